//! cvp-core: the pure-Rust core of cvp-rs.
//!
//! Pipeline stages, one module each: [`mesh`] (indexed triangle meshes), [`weld`] and
//! [`topology`] (render vertices → one surface, its components, boundaries and genus),
//! [`surface`] (the main surface prepared for the maps), [`gltf_rig`] (a rigged glTF: skinned
//! meshes, skeleton, bind pose, clips), then the consistent surface parameterization:
//! [`working_mesh`] (refinable copies that remember their origin), [`path_network`] (matching
//! networks of paths between features), [`patch_map`] (mean value maps of the patches onto base
//! triangles), [`surface_map`] (point location and composition) and [`cross_param`] (the whole
//! stage), [`refine`] (local closest points for the map refinement) and [`mvc`] (3D mean value
//! coordinates and the volume map), with [`bvh`] for exact closest points. Errors are one enum, [`error::CvpError`].

pub mod base_domain;
pub mod bvh;
pub mod cross_param;
pub mod error;
pub mod fast_hash;
pub mod features;
pub mod gltf_rig;
pub mod map_reprojection;
pub mod mesh;
pub mod mvc;
pub mod patch_map;
pub mod path_network;
pub mod refine;
pub mod smoothing;
pub mod surface;
pub mod surface_map;
#[cfg(test)]
mod test_meshes;
pub mod text_mesh;
pub mod topology;
pub mod transfer;
pub mod weld;
pub mod working_mesh;

pub use error::{CvpError, Result};
