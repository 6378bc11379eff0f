//! The Rust pipeline (`examples/support`: files → snap → cross_parameterize → transfer) against
//! the Python façade's `cvp_rs.transfer` on the same real pairs, bit for bit.
//!
//! The Python package must be importable by `CVP_PYTHON` (default `python3`): the README's test
//! command installs it before `cargo test`. Without it the test fails, naming what is missing.

mod common;
#[path = "../examples/support/mod.rs"]
mod support;

use std::path::Path;
use std::process::Command;

use common::data_dir;

/// Writes every output array of `cvp_rs.transfer` as raw little-endian bytes, one file each.
const DUMP: &str = r#"
import sys, numpy as np, cvp_rs
src, tgt, feat, out = sys.argv[1:5]
tr = cvp_rs.transfer(src, tgt, feat)
cm = tr.cross_map
arrays = {
    "t2s_face": cm.target_to_source.face.astype("<i8"), "t2s_bary": cm.target_to_source.bary.astype("<f8"),
    "s2t_face": cm.source_to_target.face.astype("<i8"), "s2t_bary": cm.source_to_target.bary.astype("<f8"),
    "source_main": tr.pairs.source_main.astype("<i8"), "target_main": tr.pairs.target_main.astype("<i8"),
    "joints": tr.joints.astype("<f8"), "joint_inside": tr.joint_inside.astype("u1"),
    "joint_distance": tr.joint_distance.astype("<f8"), "armature": tr.armature.astype("<f8"),
    "bind": tr.bind.astype("<f8"), "weight_joints": tr.weight_joints.astype("<u2"),
    "weights": tr.weights.astype("<f4"), "uv": (tr.uv if tr.uv is not None else np.zeros(0)).astype("<f4"),
    "faces": tr.faces.astype("<i8"), "vertex_of_output": tr.vertex_of_output.astype("<i8"),
}
for k, a in arrays.items():
    open(f"{out}/{k}", "wb").write(np.ascontiguousarray(a).tobytes())
"#;

fn f64s<'a>(v: impl IntoIterator<Item = &'a f64>) -> Vec<u8> {
    v.into_iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn i64s(v: impl IntoIterator<Item = i64>) -> Vec<u8> {
    v.into_iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Row-major bytes of 4×4 matrices (numpy's layout).
fn mats(m: &[glam::DMat4]) -> Vec<u8> {
    f64s(
        m.iter()
            .flat_map(|m| m.transpose().to_cols_array())
            .collect::<Vec<_>>()
            .iter(),
    )
}

fn rust_arrays(src: &Path, tgt: &Path, feat: &Path) -> Vec<(&'static str, Vec<u8>)> {
    let run = support::run(src, tgt, feat).expect("the Rust pipeline runs");
    let (c, r) = (&run.cross, &run.result);
    let bary = |b: &[[f64; 3]]| f64s(b.iter().flatten());
    vec![
        ("t2s_face", i64s(c.target_to_source.face.iter().copied())),
        ("t2s_bary", bary(&c.target_to_source.bary)),
        ("s2t_face", i64s(c.source_to_target.face.iter().copied())),
        ("s2t_bary", bary(&c.source_to_target.bary)),
        (
            "source_main",
            i64s(run.pairs.main_vertex[0].iter().map(|&v| v as i64)),
        ),
        (
            "target_main",
            i64s(run.pairs.main_vertex[1].iter().map(|&v| v as i64)),
        ),
        (
            "joints",
            f64s(
                r.joints
                    .iter()
                    .flat_map(|p| p.to_array())
                    .collect::<Vec<_>>()
                    .iter(),
            ),
        ),
        (
            "joint_inside",
            r.joint_inside.iter().map(|&b| b as u8).collect(),
        ),
        ("joint_distance", f64s(&r.joint_distance)),
        ("armature", mats(&[r.armature])),
        ("bind", mats(&r.bind)),
        (
            "weight_joints",
            r.weight_joints
                .iter()
                .flat_map(|x| x.to_le_bytes())
                .collect(),
        ),
        (
            "weights",
            r.weights.iter().flat_map(|x| x.to_le_bytes()).collect(),
        ),
        (
            "uv",
            r.uv.iter()
                .flatten()
                .flatten()
                .flat_map(|x| x.to_le_bytes())
                .collect(),
        ),
        ("faces", i64s(r.faces.iter().flatten().map(|&v| v as i64))),
        (
            "vertex_of_output",
            i64s(r.vertex_of_output.iter().map(|&v| v as i64)),
        ),
    ]
}

fn check_pair(source: &str, target: &str) {
    let d = data_dir();
    let src = d.join("sources").join(source);
    let tgt = d.join("targets").join(target);
    let stem = |f: &str| {
        f.rsplit_once('.')
            .map_or(f.to_string(), |(s, _)| s.to_string())
    };
    let feat = d
        .join("features")
        .join(format!("{}__{}.json", stem(source), stem(target)));
    let out = std::env::temp_dir().join(format!(
        "cvp-parity-{}-{}",
        std::process::id(),
        stem(source)
    ));
    std::fs::create_dir_all(&out).unwrap();
    let python = std::env::var("CVP_PYTHON").unwrap_or_else(|_| "python3".into());
    let status = Command::new(&python)
        .arg("-c")
        .arg(DUMP)
        .args([&src, &tgt, &feat, &out])
        .status()
        .unwrap_or_else(|e| {
            panic!("cannot start {python} ({e}); set CVP_PYTHON to a Python with cvp_rs installed")
        });
    assert!(
        status.success(),
        "{python} could not run cvp_rs.transfer on {source} -> {target}: install the package first \
         (pip install .) or set CVP_PYTHON"
    );
    for (name, ours) in rust_arrays(&src, &tgt, &feat) {
        let theirs = std::fs::read(out.join(name)).unwrap();
        assert_eq!(
            ours.len(),
            theirs.len(),
            "{source} -> {target}: {name} sizes differ"
        );
        let first = ours.iter().zip(&theirs).position(|(a, b)| a != b);
        assert!(
            first.is_none(),
            "{source} -> {target}: {name} differs from Python's at byte {first:?}"
        );
    }
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn knight_onto_smpl_matches_python_bit_for_bit() {
    check_pair("Quaternius_KnightCharacter.glb", "SMPL_human_man.obj");
}

#[test]
fn fox_onto_husky_matches_python_bit_for_bit() {
    check_pair("Fox.glb", "Quaternius_Husky_static.obj");
}
