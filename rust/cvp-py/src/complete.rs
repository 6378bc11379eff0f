//! Binding of the feature-set completion (`cvp_core::complete`), with the registration it
//! reads the target positions from.

use cvp_core::complete::{
    complete_features as core_complete, CompletionOptions, ProposedPair, SourceSkeleton,
};
use cvp_core::register::{register as core_register, RegistrationOptions};
use glam::DVec3;
use numpy::{PyReadonlyArray1, PyReadonlyArray2};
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

fn direction(name: &str, v: Vec<f64>) -> PyResult<DVec3> {
    if v.len() != 3 {
        return Err(ArgumentError::new_err(format!(
            "{name}: expected 3 components, got {}",
            v.len()
        )));
    }
    Ok(DVec3::new(v[0], v[1], v[2]))
}

/// Registers the source onto the target through the given pairs (default options), then
/// completes the pairs from the source's skeleton (`cvp_core::complete::complete_features`).
/// Returns `added` and `skipped` (dicts: name, kind, joint, source and target main vertices,
/// reason), `registered` (the source's main vertices on the target) and `registration_stats`.
#[pyfunction]
#[pyo3(signature = (source, target, source_features, target_features, names, joint_names,
    parents, joint_positions, deforming, dominant, up, facing, spacing=0.05, max_distance=0.03,
    min_bone=0.03))]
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
    deforming: Vec<bool>,
    dominant: PyReadonlyArray1<'py, i64>,
    up: Vec<f64>,
    facing: Vec<f64>,
    spacing: f64,
    max_distance: f64,
    min_bone: f64,
) -> PyResult<Py<PyDict>> {
    let sfeat = indices("source_features", &source_features)?;
    let tfeat = indices("target_features", &target_features)?;
    let dominant: Vec<i32> = dominant
        .as_array()
        .iter()
        .map(|&d| i32::try_from(d).unwrap_or(i32::MAX))
        .collect();
    let sk = SourceSkeleton {
        names: joint_names,
        parents,
        positions: points_from_numpy("joint_positions", "bind positions", &joint_positions)?,
        deforming,
        dominant,
        up: direction("up", up)?,
        facing: direction("facing", facing)?,
    };
    let opts = CompletionOptions {
        spacing,
        max_distance,
        min_bone,
        ..CompletionOptions::default()
    };
    let (s, t) = (source.0.clone(), target.0.clone());
    let (reg, c) = run(py, "complete_features", || {
        let reg = core_register(&s, &t, &sfeat, &tfeat, &RegistrationOptions::default())?;
        let c = core_complete(&s, &t, &sk, (&sfeat, &tfeat, &names), &reg, &opts)?;
        Ok((reg, c))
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
