//! The target follows the source: the source's path carried into the target's space by an
//! affine fit of nearby feature pairs, and the penalty for straying from it.

use glam::DVec3;

use super::network_mesh::{diag, NetworkMesh};

/// Where the source's path runs, carried into the target's space by the least-squares affine
/// map of the feature pairs. The target's search pays extra for straying from it, so both paths
/// pass the same features on the same side (the tree phase alone cannot tell sides apart).
pub struct Guide {
    points: Vec<DVec3>,
    scale: f64,
    /// Bounding ball (centre, radius) of each run of [`GUIDE_RUN`] segments, for pruning.
    runs: Vec<(DVec3, f64)>,
    /// The run that held the closest segment at the previous query: searched first, since the
    /// search asks about neighbouring vertices one after another.
    hint: std::cell::Cell<usize>,
}

/// Extra cost per unit of distance from the guide, in units of `Guide::scale`.
const GUIDE_WEIGHT: f64 = 4.0;
const GUIDE_CAP: f64 = 8.0;
/// Segments per bounding ball of the guide.
const GUIDE_RUN: usize = 8;

impl Guide {
    pub(super) fn new(points: Vec<DVec3>, scale: f64) -> Self {
        let segments = points.len().saturating_sub(1);
        let runs = (0..segments.div_ceil(GUIDE_RUN))
            .map(|r| {
                let run = &points[r * GUIDE_RUN..((r + 1) * GUIDE_RUN + 1).min(points.len())];
                let (lo, hi) = crate::mesh::bounding_box(run);
                let centre = 0.5 * (lo + hi);
                let radius = run.iter().map(|q| q.distance(centre)).fold(0.0, f64::max);
                (centre, radius)
            })
            .collect();
        Guide {
            points,
            scale,
            runs,
            hint: std::cell::Cell::new(0),
        }
    }

    /// 1 + GUIDE_WEIGHT · min(distance to the guide polyline / scale, GUIDE_CAP).
    ///
    /// The same value as a scan of every segment: runs of segments whose bounding ball lies
    /// farther than the best distance so far (or than the cap, with a 1 % margin, beyond which
    /// every distance gives the same penalty) are skipped. The margin of 1e-9 × scale keeps the
    /// ball test a true lower bound under rounding.
    pub(super) fn penalty(&self, p: DVec3) -> f64 {
        let mut best = if self.points.len() == 1 {
            p.distance(self.points[0])
        } else {
            1.01 * GUIDE_CAP * self.scale
        };
        let margin = 1e-9 * self.scale;
        let run_distance = |r: usize| -> f64 {
            let end = ((r + 1) * GUIDE_RUN + 1).min(self.points.len());
            let mut d = f64::INFINITY;
            for w in self.points[r * GUIDE_RUN..end].windows(2) {
                let (a, b) = (w[0], w[1]);
                let ab = b - a;
                let t = if ab.length_squared() > 0.0 {
                    ((p - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                d = d.min(p.distance(a + t * ab));
            }
            d
        };
        let hint = self.hint.get().min(self.runs.len().saturating_sub(1));
        let mut best_run = hint;
        if !self.runs.is_empty() {
            let d = run_distance(hint);
            if d < best {
                best = d;
            }
        }
        for (r, &(centre, radius)) in self.runs.iter().enumerate() {
            if r == hint || p.distance(centre) - radius - margin >= best {
                continue;
            }
            let d = run_distance(r);
            if d < best {
                best = d;
                best_run = r;
            }
        }
        self.hint.set(best_run);
        1.0 + GUIDE_WEIGHT * (best / self.scale).min(GUIDE_CAP)
    }
}

pub use crate::mesh::fit::{affine_fit, affine_fit_weighted};

/// Feature positions on both meshes and their combined geodesic distances: what a guide needs
/// to carry a source path into the target's space.
pub struct Frames {
    pub(super) source: Vec<DVec3>,
    pub(super) target: Vec<DVec3>,
    pub(super) dist: Vec<Vec<f64>>,
    /// A dense first guess of the correspondence, when there is one: it carries source paths
    /// over instead of the local affine fits.
    pub(super) image: Option<SourceImage>,
}

/// Where every point of the source's main surface goes on the target, as a dense first guess
/// (a registration): per source main vertex, its image in the target's working frame (the
/// frame the target's network mesh is in), and the source's main faces to interpolate it.
#[derive(Debug, Clone)]
pub struct SourceImage {
    pub main_faces: Vec<[u32; 3]>,
    pub positions: Vec<DVec3>,
}

impl SourceImage {
    /// The image of working-mesh vertex `v` of the source, or None for a vertex on a capped
    /// hole (the guess covers only the main surface).
    fn of_vertex(&self, mesh: &crate::mesh::working_mesh::WorkingMesh, v: u32) -> Option<DVec3> {
        let (f, w) = mesh.vertex_location(v);
        let (of, ob) = mesh.original_location(f, w);
        let corners = self.main_faces.get(of as usize)?;
        let [a, b, c] = corners.map(|k| self.positions[k as usize]);
        Some(a * ob.x + b * ob.y + c * ob.z)
    }
}

impl Frames {
    /// The affine map of the feature pairs near path `a`–`b`: each pair weighs
    /// exp(−(its geodesic distance to the nearer end / the path's)²), floored so that the fit
    /// stays well posed. A global fit cannot follow a limb posed differently on the two meshes
    /// (arms down on one, out on the other); a fit around the path can.
    pub(super) fn local_align(&self, a: u32, b: u32) -> glam::DAffine3 {
        let (a, b) = (a as usize, b as usize);
        let sigma = self.dist[a][b].max(f64::MIN_POSITIVE);
        let weight: Vec<f64> = (0..self.source.len())
            .map(|i| {
                let m = self.dist[a][i].min(self.dist[b][i]) / sigma;
                (-m * m).exp().max(LOCAL_FIT_FLOOR)
            })
            .collect();
        affine_fit_weighted(&self.source, &self.target, &weight)
    }
}

/// Smallest weight of a feature pair in a path's local fit.
const LOCAL_FIT_FLOOR: f64 = 1e-2;

pub(super) fn guide_from(
    meshes: &[NetworkMesh; 2],
    frames: &Frames,
    a: u32,
    b: u32,
    path: &[u32],
) -> Guide {
    let align = frames.local_align(a, b);
    let carried = |v: u32| align.transform_point3(meshes[0].mesh.positions[v as usize]);
    let points = match &frames.image {
        // A cap vertex (outside the guess) is carried by the local fit.
        Some(image) => path
            .iter()
            .map(|&v| {
                image
                    .of_vertex(&meshes[0].mesh, v)
                    .unwrap_or_else(|| carried(v))
            })
            .collect(),
        None => path.iter().map(|&v| carried(v)).collect(),
    };
    Guide::new(points, 0.02 * diag(&meshes[1].mesh))
}
