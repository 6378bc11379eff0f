//! `cargo run --release --example transfer -- SOURCE.glb TARGET.obj PAIRS.json`
//!
//! Gives TARGET the skeleton, weights and UVs of SOURCE through the feature pairs, with the core
//! alone (no Python), and prints a summary, the largest rest-pose corrections among it (the bind
//! frames in `TransferResult::bind` carry them; `TransferOptions::rest_correction = false` keeps
//! the source's). Writing glTF is the Python façade's job
//! (`cvp-rs transfer`); this shows what a Rust tool gets from `cvp_core::transfer::transfer`.

mod support;

use std::path::PathBuf;
use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<PathBuf> = std::env::args_os().skip(1).map(PathBuf::from).collect();
    let [source, target, features] = args.as_slice() else {
        eprintln!("usage: transfer SOURCE.glb TARGET.(obj|off|glb) PAIRS.json");
        return ExitCode::from(2);
    };
    let run = match support::run(source, target, features) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let r = &run.result;
    let names: Vec<&str> = run.rig.skeleton.iter().map(|j| j.name.as_str()).collect();
    let outside: Vec<&str> = (0..names.len())
        .filter(|&j| !r.joint_inside[j])
        .map(|j| names[j])
        .collect();
    let k = r.max_influences;
    let n = run.target.positions.len();
    let dominant_joints = {
        let mut d: Vec<u16> = (0..n).map(|v| r.weight_joints[v * k]).collect();
        d.sort_unstable();
        d.dedup();
        d.len()
    };
    println!(
        "{} ({} joints, {} clips) -> {} ({} vertices), {} feature pairs ({} given, {} added{})",
        source.display(),
        names.len(),
        run.rig.clips.len(),
        target.display(),
        run.target.positions.len(),
        run.pairs.len(),
        run.given,
        run.pairs.len() - run.given,
        if run.pairs.len() == run.given {
            "; a mirror image is not completed"
        } else {
            ""
        }
    );
    println!(
        "cross-parameterization: {} base triangles, {} paths, {} local splits",
        run.cross.base_triangles.len(),
        run.cross.path_ends.len(),
        run.cross.stats.network.local_splits.iter().sum::<usize>()
    );
    println!(
        "joints: {} mapped, {} outside the target{}",
        names.len(),
        outside.len(),
        if outside.is_empty() {
            String::new()
        } else {
            format!(" ({})", outside.join(", "))
        }
    );
    println!("weights: {n} vertices x {k} influences, {dominant_joints} joints dominate somewhere");
    let angles = r.rest_correction.angles_degrees();
    let mut order: Vec<usize> = (0..names.len()).collect();
    order.sort_by(|&a, &b| angles[b].total_cmp(&angles[a]));
    let top: Vec<String> = order
        .iter()
        .take(3)
        .map(|&j| {
            format!(
                "{} {:.1} deg ({})",
                names[j],
                angles[j],
                r.rest_correction.kind[j].name()
            )
        })
        .collect();
    println!("rest pose: largest corrections {}", top.join(", "));
    match &r.uv {
        Some(_) => println!(
            "uvs: copied, {} vertices split along seams",
            r.uv_seam_vertices_split
        ),
        None => println!("uvs: none (the source has no TEXCOORD_0)"),
    }
    let total: f64 = run.times.iter().map(|t| t.1).sum();
    let stages: Vec<String> = run
        .times
        .iter()
        .map(|(s, t)| format!("{s} {:.0} ms", t * 1e3))
        .collect();
    println!("time: {:.0} ms ({})", total * 1e3, stages.join(", "));
    ExitCode::SUCCESS
}
