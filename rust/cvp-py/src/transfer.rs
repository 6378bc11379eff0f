//! Binding of the feature snapping (`cvp_core::io::features`) and the transfer (`cvp_core::transfer`).

use cvp_core::cross::SurfacePoints;
use cvp_core::io::features::{
    snap_feature_pairs as core_snap, Endpoint, FeaturePairs, FeatureSide,
};
use cvp_core::transfer::{
    transfer as core_transfer, SurfaceMaps, TransferOptions, TransferSource, TransferTarget,
};
use glam::{DMat4, DVec3};
use numpy::{PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{
    arr1, arr2, faces_from_numpy, faces_to_numpy, points_from_numpy, points_to_numpy,
};
use crate::cross::PreparedSurfaceHandle;
use crate::errors::{run, ArgumentError};

/// A feature endpoint as the façade passes it: a raw vertex index or a position.
#[derive(FromPyObject)]
pub enum EndpointArg {
    Index(i64),
    Position([f64; 3]),
}

impl From<&EndpointArg> for Endpoint {
    fn from(e: &EndpointArg) -> Self {
        match *e {
            EndpointArg::Index(i) => Endpoint::Vertex(i),
            EndpointArg::Position(p) => Endpoint::Position(DVec3::from_array(p)),
        }
    }
}

/// A 4×4 row-major numpy matrix as a glam matrix.
fn mat4(name: &str, a: &PyReadonlyArray2<'_, f64>) -> PyResult<DMat4> {
    if a.shape() != [4, 4] {
        return Err(ArgumentError::new_err(format!(
            "{name}: expected shape (4, 4), got {:?}",
            a.shape()
        )));
    }
    let v: Vec<f64> = a.as_array().iter().copied().collect();
    Ok(DMat4::from_cols_slice(&v).transpose())
}

/// Checks the pairs and snaps them onto the two main surfaces (`cvp_core::io::features`).
#[pyfunction]
#[allow(clippy::too_many_arguments)]
pub fn snap_feature_pairs<'py>(
    py: Python<'py>,
    file: String,
    names: Vec<String>,
    source: &PreparedSurfaceHandle,
    source_endpoints: Vec<EndpointArg>,
    source_to_surface: PyReadonlyArray2<'py, f64>,
    target: &PreparedSurfaceHandle,
    target_endpoints: Vec<EndpointArg>,
    target_to_surface: PyReadonlyArray2<'py, f64>,
) -> PyResult<Py<PyDict>> {
    let to_surface = mat4("source_to_surface", &source_to_surface)?;
    let target_to = mat4("target_to_surface", &target_to_surface)?;
    let se: Vec<Endpoint> = source_endpoints.iter().map(Endpoint::from).collect();
    let te: Vec<Endpoint> = target_endpoints.iter().map(Endpoint::from).collect();
    let (s, t) = (source.0.clone(), target.0.clone());
    let fp = run(py, "snap_feature_pairs", || {
        core_snap(
            &file,
            &names,
            FeatureSide {
                surface: &s,
                endpoints: &se,
                to_surface,
                label: "source",
            },
            FeatureSide {
                surface: &t,
                endpoints: &te,
                to_surface: target_to,
                label: "target",
            },
        )
    })?;
    let d = PyDict::new(py);
    for (k, side) in ["source", "target"].iter().enumerate() {
        let raw = fp.raw_vertex[k].iter().map(|&v| v as i64).collect();
        let main = fp.main_vertex[k].iter().map(|&v| v as i64).collect();
        d.set_item(format!("{side}_vertex"), arr1(py, raw))?;
        d.set_item(format!("{side}_main"), arr1(py, main))?;
        d.set_item(
            format!("{side}_snap_distance"),
            arr1(py, fp.snap_distance[k].clone()),
        )?;
    }
    Ok(d.unbind())
}

fn surface_points(
    name: &str,
    face: &PyReadonlyArray1<'_, i64>,
    bary: &PyReadonlyArray2<'_, f64>,
    n: usize,
    n_faces: usize,
) -> PyResult<SurfacePoints> {
    let face: Vec<i64> = face.as_array().iter().copied().collect();
    if face.len() != n || bary.shape() != [n, 3] {
        return Err(ArgumentError::new_err(format!(
            "{name}: expected {n} faces and ({n}, 3) barycentrics, got {} and {:?}",
            face.len(),
            bary.shape()
        )));
    }
    if let Some(f) = face.iter().find(|&&f| f >= n_faces as i64) {
        return Err(ArgumentError::new_err(format!(
            "{name}: face {f} is out of range ({n_faces} faces)"
        )));
    }
    let b = bary.as_array();
    let bary = (0..n).map(|i| [b[[i, 0]], b[[i, 1]], b[[i, 2]]]).collect();
    Ok(SurfacePoints { face, bary })
}

fn rows<T: numpy::Element + Copy + Default, const K: usize>(
    name: &str,
    a: &PyReadonlyArray2<'_, T>,
    n: usize,
) -> PyResult<Vec<[T; K]>> {
    if a.shape() != [n, K] {
        return Err(ArgumentError::new_err(format!(
            "{name}: expected shape ({n}, {K}), got {:?}",
            a.shape()
        )));
    }
    let v = a.as_array();
    Ok((0..n).map(|i| std::array::from_fn(|k| v[[i, k]])).collect())
}

/// Transfers joints, weights and UVs (`cvp_core::transfer::transfer`); plain arrays in and out.
#[pyfunction]
#[pyo3(signature = (source_positions, source_faces, joints, weights, inverse_bind_matrices, uv0,
    source_surface, target_positions, target_faces, target_surface, source_features,
    target_features, t2s_face, t2s_bary, s2t_face, s2t_bary, max_influences=4, *,
    joint_parents, rest_correction=true))]
#[allow(clippy::too_many_arguments)]
pub fn transfer<'py>(
    py: Python<'py>,
    source_positions: PyReadonlyArray2<'py, f64>,
    source_faces: PyReadonlyArray2<'py, i64>,
    joints: PyReadonlyArray2<'py, u16>,
    weights: PyReadonlyArray2<'py, f32>,
    inverse_bind_matrices: PyReadonlyArray3<'py, f64>,
    uv0: Option<PyReadonlyArray2<'py, f32>>,
    source_surface: &PreparedSurfaceHandle,
    target_positions: PyReadonlyArray2<'py, f64>,
    target_faces: PyReadonlyArray2<'py, i64>,
    target_surface: &PreparedSurfaceHandle,
    source_features: PyReadonlyArray1<'py, i64>,
    target_features: PyReadonlyArray1<'py, i64>,
    t2s_face: PyReadonlyArray1<'py, i64>,
    t2s_bary: PyReadonlyArray2<'py, f64>,
    s2t_face: PyReadonlyArray1<'py, i64>,
    s2t_bary: PyReadonlyArray2<'py, f64>,
    max_influences: usize,
    joint_parents: PyReadonlyArray1<'py, i64>,
    rest_correction: bool,
) -> PyResult<Py<PyDict>> {
    let sp = points_from_numpy("source_positions", "positions", &source_positions)?;
    let sf = faces_from_numpy("source_faces", &source_faces, sp.len())?;
    let tp = points_from_numpy("target_positions", "positions", &target_positions)?;
    let tf = faces_from_numpy("target_faces", &target_faces, tp.len())?;
    let js: Vec<[u16; 8]> = rows("joints", &joints, sp.len())?;
    let ws: Vec<[f32; 8]> = rows("weights", &weights, sp.len())?;
    let uv: Option<Vec<[f32; 2]>> = uv0.map(|u| rows("uv0", &u, sp.len())).transpose()?;
    let ibm_shape = inverse_bind_matrices.shape().to_vec();
    if ibm_shape.len() != 3 || ibm_shape[1..] != [4, 4] {
        return Err(ArgumentError::new_err(format!(
            "inverse_bind_matrices: expected shape (J, 4, 4), got {ibm_shape:?}"
        )));
    }
    let ibm_arr = inverse_bind_matrices.as_array();
    let ibm: Vec<DMat4> = (0..ibm_shape[0])
        .map(|j| DMat4::from_cols_array(&std::array::from_fn(|i| ibm_arr[[j, i % 4, i / 4]])))
        .collect();
    let parents: Vec<Option<usize>> = joint_parents
        .as_array()
        .iter()
        .map(|&p| usize::try_from(p).ok())
        .collect();
    let feature = |name: &str, a: &PyReadonlyArray1<'_, i64>, n: usize| -> PyResult<Vec<u32>> {
        a.as_array()
            .iter()
            .map(|&v| {
                u32::try_from(v)
                    .ok()
                    .filter(|&v| (v as usize) < n)
                    .ok_or_else(|| {
                        ArgumentError::new_err(format!(
                            "{name}: vertex {v} is out of range ({n} vertices)"
                        ))
                    })
            })
            .collect()
    };
    let pairs = FeaturePairs {
        raw_vertex: [
            feature("source_features", &source_features, sp.len())?,
            feature("target_features", &target_features, tp.len())?,
        ],
        ..FeaturePairs::default()
    };
    let t2s = surface_points("target_to_source", &t2s_face, &t2s_bary, tp.len(), sf.len())?;
    let s2t = surface_points("source_to_target", &s2t_face, &s2t_bary, sp.len(), tf.len())?;
    let (ss, ts) = (source_surface.0.clone(), target_surface.0.clone());
    let r = run(py, "transfer", || {
        let source = TransferSource {
            positions: &sp,
            faces: &sf,
            joints: &js,
            weights: &ws,
            inverse_bind_matrices: &ibm,
            parents: &parents,
            uv0: uv.as_deref(),
            surface: &ss,
        };
        let target = TransferTarget {
            positions: &tp,
            faces: &tf,
            surface: &ts,
        };
        let maps = SurfaceMaps {
            target_to_source: &t2s,
            source_to_target: &s2t,
        };
        core_transfer(
            &source,
            &target,
            &pairs,
            maps,
            &TransferOptions {
                max_influences,
                rest_correction,
            },
        )
    })?;
    let d = PyDict::new(py);
    let row_major = |m: &DMat4| m.transpose().to_cols_array();
    d.set_item("armature", arr2(py, row_major(&r.armature).to_vec(), 4)?)?;
    d.set_item("joints", points_to_numpy(py, &r.joints)?)?;
    d.set_item("joint_inside", arr1(py, r.joint_inside.clone()))?;
    d.set_item("joint_distance", arr1(py, r.joint_distance.clone()))?;
    d.set_item(
        "joints_moved_inside",
        arr1(
            py,
            r.joints_moved_inside.iter().map(|&j| j as i64).collect(),
        ),
    )?;
    d.set_item(
        "bind",
        crate::convert::arr3(py, r.bind.iter().flat_map(row_major).collect(), 4, 4)?,
    )?;
    let rc = &r.rest_correction;
    d.set_item(
        "rest_correction",
        arr2(
            py,
            rc.rotation.iter().flat_map(|q| q.to_array()).collect(),
            4,
        )?,
    )?;
    d.set_item(
        "rest_correction_kind",
        rc.kind.iter().map(|k| k.name()).collect::<Vec<_>>(),
    )?;
    d.set_item(
        "rest_correction_ring",
        arr1(py, rc.ring_vertices.iter().map(|&v| v as i64).collect()),
    )?;
    d.set_item(
        "weight_joints",
        arr2(py, r.weight_joints.clone(), r.max_influences)?,
    )?;
    d.set_item("weights", arr2(py, r.weights.clone(), r.max_influences)?)?;
    match &r.uv {
        Some(uv) => d.set_item("uv", arr2(py, uv.iter().flatten().copied().collect(), 2)?)?,
        None => d.set_item("uv", py.None())?,
    }
    d.set_item("faces", faces_to_numpy(py, &r.faces)?)?;
    d.set_item(
        "vertex_of_output",
        arr1(py, r.vertex_of_output.iter().map(|&v| v as i64).collect()),
    )?;
    d.set_item("uv_seam_vertices_split", r.uv_seam_vertices_split)?;
    d.set_item("vertices_off_main_surface", r.vertices_off_main_surface)?;
    Ok(d.unbind())
}
