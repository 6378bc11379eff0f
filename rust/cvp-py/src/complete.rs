//! Binding of the feature-set completion (`cvp_core::complete`), with the registration it
//! reads the target positions from.

use cvp_core::complete::{
    completion_registration, mirror_check as core_mirror_check, register_and_complete,
    CompletionOptions, ProposedPair, SourceSkeleton,
};
use numpy::{PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::convert::{points_from_numpy, points_to_numpy};
use crate::cross::{indices, PreparedSurfaceHandle};
use crate::errors::{run, ArgumentError};

fn proposed<'py>(py: Python<'py>, list: &[ProposedPair]) -> PyResult<Bound<'py, PyList>> {
    let out = PyList::empty(py);
    for p in list {
        let d = PyDict::new(py);
        d.set_item("name", &p.name)?;
        d.set_item("kind", format!("{:?}", p.kind).to_lowercase())?;
        d.set_item("joint", p.joint)?;
        d.set_item("source", p.source)?;
        d.set_item(
            "target",
            if p.target == u32::MAX {
                -1
            } else {
                p.target as i64
            },
        )?;
        d.set_item("reason", &p.reason)?;
        out.append(d)?;
    }
    Ok(out)
}

/// Registers the source onto the target through the given pairs (default options), then
/// completes the pairs from the source's skeleton (`cvp_core::complete::register_and_complete`;
/// the skeleton from `SourceSkeleton::from_skinning`: raw `joints`/`weights` (N, 8)).
/// Returns `added` and `skipped` (dicts: name, kind, joint, source and target main vertices,
/// reason), `registered` (the source's main vertices on the target) and `registration_stats`.
#[pyfunction]
#[pyo3(signature = (source, target, source_features, target_features, names, joint_names,
    parents, joint_positions, joints, weights, spacing=0.05, max_distance=0.03, min_bone=0.03))]
#[allow(clippy::too_many_arguments)]
pub fn complete_features<'py>(
    py: Python<'py>,
    source: &PreparedSurfaceHandle,
    target: &PreparedSurfaceHandle,
    source_features: PyReadonlyArray1<'py, i64>,
    target_features: PyReadonlyArray1<'py, i64>,
    names: Vec<String>,
    joint_names: Vec<String>,
    parents: Vec<i32>,
    joint_positions: PyReadonlyArray2<'py, f64>,
    joints: PyReadonlyArray2<'py, u16>,
    weights: PyReadonlyArray2<'py, f32>,
    spacing: f64,
    max_distance: f64,
    min_bone: f64,
) -> PyResult<Py<PyDict>> {
    let sfeat = indices("source_features", &source_features)?;
    let tfeat = indices("target_features", &target_features)?;
    let rows8 = |what: &str, shape: &[usize]| -> PyResult<()> {
        if shape[1] != 8 {
            return Err(ArgumentError::new_err(format!(
                "{what}: expected shape (N, 8), got {shape:?}"
            )));
        }
        Ok(())
    };
    rows8("joints", joints.shape())?;
    rows8("weights", weights.shape())?;
    let js: Vec<[u16; 8]> = joints
        .as_array()
        .rows()
        .into_iter()
        .map(|r| std::array::from_fn(|k| r[k]))
        .collect();
    let ws: Vec<[f32; 8]> = weights
        .as_array()
        .rows()
        .into_iter()
        .map(|r| std::array::from_fn(|k| r[k]))
        .collect();
    let positions = points_from_numpy("joint_positions", "bind positions", &joint_positions)?;
    let opts = CompletionOptions {
        spacing,
        max_distance,
        min_bone,
        ..CompletionOptions::default()
    };
    let (s, t) = (source.0.clone(), target.0.clone());
    let (reg, c) = run(py, "complete_features", || {
        let sk = SourceSkeleton::from_skinning(joint_names, parents, positions, &js, &ws, &s)?;
        register_and_complete(
            &s,
            &t,
            &sk,
            (&sfeat, &tfeat, &names),
            &completion_registration(),
            &opts,
        )
    })?;
    let out = PyDict::new(py);
    out.set_item("added", proposed(py, &c.added)?)?;
    out.set_item("skipped", proposed(py, &c.skipped)?)?;
    out.set_item("registered", points_to_numpy(py, &reg.positions)?)?;
    let st = PyDict::new(py);
    st.set_item("landmark_residual_max", reg.stats.landmark_residual_max)?;
    st.set_item("mean_distance", reg.stats.mean_distance)?;
    st.set_item("max_distance", reg.stats.max_distance)?;
    st.set_item("affine_prealignment", reg.stats.affine_prealignment)?;
    out.set_item("registration_stats", st)?;
    Ok(out.unbind())
}

/// `cvp_core::complete::mirror_check`: (mirrored, ratio) of matching source and target points.
#[pyfunction]
pub fn mirror_check<'py>(
    source: PyReadonlyArray2<'py, f64>,
    target: PyReadonlyArray2<'py, f64>,
) -> PyResult<(bool, f64)> {
    let s = points_from_numpy("source", "feature points", &source)?;
    let t = points_from_numpy("target", "feature points", &target)?;
    if s.len() != t.len() || s.is_empty() {
        return Err(ArgumentError::new_err(format!(
            "mirror_check: {} source and {} target points (equal, at least one)",
            s.len(),
            t.len()
        )));
    }
    let c = core_mirror_check(&s, &t);
    Ok((c.mirrored, c.ratio))
}
