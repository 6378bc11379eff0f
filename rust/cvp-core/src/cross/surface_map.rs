//! Composing the two parameterizations into surface maps.
//!
//! A vertex of one mesh has a base-domain location ([`DomainPoint`]); the triangle of the other
//! mesh whose parameter triangle contains that location gives the image point. Parameter
//! triangles may straddle base-triangle borders (after smoothing), so each base triangle indexes
//! every mesh triangle with a corner in it, unfolded into its plane.

use glam::{DVec2, DVec3};
use rayon::prelude::*;

use crate::cross::base_domain::{BaseDomain, DomainPoint};
use crate::cross::migration_smoothing::vertex_position;
use crate::mesh::triangle::barycentric;
use crate::mesh::working_mesh::WorkingMesh;

/// A point on a working mesh: face and barycentric coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorkingPoint {
    pub face: u32,
    pub bary: DVec3,
}

/// Grid over one base triangle (with a margin) of the mesh triangles touching it.
struct TriangleGrid {
    res: usize,
    lo: DVec2,
    size: DVec2,
    cells: Vec<Vec<u32>>,
    /// (working face, unfolded corner positions)
    faces: Vec<(u32, [DVec2; 3])>,
}

const MARGIN: f64 = 0.25;

impl TriangleGrid {
    fn cell(&self, x: DVec2) -> (usize, usize) {
        let r = self.res as f64;
        let c = ((x - self.lo) / self.size * r).floor();
        (
            c.x.clamp(0.0, r - 1.0) as usize,
            c.y.clamp(0.0, r - 1.0) as usize,
        )
    }
}

/// Point location in one mesh's parameterization over the base domain.
pub struct Locator {
    grids: Vec<TriangleGrid>,
    shape: Vec<[DVec2; 3]>,
}

impl Locator {
    /// Indexes the faces of `mesh` whose corners have base-domain locations `points`.
    pub fn new(
        mesh: &WorkingMesh,
        base: &BaseDomain,
        points: &[DomainPoint],
        feature_of: &[u32],
    ) -> Locator {
        // Which base triangles each face touches: those of its non-feature corners, both sides
        // for a corner on a base edge; a face of three features is its own base triangle.
        let mut touching: Vec<Vec<u32>> = vec![Vec::new(); base.len()];
        for (f, t) in mesh.faces.iter().enumerate() {
            let mut tris: Vec<u32> = Vec::with_capacity(6);
            for &v in t {
                if feature_of[v as usize] != u32::MAX {
                    continue;
                }
                let p = points[v as usize];
                tris.push(p.tri);
                for k in 0..3 {
                    if p.bary[k] <= 1e-12 {
                        let (nt, _) = base.neighbor[p.tri as usize][(k + 1) % 3];
                        if nt != u32::MAX {
                            tris.push(nt);
                        }
                    }
                }
            }
            if tris.is_empty() {
                let fs = t.map(|v| feature_of[v as usize]);
                tris.extend(
                    base.corners
                        .iter()
                        .enumerate()
                        .filter(|(_, c)| fs.iter().all(|x| c.contains(x)))
                        .map(|(bt, _)| bt as u32),
                );
            }
            tris.sort_unstable();
            tris.dedup();
            for bt in tris {
                touching[bt as usize].push(f as u32);
            }
        }
        let grids = touching
            .into_par_iter()
            .enumerate()
            .map(|(bt, faces)| {
                let bt = bt as u32;
                let faces: Vec<(u32, [DVec2; 3])> = faces
                    .into_iter()
                    .filter_map(|f| {
                        let t = mesh.faces[f as usize];
                        let p0 = vertex_position(base, bt, points, feature_of, t[0])?;
                        let p1 = vertex_position(base, bt, points, feature_of, t[1])?;
                        let p2 = vertex_position(base, bt, points, feature_of, t[2])?;
                        Some((f, [p0, p1, p2]))
                    })
                    .collect();
                let sh = base.shape[bt as usize];
                let (slo, shi) = (sh[0].min(sh[1]).min(sh[2]), sh[0].max(sh[1]).max(sh[2]));
                let pad = MARGIN * (shi - slo).max_element();
                let lo = slo - DVec2::splat(pad);
                let size = (shi - slo) + DVec2::splat(2.0 * pad);
                let res = ((faces.len() as f64).sqrt().ceil() as usize).clamp(1, 512);
                let mut grid = TriangleGrid {
                    res,
                    lo,
                    size,
                    cells: vec![Vec::new(); res * res],
                    faces,
                };
                for (k, (_, c)) in grid.faces.iter().enumerate() {
                    let (x0, y0) = grid.cell(c[0].min(c[1]).min(c[2]));
                    let (x1, y1) = grid.cell(c[0].max(c[1]).max(c[2]));
                    for y in y0..=y1 {
                        for x in x0..=x1 {
                            grid.cells[y * res + x].push(k as u32);
                        }
                    }
                }
                grid
            })
            .collect();
        Locator {
            grids,
            shape: base.shape.clone(),
        }
    }

    fn best(
        grid: &TriangleGrid,
        candidates: impl Iterator<Item = u32>,
        x: DVec2,
    ) -> Option<(f64, u32, DVec3)> {
        let mut best: Option<(f64, u32, DVec3)> = None;
        for k in candidates {
            let (f, c) = grid.faces[k as usize];
            let w = barycentric(x, c[0], c[1], c[2]);
            let score = w.min_element();
            if best.is_none_or(|(s, bf, _)| score > s || (score == s && f < bf)) {
                best = Some((score, f, w));
            }
        }
        best
    }

    /// The working face whose parameter triangle contains `p`, with barycentrics. Points a
    /// rounding error outside every triangle snap to the closest one.
    pub fn locate(&self, p: DomainPoint) -> WorkingPoint {
        let g = &self.grids[p.tri as usize];
        let [c0, c1, c2] = self.shape[p.tri as usize];
        let x = c0 * p.bary.x + c1 * p.bary.y + c2 * p.bary.z;
        let (cx, cy) = g.cell(x);
        let mut best = Self::best(g, g.cells[cy * g.res + cx].iter().copied(), x);
        if best.is_none_or(|(s, ..)| s < -1e-9) {
            best = Self::best(g, 0..g.faces.len() as u32, x);
        }
        let (_, face, w) = best.expect("every base triangle is touched by some face");
        let w = w.max(DVec3::ZERO);
        WorkingPoint {
            face,
            bary: w / w.element_sum(),
        }
    }
}

/// Maps working vertices `0..count` of the `from` mesh (domain points `from_points`) into the
/// `into` mesh. `feature_pairs` (from vertex, into vertex) map exactly onto each other.
pub fn map_vertices(
    from_points: &[DomainPoint],
    count: usize,
    into: &Locator,
    into_mesh: &WorkingMesh,
    feature_pairs: &[(u32, u32)],
) -> Vec<WorkingPoint> {
    let mut out: Vec<WorkingPoint> = (0..count)
        .into_par_iter()
        .map(|v| into.locate(from_points[v]))
        .collect();
    for &(fv, iv) in feature_pairs {
        if (fv as usize) < count {
            let (face, bary) = into_mesh.vertex_location(iv);
            out[fv as usize] = WorkingPoint { face, bary };
        }
    }
    out
}
