//! Closest-point correspondences with the rejection rules of non-rigid ICP.
//!
//! A query point is matched to its exact closest point on a surface ([`FaceBvh`]) and the match
//! is *accepted* only when (1) it is within a distance bound, (2) the surface normal there
//! (vertex normals interpolated by barycentrics) agrees with the query's normal
//! (cos ≥ a threshold), and (3) it does not lie on the surface's boundary (Amberg et al. 2007:
//! boundary matches pull a template over a hole's rim). Queries run in parallel over points;
//! every result depends on its own point only, so the output is the same for any thread count.

use glam::DVec3;
use rayon::prelude::*;

use crate::mesh::bvh::{ClosestPoint, FaceBvh};

/// A surface to match against: its BVH, per-vertex normals and boundary flags.
pub(crate) struct MatchSurface<'a> {
    pub bvh: FaceBvh,
    pub positions: &'a [DVec3],
    pub faces: &'a [[u32; 3]],
    pub normals: Vec<DVec3>,
    pub boundary: Vec<bool>,
}

/// The rejection rules' parameters.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Acceptance {
    pub max_distance: f64,
    pub min_normal_cos: f64,
}

/// An accepted match: where on the surface, and the point itself.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Match {
    pub closest: ClosestPoint,
    pub point: DVec3,
}

impl<'a> MatchSurface<'a> {
    pub fn new(positions: &'a [DVec3], faces: &'a [[u32; 3]], boundary: Vec<bool>) -> Self {
        Self::with_bvh(FaceBvh::new(positions, faces), positions, faces, boundary)
    }

    /// [`Self::new`] with a tree already over `faces` of `positions` (built or refitted there).
    pub fn with_bvh(
        bvh: FaceBvh,
        positions: &'a [DVec3],
        faces: &'a [[u32; 3]],
        boundary: Vec<bool>,
    ) -> Self {
        MatchSurface {
            bvh,
            positions,
            faces,
            normals: vertex_normals(positions, faces),
            boundary,
        }
    }

    /// The point of `cp` on this surface.
    pub fn point(&self, cp: &ClosestPoint) -> DVec3 {
        let f = self.faces[cp.face as usize];
        (0..3)
            .map(|k| self.positions[f[k] as usize] * cp.bary[k])
            .sum()
    }

    /// The accepted match of each query (`None` when rejected), in query order.
    pub fn match_points(
        &self,
        points: &[DVec3],
        normals: &[DVec3],
        rule: Acceptance,
    ) -> Vec<Option<Match>> {
        points
            .par_iter()
            .zip(normals.par_iter())
            .map(|(&p, &n)| {
                let cp = self.bvh.closest_point_within(p, rule.max_distance)?;
                let f = self.faces[cp.face as usize];
                // On an edge or a corner whose vertices are all on the boundary: a rim match.
                let on_rim = cp.bary.contains(&0.0)
                    && (0..3).all(|k| cp.bary[k] == 0.0 || self.boundary[f[k] as usize]);
                if on_rim {
                    return None;
                }
                let sn: DVec3 = (0..3)
                    .map(|k| self.normals[f[k] as usize] * cp.bary[k])
                    .sum();
                let sn = sn.normalize_or_zero();
                if sn.dot(n) < rule.min_normal_cos {
                    return None;
                }
                Some(Match {
                    closest: cp,
                    point: self.point(&cp),
                })
            })
            .collect()
    }
}

/// Area-weighted vertex normals (unit; zero where the faces around a vertex have no area).
pub(crate) fn vertex_normals(positions: &[DVec3], faces: &[[u32; 3]]) -> Vec<DVec3> {
    let mut n = vec![DVec3::ZERO; positions.len()];
    for f in faces {
        let [a, b, c] = f.map(|v| positions[v as usize]);
        let fn_ = (b - a).cross(c - a);
        for &v in f {
            n[v as usize] += fn_;
        }
    }
    n.iter_mut().for_each(|v| *v = v.normalize_or_zero());
    n
}

/// Per-vertex area: a third of the area of each face around it.
pub(crate) fn vertex_areas(positions: &[DVec3], faces: &[[u32; 3]]) -> Vec<f64> {
    let mut out = vec![0.0; positions.len()];
    for f in faces {
        let [a, b, c] = f.map(|v| positions[v as usize]);
        let area = (b - a).cross(c - a).length() / 6.0;
        for &v in f {
            out[v as usize] += area;
        }
    }
    out
}
