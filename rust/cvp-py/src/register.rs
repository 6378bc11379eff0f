//! Binding of the landmark-constrained non-rigid registration (`cvp_core::register`).

use cvp_core::register::{register as core_register, RegistrationOptions};
use numpy::PyReadonlyArray1;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{arr1, arr2, points_to_numpy};
use crate::cross::{indices, PreparedSurfaceHandle};
use crate::errors::run;

/// Registers the source's main surface onto the target's through matching main-surface
/// feature vertices. Returns `positions` (the source's main vertices deformed, target
/// coordinates), `target_face` / `bary` (each one's closest point on the target's main
/// surface) and `stats`. Defaults are `RegistrationOptions::default()`'s.
#[pyfunction]
#[pyo3(signature = (source, target, source_features, target_features, stiffness=None,
    steps_per_stage=None, landmark_weight=None, backward_weight=None, backward_samples=None, min_normal_cos=None,
    max_distance_start=None, max_distance_end=None, gamma=None, convergence=None, max_anisotropy=None))]
#[allow(clippy::too_many_arguments)]
pub fn register<'py>(
    py: Python<'py>,
    source: &PreparedSurfaceHandle,
    target: &PreparedSurfaceHandle,
    source_features: PyReadonlyArray1<'py, i64>,
    target_features: PyReadonlyArray1<'py, i64>,
    stiffness: Option<Vec<f64>>,
    steps_per_stage: Option<usize>,
    landmark_weight: Option<f64>,
    backward_weight: Option<f64>,
    backward_samples: Option<usize>,
    min_normal_cos: Option<f64>,
    max_distance_start: Option<f64>,
    max_distance_end: Option<f64>,
    gamma: Option<f64>,
    convergence: Option<f64>,
    max_anisotropy: Option<f64>,
) -> PyResult<Py<PyDict>> {
    let sfeat = indices("source_features", &source_features)?;
    let tfeat = indices("target_features", &target_features)?;
    let d = RegistrationOptions::default();
    let opts = RegistrationOptions {
        stiffness: stiffness.unwrap_or(d.stiffness),
        steps_per_stage: steps_per_stage.unwrap_or(d.steps_per_stage),
        landmark_weight: landmark_weight.unwrap_or(d.landmark_weight),
        backward_weight: backward_weight.unwrap_or(d.backward_weight),
        backward_samples: backward_samples.unwrap_or(d.backward_samples),
        min_normal_cos: min_normal_cos.unwrap_or(d.min_normal_cos),
        max_distance_start: max_distance_start.unwrap_or(d.max_distance_start),
        max_distance_end: max_distance_end.unwrap_or(d.max_distance_end),
        gamma: gamma.unwrap_or(d.gamma),
        convergence: convergence.unwrap_or(d.convergence),
        max_anisotropy: max_anisotropy.unwrap_or(d.max_anisotropy),
    };
    let (s, t) = (source.0.clone(), target.0.clone());
    let r = run(py, "register", || {
        core_register(&s, &t, &sfeat, &tfeat, &opts)
    })?;
    let out = PyDict::new(py);
    out.set_item("positions", points_to_numpy(py, &r.positions)?)?;
    out.set_item(
        "target_face",
        arr1(py, r.closest.iter().map(|c| c.0 as i64).collect()),
    )?;
    out.set_item(
        "bary",
        arr2(py, r.closest.iter().flat_map(|c| c.1).collect(), 3)?,
    )?;
    let st = PyDict::new(py);
    st.set_item("stages", r.stats.stages)?;
    st.set_item("steps", r.stats.steps)?;
    st.set_item("landmark_residual_max", r.stats.landmark_residual_max)?;
    st.set_item("mean_distance", r.stats.mean_distance)?;
    st.set_item("max_distance", r.stats.max_distance)?;
    st.set_item("accepted_forward", r.stats.accepted_forward)?;
    st.set_item("accepted_backward", r.stats.accepted_backward)?;
    st.set_item("affine_prealignment", r.stats.affine_prealignment)?;
    out.set_item("stats", st)?;
    Ok(out.unbind())
}
