//! The volume map: 3D mean value coordinates of a closed cage ([`Cage`], [`mvc_weights`]), the
//! map of points through the cage onto its images ([`volume_map`]), and where those images lie
//! relative to a target ([`winding_numbers`], [`surface_distances`]).

mod cage;
mod checks;
mod chunks;
mod far_field;
mod surface_cage;
mod volume_map;
mod winding;

#[cfg(test)]
mod tests;

pub use cage::{
    mvc_interpolate, mvc_weights, Cage, COPLANAR_EPSILON, FACE_CHUNK, NEAR_FACE_EPSILON,
    ON_SURFACE_TOLERANCE,
};
pub use far_field::FAR_RATIO;
pub use surface_cage::{surface_cage, SurfaceCage};
pub use volume_map::{surface_distances, volume_map, VolumeMap};
pub use winding::{winding_numbers, WINDING_FAR_RATIO};
