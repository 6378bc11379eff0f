//! The common base domain: 2U−4 equilateral triangles glued along the network's paths.
//!
//! A point of the domain is a [`DomainPoint`] (base triangle, barycentrics). Neighbouring
//! triangles are laid out in one plane by *unfolding* across shared edges, so that points near a
//! border can be averaged and moved across it (vertex migration during smoothing, point location
//! near patch borders). Around a feature whose valence is not 6 the domain is a cone and
//! unfolding depends on the way around; charts take the shortest chain of triangles.

use crate::mesh::triangle::barycentric;
use rustc_hash::FxHashMap;

use glam::{DVec2, DVec3};

use crate::cross::path_network::Region;

/// A point of the base domain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DomainPoint {
    pub tri: u32,
    pub bary: DVec3,
}

/// How far (in triangles) charts reach around each base triangle.
const CHART_DEPTH: usize = 4;

/// Base triangles, their adjacency through paths, and planar charts around every triangle.
#[derive(Debug, Clone)]
pub struct BaseDomain {
    /// Corner features of each triangle, counter-clockwise.
    pub corners: Vec<[u32; 3]>,
    /// Planar shape of each triangle (its own frame), counter-clockwise; a side shared by two
    /// triangles has the same length in both.
    pub shape: Vec<[DVec2; 3]>,
    /// `neighbor[t][k]` = (triangle across side k, that triangle's side index).
    pub neighbor: Vec<[(u32, u8); 3]>,
    /// For every triangle t, the corner positions of nearby triangles in t's plane, in BFS order.
    charts: Vec<Vec<(u32, [DVec2; 3])>>,
    chart_index: Vec<FxHashMap<u32, usize>>,
}

impl BaseDomain {
    /// Builds the domain from the network's (triangular) regions with planar `shape`s; side `k`
    /// of region `r` runs from corner `k` to corner `k + 1` along a path shared with exactly one
    /// other region.
    pub fn new(regions: &[Region], shape: Vec<[DVec2; 3]>) -> BaseDomain {
        let corners: Vec<[u32; 3]> = regions
            .iter()
            .map(|r| [0, 1, 2].map(|k| r.corners[k].feature))
            .collect();
        let mut by_path: FxHashMap<u32, Vec<(u32, u8)>> = FxHashMap::default();
        for (t, r) in regions.iter().enumerate() {
            for (k, &(p, _)) in r.sides.iter().enumerate() {
                by_path.entry(p).or_default().push((t as u32, k as u8));
            }
        }
        let mut neighbor = vec![[(u32::MAX, 0u8); 3]; regions.len()];
        for sides in by_path.values() {
            if let [(t0, k0), (t1, k1)] = sides[..] {
                neighbor[t0 as usize][k0 as usize] = (t1, k1);
                neighbor[t1 as usize][k1 as usize] = (t0, k0);
            }
        }
        let mut domain = BaseDomain {
            corners,
            shape,
            neighbor,
            charts: Vec::new(),
            chart_index: Vec::new(),
        };
        for t in 0..regions.len() as u32 {
            let chart = domain.build_chart(t);
            domain
                .chart_index
                .push(chart.iter().enumerate().map(|(i, c)| (c.0, i)).collect());
            domain.charts.push(chart);
        }
        domain
    }

    pub fn len(&self) -> usize {
        self.corners.len()
    }

    pub fn is_empty(&self) -> bool {
        self.corners.is_empty()
    }

    fn build_chart(&self, t: u32) -> Vec<(u32, [DVec2; 3])> {
        let mut out = vec![(t, self.shape[t as usize])];
        let mut frontier = vec![0usize];
        for _ in 0..CHART_DEPTH {
            let mut next = Vec::new();
            for &i in &frontier {
                let (cur, q) = out[i];
                for k in 0..3 {
                    let (nt, nk) = self.neighbor[cur as usize][k];
                    if nt == u32::MAX || out.iter().any(|c| c.0 == nt) {
                        continue;
                    }
                    // Side k of `cur` runs q[k] → q[k+1]; the neighbour traverses it backwards as
                    // its side nk: its corner nk sits at q[k+1], corner nk+1 at q[k].
                    // The rigid motion taking the neighbour's own corners nk, nk+1 onto them.
                    let nk = nk as usize;
                    let own = self.shape[nt as usize];
                    let motion = |x: DVec2| -> DVec2 {
                        let (p0, p1) = (own[nk], own[(nk + 1) % 3]);
                        let (q0, q1) = (q[(k + 1) % 3], q[k]);
                        let d = p1 - p0;
                        let e = q1 - q0;
                        // Complex ratio e / d: rotation (and the tiny scale mismatch, if any).
                        let alpha = DVec2::new(e.x * d.x + e.y * d.y, e.y * d.x - e.x * d.y)
                            / d.length_squared();
                        let z = x - p0;
                        q0 + DVec2::new(
                            alpha.x * z.x - alpha.y * z.y,
                            alpha.x * z.y + alpha.y * z.x,
                        )
                    };
                    let mut pos = [DVec2::ZERO; 3];
                    pos[nk] = q[(k + 1) % 3];
                    pos[(nk + 1) % 3] = q[k];
                    pos[(nk + 2) % 3] = motion(own[(nk + 2) % 3]);
                    out.push((nt, pos));
                    next.push(out.len() - 1);
                }
            }
            frontier = next;
        }
        out
    }

    /// Corner positions of triangle `other` in the plane of triangle `frame`, when in reach.
    pub fn chart(&self, frame: u32, other: u32) -> Option<&[DVec2; 3]> {
        self.chart_index[frame as usize]
            .get(&other)
            .map(|&i| &self.charts[frame as usize][i].1)
    }

    /// Position of `p` in the plane of triangle `frame`.
    pub fn position_in(&self, frame: u32, p: DomainPoint) -> Option<DVec2> {
        let c = self.chart(frame, p.tri)?;
        Some(c[0] * p.bary.x + c[1] * p.bary.y + c[2] * p.bary.z)
    }

    /// The triangle (searched in chart order around `frame`) containing planar point `x` of
    /// `frame`'s plane, with barycentrics; `None` when `x` is outside every charted triangle.
    pub fn locate_from(&self, frame: u32, x: DVec2, eps: f64) -> Option<DomainPoint> {
        for &(t, c) in &self.charts[frame as usize] {
            let w = barycentric(x, c[0], c[1], c[2]);
            if w.min_element() >= -eps {
                let w = w.max(DVec3::ZERO);
                return Some(DomainPoint {
                    tri: t,
                    bary: w / w.element_sum(),
                });
            }
        }
        None
    }
}

/// Planar triangle with side lengths `l0` (corner 0 → 1), `l1` (1 → 2), `l2` (2 → 0), corner 0
/// at the origin and corner 1 on the +x axis, counter-clockwise. Paths are curves, so their
/// lengths need not satisfy the triangle inequality, and a sliver would ruin the maps: the
/// lengths are blended halfway towards their mean, and a triangle with an angle under 10° or
/// any violated inequality falls back to the equilateral shape.
pub fn triangle_from_sides(l0: f64, l1: f64, l2: f64) -> [DVec2; 3] {
    let mean = (l0 + l1 + l2) / 3.0;
    if !(mean.is_finite() && mean > 0.0) {
        return EQUILATERAL;
    }
    let [a, b, c] = [l0, l1, l2].map(|l| 0.5 * (l / mean) + 0.5);
    if a >= b + c || b >= a + c || c >= a + b {
        return EQUILATERAL;
    }
    let x = (a * a + c * c - b * b) / (2.0 * a);
    let y = (c * c - x * x).max(0.0).sqrt();
    let t = [DVec2::ZERO, DVec2::new(a, 0.0), DVec2::new(x, y)];
    let min_angle = (0..3)
        .map(|k| {
            let (u, v) = (t[(k + 1) % 3] - t[k], t[(k + 2) % 3] - t[k]);
            u.angle_to(v).abs()
        })
        .fold(f64::INFINITY, f64::min);
    if min_angle < 10f64.to_radians() {
        EQUILATERAL
    } else {
        t
    }
}

/// The equilateral shape with unit sides.
pub const EQUILATERAL: [DVec2; 3] = [
    DVec2::new(0.0, 0.0),
    DVec2::new(1.0, 0.0),
    DVec2::new(0.5, 0.866_025_403_784_438_6),
];
