//! numpy ⇄ Rust conversions with shape and value checks that name the argument.

use glam::DVec3;
use numpy::{IntoPyArray, PyArray1, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::errors::ArgumentError;

pub fn arr1<T: numpy::Element>(py: Python<'_>, v: Vec<T>) -> Bound<'_, PyArray1<T>> {
    v.into_pyarray(py)
}

pub fn arr2<T: numpy::Element>(
    py: Python<'_>,
    v: Vec<T>,
    cols: usize,
) -> PyResult<Bound<'_, PyAny>> {
    let rows = v.len().checked_div(cols).unwrap_or(0);
    Ok(v.into_pyarray(py).reshape([rows, cols])?.into_any())
}

pub fn arr3<T: numpy::Element>(
    py: Python<'_>,
    v: Vec<T>,
    a: usize,
    b: usize,
) -> PyResult<Bound<'_, PyAny>> {
    let n = v.len() / (a * b);
    Ok(v.into_pyarray(py).reshape([n, a, b])?.into_any())
}

/// Points as an (N, 3) float64 array.
pub fn points_to_numpy<'py>(py: Python<'py>, points: &[DVec3]) -> PyResult<Bound<'py, PyAny>> {
    arr2(py, points.iter().flat_map(|p| p.to_array()).collect(), 3)
}

/// Triangles as an (F, 3) int64 array.
pub fn faces_to_numpy<'py>(py: Python<'py>, faces: &[[u32; 3]]) -> PyResult<Bound<'py, PyAny>> {
    arr2(py, faces.iter().flatten().map(|&v| v as i64).collect(), 3)
}

/// An (N, 3) float64 array as points; the error names `name` and `what`.
pub fn points_from_numpy(
    name: &str,
    what: &str,
    a: &PyReadonlyArray2<'_, f64>,
) -> PyResult<Vec<DVec3>> {
    let shape = a.shape();
    if shape[1] != 3 {
        return Err(ArgumentError::new_err(format!(
            "{name}: {what}: expected shape (N, 3), got {shape:?}"
        )));
    }
    let view = a.as_array();
    Ok(view
        .rows()
        .into_iter()
        .map(|r| DVec3::new(r[0], r[1], r[2]))
        .collect())
}

/// An (F, 3) int64 array as faces, every index checked against `n_vertices`.
pub fn faces_from_numpy(
    name: &str,
    a: &PyReadonlyArray2<'_, i64>,
    n_vertices: usize,
) -> PyResult<Vec<[u32; 3]>> {
    let shape = a.shape();
    if shape[1] != 3 {
        return Err(ArgumentError::new_err(format!(
            "{name}: faces: expected shape (F, 3), got {shape:?}"
        )));
    }
    let view = a.as_array();
    let mut out = Vec::with_capacity(shape[0]);
    for (f, r) in view.rows().into_iter().enumerate() {
        let mut face = [0u32; 3];
        for k in 0..3 {
            let v = r[k];
            if v < 0 || v as usize >= n_vertices {
                return Err(ArgumentError::new_err(format!(
                    "{name}: face {f}: vertex index {v} is out of range (the mesh has {n_vertices} vertices)"
                )));
            }
            face[k] = v as u32;
        }
        out.push(face);
    }
    Ok(out)
}

/// An (N, D) float64 array as row-major values and D; the error names `name` and `what`.
pub fn matrix_from_numpy(
    name: &str,
    what: &str,
    a: &PyReadonlyArray2<'_, f64>,
) -> PyResult<(Vec<f64>, usize)> {
    let shape = a.shape();
    if shape[1] == 0 {
        return Err(ArgumentError::new_err(format!(
            "{name}: {what}: expected shape (N, D) with D >= 1, got {shape:?}"
        )));
    }
    Ok((a.as_array().iter().copied().collect(), shape[1]))
}

/// Indices from an int64 array; a negative or too-large index becomes `u32::MAX`, which the core
/// rejects as out of range (with its own message naming the item).
pub fn indices_from_numpy(a: &numpy::PyReadonlyArray1<'_, i64>) -> Vec<u32> {
    a.as_array()
        .iter()
        .map(|&x| u32::try_from(x).unwrap_or(u32::MAX))
        .collect()
}

/// Surface points (face, barycentrics) as numpy: (face (N,) int64, bary (N, 3) float64).
pub fn surface_points_to_numpy<'py>(
    py: Python<'py>,
    points: impl IntoIterator<Item = (u32, [f64; 3])>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let (face, bary): (Vec<i64>, Vec<[f64; 3]>) =
        points.into_iter().map(|(f, b)| (i64::from(f), b)).unzip();
    let flat: Vec<f64> = bary.into_iter().flatten().collect();
    Ok((arr1(py, face).into_any(), arr2(py, flat, 3)?))
}
