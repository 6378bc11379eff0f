//! Every triangle mesh of a glTF file as one static mesh.

use std::path::Path;

use glam::DVec3;

use super::file::GltfFile;
use super::rig::rig_of;
use crate::error::Result;

/// A static glTF mesh in scene world coordinates (or a rigged one's bind-pose surface).
#[derive(Debug, Clone, PartialEq)]
pub struct GltfMesh {
    pub positions: Vec<DVec3>,
    pub faces: Vec<[u32; 3]>,
    pub vertex_part: Vec<u32>,
    pub part_names: Vec<String>,
}

/// Loads every triangle mesh of a glTF file as one static mesh.
///
/// A rigged file gives its bind-pose surface in skin space (the same frame as [`load_rig`](super::load_rig)); a
/// static file gives its mesh nodes in the default scene's world coordinates.
pub fn load_gltf_mesh(path: &Path) -> Result<GltfMesh> {
    mesh_of(&GltfFile::open(path)?)
}

/// [`load_gltf_mesh`] of a glTF document held in memory; `name` and `base` as in
/// [`GltfFile::from_slice`]. Any input gives `Ok` or a [`CvpError`](crate::CvpError), never a
/// panic (this is the fuzzed entry point).
pub fn load_gltf_mesh_from_slice(
    bytes: &[u8],
    name: &str,
    base: Option<&Path>,
) -> Result<GltfMesh> {
    mesh_of(&GltfFile::from_slice(bytes, name, base)?)
}

fn mesh_of(file: &GltfFile) -> Result<GltfMesh> {
    if file.doc.skins().next().is_some() {
        let rig = rig_of(file)?;
        return Ok(GltfMesh {
            positions: rig.positions,
            faces: rig.faces,
            vertex_part: rig.vertex_part,
            part_names: rig.parts.into_iter().map(|p| p.name).collect(),
        });
    }
    let mut out = GltfMesh {
        positions: Vec::new(),
        faces: Vec::new(),
        vertex_part: Vec::new(),
        part_names: Vec::new(),
    };
    for node in file.doc.nodes() {
        let Some(mesh) = node.mesh() else { continue };
        if !file.in_scene[node.index()] {
            continue;
        }
        let m = file.world[node.index()];
        for prim in mesh.primitives() {
            let item = format!(
                "node {} mesh {} primitive {}",
                node.index(),
                mesh.index(),
                prim.index()
            );
            let acc = prim
                .get(&gltf::Semantic::Positions)
                .ok_or_else(|| file.err(&item, "has no POSITION attribute"))?;
            let pos = file.read_vec::<3>(&acc, &format!("{item} POSITION"))?;
            let faces = file.read_triangles(&prim, pos.len(), &item)?;
            let base = out.positions.len() as u32;
            let part = out.part_names.len() as u32;
            out.positions.extend(
                pos.iter()
                    .map(|p| m.transform_point3(DVec3::from_array(*p))),
            );
            out.faces.extend(faces.iter().map(|f| f.map(|v| v + base)));
            out.vertex_part.extend(std::iter::repeat_n(part, pos.len()));
            out.part_names
                .push(format!("{}/{}", file.node_name(node.index()), prim.index()));
        }
    }
    if out.faces.is_empty() {
        return Err(file.err("meshes", "no triangle mesh in the default scene"));
    }
    Ok(out)
}
