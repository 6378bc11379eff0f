//! The consistent surface parameterization of two genus-0 surfaces: both cut into the same
//! triangles by matching path networks, each patch mapped onto its base triangle, and points
//! carried from one surface to the other through the base domain.
//!
//! - [`path_network`]: matching networks of paths between corresponding features.
//! - [`base_domain`]: the base triangles and their charts across shared sides.
//! - [`patch_map`]: mean value maps of the patches onto the base triangles.
//! - [`migration_smoothing`]: Gauss–Seidel smoothing of those maps with vertex migration across
//!   patches.
//! - [`surface_map`]: point location in the base domain and composition of the two maps.
//! - [`parameterize`]: the whole stage, [`cross_parameterize`].
//! - [`reproject`]: the map's reprojection by local closest points after a smoothed alignment.

pub mod base_domain;
pub mod map_reprojection;
pub mod migration_smoothing;
pub mod parameterize;
pub mod patch_map;
pub mod path_network;
pub mod reproject;
pub mod surface_map;

pub use parameterize::{
    cross_parameterize, cross_parameterize_guided, BaseShape, CrossMap, CrossParamOptions,
    SurfacePoints,
};
