//! `cvp_rs._core`: the thin PyO3 binding of cvp-core.
//!
//! Only conversion lives here: numpy arrays in, plain dicts of numpy arrays out. The Python
//! façade (`python/cvp_rs`) wraps the dicts in typed classes.

mod complete;
mod convert;
mod cross;
mod envelope;
mod errors;
mod mvc;
mod register;
mod transfer;

use std::path::PathBuf;

use cvp_core::io::{self, Binding};
use cvp_core::mesh::TriMesh;
use cvp_core::mesh::{MainComponent, PreparedSurface};
use numpy::{PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use convert::{
    arr1, arr2, arr3, faces_from_numpy, faces_to_numpy, points_from_numpy, points_to_numpy,
};
use errors::run;

/// Loads the rig of a glTF file as a dict of numpy arrays (see `cvp_rs.Rig`).
#[pyfunction]
fn load_rig(py: Python<'_>, path: PathBuf) -> PyResult<Py<PyDict>> {
    let rig = run(py, "load_rig", || io::load_rig(&path))?;
    let d = PyDict::new(py);
    let nv = rig.positions.len();
    d.set_item("path", &rig.path)?;
    d.set_item("positions", points_to_numpy(py, &rig.positions)?)?;
    d.set_item(
        "normals",
        arr2(py, rig.normals.iter().flatten().copied().collect(), 3)?,
    )?;
    for (k, uv) in rig.uvs.iter().enumerate() {
        d.set_item(
            format!("uv{k}"),
            arr2(py, uv.iter().flatten().copied().collect(), 2)?,
        )?;
    }
    d.set_item("faces", faces_to_numpy(py, &rig.faces)?)?;
    d.set_item(
        "vertex_part",
        arr1(py, rig.vertex_part.iter().map(|&p| p as i64).collect()),
    )?;
    d.set_item(
        "face_part",
        arr1(py, rig.face_part.iter().map(|&p| p as i64).collect()),
    )?;
    d.set_item(
        "joints",
        arr2(py, rig.joints.iter().flatten().copied().collect(), 8)?,
    )?;
    d.set_item(
        "weights",
        arr2(py, rig.weights.iter().flatten().copied().collect(), 8)?,
    )?;
    d.set_item("influence_sets", rig.influence_sets)?;
    debug_assert_eq!(rig.joints.len(), nv);

    let parts = PyList::empty(py);
    for p in &rig.parts {
        let pd = PyDict::new(py);
        pd.set_item("name", &p.name)?;
        pd.set_item("node", p.node)?;
        pd.set_item("mesh", p.mesh)?;
        pd.set_item("primitive", p.primitive)?;
        pd.set_item("material", p.material.map_or(-1, |m| m as i64))?;
        match p.binding {
            Binding::Skinned { skin } => {
                pd.set_item("binding", "skinned")?;
                pd.set_item("skin", skin)?;
                pd.set_item("rigid_joint", -1)?;
            }
            Binding::Rigid { joint } => {
                pd.set_item("binding", "rigid")?;
                pd.set_item("skin", -1)?;
                pd.set_item("rigid_joint", joint)?;
            }
        }
        pd.set_item("vertex_start", p.vertex_start)?;
        pd.set_item("vertex_count", p.vertex_count)?;
        pd.set_item("face_start", p.face_start)?;
        pd.set_item("face_count", p.face_count)?;
        pd.set_item("has_normals", p.has_normals)?;
        pd.set_item("uv_sets", p.uv_sets)?;
        pd.set_item("morph_targets", p.morph_targets)?;
        parts.append(pd)?;
    }
    d.set_item("parts", parts)?;

    let sk = &rig.skeleton;
    d.set_item(
        "joint_names",
        sk.iter().map(|j| j.name.clone()).collect::<Vec<_>>(),
    )?;
    d.set_item(
        "joint_nodes",
        arr1(py, sk.iter().map(|j| j.node as i64).collect()),
    )?;
    d.set_item(
        "joint_parents",
        arr1(
            py,
            sk.iter()
                .map(|j| j.parent.map_or(-1, |p| p as i64))
                .collect(),
        ),
    )?;
    d.set_item(
        "rest_translation",
        arr2(
            py,
            sk.iter()
                .flat_map(|j| j.rest.translation.to_array())
                .collect(),
            3,
        )?,
    )?;
    d.set_item(
        "rest_rotation",
        arr2(
            py,
            sk.iter().flat_map(|j| j.rest.rotation.to_array()).collect(),
            4,
        )?,
    )?;
    d.set_item(
        "rest_scale",
        arr2(
            py,
            sk.iter().flat_map(|j| j.rest.scale.to_array()).collect(),
            3,
        )?,
    )?;
    // Row-major 4×4 for numpy (glam is column-major).
    d.set_item(
        "inverse_bind_matrices",
        arr3(
            py,
            sk.iter()
                .flat_map(|j| j.inverse_bind.transpose().to_cols_array())
                .collect(),
            4,
            4,
        )?,
    )?;
    d.set_item(
        "skin_to_world",
        arr2(
            py,
            rig.skin_to_world.transpose().to_cols_array().to_vec(),
            4,
        )?,
    )?;
    d.set_item(
        "mesh_to_skin",
        arr2(py, rig.mesh_to_skin.transpose().to_cols_array().to_vec(), 4)?,
    )?;
    d.set_item("material_names", rig.material_names.clone())?;

    let clips = PyList::empty(py);
    for c in &rig.clips {
        let cd = PyDict::new(py);
        cd.set_item("name", &c.name)?;
        cd.set_item("duration", c.duration)?;
        let chans = PyList::empty(py);
        for ch in &c.channels {
            let chd = PyDict::new(py);
            chd.set_item("node", ch.node)?;
            chd.set_item("joint", ch.joint.map_or(-1, |j| j as i64))?;
            chd.set_item("path", ch.path.as_str())?;
            chd.set_item("interpolation", ch.interpolation.as_str())?;
            chd.set_item("times", arr1(py, ch.times.clone()))?;
            chd.set_item("values", arr2(py, ch.values.clone(), ch.width)?)?;
            chans.append(chd)?;
        }
        cd.set_item("channels", chans)?;
        clips.append(cd)?;
    }
    d.set_item("clips", clips)?;
    Ok(d.unbind())
}

/// Loads every triangle mesh of a glTF file as one static mesh (world coordinates; a rigged
/// file gives its bind-pose surface in skin space).
#[pyfunction]
fn load_gltf_mesh(py: Python<'_>, path: PathBuf) -> PyResult<Py<PyDict>> {
    let m = run(py, "load_gltf_mesh", || io::load_gltf_mesh(&path))?;
    let d = PyDict::new(py);
    d.set_item("positions", points_to_numpy(py, &m.positions)?)?;
    d.set_item("faces", faces_to_numpy(py, &m.faces)?)?;
    d.set_item(
        "vertex_part",
        arr1(py, m.vertex_part.iter().map(|&p| p as i64).collect()),
    )?;
    d.set_item("part_names", m.part_names)?;
    Ok(d.unbind())
}

/// Reads an OBJ or OFF file (`kind` = "obj" | "off") keeping the file's vertex order.
#[pyfunction]
fn load_text_mesh(py: Python<'_>, path: PathBuf, kind: &str) -> PyResult<Py<PyDict>> {
    let obj = kind == "obj";
    let m = run(py, "load_text_mesh", || {
        if obj {
            cvp_core::io::text_mesh::load_obj(&path)
        } else {
            cvp_core::io::text_mesh::load_off(&path)
        }
    })?;
    let d = PyDict::new(py);
    d.set_item("positions", points_to_numpy(py, &m.positions)?)?;
    d.set_item("faces", faces_to_numpy(py, &m.faces)?)?;
    Ok(d.unbind())
}

/// Welds, analyses and extracts the main surface of a triangle mesh (see `cvp_rs.Surface`).
#[pyfunction]
#[pyo3(signature = (name, positions, faces, weld_tolerance=cvp_core::mesh::DEFAULT_WELD_TOLERANCE, main_component=None))]
fn prepare_surface<'py>(
    py: Python<'py>,
    name: String,
    positions: PyReadonlyArray2<'py, f64>,
    faces: PyReadonlyArray2<'py, i64>,
    weld_tolerance: f64,
    main_component: Option<usize>,
) -> PyResult<Py<PyDict>> {
    let p = points_from_numpy(&name, "positions", &positions)?;
    let f = faces_from_numpy(&name, &faces, p.len())?;
    let nf = faces.shape()[0];
    let main = main_component.map_or(MainComponent::LargestArea, MainComponent::Index);
    let (s, closed) = run(py, "prepare_surface", || {
        let mesh = TriMesh::new(name.clone(), p, f)?;
        let s = PreparedSurface::new(&mesh, weld_tolerance, main)?;
        let closed = s.closed_main().ok();
        Ok((s, closed))
    })?;
    let s = std::sync::Arc::new(s);
    let d = PyDict::new(py);
    d.set_item("prepared", cross::PreparedSurfaceHandle(s.clone()))?;
    let raw = |w: u32| s.weld.raw_of_welded[w as usize] as i64;
    d.set_item(
        "welded_of_raw",
        arr1(py, s.weld.welded_of_raw.iter().map(|&w| w as i64).collect()),
    )?;
    d.set_item(
        "raw_of_welded",
        arr1(py, s.weld.raw_of_welded.iter().map(|&w| w as i64).collect()),
    )?;
    d.set_item(
        "degenerate_faces",
        arr1(py, s.degenerate_faces.iter().map(|&w| w as i64).collect()),
    )?;
    d.set_item(
        "duplicate_faces",
        arr1(py, s.duplicate_faces.iter().map(|&w| w as i64).collect()),
    )?;
    let t = &s.topology;
    let comps = PyList::empty(py);
    for c in &t.components {
        let cd = PyDict::new(py);
        cd.set_item("faces", c.faces)?;
        cd.set_item("vertices", c.vertices)?;
        cd.set_item("edges", c.edges)?;
        cd.set_item("boundary_loops", c.boundary_loops)?;
        cd.set_item("euler_characteristic", c.euler_characteristic)?;
        cd.set_item("genus", c.genus)?;
        cd.set_item("area", c.area)?;
        cd.set_item("closed", c.closed)?;
        cd.set_item("manifold", c.manifold)?;
        cd.set_item("consistently_oriented", c.consistently_oriented)?;
        comps.append(cd)?;
    }
    d.set_item("components", comps)?;
    let mut comp_of_raw_face = vec![-1i64; nf];
    for (tf, &rf) in s.raw_face_of_topology_face.iter().enumerate() {
        comp_of_raw_face[rf as usize] = t.component_of_face[tf] as i64;
    }
    d.set_item("component_of_face", arr1(py, comp_of_raw_face))?;
    d.set_item(
        "boundary_loops",
        t.boundary_loops
            .iter()
            .map(|l| l.iter().map(|&w| raw(w)).collect::<Vec<_>>())
            .collect::<Vec<_>>(),
    )?;
    d.set_item(
        "non_manifold_edges",
        arr2(
            py,
            t.non_manifold_edges
                .iter()
                .flat_map(|e| [raw(e[0]), raw(e[1])])
                .collect(),
            2,
        )?,
    )?;
    d.set_item(
        "non_manifold_vertices",
        arr1(
            py,
            t.non_manifold_vertices.iter().map(|&v| raw(v)).collect(),
        ),
    )?;
    d.set_item(
        "misoriented_edges",
        arr2(
            py,
            t.misoriented_edges
                .iter()
                .flat_map(|e| [raw(e[0]), raw(e[1])])
                .collect(),
            2,
        )?,
    )?;
    d.set_item("main_component", s.main_component)?;
    d.set_item("main_positions", points_to_numpy(py, &s.main_positions)?)?;
    d.set_item("main_faces", faces_to_numpy(py, &s.main_faces)?)?;
    d.set_item(
        "main_vertex_of_raw",
        arr1(
            py,
            s.main_vertex_of_raw().into_iter().map(i64::from).collect(),
        ),
    )?;
    d.set_item(
        "raw_of_main_vertex",
        arr1(
            py,
            s.welded_of_main_vertex.iter().map(|&w| raw(w)).collect(),
        ),
    )?;
    d.set_item(
        "main_face_of_raw",
        arr1(py, s.main_face_of_raw.iter().map(|&f| f as i64).collect()),
    )?;
    d.set_item(
        "raw_face_of_main_face",
        arr1(
            py,
            s.raw_face_of_main_face.iter().map(|&f| f as i64).collect(),
        ),
    )?;
    match closed {
        Some((cp, cf)) => {
            d.set_item("closed_positions", points_to_numpy(py, &cp)?)?;
            d.set_item("closed_faces", faces_to_numpy(py, &cf)?)?;
        }
        None => {
            d.set_item("closed_positions", py.None())?;
            d.set_item("closed_faces", py.None())?;
        }
    }
    Ok(d.unbind())
}

/// Raises the `MeshError` that `prepare_surface` data would give for the maps: the main surface
/// must be a consistently oriented 2-manifold (closed unless `allow_holes`).
#[pyfunction]
#[pyo3(signature = (name, positions, faces, allow_holes, weld_tolerance=cvp_core::mesh::DEFAULT_WELD_TOLERANCE, main_component=None))]
fn require_manifold<'py>(
    py: Python<'py>,
    name: String,
    positions: PyReadonlyArray2<'py, f64>,
    faces: PyReadonlyArray2<'py, i64>,
    allow_holes: bool,
    weld_tolerance: f64,
    main_component: Option<usize>,
) -> PyResult<()> {
    let p = points_from_numpy(&name, "positions", &positions)?;
    let f = faces_from_numpy(&name, &faces, p.len())?;
    let main = main_component.map_or(MainComponent::LargestArea, MainComponent::Index);
    run(py, "require_manifold", || {
        let mesh = TriMesh::new(name.clone(), p, f)?;
        PreparedSurface::new(&mesh, weld_tolerance, main)?.require_manifold(allow_holes)
    })
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    errors::register(m)?;
    m.add_function(wrap_pyfunction!(load_rig, m)?)?;
    m.add_function(wrap_pyfunction!(load_gltf_mesh, m)?)?;
    m.add_function(wrap_pyfunction!(load_text_mesh, m)?)?;
    m.add_function(wrap_pyfunction!(prepare_surface, m)?)?;
    m.add_class::<cross::PreparedSurfaceHandle>()?;
    m.add_function(wrap_pyfunction!(require_manifold, m)?)?;
    m.add_function(wrap_pyfunction!(cross::cross_parameterize, m)?)?;
    m.add_function(wrap_pyfunction!(register::register, m)?)?;
    m.add_function(wrap_pyfunction!(complete::complete_features, m)?)?;
    m.add_function(wrap_pyfunction!(complete::mirror_check, m)?)?;
    m.add_function(wrap_pyfunction!(transfer::snap_feature_pairs, m)?)?;
    m.add_function(wrap_pyfunction!(transfer::transfer, m)?)?;
    m.add_function(wrap_pyfunction!(envelope::build_envelope, m)?)?;
    m.add_function(wrap_pyfunction!(envelope::closest_points, m)?)?;
    m.add_function(wrap_pyfunction!(envelope::decimate, m)?)?;
    m.add_function(wrap_pyfunction!(envelope::lowest_pass, m)?)?;
    m.add_class::<envelope::ClosestPointMesh>()?;
    mvc::register(m)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
