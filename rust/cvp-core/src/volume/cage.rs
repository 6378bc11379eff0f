//! 3D mean value coordinates of a closed triangle mesh (the cage) and the volume map built on them.
//!
//! Ju, Schaefer & Warren 2005, *Mean value coordinates for closed triangular meshes*, §3.3 and
//! Fig. 4, evaluated in f64. For a point x and cage vertices p_i the weights λ_i(x) sum to 1 and
//! reproduce linear functions: Σ λ_i p_i = x, inside and outside the cage alike.
//!
//! Per face (p_0, p_1, p_2), with u_i = (p_i − x)/d_i and θ_i the arc between u_{i+1}, u_{i−1}:
//!
//! ```text
//! h = (θ_0 + θ_1 + θ_2)/2,  c_i = 2 sin h sin(h − θ_i) / (sin θ_{i+1} sin θ_{i−1}) − 1,
//! s_i = det[u_0, u_1, u_2] / (sin θ_{i+1} sin θ_{i−1})            (= sign(det)·√(1 − c_i²))
//! w_i = (θ_i − c_{i+1} θ_{i−1} − c_{i−1} θ_{i+1}) / (d_i sin θ_{i+1} s_{i−1})
//!     = (θ_i − c_{i+1} θ_{i−1} − c_{i−1} θ_{i+1}) · sin θ_i / (d_i det[u_0, u_1, u_2])
//! ```
//!
//! and λ = w / Σ w over all faces. Where this implementation departs from the letter of Fig. 4, it
//! is for accuracy, and the formulas are the same quantities:
//!
//! - θ_i = 2·atan2(|u_j − u_k|, |u_j + u_k|), which equals the paper's 2·asin(|u_j − u_k|/2) but
//!   stays accurate when θ_i is close to π (x next to an edge), where asin is ill-conditioned.
//! - sin h and sin(h − θ_i) come from the half-angle sines and cosines by the addition formulas,
//!   and 1 + c_i is formed directly, so no `−1 … +1` cancels when x is close to a face.
//! - s_i uses det[u] (spherical law of sines) instead of √(1 − c_i²): √(1 − c²) loses half the
//!   digits when c ≈ ±1, which is exactly the case next to a face. det[u] itself is computed as
//!   (p_0 − x)·((p_1 − p_0) × (p_2 − p_0)) / (d_0 d_1 d_2), accurate to the distance from the plane.
//! - "x lies on t" (the paper's π − h < ε) is decided by distance instead: x within
//!   [`ON_SURFACE_TOLERANCE`] × bbox diagonal of the closed triangle gets the barycentric
//!   interpolation of its closest point on the first such triangle (in face order; exactly on a
//!   vertex that is the vertex's value, weight row e_v). The angle test with a representable ε would snap points as far as ~1e-7 of an
//!   edge length off the face, which costs more linear precision than the formula itself loses.
//! - Near-coplanar faces (∃ i: |s_i| ≤ [`COPLANAR_EPSILON`]) are skipped as in the paper, but only
//!   when x is not next to the triangle (π − h ≥ [`NEAR_FACE_EPSILON`]): the paper's test also
//!   fires next to an edge (where u_j ≈ −u_k makes det[u] small), and skipping both faces of an edge
//!   there would throw away the dominant weights. Exactly in the plane (outside the triangle) a
//!   face contributes nothing and is skipped.
//!
//! Far faces: when a face's bounding radius (from its centroid) is at most [`FAR_RATIO`] times the
//! distance from x to the centroid, its weights come instead from the equivalent integral over
//! the flat triangle, w_i = 2h ∫_T λ_i(p) / |p − x|⁴ dA with h = n̂·(p_0 − x) (the spherical
//! integral ∫ λ_i / r dΩ with dΩ = h dA / r³, scaled like the closed form above), by Radon's
//! 7-point degree-5 rule. This is proportional to h, so a face seen edge-on or from far away
//! loses nothing to cancellation (the closed form's θ_i − c_{i+1}θ_{i−1} − c_{i−1}θ_{i+1} is
//! O(θ³) from O(θ) terms and 0/0 as det[u] → 0), and it needs no transcendental function. The
//! rule's relative error is bounded by ~84·(ρ/2R)⁶ (the sixth Taylor term of r⁻⁴ over a face of
//! radius ρ at distance R): about 2e-8 of a face's weights at the default ratio 0.05 (measured
//! ≤ 4.2e-8 against a composite rule, see the unit tests), and these errors are smooth and
//! largely cancel over a closed cage: measured linear precision on the real meshes is ≤ 4e-10 ×
//! bbox diagonal (see tests/test_mvc.py).
//!
//! Speed. The far-field rule runs on four faces at once, from a struct-of-arrays copy of the
//! nodes built once per [`Cage`], with one division for the seven 1/r⁴ of a face (a product tree,
//! see `inverses_of_seven`). On x86-64 CPUs with AVX2 it runs as AVX2 intrinsics (chosen at run
//! time); the portable version performs the same IEEE operations in the same order, without FMA,
//! so both give the same bits (a unit test compares them). Points on the surface are found by the
//! near faces themselves (no per-vertex scan).
//!
//! Parallelism (rayon) is over face chunks for blocks of points (a chunk's tables are then read
//! once per block), or over points when the cage has too few chunks to share; weight rows with
//! few points go over chunks too. Either way the faces are summed in fixed chunks of
//! [`FACE_CHUNK`] in index order and the chunk sums are combined in chunk order, so results are
//! bit-identical for every thread count.

// Lane loops index several arrays in lockstep (nodes, coordinates, lanes); iterators would hide
// the struct-of-arrays layout the vectorization depends on.
#![allow(clippy::needless_range_loop)]

use std::f64::consts::PI;

use glam::DVec3;
use rayon::prelude::*;

use super::checks::{
    check_points, check_total, check_triangle_mesh, check_values, require_closed_manifold,
};
use super::chunks::parallel_over_faces;
#[cfg(target_arch = "x86_64")]
use super::far_field::far_chunk_avx2;
use super::far_field::{
    far_quad_weights, FarBuffer, FarQuad, Lanes, CHUNK_QUADS, FAR_RATIO, LANES,
};
use crate::error::{CvpError, Result};
use crate::mesh::bounding_box;
use crate::mesh::triangle::closest_point_on_triangle;

/// A point within this distance (relative to the cage's bbox diagonal) of a cage vertex or
/// triangle is on the surface and gets the linear surface interpolation there.
pub const ON_SURFACE_TOLERANCE: f64 = 1e-12;
/// The paper's ε for near-coplanar faces: |s_i| ≤ ε skips the face (away from the triangle).
pub const COPLANAR_EPSILON: f64 = 1e-8;
/// π − h below this means x is next to the triangle, where no face is skipped.
pub const NEAR_FACE_EPSILON: f64 = 1e-4;
/// Faces per summation chunk. Fixed (never derived from the thread count) for determinism.
pub const FACE_CHUNK: usize = 1024;

/// A cage checked for mean value coordinates, with the per-face data every point shares.
///
/// Build it once ([`Cage::new`], which does all the checks) and evaluate it for any number of
/// point sets ([`Cage::weights`], [`Cage::interpolate`]): the checks and tables cost about as much
/// as evaluating a few dozen points, so a caller with several queries should keep the cage.
#[derive(Debug, Clone)]
pub struct Cage {
    pub(super) vertices: Vec<DVec3>,
    pub(super) faces: Vec<[u32; 3]>,
    /// (p_1 − p_0) × (p_2 − p_0) per face and its unit vector.
    normals: Vec<DVec3>,
    unit_normals: Vec<DVec3>,
    /// Far-field data, four faces per group (the last group padded).
    pub(super) quads: Vec<FarQuad>,
    /// Opening ratio²: faces with radius ≤ τ·|x − centroid| take the quadrature.
    pub(super) far_ratio2: f64,
    /// A power of two near 1 / bbox diagonal. The far-field kernel works in coordinates multiplied
    /// by it (exactly, being a power of two), so that the product of its seven r⁴ stays far from
    /// overflow and underflow whatever the model's units.
    pub(super) scale: f64,
    /// Absolute on-surface tolerance.
    tolerance: f64,
}

/// A unit direction from the evaluation point to a vertex, and the distance.
#[derive(Debug, Clone, Copy, Default)]
struct Spoke {
    u: DVec3,
    d: f64,
}

/// What one face gives one point.
#[derive(Debug, Clone, Copy)]
enum FaceTerm {
    /// No contribution (x in or near the face's plane, away from the triangle).
    Skip,
    /// x is on this triangle: barycentric coordinates of its closest point.
    OnSurface([f64; 3]),
    /// Unnormalized mean value weights of the face's three vertices.
    Weights([f64; 3]),
}

/// The sum over one chunk of faces for interpolation: Σ w f (D values) and Σ w, or the first
/// face of the chunk on which the point lies.
#[derive(Debug, Clone)]
struct Partial {
    on_surface: Option<(usize, [f64; 3])>,
    numerator: Vec<f64>,
    denominator: f64,
}

/// Per chunk, the values of each face's corners laid out like the face groups:
/// `[(group · 3 + corner) · D + d][lane]`.
type ValueTable = Vec<Lanes>;

/// The first face a point lies on, with the barycentric coordinates of its closest point there.
type OnSurface = Option<(usize, [f64; 3])>;

impl Cage {
    /// Checks that `vertices`/`faces` form a closed, consistently oriented, connected 2-manifold
    /// with finite positions and no zero-area face, and builds the per-face tables; the error
    /// (`CvpError::Mesh` named `name`) names the first offending item.
    ///
    /// ```
    /// use cvp_core::volume::Cage;
    /// use glam::DVec3;
    /// let positions = vec![DVec3::X, -DVec3::X, DVec3::Y, -DVec3::Y, DVec3::Z, -DVec3::Z];
    /// let faces = vec![
    ///     [0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4],
    ///     [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5],
    /// ];
    /// let cage = Cage::new("cage", &positions, &faces)?;
    /// // Linear precision: the weights reproduce the point, inside the cage and outside.
    /// let points = [DVec3::new(0.1, -0.2, 0.3), DVec3::new(2.0, 1.0, -0.5)];
    /// let w = cage.weights(&points)?;
    /// for (x, row) in points.iter().zip(w.chunks(positions.len())) {
    ///     let y: DVec3 = row.iter().zip(&positions).map(|(&l, &p)| l * p).sum();
    ///     assert!((y - *x).length() < 1e-12);
    ///     assert!((row.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    /// }
    /// # Ok::<(), cvp_core::CvpError>(())
    /// ```
    pub fn new(name: &str, vertices: &[DVec3], faces: &[[u32; 3]]) -> Result<Self> {
        check_triangle_mesh(name, vertices, faces)?;
        let (lo, hi) = bounding_box(vertices);
        let diagonal = (hi - lo).length();
        let scale = if diagonal > 0.0 && diagonal.is_finite() {
            (-diagonal.log2().round()).exp2()
        } else {
            1.0
        };
        let mut normals = Vec::with_capacity(faces.len());
        let mut unit_normals = Vec::with_capacity(faces.len());
        let mut quads = vec![FarQuad::padding(); faces.len().div_ceil(LANES)];
        for (f, face) in faces.iter().enumerate() {
            if let Some(k) = (0..3).find(|&k| face[k] == face[(k + 1) % 3]) {
                return Err(CvpError::mesh(
                    name,
                    format!("face {f}"),
                    format!("repeats vertex {}", face[k]),
                ));
            }
            let [a, b, c] = face.map(|v| vertices[v as usize]);
            let n = (b - a).cross(c - a);
            let len = n.length();
            if len == 0.0 {
                return Err(CvpError::mesh(
                    name,
                    format!("face {f}"),
                    "has zero area (its plane is undefined)",
                ));
            }
            quads[f / LANES].set_lane(f % LANES, [a, b, c], n, scale);
            normals.push(n);
            unit_normals.push(n / len);
        }
        require_closed_manifold(name, vertices, faces)?;
        Ok(Cage {
            vertices: vertices.to_vec(),
            faces: faces.to_vec(),
            normals,
            unit_normals,
            quads,
            far_ratio2: FAR_RATIO * FAR_RATIO,
            scale,
            tolerance: ON_SURFACE_TOLERANCE * diagonal,
        })
    }

    pub fn vertex_count(&self) -> usize {
        self.vertices.len()
    }

    pub fn face_count(&self) -> usize {
        self.faces.len()
    }

    fn chunk_count(&self) -> usize {
        self.faces.len().div_ceil(FACE_CHUNK)
    }

    /// The face groups of chunk `c`.
    fn chunk_quads(&self, c: usize) -> std::ops::Range<usize> {
        c * CHUNK_QUADS..((c + 1) * CHUNK_QUADS).min(self.quads.len())
    }

    fn spoke(&self, x: DVec3, v: usize) -> Spoke {
        let r = self.vertices[v] - x;
        let d = r.length();
        Spoke {
            u: if d > 0.0 { r / d } else { DVec3::ZERO },
            d,
        }
    }

    /// The contribution of face `f` to point `x` by the closed form (see the module docs), for
    /// faces too close to x for the quadrature.
    fn near_face_term(&self, f: usize, x: DVec3) -> FaceTerm {
        let face = self.faces[f];
        let p0 = self.vertices[face[0] as usize];
        let plane_distance = self.unit_normals[f].dot(x - p0);
        if plane_distance.abs() <= self.tolerance {
            let [p1, p2] = [face[1], face[2]].map(|v| self.vertices[v as usize]);
            let (bary, q) = closest_point_on_triangle(x, p0, p1, p2);
            if (q - x).length() <= self.tolerance {
                return FaceTerm::OnSurface(bary);
            }
            // In the plane, outside the triangle: the face subtends no solid angle.
            return FaceTerm::Skip;
        }
        let sp = face.map(|v| self.spoke(x, v as usize));
        // Half-angle sines and cosines of θ_i, the arc opposite vertex i.
        let mut sh = [0.0; 3];
        let mut ch = [0.0; 3];
        for i in 0..3 {
            let (j, k) = ((i + 1) % 3, (i + 2) % 3);
            sh[i] = 0.5 * (sp[j].u - sp[k].u).length();
            ch[i] = 0.5 * (sp[j].u + sp[k].u).length();
        }
        let theta = [0, 1, 2].map(|i| 2.0 * sh[i].atan2(ch[i]));
        let sin_theta = [0, 1, 2].map(|i| 2.0 * sh[i] * ch[i]);
        let h = 0.5 * (theta[0] + theta[1] + theta[2]);
        // sin h = sin(a0 + a1 + a2) and sin(h − θ_i) = sin(a_j + a_k − a_i), a_i = θ_i / 2.
        let sin_h = sh[0] * ch[1] * ch[2] + ch[0] * sh[1] * ch[2] + ch[0] * ch[1] * sh[2]
            - sh[0] * sh[1] * sh[2];
        let sin_h_minus = [0, 1, 2].map(|i| {
            let (j, k) = ((i + 1) % 3, (i + 2) % 3);
            (sh[j] * ch[k] + ch[j] * sh[k]) * ch[i] - (ch[j] * ch[k] - sh[j] * sh[k]) * sh[i]
        });
        // det[u_0, u_1, u_2] from the face normal: accurate down to the distance from the plane.
        let det = -plane_distance * self.normals[f].length() / (sp[0].d * sp[1].d * sp[2].d);
        let mut one_plus_c = [0.0; 3];
        let mut s = [0.0; 3];
        for i in 0..3 {
            let (j, k) = ((i + 1) % 3, (i + 2) % 3);
            let den = sin_theta[j] * sin_theta[k];
            one_plus_c[i] = 2.0 * sin_h * sin_h_minus[i] / den;
            s[i] = det / den;
        }
        if PI - h >= NEAR_FACE_EPSILON && s.iter().any(|v| v.abs() <= COPLANAR_EPSILON) {
            return FaceTerm::Skip;
        }
        let mut w = [0.0; 3];
        for i in 0..3 {
            let (j, k) = ((i + 1) % 3, (i + 2) % 3);
            // θ_i − c_j θ_k − c_k θ_j with θ_i + θ_j + θ_k = 2h.
            let numerator = 2.0 * h - one_plus_c[j] * theta[k] - one_plus_c[k] * theta[j];
            w[i] = numerator * sin_theta[i] / (sp[i].d * det);
        }
        if w.iter().all(|v| v.is_finite()) {
            FaceTerm::Weights(w)
        } else {
            // Only when x lies on the line of an edge to rounding (sin θ = 0), outside the
            // triangle: the face subtends no solid angle there.
            FaceTerm::Skip
        }
    }

    /// The far-field weights of every face group of chunk `c` at the scaled point `xs` into
    /// `buf`, with the AVX2 kernel when the CPU has it (the same bits either way).
    fn far_chunk(&self, c: usize, xs: [f64; 3], buf: &mut FarBuffer) {
        let quads = &self.quads[self.chunk_quads(c)];
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            unsafe { far_chunk_avx2(quads, xs, self.far_ratio2, buf) };
            return;
        }
        for (g, q) in quads.iter().enumerate() {
            (buf.weights[g], buf.far[g]) = far_quad_weights(q, xs, self.far_ratio2);
        }
    }

    /// Every face term of chunk `c` at x into `buf.weights`, one `[Lanes; 3]` per face group in
    /// order (lane l of group g = face 4(first + g) + l; far faces by the quadrature, near ones by
    /// the closed form, skipped and padding faces as 0). Stops at the first face x lies on and
    /// returns it (`buf` is then incomplete).
    fn chunk_terms(&self, c: usize, x: DVec3, buf: &mut FarBuffer) -> OnSurface {
        self.far_chunk(c, (x * self.scale).to_array(), buf);
        let quads = self.chunk_quads(c);
        for (g, qi) in quads.enumerate() {
            let far = buf.far[g];
            if far.iter().all(|&b| b) {
                continue;
            }
            let w = &mut buf.weights[g];
            for l in (0..LANES).filter(|&l| !far[l]) {
                let f = qi * LANES + l;
                let term = if f < self.faces.len() {
                    self.near_face_term(f, x)
                } else {
                    FaceTerm::Skip
                };
                let v = match term {
                    FaceTerm::Skip => [0.0; 3],
                    FaceTerm::OnSurface(b) => return Some((f, b)),
                    FaceTerm::Weights(v) => v,
                };
                for k in 0..3 {
                    w[k][l] = v[k];
                }
            }
        }
        None
    }

    /// `values` (V × dims) at the corners of chunk `c`'s faces, as a [`ValueTable`].
    fn value_table(&self, c: usize, values: &[f64], dims: usize) -> ValueTable {
        let quads = self.chunk_quads(c);
        let mut table = vec![[0.0; LANES]; quads.len() * 3 * dims];
        for (g, qi) in quads.enumerate() {
            for l in 0..LANES {
                let Some(face) = self.faces.get(qi * LANES + l) else {
                    break;
                };
                for (k, &v) in face.iter().enumerate() {
                    let row = &values[v as usize * dims..(v as usize + 1) * dims];
                    for (d, &fv) in row.iter().enumerate() {
                        table[(g * 3 + k) * dims + d][l] = fv;
                    }
                }
            }
        }
        table
    }

    /// Σ w f and Σ w over chunk `c` of the faces, or the first face of it x lies on.
    #[inline(always)]
    fn chunk_partial_generic(
        &self,
        c: usize,
        x: DVec3,
        table: &[Lanes],
        dims: usize,
        buf: &mut FarBuffer,
    ) -> Partial {
        let on_surface = self.chunk_terms(c, x, buf);
        let n = if on_surface.is_some() {
            0
        } else {
            self.chunk_quads(c).len()
        };
        let weights = &buf.weights[..n];
        let mut den = [0.0; LANES];
        for w in weights {
            for l in 0..LANES {
                den[l] += w[0][l] + w[1][l] + w[2][l];
            }
        }
        // Up to four dimensions per pass, their sums held in registers (a running sum in memory
        // would wait on store forwarding at every face group).
        let mut acc = vec![[0.0; LANES]; dims];
        for d0 in (0..dims).step_by(4) {
            let width = (dims - d0).min(4);
            let mut a = [[0.0; LANES]; 4];
            for (g, w) in weights.iter().enumerate() {
                let base = g * 3 * dims + d0;
                for (j, aj) in a.iter_mut().enumerate().take(width) {
                    let [v0, v1, v2] = [0, 1, 2].map(|k| &table[base + k * dims + j]);
                    for l in 0..LANES {
                        aj[l] += w[0][l] * v0[l] + w[1][l] * v1[l] + w[2][l] * v2[l];
                    }
                }
            }
            acc[d0..d0 + width].copy_from_slice(&a[..width]);
        }
        let lanes_sum = |v: &Lanes| (v[0] + v[1]) + (v[2] + v[3]);
        Partial {
            on_surface,
            numerator: acc.iter().map(lanes_sum).collect(),
            denominator: lanes_sum(&den),
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn chunk_partial_avx2(
        &self,
        c: usize,
        x: DVec3,
        table: &[Lanes],
        dims: usize,
        buf: &mut FarBuffer,
    ) -> Partial {
        self.chunk_partial_generic(c, x, table, dims, buf)
    }

    /// [`Self::chunk_partial_generic`], its accumulation compiled for AVX2 when the CPU has it.
    /// No FMA is used in either version, so both give the same bits.
    fn chunk_partial(
        &self,
        c: usize,
        x: DVec3,
        table: &[Lanes],
        dims: usize,
        buf: &mut FarBuffer,
    ) -> Partial {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { self.chunk_partial_avx2(c, x, table, dims, buf) };
        }
        self.chunk_partial_generic(c, x, table, dims, buf)
    }

    /// The unnormalized weights of chunk `c` at x, one `[Lanes; 3]` per face group in order, or
    /// the first face of it x lies on.
    fn chunk_weights(
        &self,
        c: usize,
        x: DVec3,
        buf: &mut FarBuffer,
    ) -> (Vec<[Lanes; 3]>, OnSurface) {
        let on_surface = self.chunk_terms(c, x, buf);
        let n = if on_surface.is_some() {
            0
        } else {
            self.chunk_quads(c).len()
        };
        (buf.weights[..n].to_vec(), on_surface)
    }

    /// Linear interpolation of `values` on face `f` with barycentric coordinates `b`.
    fn surface_value(&self, f: usize, b: [f64; 3], values: &[f64], dims: usize, out: &mut [f64]) {
        out.fill(0.0);
        for (k, &v) in self.faces[f].iter().enumerate() {
            let row = &values[v as usize * dims..(v as usize + 1) * dims];
            for (o, &fv) in out.iter_mut().zip(row) {
                *o += b[k] * fv;
            }
        }
    }

    /// Combines chunk partials in chunk order into `out` (one point's D values).
    fn finish_interpolation<'p>(
        &self,
        point: usize,
        partials: impl IntoIterator<Item = &'p Partial>,
        values: &[f64],
        dims: usize,
        out: &mut [f64],
    ) -> Result<()> {
        let mut numerator = vec![0.0; dims];
        let mut denominator = 0.0;
        for p in partials {
            if let Some((f, b)) = p.on_surface {
                self.surface_value(f, b, values, dims, out);
                return Ok(());
            }
            for (n, v) in numerator.iter_mut().zip(&p.numerator) {
                *n += v;
            }
            denominator += p.denominator;
        }
        check_total(point, denominator)?;
        for (o, n) in out.iter_mut().zip(&numerator) {
            *o = n / denominator;
        }
        Ok(())
    }

    /// Adds one chunk's face-group weights into a row of V, in face order; false once x is found
    /// on a face (the row then holds its barycentric coordinates and is final).
    fn scatter_chunk(
        &self,
        c: usize,
        terms: &(Vec<[Lanes; 3]>, OnSurface),
        row: &mut [f64],
    ) -> bool {
        let (groups, on_surface) = terms;
        let first = self.chunk_quads(c).start;
        for (g, w) in groups.iter().enumerate() {
            for l in 0..LANES {
                let Some(face) = self.faces.get((first + g) * LANES + l) else {
                    break;
                };
                for (k, &v) in face.iter().enumerate() {
                    row[v as usize] += w[k][l];
                }
            }
        }
        if let Some((f, b)) = on_surface {
            row.fill(0.0);
            for (k, &v) in self.faces[*f].iter().enumerate() {
                row[v as usize] += b[k];
            }
            return false;
        }
        true
    }

    /// Normalizes a row of summed weights (unless it is a surface point's, already final).
    fn finish_weights(point: usize, row: &mut [f64], on_surface: bool) -> Result<()> {
        if on_surface {
            return Ok(());
        }
        let total: f64 = row.iter().sum();
        check_total(point, total)?;
        for r in row.iter_mut() {
            *r /= total;
        }
        Ok(())
    }

    /// Mean value coordinates of `points` (checked: at least one, all finite): a dense row-major
    /// P × V matrix whose rows sum to 1 and reproduce the points (Σ_i λ_i p_i = x).
    ///
    /// Parallel over points, or over the face chunks of each point when there are few points;
    /// rows are summed in face order either way, so the bits do not depend on the thread count.
    pub fn weights(&self, points: &[DVec3]) -> Result<Vec<f64>> {
        check_points("points", points)?;
        let nv = self.vertex_count();
        let mut out = vec![0.0; points.len() * nv];
        let n_chunks = self.chunk_count();
        if parallel_over_faces(points.len()) {
            for (p, (x, row)) in points.iter().zip(out.chunks_mut(nv)).enumerate() {
                let terms: Vec<_> = (0..n_chunks)
                    .into_par_iter()
                    .map_init(FarBuffer::new, |buf, c| self.chunk_weights(c, *x, buf))
                    .collect();
                let done = !terms
                    .iter()
                    .enumerate()
                    .all(|(c, t)| self.scatter_chunk(c, t, row));
                Self::finish_weights(p, row, done)?;
            }
        } else {
            out.par_chunks_mut(nv)
                .enumerate()
                .try_for_each(|(p, row)| {
                    let x = points[p];
                    let mut buf = FarBuffer::new();
                    let done = !(0..n_chunks)
                        .all(|c| self.scatter_chunk(c, &self.chunk_weights(c, x, &mut buf), row));
                    Self::finish_weights(p, row, done)
                })?;
        }
        Ok(out)
    }

    /// Σ_i λ_i(x) f_i for every point (checked: at least one, all finite), where `values` holds
    /// one row of `dims` values per cage vertex (row-major V × `dims`); returns P × `dims`,
    /// row-major. Never forms the weight matrix: each point accumulates Σ w_i f_i and Σ w_i.
    ///
    /// Blocks of points are evaluated chunk by chunk in parallel, so a chunk's tables are read once
    /// for the whole block (cache); with too few chunks to share, parallel over points instead.
    /// Every point sums its faces chunk by chunk in index order either way: the same bits.
    pub fn interpolate(&self, points: &[DVec3], values: &[f64], dims: usize) -> Result<Vec<f64>> {
        check_points("points", points)?;
        check_values(values, dims, self.vertex_count())?;
        let mut out = vec![0.0; points.len() * dims];
        let n_chunks = self.chunk_count();
        if n_chunks >= 2 * rayon::current_num_threads() {
            for (b, (block, out_block)) in points
                .chunks(POINT_BLOCK)
                .zip(out.chunks_mut(POINT_BLOCK * dims))
                .enumerate()
            {
                let per_chunk: Vec<Vec<Partial>> = (0..n_chunks)
                    .into_par_iter()
                    .map(|c| {
                        let table = self.value_table(c, values, dims);
                        let mut buf = FarBuffer::new();
                        block
                            .iter()
                            .map(|&x| self.chunk_partial(c, x, &table, dims, &mut buf))
                            .collect()
                    })
                    .collect();
                for (i, row) in out_block.chunks_mut(dims).enumerate() {
                    let partials = per_chunk.iter().map(|ps| &ps[i]);
                    self.finish_interpolation(b * POINT_BLOCK + i, partials, values, dims, row)?;
                }
            }
        } else {
            let tables: Vec<ValueTable> = (0..n_chunks)
                .map(|c| self.value_table(c, values, dims))
                .collect();
            out.par_chunks_mut(dims)
                .enumerate()
                .try_for_each(|(p, row)| {
                    let mut buf = FarBuffer::new();
                    let partials: Vec<Partial> = (0..n_chunks)
                        .map(|c| self.chunk_partial(c, points[p], &tables[c], dims, &mut buf))
                        .collect();
                    self.finish_interpolation(p, &partials, values, dims, row)
                })?;
        }
        Ok(out)
    }
}

/// Points per block of the chunk-parallel interpolation (their partial sums are held per chunk).
const POINT_BLOCK: usize = 256;

/// Mean value coordinates of `points` with respect to the closed cage `vertices`/`faces`: a dense
/// row-major P × V matrix whose rows sum to 1 and reproduce the points (Σ_i λ_i p_i = x).
///
/// ```
/// use cvp_core::volume::mvc_weights;
/// use glam::DVec3;
/// let positions = vec![DVec3::X, -DVec3::X, DVec3::Y, -DVec3::Y, DVec3::Z, -DVec3::Z];
/// let faces = vec![
///     [0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4],
///     [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5],
/// ];
/// // At a cage vertex the weights are that vertex's unit row.
/// let w = mvc_weights(&positions, &faces, &[DVec3::Z])?;
/// assert_eq!(w, vec![0.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
/// # Ok::<(), cvp_core::CvpError>(())
/// ```
///
/// Errors: `CvpError::Mesh` ("cage") for an unusable cage (see [`Cage::new`]),
/// `CvpError::Argument` ("points") for no points or a non-finite point.
pub fn mvc_weights(vertices: &[DVec3], faces: &[[u32; 3]], points: &[DVec3]) -> Result<Vec<f64>> {
    // The argument checks come before the cage is built (up to ~0.1 s at 200k faces) so a bad
    // point fails at once; the `Cage` methods repeat these O(P) scans because they are public.
    check_points("points", points)?;
    Cage::new("cage", vertices, faces)?.weights(points)
}

/// Σ_i λ_i(x) f_i for every point, where `values` holds one row of `dims` values per cage vertex
/// (row-major V × `dims`); returns P × `dims`, row-major (see [`Cage::interpolate`]).
///
/// Errors as [`mvc_weights`], plus `CvpError::Argument` ("values") for a wrong length, `dims` = 0
/// or a non-finite value.
pub fn mvc_interpolate(
    vertices: &[DVec3],
    faces: &[[u32; 3]],
    points: &[DVec3],
    values: &[f64],
    dims: usize,
) -> Result<Vec<f64>> {
    // Cheap argument checks before the costly cage (see `mvc_weights`).
    check_points("points", points)?;
    check_values(values, dims, vertices.len())?;
    Cage::new("cage", vertices, faces)?.interpolate(points, values, dims)
}
