//! The cage a surface map gives the volume map: a mesh's closed main surface, with images.

use glam::DVec3;

use crate::error::{CvpError, Result};
use crate::mesh::PreparedSurface;

/// A closed cage and the image of each of its vertices.
#[derive(Debug, Clone, PartialEq)]
pub struct SurfaceCage {
    /// The closed main surface: main vertices first (same indices), then one centre per capped
    /// hole.
    pub vertices: Vec<DVec3>,
    pub faces: Vec<[u32; 3]>,
    /// Where each cage vertex goes.
    pub images: Vec<DVec3>,
}

/// The closed main surface of `surface` (holes capped, [`PreparedSurface::closed_main`]) as a
/// cage whose main vertex `m` goes to `main_images[m]` and whose cap centres go to the mean image
/// of their hole's rim (a cap has no image of its own: it is not part of the mesh).
///
/// Errors: the surface's own (`closed_main`), and `CvpError::Argument` for a `main_images`
/// length other than the main vertex count or a non-finite image.
pub fn surface_cage(surface: &PreparedSurface, main_images: &[DVec3]) -> Result<SurfaceCage> {
    let n_main = surface.main_positions.len();
    if main_images.len() != n_main {
        return Err(CvpError::argument(
            "main_images",
            format!(
                "{} images for the {n_main} main vertices of {}",
                main_images.len(),
                surface.name
            ),
        ));
    }
    if let Some(m) = main_images.iter().position(|p| !p.is_finite()) {
        return Err(CvpError::argument(
            "main_images",
            format!(
                "the image of main vertex {m} of {} is not finite",
                surface.name
            ),
        ));
    }
    let (vertices, faces) = surface.closed_main()?;
    let mut images = main_images.to_vec();
    let caps = &faces[surface.main_faces.len()..];
    for c in n_main as u32..vertices.len() as u32 {
        let mut rim: Vec<u32> = caps
            .iter()
            .filter(|t| t.contains(&c))
            .flatten()
            .copied()
            .filter(|&v| v != c)
            .collect();
        rim.sort_unstable();
        rim.dedup();
        let sum = rim
            .iter()
            .fold(DVec3::ZERO, |acc, &v| acc + images[v as usize]);
        images.push(sum / rim.len() as f64);
    }
    Ok(SurfaceCage {
        vertices,
        faces,
        images,
    })
}
