//! Binding of the envelope around a character made of pieces (`cvp_core::mesh::envelope`) and of
//! the closest-point queries that carry attributes between the envelope and the pieces.

use cvp_core::error::CvpError;
use cvp_core::mesh::bvh::{ClosestPoint, FaceBvh};
use cvp_core::mesh::decimate::decimate as core_decimate;
use cvp_core::mesh::envelope::{build_envelope as core_build_envelope, EnvelopeOptions};
use cvp_core::mesh::sublevel::lowest_pass as core_lowest_pass;
use glam::DVec3;
use numpy::PyReadonlyArray2;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{
    arr1, arr2, faces_from_numpy, faces_to_numpy, points_from_numpy, points_to_numpy,
};
use crate::errors::run;

/// One closed, manifold genus-0 envelope around every face of `positions`/`faces`
/// (`cvp_core::mesh::envelope::build_envelope`). Returns `positions`, `faces` and the fit
/// statistics (`voxel_size`, `max_distance_to_parts`, `mean_distance_to_parts`,
/// `max_distance_from_parts`, `voxels_inside`, `voxels_left_out`).
#[pyfunction]
#[pyo3(signature = (positions, faces, resolution=96, closing_voxels=1.0, smoothing_iterations=12))]
pub fn build_envelope<'py>(
    py: Python<'py>,
    positions: PyReadonlyArray2<'py, f64>,
    faces: PyReadonlyArray2<'py, i64>,
    resolution: usize,
    closing_voxels: f64,
    smoothing_iterations: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let p = points_from_numpy("build_envelope", "positions", &positions)?;
    let f = faces_from_numpy("build_envelope", &faces, p.len())?;
    let opts = EnvelopeOptions {
        resolution,
        closing_voxels,
        smoothing_iterations,
    };
    let env = run(py, "build_envelope", || core_build_envelope(&p, &f, &opts))?;
    let d = PyDict::new(py);
    d.set_item("positions", points_to_numpy(py, &env.positions)?)?;
    d.set_item("faces", faces_to_numpy(py, &env.faces)?)?;
    d.set_item("voxel_size", env.voxel_size)?;
    d.set_item("max_distance_to_parts", env.max_distance_to_parts)?;
    d.set_item("mean_distance_to_parts", env.mean_distance_to_parts)?;
    d.set_item("max_distance_from_parts", env.max_distance_from_parts)?;
    d.set_item("voxels_inside", env.voxels_inside)?;
    d.set_item("voxels_left_out", env.voxels_left_out)?;
    Ok(d)
}

/// The mesh `positions`/`faces` decimated to at most `target_vertices` by half-edge collapses
/// (`cvp_core::mesh::decimate::decimate`), keeping the `locked` vertices and every boundary
/// vertex: `(kept (K,) int64: input vertex of each kept vertex, ascending; faces (M, 3) int64
/// over the kept vertices)`. `mesh` names the mesh in errors.
#[pyfunction]
pub fn decimate<'py>(
    py: Python<'py>,
    positions: PyReadonlyArray2<'py, f64>,
    faces: PyReadonlyArray2<'py, i64>,
    target_vertices: usize,
    locked: numpy::PyReadonlyArray1<'py, i64>,
    mesh: &str,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let p = points_from_numpy("decimate", "positions", &positions)?;
    let f = faces_from_numpy("decimate", &faces, p.len())?;
    let lock = crate::convert::indices_from_numpy(&locked);
    let d = run(py, "decimate", || {
        core_decimate(mesh, &p, &f, target_vertices, &lock)
    })?;
    Ok((
        arr1(py, d.kept.iter().map(|&v| v as i64).collect()).into_any(),
        faces_to_numpy(py, &d.faces)?,
    ))
}

/// The lowest pass between vertices `a` and `b` of the height function `height` (N,) over
/// `faces` (`cvp_core::mesh::sublevel::lowest_pass`): the vertex at which they first connect in
/// the sublevel sets, or -1 when they never do. `mesh` names the mesh in errors.
#[pyfunction]
pub fn lowest_pass<'py>(
    py: Python<'py>,
    height: numpy::PyReadonlyArray1<'py, f64>,
    faces: PyReadonlyArray2<'py, i64>,
    a: u32,
    b: u32,
    mesh: &str,
) -> PyResult<i64> {
    let h: Vec<f64> = height.as_array().iter().copied().collect();
    let f = faces_from_numpy("lowest_pass", &faces, h.len())?;
    let pass = run(py, "lowest_pass", || core_lowest_pass(mesh, &h, &f, a, b))?;
    Ok(pass.map_or(-1, |v| v as i64))
}

type Hits<'py> = (Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>);

fn hits_to_numpy<'py>(py: Python<'py>, hits: &[ClosestPoint]) -> PyResult<Hits<'py>> {
    Ok((
        arr1(py, hits.iter().map(|h| h.face as i64).collect()).into_any(),
        arr2(py, hits.iter().flat_map(|h| h.bary).collect(), 3)?,
        arr1(py, hits.iter().map(|h| h.distance).collect()).into_any(),
    ))
}

fn check_finite(what: &str, points: &[DVec3]) -> Result<(), CvpError> {
    match points.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(CvpError::argument(
            format!("closest_points: {what}"),
            format!("point {i} is not finite"),
        )),
        None => Ok(()),
    }
}

fn bvh_of(positions: &[DVec3], faces: &[[u32; 3]]) -> Result<FaceBvh, CvpError> {
    if faces.is_empty() {
        return Err(CvpError::argument(
            "closest_points: faces",
            "there are none",
        ));
    }
    check_finite("mesh vertices", positions)?;
    Ok(FaceBvh::new(positions, faces))
}

/// For every point, the closest point of the mesh `positions`/`faces`: `(face (N,) int64,
/// bary (N, 3), distance (N,))`, the lowest face index among equals.
#[pyfunction]
pub fn closest_points<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    positions: PyReadonlyArray2<'py, f64>,
    faces: PyReadonlyArray2<'py, i64>,
) -> PyResult<Hits<'py>> {
    let q = points_from_numpy("closest_points", "points", &points)?;
    let p = points_from_numpy("closest_points", "positions", &positions)?;
    let f = faces_from_numpy("closest_points", &faces, p.len())?;
    let hits = run(py, "closest_points", || {
        check_finite("points", &q)?;
        let bvh = bvh_of(&p, &f)?;
        Ok(bvh.closest_points(&q))
    })?;
    hits_to_numpy(py, &hits)
}

/// A mesh kept for many closest-point queries (its BVH built once).
#[pyclass(name = "ClosestPointMesh", module = "cvp_rs._core", frozen)]
pub struct ClosestPointMesh(FaceBvh);

#[pymethods]
impl ClosestPointMesh {
    #[new]
    fn new(
        py: Python<'_>,
        positions: PyReadonlyArray2<'_, f64>,
        faces: PyReadonlyArray2<'_, i64>,
    ) -> PyResult<Self> {
        let p = points_from_numpy("ClosestPointMesh", "positions", &positions)?;
        let f = faces_from_numpy("ClosestPointMesh", &faces, p.len())?;
        Ok(ClosestPointMesh(run(py, "ClosestPointMesh", || {
            bvh_of(&p, &f)
        })?))
    }

    /// `(face, bary, distance)` of the closest point to every point, as `closest_points`.
    fn query<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Hits<'py>> {
        let q = points_from_numpy("ClosestPointMesh.query", "points", &points)?;
        let hits = run(py, "ClosestPointMesh.query", || {
            check_finite("points", &q)?;
            Ok(self.0.closest_points(&q))
        })?;
        hits_to_numpy(py, &hits)
    }
}
