//! Meshes: indexed triangle meshes, the one surface welded from their render vertices, its
//! topology, and the geometry every later stage builds on.

pub mod bvh;
pub mod decimate;
pub mod envelope;
#[cfg(feature = "solve")]
pub mod fit;
pub mod sublevel;
pub mod surface;
pub mod topology;
mod tri_mesh;
pub mod triangle;
pub mod weld;
pub mod working_mesh;

pub use surface::{MainComponent, PreparedSurface, DEFAULT_WELD_TOLERANCE};
pub use tri_mesh::{bounding_box, TriMesh};
