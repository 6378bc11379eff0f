//! Loading a rigged, animated character (or a static mesh) from glTF 2.0.
//!
//! Bounds are checked here, not trusted to the file: every accessor is read by
//! [`GltfFile::read_accessor`], which validates offsets, strides and counts against the buffer it
//! reads from, so a malformed file gives a [`CvpError::Format`](crate::CvpError::Format) naming the item, never a panic.
//!
//! The bind pose comes from the inverse bind matrices (IBM), not from the scene's node pose. All
//! geometry is returned in *skin space*: the space of the first skin's POSITION data, in which
//! joint `j`'s bind transform is `IBM_j⁻¹`.

mod clips;
mod file;
mod rig;
mod static_mesh;
mod validate;

pub use clips::{Channel, ChannelPath, Clip, KeyInterpolation};
pub use file::GltfFile;
pub use rig::{load_rig, load_rig_from_slice, Binding, Joint, Part, Rig, Trs};
pub use static_mesh::{load_gltf_mesh, load_gltf_mesh_from_slice, GltfMesh};
