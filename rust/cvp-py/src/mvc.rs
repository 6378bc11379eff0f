//! Mean value coordinates and the volume map (`cvp_core::mvc`): numpy in, numpy out.

use cvp_core::mvc;
use numpy::PyReadonlyArray2;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{arr1, arr2, faces_from_numpy, matrix_from_numpy, points_from_numpy};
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
    let w = run(py, "mvc_weights", || mvc::mvc_weights(&v, &f, &x))?;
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
        mvc::mvc_interpolate(&v, &f, &x, &vals, dims)
    })?;
    arr2(py, out, dims)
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
        mvc::volume_map(&cv, &cf, &ci, &x, &tv, &tf)
    })?;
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

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(mvc_weights, m)?)?;
    m.add_function(wrap_pyfunction!(mvc_interpolate, m)?)?;
    m.add_function(wrap_pyfunction!(volume_map, m)?)?;
    Ok(())
}
