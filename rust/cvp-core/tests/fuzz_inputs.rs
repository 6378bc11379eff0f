//! Replays the fuzz corpus and every crash the fuzzers found (tests/fuzz/, see
//! benches/README.md "Fuzzing") through the readers: each input loads or gives a `CvpError`
//! that names the input; a panic fails the test.

use std::path::{Path, PathBuf};

use cvp_core::io::text_mesh::{load_obj_from_slice, load_off_from_slice};
use cvp_core::io::{load_gltf_mesh_from_slice, load_rig_from_slice};
use cvp_core::CvpError;

/// The fuzz targets' allocator (`rust/fuzz/src/lib.rs`, compiled into this test too): one
/// allocation over 256 MiB aborts the test, so that an input that once allocated gigabytes (of
/// lazily mapped zeros, say) fails here as it did in the fuzzer.
#[allow(dead_code)]
#[path = "../../fuzz/src/lib.rs"]
mod capped;

#[global_allocator]
static ALLOC: capped::CappedAlloc = capped::CappedAlloc;

fn inputs(target: &str) -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fuzz");
    let mut out = Vec::new();
    for kind in ["corpus", "regressions"] {
        let Ok(dir) = std::fs::read_dir(root.join(kind).join(target)) else {
            continue;
        };
        for e in dir {
            let p = e.unwrap().path();
            if p.is_file() && p.file_name().is_some_and(|n| n != "README.md") {
                out.push(p);
            }
        }
    }
    out.sort();
    assert!(
        out.len() >= 10,
        "{target}: only {} fuzz inputs under {}",
        out.len(),
        root.display()
    );
    out
}

fn check<T>(path: &Path, reader: &str, r: Result<T, CvpError>) -> bool {
    match r {
        Ok(_) => true,
        Err(e) => {
            let shown = e.to_string();
            assert!(
                shown.starts_with("<fuzz>: "),
                "{} via {reader}: the error does not name the input: {shown}",
                path.display()
            );
            false
        }
    }
}

#[test]
fn gltf_fuzz_inputs_load_or_give_an_error() {
    let (mut ok, files) = (0, inputs("gltf"));
    for p in &files {
        let data = std::fs::read(p).unwrap();
        ok += check(p, "load_rig", load_rig_from_slice(&data, "<fuzz>", None)) as usize;
        ok += check(
            p,
            "load_gltf_mesh",
            load_gltf_mesh_from_slice(&data, "<fuzz>", None),
        ) as usize;
    }
    println!("gltf: {} inputs, {ok} loads succeeded", files.len());
    assert!(
        ok > 0,
        "no fuzz input loads: the corpus exercises only the error paths"
    );
}

#[test]
fn text_mesh_fuzz_inputs_load_or_give_an_error() {
    let (mut ok, files) = (0, inputs("text_mesh"));
    for p in &files {
        let data = std::fs::read(p).unwrap();
        ok += check(p, "load_obj", load_obj_from_slice(&data, "<fuzz>")) as usize;
        ok += check(p, "load_off", load_off_from_slice(&data, "<fuzz>")) as usize;
    }
    println!("text_mesh: {} inputs, {ok} loads succeeded", files.len());
    assert!(
        ok > 0,
        "no fuzz input loads: the corpus exercises only the error paths"
    );
}
