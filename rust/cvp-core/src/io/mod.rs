//! Reading meshes and rigs from files: rigged glTF ([`gltf`]) and plain text meshes
//! ([`text_mesh`]: OBJ, OFF).

pub mod features;
pub mod gltf;
pub mod text_mesh;

pub use gltf::{
    load_gltf_mesh, load_gltf_mesh_from_slice, load_rig, load_rig_from_slice, Binding, Rig,
};
