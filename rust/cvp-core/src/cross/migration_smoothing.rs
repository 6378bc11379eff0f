//! Smoothing with vertex migration across patch borders (after Kraevoy & Sheffer 2004).
//!
//! The patch-wise maps pin every path vertex to its base edge, so a path that wanders on one
//! surface and not on the other distorts both neighbouring patches. Smoothing frees them: every
//! non-feature vertex moves to the mean-value average of its neighbours, computed in the plane of
//! its base triangle with neighbouring triangles unfolded into it, and may cross into a
//! neighbouring triangle. Features stay on their corners. Sweeps are sequential Gauss–Seidel in
//! vertex order, so the result does not depend on the thread count, and a move that would flip
//! one of the vertex's triangles is not taken.

use glam::DVec2;
use rayon::prelude::*;

use crate::cross::base_domain::{BaseDomain, DomainPoint};
use crate::cross::patch_map::{mean_value_weights, PatchLayout};
use crate::mesh::triangle::barycentric;
use crate::mesh::working_mesh::WorkingMesh;

/// What smoothing did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SmoothingStats {
    pub iterations: usize,
    /// Vertices that ended in a different base triangle than they started in.
    pub migrated: usize,
    /// Largest parameter move in the last sweep (base edge = 1).
    pub last_max_move: f64,
    /// Mesh triangles with non-positive unfolded parameter area before and after smoothing.
    pub flipped_before: usize,
    pub flipped: usize,
}

/// Domain points of every working vertex from the patch maps (vertices on paths: the
/// lowest-numbered patch containing them).
pub fn initial_points(
    mesh: &WorkingMesh,
    layout: &PatchLayout,
    base: &BaseDomain,
) -> Vec<DomainPoint> {
    let mut out = vec![
        DomainPoint {
            tri: u32::MAX,
            bary: glam::DVec3::ZERO
        };
        mesh.vertex_count()
    ];
    for (r, p) in layout.patches.iter().enumerate() {
        for (k, &v) in p.vertices.iter().enumerate() {
            if out[v as usize].tri == u32::MAX {
                let [c0, c1, c2] = base.shape[r];
                let w = barycentric(p.uv[k], c0, c1, c2);
                out[v as usize] = DomainPoint {
                    tri: r as u32,
                    bary: w.max(glam::DVec3::ZERO) / w.max(glam::DVec3::ZERO).element_sum(),
                };
            }
        }
    }
    out
}

/// Position of vertex `v` in the plane of `frame`; features are placed at whichever of their
/// corners is charted around `frame` (they sit on a corner of every incident triangle).
pub fn vertex_position(
    base: &BaseDomain,
    frame: u32,
    points: &[DomainPoint],
    feature_of: &[u32],
    v: u32,
) -> Option<DVec2> {
    let f = feature_of[v as usize];
    if f != u32::MAX {
        let c = base.corners[frame as usize];
        if let Some(k) = c.iter().position(|&x| x == f) {
            return Some(base.shape[frame as usize][k]);
        }
        for t in 0..base.len() as u32 {
            if let Some(k) = base.corners[t as usize].iter().position(|&x| x == f) {
                if let Some(ch) = base.chart(frame, t) {
                    return Some(ch[k]);
                }
            }
        }
        return None;
    }
    base.position_in(frame, points[v as usize])
}

/// Runs up to `sweeps` Gauss–Seidel sweeps of mean-value smoothing on `points` (features fixed),
/// in vertex order. A move is taken only if none of the vertex's triangles flips, so a valid
/// parameterization stays valid; sweeps stop early when no vertex moves more than `tolerance`.
pub fn smooth(
    mesh: &mut WorkingMesh,
    base: &BaseDomain,
    points: &mut [DomainPoint],
    feature_of: &[u32],
    sweeps: usize,
    tolerance: f64,
) -> SmoothingStats {
    let n = mesh.vertex_count();
    let rings: Vec<Vec<u32>> = (0..n as u32).map(|v| mesh.ring(v).to_vec()).collect();
    let weights: Vec<Vec<f64>> = (0..n as u32)
        .into_par_iter()
        .map(|v| mean_value_weights(&mesh.positions, v, &rings[v as usize]))
        .collect();
    let start: Vec<u32> = points.iter().map(|p| p.tri).collect();
    let mut stats = SmoothingStats {
        flipped_before: count_flips(mesh, base, points, feature_of),
        ..Default::default()
    };
    let mut nbr: Vec<DVec2> = Vec::new();
    for _ in 0..sweeps {
        let mut max_move: f64 = 0.0;
        for v in 0..n {
            if feature_of[v] != u32::MAX {
                continue;
            }
            let cur = points[v];
            let frame = cur.tri;
            // Only where unfolding is unambiguous: neighbours in the vertex's triangle or one of
            // its three edge neighbours, no feature (cone point) in the ring.
            let near =
                |t: u32| t == frame || base.neighbor[frame as usize].iter().any(|x| x.0 == t);
            if rings[v]
                .iter()
                .any(|&j| feature_of[j as usize] != u32::MAX || !near(points[j as usize].tri))
            {
                continue;
            }
            nbr.clear();
            let mut ok = true;
            for &j in &rings[v] {
                match vertex_position(base, frame, points, feature_of, j) {
                    Some(x) => nbr.push(x),
                    None => {
                        ok = false;
                        break;
                    }
                }
            }
            if !ok {
                continue;
            }
            let wsum: f64 = weights[v].iter().sum();
            let x = nbr
                .iter()
                .zip(&weights[v])
                .fold(DVec2::ZERO, |acc, (p, &w)| acc + w * *p)
                / wsum;
            let d = nbr.len();
            if (0..d).any(|k| (nbr[k] - x).perp_dot(nbr[(k + 1) % d] - x) <= 0.0) {
                continue; // the move would flip a triangle
            }
            let Some(p) = base.locate_from(frame, x, 1e-12) else {
                continue;
            };
            // After a migration every neighbour must still be one unfolding away.
            let near_new =
                |t: u32| t == p.tri || base.neighbor[p.tri as usize].iter().any(|x| x.0 == t);
            if !near(p.tri) || rings[v].iter().any(|&j| !near_new(points[j as usize].tri)) {
                continue;
            }
            let old = base
                .position_in(frame, cur)
                .expect("own triangle is charted");
            max_move = max_move.max(old.distance(x));
            points[v] = p;
        }
        stats.iterations += 1;
        stats.last_max_move = max_move;
        if max_move <= tolerance {
            break;
        }
    }
    stats.migrated = points
        .iter()
        .zip(&start)
        .filter(|(p, &s)| p.tri != s)
        .count();
    stats.flipped = count_flips(mesh, base, points, feature_of);
    stats
}

/// Mesh triangles whose parameter triangle (unfolded into the frame of a non-feature corner) has
/// non-positive area, or cannot be unfolded.
pub fn count_flips(
    mesh: &WorkingMesh,
    base: &BaseDomain,
    points: &[DomainPoint],
    feature_of: &[u32],
) -> usize {
    mesh.faces
        .par_iter()
        .filter(|t| {
            let free: Vec<u32> = t
                .iter()
                .copied()
                .filter(|&v| feature_of[v as usize] == u32::MAX)
                .collect();
            if free.is_empty() {
                return false; // three features: a base triangle itself
            }
            // The frame of a corner from which the others are at most one unfolding away.
            let near = |frame: u32, x: u32| {
                x == frame || base.neighbor[frame as usize].iter().any(|n| n.0 == x)
            };
            let frame = free
                .iter()
                .map(|&a| points[a as usize].tri)
                .find(|&fr| free.iter().all(|&b| near(fr, points[b as usize].tri)))
                .unwrap_or(points[free[0] as usize].tri);
            let pos: Option<Vec<DVec2>> = t
                .iter()
                .map(|&v| vertex_position(base, frame, points, feature_of, v))
                .collect();
            match pos {
                Some(p) => (p[1] - p[0]).perp_dot(p[2] - p[0]) <= 0.0,
                None => true,
            }
        })
        .count()
}
