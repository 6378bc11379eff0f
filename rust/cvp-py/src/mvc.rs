//! Mean value coordinates and the volume map (`cvp_core::volume`): numpy in, numpy out.

use cvp_core::volume;
use numpy::PyReadonlyArray2;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{
    arr1, arr2, faces_from_numpy, indices_from_numpy, matrix_from_numpy, points_from_numpy,
    surface_points_to_numpy,
};
use crate::errors::run;

/// (P, V) mean value coordinates of `points` with respect to the closed cage.
#[pyfunction]
fn mvc_weights<'py>(
    py: Python<'py>,
    vertices: PyReadonlyArray2<'py, f64>,
    faces: PyReadonlyArray2<'py, i64>,
    points: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, PyAny>> {
    let v = points_from_numpy("cage", "vertices", &vertices)?;
    let f = faces_from_numpy("cage", &faces, v.len())?;
    let x = points_from_numpy("mvc_weights", "points", &points)?;
    let nv = v.len();
    let w = run(py, "mvc_weights", || volume::mvc_weights(&v, &f, &x))?;
    arr2(py, w, nv)
}

/// (P, D) interpolation Σ λ_i(x) values_i, without forming the weight matrix.
#[pyfunction]
fn mvc_interpolate<'py>(
    py: Python<'py>,
    vertices: PyReadonlyArray2<'py, f64>,
    faces: PyReadonlyArray2<'py, i64>,
    points: PyReadonlyArray2<'py, f64>,
    values: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, PyAny>> {
    let v = points_from_numpy("cage", "vertices", &vertices)?;
    let f = faces_from_numpy("cage", &faces, v.len())?;
    let x = points_from_numpy("mvc_interpolate", "points", &points)?;
    let (vals, dims) = matrix_from_numpy("mvc_interpolate", "values", &values)?;
    let out = run(py, "mvc_interpolate", || {
        volume::mvc_interpolate(&v, &f, &x, &vals, dims)
    })?;
    arr2(py, out, dims)
}

/// A checked cage kept across calls (`cvp_core::volume::Cage`): the closed-manifold check and the
/// per-face tables are built once.
#[pyclass(name = "MvcCage", module = "cvp_rs._core", frozen)]
pub struct PyMvcCage {
    cage: volume::Cage,
}

#[pymethods]
impl PyMvcCage {
    #[new]
    fn new(
        py: Python<'_>,
        vertices: PyReadonlyArray2<'_, f64>,
        faces: PyReadonlyArray2<'_, i64>,
    ) -> PyResult<Self> {
        let v = points_from_numpy("cage", "vertices", &vertices)?;
        let f = faces_from_numpy("cage", &faces, v.len())?;
        let cage = run(py, "MvcCage", || volume::Cage::new("cage", &v, &f))?;
        Ok(PyMvcCage { cage })
    }

    #[getter]
    fn vertex_count(&self) -> usize {
        self.cage.vertex_count()
    }

    #[getter]
    fn face_count(&self) -> usize {
        self.cage.face_count()
    }

    /// (P, V) mean value coordinates of `points`.
    fn weights<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let x = points_from_numpy("MvcCage.weights", "points", &points)?;
        let w = run(py, "MvcCage.weights", || self.cage.weights(&x))?;
        arr2(py, w, self.cage.vertex_count())
    }

    /// (P, D) Σ λ_i(x) values_i.
    fn interpolate<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
        values: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let x = points_from_numpy("MvcCage.interpolate", "points", &points)?;
        let (vals, dims) = matrix_from_numpy("MvcCage.interpolate", "values", &values)?;
        let out = run(py, "MvcCage.interpolate", || {
            self.cage.interpolate(&x, &vals, dims)
        })?;
        arr2(py, out, dims)
    }

    /// The volume map through this cage: dict with positions (P, 3), inside (P,), distance (P,).
    fn map_points<'py>(
        &self,
        py: Python<'py>,
        cage_images: PyReadonlyArray2<'py, f64>,
        points: PyReadonlyArray2<'py, f64>,
        target_vertices: PyReadonlyArray2<'py, f64>,
        target_faces: PyReadonlyArray2<'py, i64>,
    ) -> PyResult<Py<PyDict>> {
        let ci = points_from_numpy("MvcCage.map_points", "cage_images", &cage_images)?;
        let x = points_from_numpy("MvcCage.map_points", "points", &points)?;
        let tv = points_from_numpy("target", "vertices", &target_vertices)?;
        let tf = faces_from_numpy("target", &target_faces, tv.len())?;
        let m = run(py, "MvcCage.map_points", || {
            self.cage.map_points(&ci, &x, &tv, &tf)
        })?;
        volume_map_dict(py, m)
    }
}

/// The volume map's result as a dict (positions, inside, distance).
fn volume_map_dict(py: Python<'_>, m: volume::VolumeMap) -> PyResult<Py<PyDict>> {
    let d = PyDict::new(py);
    d.set_item(
        "positions",
        arr2(
            py,
            m.positions.iter().flat_map(|p| p.to_array()).collect(),
            3,
        )?,
    )?;
    d.set_item("inside", arr1(py, m.inside))?;
    d.set_item("distance", arr1(py, m.distance))?;
    Ok(d.unbind())
}

/// The cage a surface map gives the volume map (`cvp_core::volume::surface_cage`):
/// (vertices, faces, images) of the closed main surface.
#[pyfunction]
fn surface_cage<'py>(
    py: Python<'py>,
    surface: &crate::cross::PreparedSurfaceHandle,
    main_images: PyReadonlyArray2<'py, f64>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let images = points_from_numpy("surface_cage", "main_images", &main_images)?;
    let s = surface.0.clone();
    let c = run(py, "surface_cage", || volume::surface_cage(&s, &images))?;
    Ok((
        crate::convert::points_to_numpy(py, &c.vertices)?,
        crate::convert::faces_to_numpy(py, &c.faces)?,
        crate::convert::points_to_numpy(py, &c.images)?,
    ))
}

/// Maps points through the cage (vertex i → cage_images[i]) and locates them on the target:
/// dict with positions (P, 3), inside (P,) bool, distance (P,) f64.
#[pyfunction]
fn volume_map<'py>(
    py: Python<'py>,
    cage_vertices: PyReadonlyArray2<'py, f64>,
    cage_faces: PyReadonlyArray2<'py, i64>,
    cage_images: PyReadonlyArray2<'py, f64>,
    points: PyReadonlyArray2<'py, f64>,
    target_vertices: PyReadonlyArray2<'py, f64>,
    target_faces: PyReadonlyArray2<'py, i64>,
) -> PyResult<Py<PyDict>> {
    let cv = points_from_numpy("cage", "vertices", &cage_vertices)?;
    let cf = faces_from_numpy("cage", &cage_faces, cv.len())?;
    let ci = points_from_numpy("volume_map", "cage_images", &cage_images)?;
    let x = points_from_numpy("volume_map", "points", &points)?;
    let tv = points_from_numpy("target", "vertices", &target_vertices)?;
    let tf = faces_from_numpy("target", &target_faces, tv.len())?;
    let m = run(py, "volume_map", || {
        volume::volume_map(&cv, &cf, &ci, &x, &tv, &tf)
    })?;
    volume_map_dict(py, m)
}

/// Closest points on a mesh searched near known surface points (`cvp_core::cross::reproject`):
/// (face (N,) int64, bary (N, 3) float64).
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn local_closest_points<'py>(
    py: Python<'py>,
    positions: PyReadonlyArray2<'py, f64>,
    faces: PyReadonlyArray2<'py, i64>,
    start_face: numpy::PyReadonlyArray1<'py, i64>,
    start_point: PyReadonlyArray2<'py, f64>,
    queries: PyReadonlyArray2<'py, f64>,
    radius: f64,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let v = points_from_numpy("local_closest_points", "positions", &positions)?;
    let f = faces_from_numpy("local_closest_points", &faces, v.len())?;
    let sf = indices_from_numpy(&start_face);
    let sp = points_from_numpy("local_closest_points", "start_point", &start_point)?;
    let q = points_from_numpy("local_closest_points", "queries", &queries)?;
    let out = run(py, "local_closest_points", || {
        cvp_core::cross::reproject::local_closest_points(&v, &f, &sf, &sp, &q, radius)
    })?;
    surface_points_to_numpy(py, out)
}

/// The reprojection kernel (`cvp_core::cross::reproject::reproject_map`): (face (N,), bary (N, 3), per-round
/// largest move (rounds,)).
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn reproject_map<'py>(
    py: Python<'py>,
    frm: PyReadonlyArray2<'py, f64>,
    frm_faces: PyReadonlyArray2<'py, i64>,
    onto: PyReadonlyArray2<'py, f64>,
    onto_faces: PyReadonlyArray2<'py, i64>,
    face: numpy::PyReadonlyArray1<'py, i64>,
    bary: PyReadonlyArray2<'py, f64>,
    fixed: numpy::PyReadonlyArray1<'py, bool>,
    rounds: usize,
    smoothing: usize,
    radius: f64,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let x = points_from_numpy("reproject_map", "frm", &frm)?;
    let xf = faces_from_numpy("reproject_map", &frm_faces, x.len())?;
    let v = points_from_numpy("reproject_map", "onto", &onto)?;
    let vf = faces_from_numpy("reproject_map", &onto_faces, v.len())?;
    let f = indices_from_numpy(&face);
    let b: Vec<[f64; 3]> = points_from_numpy("reproject_map", "bary", &bary)?
        .into_iter()
        .map(|p| p.to_array())
        .collect();
    let fx: Vec<bool> = fixed.as_array().iter().copied().collect();
    let out = run(py, "reproject_map", || {
        cvp_core::cross::reproject::reproject_map(
            &x, &xf, &v, &vf, &f, &b, &fx, rounds, smoothing, radius,
        )
    })?;
    let (face, bary) = surface_points_to_numpy(py, out.face.into_iter().zip(out.bary))?;
    Ok((face, bary, arr1(py, out.round_max_move).into_any()))
}

/// `iterations` low-pass steps of a per-vertex field over undirected edges
/// (`cvp_core::cross::reproject::smooth_over_edges`): (N, D) float64.
#[pyfunction]
fn smooth_over_edges<'py>(
    py: Python<'py>,
    values: PyReadonlyArray2<'py, f64>,
    edges: PyReadonlyArray2<'py, i64>,
    iterations: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let (vals, dims) = matrix_from_numpy("smooth_over_edges", "values", &values)?;
    let e = edges.as_array();
    if e.ncols() != 2 {
        return Err(crate::errors::to_py(cvp_core::CvpError::argument(
            "smooth_over_edges",
            format!("edges must be (E, 2), got {:?}", e.shape()),
        )));
    }
    // Negative indices become u32::MAX, which the core rejects as out of range.
    let pairs: Vec<[u32; 2]> = e
        .rows()
        .into_iter()
        .map(|r| [r[0], r[1]].map(|x| u32::try_from(x).unwrap_or(u32::MAX)))
        .collect();
    let out = run(py, "smooth_over_edges", || {
        cvp_core::cross::reproject::smooth_over_edges(&vals, dims, &pairs, iterations)
    })?;
    arr2(py, out, dims)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(smooth_over_edges, m)?)?;
    m.add_function(wrap_pyfunction!(reproject_map, m)?)?;
    m.add_class::<PyMvcCage>()?;
    m.add_function(wrap_pyfunction!(local_closest_points, m)?)?;
    m.add_function(wrap_pyfunction!(mvc_weights, m)?)?;
    m.add_function(wrap_pyfunction!(mvc_interpolate, m)?)?;
    m.add_function(wrap_pyfunction!(volume_map, m)?)?;
    m.add_function(wrap_pyfunction!(surface_cage, m)?)?;
    Ok(())
}
