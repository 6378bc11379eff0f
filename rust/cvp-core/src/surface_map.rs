//! Composing the two parameterizations into surface maps.
//!
//! A vertex of one mesh has a base-domain location (patch, parameter); the triangle of the other
//! mesh's parameterization of the same patch that contains that parameter gives the image point.

use glam::{DVec2, DVec3};
use rayon::prelude::*;

use crate::patch_map::{Patch, PatchLayout, BASE_CORNERS};
use crate::working_mesh::WorkingMesh;

/// A point on a working mesh: face and barycentric coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorkingPoint {
    pub face: u32,
    pub bary: DVec3,
}

/// Uniform grid over the base triangle of one patch, bucketing its parameter triangles.
struct PatchGrid {
    res: usize,
    cells: Vec<Vec<u32>>,
}

const MAX_Y: f64 = 0.866_025_403_784_438_6;

fn cell_range(res: usize, lo: f64, hi: f64, max: f64) -> (usize, usize) {
    let f = |x: f64| ((x / max * res as f64).floor().max(0.0) as usize).min(res - 1);
    (f(lo), f(hi))
}

impl PatchGrid {
    fn new(patch: &Patch, mesh: &WorkingMesh) -> PatchGrid {
        let res = ((patch.faces.len() as f64).sqrt().ceil() as usize).clamp(1, 512);
        let mut cells = vec![Vec::new(); res * res];
        for (k, &f) in patch.faces.iter().enumerate() {
            let [a, b, c] =
                mesh.faces[f as usize].map(|v| patch.uv_of(v).expect("vertex in patch"));
            let lo = a.min(b).min(c);
            let hi = a.max(b).max(c);
            let (x0, x1) = cell_range(res, lo.x, hi.x, 1.0);
            let (y0, y1) = cell_range(res, lo.y, hi.y, MAX_Y);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    cells[y * res + x].push(k as u32);
                }
            }
        }
        PatchGrid { res, cells }
    }
}

fn barycentric(p: DVec2, a: DVec2, b: DVec2, c: DVec2) -> DVec3 {
    let area = (b - a).perp_dot(c - a);
    if area.abs() < 1e-300 {
        return DVec3::splat(f64::NEG_INFINITY);
    }
    let l1 = (c - b).perp_dot(p - b) / area;
    let l2 = (a - c).perp_dot(p - c) / area;
    DVec3::new(l1, l2, 1.0 - l1 - l2)
}

/// Point location in the parameterizations of one mesh.
pub struct Locator<'a> {
    mesh: &'a WorkingMesh,
    layout: &'a PatchLayout,
    grids: Vec<PatchGrid>,
}

impl<'a> Locator<'a> {
    pub fn new(mesh: &'a WorkingMesh, layout: &'a PatchLayout) -> Locator<'a> {
        let grids = layout
            .patches
            .par_iter()
            .map(|p| PatchGrid::new(p, mesh))
            .collect();
        Locator {
            mesh,
            layout,
            grids,
        }
    }

    fn best_in(
        &self,
        patch: &Patch,
        candidates: impl Iterator<Item = u32>,
        uv: DVec2,
    ) -> Option<(f64, u32, DVec3)> {
        let mut best: Option<(f64, u32, DVec3)> = None;
        for k in candidates {
            let f = patch.faces[k as usize];
            let [a, b, c] =
                self.mesh.faces[f as usize].map(|v| patch.uv_of(v).expect("vertex in patch"));
            let w = barycentric(uv, a, b, c);
            let score = w.min_element();
            if best.is_none_or(|(s, bf, _)| score > s || (score == s && f < bf)) {
                best = Some((score, f, w));
            }
        }
        best
    }

    /// The working face of `patch` whose parameter triangle contains `uv`, with barycentrics.
    /// Points a rounding error outside every triangle snap to the closest one.
    pub fn locate(&self, patch: u32, uv: DVec2) -> WorkingPoint {
        let p = &self.layout.patches[patch as usize];
        let g = &self.grids[patch as usize];
        let (x, _) = cell_range(g.res, uv.x, uv.x, 1.0);
        let (y, _) = cell_range(g.res, uv.y, uv.y, MAX_Y);
        let mut best = self.best_in(p, g.cells[y * g.res + x].iter().copied(), uv);
        if best.is_none_or(|(s, ..)| s < -1e-9) {
            best = self.best_in(p, 0..p.faces.len() as u32, uv);
        }
        let (_, face, w) = best.expect("a patch has faces");
        let w = w.max(DVec3::ZERO);
        let w = w / w.element_sum();
        WorkingPoint { face, bary: w }
    }
}

/// For every working vertex, one (patch, parameter) location: the lowest-numbered patch that
/// contains it (vertices on paths belong to two or more patches).
pub fn vertex_parameters(mesh: &WorkingMesh, layout: &PatchLayout) -> Vec<(u32, DVec2)> {
    let mut out = vec![(u32::MAX, DVec2::NAN); mesh.vertex_count()];
    for (r, p) in layout.patches.iter().enumerate() {
        for (k, &v) in p.vertices.iter().enumerate() {
            if out[v as usize].0 == u32::MAX {
                out[v as usize] = (r as u32, p.uv[k]);
            }
        }
    }
    out
}

/// Maps working vertices `0..count` of the `from` mesh into the `into` mesh. `feature_pairs`
/// (from vertex, into vertex) map exactly onto each other.
pub fn map_vertices(
    from_params: &[(u32, DVec2)],
    count: usize,
    into: &Locator<'_>,
    feature_pairs: &[(u32, u32)],
) -> Vec<WorkingPoint> {
    let mut out: Vec<WorkingPoint> = (0..count)
        .into_par_iter()
        .map(|v| {
            let (patch, uv) = from_params[v];
            into.locate(patch, uv)
        })
        .collect();
    for &(fv, iv) in feature_pairs {
        if (fv as usize) < count {
            let (face, bary) = into.mesh.vertex_location(iv);
            out[fv as usize] = WorkingPoint { face, bary };
        }
    }
    out
}

/// Corner parameters of the base triangle, for tests.
pub fn base_corners() -> [DVec2; 3] {
    BASE_CORNERS
}
