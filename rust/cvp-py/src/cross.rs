//! Binding of the consistent surface parameterization (`cvp_core::cross`).

use cvp_core::cross::map_reprojection::{MapReprojectionStats, ReprojectionOptions};
use cvp_core::cross::{
    cross_parameterize_guided as core_cross, BaseShape, CrossParamOptions, SurfacePoints,
};
use std::sync::Arc;

use cvp_core::mesh::PreparedSurface;
use numpy::{PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::convert::{arr1, arr2, faces_to_numpy, points_from_numpy, points_to_numpy};
use crate::errors::{run, ArgumentError};

pub(crate) fn indices(name: &str, a: &PyReadonlyArray1<'_, i64>) -> PyResult<Vec<u32>> {
    a.as_array()
        .iter()
        .map(|&v| {
            u32::try_from(v)
                .map_err(|_| ArgumentError::new_err(format!("{name}: index {v} is out of range")))
        })
        .collect()
}

fn points_dict<'py>(py: Python<'py>, p: &SurfacePoints) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("face", arr1(py, p.face.clone()))?;
    d.set_item(
        "bary",
        arr2(py, p.bary.iter().flatten().copied().collect(), 3)?,
    )?;
    Ok(d)
}

/// A surface welded and analysed by `prepare_surface`, kept on the Rust side so that
/// `cross_parameterize` works on exactly the surface (and main component) the Python façade
/// indexed its features on, without preparing it a second time.
#[pyclass(name = "PreparedSurface", module = "cvp_rs._core", frozen)]
pub struct PreparedSurfaceHandle(pub Arc<PreparedSurface>);

#[pymethods]
impl PreparedSurfaceHandle {
    fn __repr__(&self) -> String {
        format!(
            "PreparedSurface('{}': {} main vertices, {} main faces)",
            self.0.name,
            self.0.main_positions.len(),
            self.0.main_faces.len()
        )
    }
}

/// The reprojection's statistics as the Python façade reports them.
fn reprojection_dict<'py>(
    py: Python<'py>,
    st: &MapReprojectionStats,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let t2s = PyDict::new(py);
    match &st.target_to_source {
        Some(x) => {
            t2s.set_item("rounds", x.rounds)?;
            t2s.set_item("lowpass_steps", x.lowpass_steps)?;
            t2s.set_item("radius", x.radius)?;
            t2s.set_item("moved_mean", x.moved_mean)?;
            t2s.set_item("moved_max", x.moved_max)?;
            t2s.set_item("last_round_move_max", x.last_round_move_max)?;
        }
        None => t2s.set_item("rounds", 0)?,
    }
    let s2t = PyDict::new(py);
    match &st.source_to_target {
        Some(x) => {
            s2t.set_item("inverted", x.inverted)?;
            s2t.set_item("kept", x.kept)?;
            s2t.set_item("moved_mean", x.moved_mean)?;
            s2t.set_item("moved_max", x.moved_max)?;
        }
        None => s2t.set_item("inverted", 0)?,
    }
    d.set_item("target_to_source", t2s)?;
    d.set_item("source_to_target", s2t)?;
    Ok(d)
}

/// Cross-parameterizes two prepared surfaces given matching main-surface feature vertices.
#[pyfunction]
#[pyo3(signature = (source, target, source_features, target_features, names,
    min_working_vertices=1500, max_subdivisions=3, migration_smoothing_sweeps=0, base_shape="equilateral",
    split_rounds=cvp_core::cross::path_network::SPLIT_ROUNDS, reproject_rounds=6,
    reproject_lowpass_steps=5, reproject_radius=0.03, guide=None))]
#[allow(clippy::too_many_arguments)]
pub fn cross_parameterize<'py>(
    py: Python<'py>,
    source: &PreparedSurfaceHandle,
    target: &PreparedSurfaceHandle,
    source_features: PyReadonlyArray1<'py, i64>,
    target_features: PyReadonlyArray1<'py, i64>,
    names: Vec<String>,
    min_working_vertices: usize,
    max_subdivisions: usize,
    migration_smoothing_sweeps: usize,
    base_shape: &str,
    split_rounds: usize,
    reproject_rounds: usize,
    reproject_lowpass_steps: usize,
    reproject_radius: f64,
    guide: Option<PyReadonlyArray2<'py, f64>>,
) -> PyResult<Py<PyDict>> {
    let guide = guide
        .map(|g| points_from_numpy("guide", "registered source positions", &g))
        .transpose()?;
    let sfeat = indices("source_features", &source_features)?;
    let tfeat = indices("target_features", &target_features)?;
    let base_shape = match base_shape {
        "path_lengths" => BaseShape::PathLengths,
        "equilateral" => BaseShape::Equilateral,
        other => {
            return Err(ArgumentError::new_err(format!(
                "base_shape: '{other}' is not 'path_lengths' or 'equilateral'"
            )))
        }
    };
    let opts = CrossParamOptions {
        base_shape,
        min_working_vertices,
        max_subdivisions,
        migration_smoothing_sweeps,
        split_rounds,
        reprojection: ReprojectionOptions {
            rounds: reproject_rounds,
            lowpass_steps: reproject_lowpass_steps,
            radius: reproject_radius,
        },
    };
    if !(reproject_radius.is_finite() && reproject_radius > 0.0) {
        return Err(ArgumentError::new_err(format!(
            "reproject_radius: must be positive and finite, not {reproject_radius}"
        )));
    }
    let (s, t) = (source.0.clone(), target.0.clone());
    let cm = run(py, "cross_parameterize", || {
        core_cross(&s, &t, &sfeat, &tfeat, &names, &opts, guide.as_deref())
    })?;
    let d = PyDict::new(py);
    d.set_item("base_triangles", faces_to_numpy(py, &cm.base_triangles)?)?;
    d.set_item(
        "path_ends",
        arr2(
            py,
            cm.path_ends.iter().flatten().map(|&v| v as i64).collect(),
            2,
        )?,
    )?;
    for (k, key) in ["source_paths", "target_paths"].iter().enumerate() {
        let l = PyList::empty(py);
        for path in &cm.paths[k] {
            l.append(points_to_numpy(py, path)?)?;
        }
        d.set_item(*key, l)?;
    }
    d.set_item(
        "source_patch",
        arr1(py, cm.face_patch[0].iter().map(|&p| p as i64).collect()),
    )?;
    d.set_item(
        "target_patch",
        arr1(py, cm.face_patch[1].iter().map(|&p| p as i64).collect()),
    )?;
    d.set_item("target_to_source", points_dict(py, &cm.target_to_source)?)?;
    d.set_item("source_to_target", points_dict(py, &cm.source_to_target)?)?;
    let st = &cm.stats;
    let s = PyDict::new(py);
    let n = &st.network;
    s.set_item("paths_traced", n.paths_traced)?;
    s.set_item("tree_paths", n.tree_paths)?;
    s.set_item("split_paths", n.split_paths)?;
    s.set_item("candidates_evaluated", n.candidates_evaluated)?;
    s.set_item("rejected_already_joined", n.rejected_already_joined)?;
    s.set_item("rejected_same_feature", n.rejected_same_feature)?;
    s.set_item("rejected_no_consistent_path", n.rejected_no_consistent_path)?;
    s.set_item("rejected_detour", n.rejected_detour)?;
    s.set_item("local_splits", n.local_splits.to_vec())?;
    s.set_item("final_chords_split", n.final_chords_split.to_vec())?;
    s.set_item("subdivisions", st.subdivisions.to_vec())?;
    s.set_item("working_vertices", st.working_vertices.to_vec())?;
    s.set_item("steiner_vertices", st.steiner_vertices.to_vec())?;
    s.set_item("flipped_triangles", st.flipped_triangles.to_vec())?;
    s.set_item("degenerate_triangles", st.degenerate_triangles.to_vec())?;
    s.set_item("images_in_filled_holes", st.images_in_filled_holes.to_vec())?;
    s.set_item("features_mirrored", st.features_mirrored)?;
    let sm = PyList::empty(py);
    for (x, &rev) in st
        .migration_smoothing
        .iter()
        .zip(&st.migration_smoothing_reverted)
    {
        let dd = PyDict::new(py);
        dd.set_item("iterations", x.iterations)?;
        dd.set_item("migrated", x.migrated)?;
        dd.set_item("last_max_move", x.last_max_move)?;
        dd.set_item("flipped_before", x.flipped_before)?;
        dd.set_item("flipped_after", x.flipped)?;
        dd.set_item("reverted", rev)?;
        sm.append(dd)?;
    }
    s.set_item("migration_smoothing", sm)?;
    s.set_item("reprojection", reprojection_dict(py, &st.reprojection)?)?;
    let dist = PyList::empty(py);
    for x in &st.distortion {
        let dd = PyDict::new(py);
        dd.set_item("area_log2_median", x.area_log2_median)?;
        dd.set_item("area_log2_p95", x.area_log2_p95)?;
        dd.set_item("area_log2_max", x.area_log2_max)?;
        dist.append(dd)?;
    }
    s.set_item("distortion", dist)?;
    s.set_item(
        "patch_area_share",
        [
            st.patch_area_share[0].clone(),
            st.patch_area_share[1].clone(),
        ],
    )?;
    let times = PyDict::new(py);
    for (k, v) in &st.times {
        times.set_item(k, v)?;
    }
    s.set_item("times", times)?;
    d.set_item("stats", s)?;
    Ok(d.unbind())
}
