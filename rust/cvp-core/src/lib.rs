//! cvp-core: the pure-Rust core of cvp-rs.
//!
//! Pipeline stages, one module each: [`mesh`] (indexed triangle meshes), [`weld`] and
//! [`topology`] (render vertices → one surface, its components, boundaries and genus),
//! [`surface`] (the main surface prepared for the maps), [`gltf_rig`] (a rigged glTF: skinned
//! meshes, skeleton, bind pose, clips), [`mvc`] (3D mean value coordinates and the volume map). Errors are one enum, [`error::CvpError`].

pub mod error;
pub mod gltf_rig;
pub mod mesh;
pub mod mvc;
pub mod surface;
pub mod text_mesh;
pub mod topology;
pub mod weld;

pub use error::{CvpError, Result};
