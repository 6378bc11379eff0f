//! The whole transfer from files, as a Rust program drives the core: shared by the `transfer`
//! example and the Python-parity integration test.

#![allow(dead_code)] // each user takes what it needs

use std::path::Path;
use std::time::Instant;

use cvp_core::complete::{
    completion_registration, mirror_check, register_and_complete, CompletionOptions, SourceSkeleton,
};
use cvp_core::cross::{cross_parameterize_guided, CrossMap, CrossParamOptions};
use cvp_core::io::features::{snap_feature_pairs, Endpoint, FeaturePairs, FeatureSide};
use cvp_core::io::{load_gltf_mesh, load_rig, Rig};
use cvp_core::mesh::{PreparedSurface, TriMesh, DEFAULT_WELD_TOLERANCE};
use cvp_core::transfer::{
    transfer, TransferOptions, TransferResult, TransferSource, TransferTarget,
};
use cvp_core::{CvpError, Result};
use glam::{DMat4, DVec3};

/// A static target mesh in its file's coordinates and vertex order.
pub struct Target {
    pub name: String,
    pub positions: Vec<DVec3>,
    pub faces: Vec<[u32; 3]>,
}

/// The file's base name: what the Python façade names surfaces by (it appears in messages).
fn base_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string())
}

/// Loads an OBJ, OFF or glTF target (PLY and STL are read by the Python façade only).
pub fn load_target(path: &Path) -> Result<Target> {
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    let (positions, faces) = match ext.as_str() {
        "obj" => {
            let m = cvp_core::io::text_mesh::load_obj(path)?;
            (m.positions, m.faces)
        }
        "off" => {
            let m = cvp_core::io::text_mesh::load_off(path)?;
            (m.positions, m.faces)
        }
        "glb" | "gltf" => {
            let m = load_gltf_mesh(path)?;
            (m.positions, m.faces)
        }
        _ => {
            return Err(CvpError::format(
                path.display(),
                "file",
                format!(
                "unsupported target format '.{ext}' (the Rust example reads .obj .off .glb .gltf)"
            ),
            ))
        }
    };
    Ok(Target {
        name: base_name(path),
        positions,
        faces,
    })
}

/// The pairs of a `cvp-features/1` file: names, source endpoints, target endpoints.
pub type PairFile = (Vec<String>, Vec<Endpoint>, Vec<Endpoint>);

/// Reads a `cvp-features/1` JSON file (the format of `tests/data/README.md`); the pairs are
/// checked and snapped by the core ([`snap_feature_pairs`]).
pub fn read_pairs(path: &Path) -> Result<PairFile> {
    let shown = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| CvpError::Io {
        path: shown.clone(),
        message: e.to_string(),
    })?;
    let bad = |item: String, message: String| CvpError::feature(&shown, item, message);
    let json: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| bad("file".into(), format!("not valid JSON: {e}")))?;
    if json.get("format").and_then(|f| f.as_str()) != Some("cvp-features/1") {
        return Err(bad("format".into(), "expected 'cvp-features/1'".into()));
    }
    let pairs = json
        .get("pairs")
        .and_then(|p| p.as_array())
        .ok_or_else(|| bad("pairs".into(), "'pairs' must be a list".into()))?;
    let endpoint = |i: usize, side: &str, v: Option<&serde_json::Value>| -> Result<Endpoint> {
        let v = v.ok_or_else(|| bad(format!("pair {i}"), format!("has no '{side}'")))?;
        if let Some(n) = v.as_i64() {
            return Ok(Endpoint::Vertex(n));
        }
        match v
            .as_array()
            .map(|a| a.iter().map(|c| c.as_f64()).collect::<Option<Vec<f64>>>())
        {
            Some(Some(c)) if c.len() == 3 => Ok(Endpoint::Position(DVec3::new(c[0], c[1], c[2]))),
            _ => Err(bad(
                format!("pair {i} {side}"),
                format!("expected a vertex index or [x, y, z], got {v}"),
            )),
        }
    };
    let mut out: PairFile = Default::default();
    for (i, p) in pairs.iter().enumerate() {
        let name = match p.get("name") {
            None => format!("pair{i}"),
            Some(n) => n
                .as_str()
                .ok_or_else(|| bad(format!("pair {i}"), "'name' must be a string".into()))?
                .to_string(),
        };
        out.0.push(name);
        out.1.push(endpoint(i, "source", p.get("source"))?);
        out.2.push(endpoint(i, "target", p.get("target"))?);
    }
    Ok(out)
}

/// Everything one run produced, with stage times in seconds.
pub struct Run {
    pub rig: Rig,
    pub target: Target,
    /// How many of `pairs` the file gave (the rest the completion added).
    pub given: usize,
    pub pairs: FeaturePairs,
    pub cross: CrossMap,
    pub result: TransferResult,
    pub times: Vec<(&'static str, f64)>,
}

/// Source rig + target mesh + feature file → the transferred rig, with the core's defaults (the
/// same as `cvp_rs.transfer`'s).
pub fn run(source: &Path, target: &Path, features: &Path) -> Result<Run> {
    let mut times = Vec::new();
    let t = Instant::now();
    let rig = load_rig(source)?;
    let tgt = load_target(target)?;
    let (names, src_ends, tgt_ends) = read_pairs(features)?;
    times.push(("load", t.elapsed().as_secs_f64()));

    let t = Instant::now();
    let prepare = |name: String, p: &[DVec3], f: &[[u32; 3]]| -> Result<PreparedSurface> {
        let mesh = TriMesh::new(name, p.to_vec(), f.to_vec())?;
        PreparedSurface::new(&mesh, DEFAULT_WELD_TOLERANCE, Default::default())
    };
    let ss = prepare(base_name(source), &rig.positions, &rig.faces)?;
    let ts = prepare(tgt.name.clone(), &tgt.positions, &tgt.faces)?;
    let pairs = snap_feature_pairs(
        &features.display().to_string(),
        &names,
        FeatureSide {
            surface: &ss,
            endpoints: &src_ends,
            to_surface: rig.mesh_to_skin,
            label: "source",
        },
        FeatureSide {
            surface: &ts,
            endpoints: &tgt_ends,
            to_surface: DMat4::IDENTITY,
            label: "target",
        },
    )?;
    times.push(("prepare", t.elapsed().as_secs_f64()));

    // The given pairs are completed unless they describe a mirror image (as `cvp_rs.transfer`).
    let t = Instant::now();
    let at = |pos: &[DVec3], raw: &[u32]| raw.iter().map(|&v| pos[v as usize]).collect::<Vec<_>>();
    let mirror = mirror_check(
        &at(&rig.positions, &pairs.raw_vertex[0]),
        &at(&tgt.positions, &pairs.raw_vertex[1]),
    );
    let given = pairs.len();
    let (pairs, guide) = if mirror.mirrored {
        (pairs, None)
    } else {
        let sk = SourceSkeleton::from_skinning(
            rig.skeleton.iter().map(|j| j.name.clone()).collect(),
            rig.skeleton
                .iter()
                .map(|j| j.parent.map_or(-1, |p| p as i32))
                .collect(),
            rig.skeleton
                .iter()
                .map(|j| j.inverse_bind.inverse().w_axis.truncate())
                .collect(),
            &rig.joints,
            &rig.weights,
            &ss,
        )?;
        let (reg, c) = register_and_complete(
            &ss,
            &ts,
            &sk,
            (&pairs.main_vertex[0], &pairs.main_vertex[1], &pairs.names),
            &completion_registration(),
            &CompletionOptions::default(),
        )?;
        (c.extend(&pairs, &ss, &ts), Some(reg.positions))
    };
    times.push(("complete", t.elapsed().as_secs_f64()));

    let t = Instant::now();
    let cross = cross_parameterize_guided(
        &ss,
        &ts,
        &pairs.main_vertex[0],
        &pairs.main_vertex[1],
        &pairs.names,
        &CrossParamOptions::default(),
        guide.as_deref(),
    )?;
    times.push(("cross_parameterize", t.elapsed().as_secs_f64()));

    let t = Instant::now();
    let ibm: Vec<DMat4> = rig.skeleton.iter().map(|j| j.inverse_bind).collect();
    let parents: Vec<Option<usize>> = rig.skeleton.iter().map(|j| j.parent).collect();
    let result = transfer(
        &TransferSource::from_rig(&rig, &ibm, &parents, &ss),
        &TransferTarget {
            positions: &tgt.positions,
            faces: &tgt.faces,
            surface: &ts,
        },
        &pairs,
        (&cross).into(),
        &TransferOptions::default(),
    )?;
    times.push(("transfer", t.elapsed().as_secs_f64()));
    Ok(Run {
        rig,
        target: tgt,
        given,
        pairs,
        cross,
        result,
        times,
    })
}
