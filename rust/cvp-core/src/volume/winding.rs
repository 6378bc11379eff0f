//! Generalized winding numbers: whether points lie inside a closed target.

use std::f64::consts::PI;

use glam::DVec3;

use super::cage::FACE_CHUNK;
use super::checks::{check_points, check_triangle_mesh};
use super::chunks::chunked_face_sums;
use crate::error::Result;

/// Opening ratio of the winding number's one-point rule (see [`winding_numbers`]).
pub const WINDING_FAR_RATIO: f64 = 0.05;

/// Per-face data of the winding number's far-field rule, struct of arrays (vectorizes).
struct WindingFaces {
    centroid: [Vec<f64>; 3],
    /// Half the area-weighted normal: A n̂.
    area: [Vec<f64>; 3],
    /// Squared bounding radius about the centroid.
    radius2: Vec<f64>,
}

impl WindingFaces {
    fn new(vertices: &[DVec3], faces: &[[u32; 3]]) -> Self {
        let mut w = WindingFaces {
            centroid: [vec![], vec![], vec![]],
            area: [vec![], vec![], vec![]],
            radius2: Vec::with_capacity(faces.len()),
        };
        for f in faces {
            let [a, b, c] = f.map(|v| vertices[v as usize]);
            let centroid = (a + b + c) / 3.0;
            let area = 0.5 * (b - a).cross(c - a);
            for k in 0..3 {
                w.centroid[k].push(centroid[k]);
                w.area[k].push(area[k]);
            }
            let r2 = [a, b, c].map(|q| (q - centroid).length_squared());
            w.radius2.push(r2[0].max(r2[1]).max(r2[2]));
        }
        w
    }

    /// Far-rule solid angles of faces `range` at x into `out` (0 where the face is near, with
    /// `near` set), written as one plain loop so that it vectorizes.
    #[inline(always)]
    fn far_chunk_generic(
        &self,
        range: std::ops::Range<usize>,
        x: DVec3,
        out: &mut [f64],
        near: &mut [bool],
    ) {
        let ratio2 = WINDING_FAR_RATIO * WINDING_FAR_RATIO;
        let [cx, cy, cz] = &self.centroid;
        let [ax, ay, az] = &self.area;
        for (i, f) in range.enumerate() {
            let (dx, dy, dz) = (cx[f] - x.x, cy[f] - x.y, cz[f] - x.z);
            let r2 = dx * dx + dy * dy + dz * dz;
            let is_far = self.radius2[f] <= ratio2 * r2;
            let omega = (ax[f] * dx + ay[f] * dy + az[f] * dz) / (r2 * r2.sqrt());
            out[i] = if is_far { omega } else { 0.0 };
            near[i] = !is_far;
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn far_chunk_avx2(
        &self,
        range: std::ops::Range<usize>,
        x: DVec3,
        out: &mut [f64],
        near: &mut [bool],
    ) {
        self.far_chunk_generic(range, x, out, near)
    }

    fn far_chunk(
        &self,
        range: std::ops::Range<usize>,
        x: DVec3,
        out: &mut [f64],
        near: &mut [bool],
    ) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { self.far_chunk_avx2(range, x, out, near) };
        }
        self.far_chunk_generic(range, x, out, near)
    }
}

/// Generalized winding number of each point with respect to the mesh: Σ solid angles / 4π.
/// 1 inside and 0 outside a closed mesh; the sign is taken so that the mesh's own orientation does
/// not matter (its signed volume makes it positive inside).
///
/// Faces within [`WINDING_FAR_RATIO`]⁻¹ bounding radii of x (by their centroid) take Van
/// Oosterom & Strackee's exact formula; farther ones the one-point rule A n̂·(c − x) / |c − x|³,
/// whose relative error is O(τ²) ≈ 2.5e-3 per face. The sum's error is therefore at most ~2.5e-3
/// × Σ|Ω_f| / 4π (a few thousandths for a character, whose depth complexity is a few), far below
/// the 1/2 that separates inside from outside, at a tenth of the exact formula's cost.
pub fn winding_numbers(
    vertices: &[DVec3],
    faces: &[[u32; 3]],
    points: &[DVec3],
) -> Result<Vec<f64>> {
    check_triangle_mesh("target", vertices, faces)?;
    check_points("points", points)?;
    let signed_volume: f64 = faces
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|v| vertices[v as usize]);
            a.dot(b.cross(c))
        })
        .sum();
    let orientation = if signed_volume < 0.0 { -1.0 } else { 1.0 };
    let table = WindingFaces::new(vertices, faces);
    let exact = |x: DVec3, f: usize| -> f64 {
        let [a, b, c] = faces[f].map(|v| vertices[v as usize] - x);
        let (la, lb, lc) = (a.length(), b.length(), c.length());
        let num = a.dot(b.cross(c));
        let den = la * lb * lc + a.dot(b) * lc + b.dot(c) * la + c.dot(a) * lb;
        2.0 * num.atan2(den)
    };
    let solid_angles = |x: DVec3, range: std::ops::Range<usize>| -> f64 {
        let mut omega = [0.0; FACE_CHUNK];
        let mut near = [false; FACE_CHUNK];
        let n = range.len();
        let start = range.start;
        table.far_chunk(range, x, &mut omega[..n], &mut near[..n]);
        for i in (0..n).filter(|&i| near[i]) {
            omega[i] = exact(x, start + i);
        }
        omega[..n].iter().sum()
    };
    let total = chunked_face_sums(points, faces.len(), solid_angles, |acc, v| acc + v, 0.0);
    Ok(total
        .into_iter()
        .map(|s| orientation * s / (4.0 * PI))
        .collect())
}
