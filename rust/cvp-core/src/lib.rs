//! cvp-core: the pure-Rust core of cvp-rs.
//!
//! The pipeline, one module per stage:
//!
//! - [`io`]: a rigged glTF (skinned meshes, skeleton, bind pose, clips) or a text mesh, read;
//!   feature pairs checked and snapped onto the main surfaces ([`io::features`]).
//! - [`mesh`]: meshes welded into one surface, its topology, the prepared main surface,
//!   refinable working copies, triangle geometry and exact closest points.
//! - [`register`]: landmark-constrained non-rigid registration of the source surface onto the
//!   target (a thin-plate-spline warp, then optimal-step non-rigid ICP): a dense first guess.
//! - [`cross`]: the consistent surface parameterization of the two surfaces (matching path
//!   networks, patch maps, migration smoothing, point location, the map's reprojection).
//! - [`volume`]: 3D mean value coordinates of a cage, the volume map, winding numbers.
//! - [`transfer`]: the source's joints (through the volume map), binding weights and UVs
//!   (through the surface map) given to the target, ready for a glTF writer.
//!
//! Lower stages never import higher ones: `mesh` imports none of them, `io`, `register`, `cross` and
//! `volume` only `mesh`, `transfer` all of them. Errors are one enum, [`CvpError`].
//!
//! Cargo feature `solve` (default): everything past reading (`register`, `cross`, `volume`,
//! `transfer`, `complete`, `mesh::fit`) and the crates only they need (faer, rayon). Without it
//! (`default-features = false`) the crate is the readers and the mesh types, `io`, `mesh` and
//! `error`: what the fuzz targets (`rust/fuzz`) link, so that they build in a fraction of the time.
// Without `solve` the links above to the stages left out cannot resolve.
#![cfg_attr(not(feature = "solve"), allow(rustdoc::broken_intra_doc_links))]

#[cfg(feature = "solve")]
pub mod complete;
#[cfg(feature = "solve")]
pub mod cross;
pub mod error;
pub mod io;
pub mod mesh;
#[cfg(feature = "solve")]
pub mod register;
#[cfg(test)]
mod test_meshes;
#[cfg(feature = "solve")]
pub mod transfer;
#[cfg(feature = "solve")]
pub mod volume;

pub use error::{CvpError, Result};
