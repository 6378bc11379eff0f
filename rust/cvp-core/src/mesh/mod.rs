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

/// `Err` naming `mesh` and the first face of `faces` with a corner at or past `vertex_count`.
pub fn check_face_indices(
    mesh: &str,
    faces: &[[u32; 3]],
    vertex_count: usize,
) -> crate::error::Result<()> {
    match faces
        .iter()
        .position(|t| t.iter().any(|&v| v as usize >= vertex_count))
    {
        Some(fi) => Err(crate::error::CvpError::mesh(
            mesh,
            format!("face {fi}"),
            "vertex index out of range",
        )),
        None => Ok(()),
    }
}
