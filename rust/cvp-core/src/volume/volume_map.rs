//! The volume map: points carried through a cage onto its images, and located relative to a
//! target surface.

use glam::DVec3;
use rayon::prelude::*;

use super::cage::Cage;
use super::checks::{check_points, check_triangle_mesh};
use super::winding::winding_numbers;
use crate::error::{CvpError, Result};
use crate::mesh::bvh::FaceBvh;

/// The volume map of a set of points: their images, and where those lie relative to a target.
#[derive(Debug, Clone, PartialEq)]
pub struct VolumeMap {
    /// Σ_i λ_i(x; cage) · image_i for every point.
    pub positions: Vec<DVec3>,
    /// Whether each mapped point lies inside the closed target (generalized winding number > 1/2).
    pub inside: Vec<bool>,
    /// Unsigned distance from each mapped point to the target surface.
    pub distance: Vec<f64>,
}

/// Maps `points` through the cage (`cage_vertices`/`cage_faces`, vertex i going to
/// `cage_images[i]`) and locates the images relative to the target mesh.
///
/// Errors: as [`mvc_interpolate`](super::mvc_interpolate); `CvpError::Argument` ("cage_images") when the images are not
/// one finite position per cage vertex; `CvpError::Mesh` ("target") for an empty target, a
/// non-finite target position or an out-of-range target face index.
pub fn volume_map(
    cage_vertices: &[DVec3],
    cage_faces: &[[u32; 3]],
    cage_images: &[DVec3],
    points: &[DVec3],
    target_vertices: &[DVec3],
    target_faces: &[[u32; 3]],
) -> Result<VolumeMap> {
    // Cheap argument checks before the costly cage (see `mvc_weights`).
    check_images(cage_images, cage_vertices.len())?;
    check_points("points", points)?;
    check_triangle_mesh("target", target_vertices, target_faces)?;
    Cage::new("cage", cage_vertices, cage_faces)?.map_points(
        cage_images,
        points,
        target_vertices,
        target_faces,
    )
}

/// One finite image per cage vertex (`CvpError::Argument` "cage_images").
fn check_images(cage_images: &[DVec3], n_vertices: usize) -> Result<()> {
    if cage_images.len() != n_vertices {
        return Err(CvpError::argument(
            "cage_images",
            format!(
                "{} images for {n_vertices} cage vertices (one image per vertex is needed)",
                cage_images.len(),
            ),
        ));
    }
    check_points("cage_images", cage_images)
}

impl Cage {
    /// [`volume_map`] on this cage: maps `points` (vertex i going to `cage_images[i]`) and
    /// locates the images relative to the target mesh. Errors as [`volume_map`].
    pub fn map_points(
        &self,
        cage_images: &[DVec3],
        points: &[DVec3],
        target_vertices: &[DVec3],
        target_faces: &[[u32; 3]],
    ) -> Result<VolumeMap> {
        check_images(cage_images, self.vertex_count())?;
        check_triangle_mesh("target", target_vertices, target_faces)?;
        let values: Vec<f64> = cage_images.iter().flat_map(|p| p.to_array()).collect();
        let mapped = self.interpolate(points, &values, 3)?;
        let positions: Vec<DVec3> = mapped
            .chunks_exact(3)
            .map(|r| DVec3::new(r[0], r[1], r[2]))
            .collect();
        let winding = winding_numbers(target_vertices, target_faces, &positions)?;
        let inside = winding.iter().map(|&w| w > 0.5).collect();
        let distance = surface_distances(target_vertices, target_faces, &positions)?;
        Ok(VolumeMap {
            positions,
            inside,
            distance,
        })
    }
}

/// Unsigned distance from each point to the closest point of the mesh's triangles (exact, by a
/// [`FaceBvh`] query per point, in parallel).
pub fn surface_distances(
    vertices: &[DVec3],
    faces: &[[u32; 3]],
    points: &[DVec3],
) -> Result<Vec<f64>> {
    check_triangle_mesh("target", vertices, faces)?;
    check_points("points", points)?;
    let bvh = FaceBvh::new(vertices, faces);
    Ok(points
        .par_iter()
        .map(|&x| bvh.closest_point(x).distance)
        .collect())
}
