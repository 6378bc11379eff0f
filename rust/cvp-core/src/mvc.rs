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

use crate::bvh::FaceBvh;
use crate::error::{CvpError, Result};
use crate::mesh::bounding_box;
use crate::topology::Topology;

/// A point within this distance (relative to the cage's bbox diagonal) of a cage vertex or
/// triangle is on the surface and gets the linear surface interpolation there.
pub const ON_SURFACE_TOLERANCE: f64 = 1e-12;
/// The paper's ε for near-coplanar faces: |s_i| ≤ ε skips the face (away from the triangle).
pub const COPLANAR_EPSILON: f64 = 1e-8;
/// π − h below this means x is next to the triangle, where no face is skipped.
pub const NEAR_FACE_EPSILON: f64 = 1e-4;
/// Faces per summation chunk. Fixed (never derived from the thread count) for determinism.
pub const FACE_CHUNK: usize = 1024;

/// Faces per group of the far-field kernel (one f64 lane each, 4 = one AVX2 register).
const LANES: usize = 4;
type Lanes = [f64; LANES];
/// Face groups per summation chunk.
const CHUNK_QUADS: usize = FACE_CHUNK / LANES;

/// A cage checked for mean value coordinates, with the per-face data every point shares.
///
/// Build it once ([`Cage::new`], which does all the checks) and evaluate it for any number of
/// point sets ([`Cage::weights`], [`Cage::interpolate`]): the checks and tables cost about as much
/// as evaluating a few dozen points, so a caller with several queries should keep the cage.
#[derive(Debug, Clone)]
pub struct Cage {
    vertices: Vec<DVec3>,
    faces: Vec<[u32; 3]>,
    /// (p_1 − p_0) × (p_2 − p_0) per face and its unit vector.
    normals: Vec<DVec3>,
    unit_normals: Vec<DVec3>,
    /// Far-field data, four faces per group (the last group padded).
    quads: Vec<FarQuad>,
    /// Opening ratio²: faces with radius ≤ τ·|x − centroid| take the quadrature.
    far_ratio2: f64,
    /// A power of two near 1 / bbox diagonal. The far-field kernel works in coordinates multiplied
    /// by it (exactly, being a power of two), so that the product of its seven r⁴ stays far from
    /// overflow and underflow whatever the model's units.
    scale: f64,
    /// Absolute on-surface tolerance.
    tolerance: f64,
}

/// Radon's 7-point degree-5 rule on a triangle: nodes a (a, a, 1 − 2a) and b (b, b, 1 − 2b)
/// (three each) and the centroid, with weights summing to 1.
const QA: f64 = (6.0 - 3.872_983_346_207_417) / 21.0;
const QB: f64 = (6.0 + 3.872_983_346_207_417) / 21.0;
const WA: f64 = (155.0 - 3.872_983_346_207_417) / 1200.0;
const WB: f64 = (155.0 + 3.872_983_346_207_417) / 1200.0;
const WC: f64 = 9.0 / 40.0;

/// Default opening ratio for the far-field quadrature (face radius / distance to its centroid).
pub const FAR_RATIO: f64 = 0.05;

/// Products of the seven r⁴ outside this range are inverted node by node instead (see
/// [`far_quad_weights`]); inside it the one division loses nothing.
const PRODUCT_RANGE: (f64, f64) = (1e-280, 1e280);

/// Four faces as the far-field quadrature sees them, lane l holding face 4q + l: a struct of
/// arrays, so that the kernel runs on all four at once.
#[derive(Debug, Clone)]
struct FarQuad {
    /// Quadrature nodes × scale: centroid, a-nodes (vertex k weighted 1 − 2a), b-nodes.
    nodes: [[Lanes; 3]; 7],
    /// Squared distance from the centroid to the farthest vertex (× scale²); +∞ in padding
    /// lanes, which therefore always take the near path (and contribute nothing there).
    radius2: Lanes,
    /// (p_1 − p_0) × (p_2 − p_0) × scale³: with nodes × scale, n·(c − x) / r⁴ is then exactly the
    /// unscaled value (powers of two), the same scale as the closed form.
    normal: [Lanes; 3],
}

impl FarQuad {
    fn padding() -> Self {
        FarQuad {
            nodes: [[[0.0; LANES]; 3]; 7],
            radius2: [f64::INFINITY; LANES],
            normal: [[0.0; LANES]; 3],
        }
    }

    fn set_lane(&mut self, l: usize, p: [DVec3; 3], normal: DVec3, scale: f64) {
        let centroid = (p[0] + p[1] + p[2]) / 3.0;
        let radius2 = p
            .iter()
            .map(|q| (*q - centroid).length_squared())
            .fold(0.0, f64::max);
        let node = |t: f64, k: usize| {
            let (j, m) = ((k + 1) % 3, (k + 2) % 3);
            (1.0 - 2.0 * t) * p[k] + t * p[j] + t * p[m]
        };
        let mut nodes = [centroid; 7];
        for k in 0..3 {
            nodes[1 + k] = node(QA, k);
            nodes[4 + k] = node(QB, k);
        }
        for (slot, q) in self.nodes.iter_mut().zip(nodes) {
            for (c, v) in q.to_array().into_iter().enumerate() {
                slot[c][l] = v * scale;
            }
        }
        self.radius2[l] = radius2 * scale * scale;
        for (c, v) in normal.to_array().into_iter().enumerate() {
            self.normal[c][l] = v * scale * scale * scale;
        }
    }
}

/// w_i = 2h ∫_T λ_i / |p − x|⁴ dA (h = n̂·(c − x)) for the four faces of `q` at the scaled point
/// `xs`, by the 7-point rule: twice the mean value weight of each face, ∫ over its spherical image
/// of λ_i / r dΩ (dΩ = h dA / r³), on the closed form's scale. Also returns which lanes are far
/// enough for the rule; the others' weights are garbage and must be replaced by the caller.
///
/// The seven 1/r⁴ of a lane come from one division (prefix products, then back-substitution):
/// divisions are the one slow operation here, and the products of nodes at comparable distances
/// lose only a few ulps.
#[inline(always)]
fn far_quad_weights(q: &FarQuad, xs: [f64; 3], ratio2: f64) -> ([Lanes; 3], [bool; LANES]) {
    let mut r4 = [[0.0; LANES]; 7];
    let mut ha = [0.0; LANES];
    let mut far = [false; LANES];
    for k in 0..7 {
        for l in 0..LANES {
            let dx = q.nodes[k][0][l] - xs[0];
            let dy = q.nodes[k][1][l] - xs[1];
            let dz = q.nodes[k][2][l] - xs[2];
            let r2 = dx * dx + dy * dy + dz * dz;
            if k == 0 {
                // The centroid lies in the plane: 2hA = normal·(c − x).
                ha[l] = q.normal[0][l] * dx + q.normal[1][l] * dy + q.normal[2][l] * dz;
                far[l] = q.radius2[l] <= ratio2 * r2;
            }
            r4[k][l] = r2 * r2;
        }
    }
    let mut s = [[0.0; LANES]; 7];
    let mut total = [0.0; LANES];
    for l in 0..LANES {
        let r = [0, 1, 2, 3, 4, 5, 6].map(|k| r4[k][l]);
        let inv = inverses_of_seven(r, |a, b| a * b, |a| 1.0 / a);
        for k in 0..7 {
            s[k][l] = inv.1[k];
        }
        total[l] = inv.0;
    }
    for l in (0..LANES).filter(|&l| !(total[l] >= PRODUCT_RANGE.0 && total[l] <= PRODUCT_RANGE.1)) {
        for k in 0..7 {
            s[k][l] = 1.0 / r4[k][l];
        }
    }
    let mut w = [[0.0; LANES]; 3];
    for l in 0..LANES {
        let c = WC / 3.0 * s[0][l];
        let ta = QA * (s[1][l] + s[2][l] + s[3][l]);
        let tb = QB * (s[4][l] + s[5][l] + s[6][l]);
        for i in 0..3 {
            w[i][l] = ha[l]
                * (c + WA * (ta + (1.0 - 3.0 * QA) * s[1 + i][l])
                    + WB * (tb + (1.0 - 3.0 * QB) * s[4 + i][l]));
        }
    }
    (w, far)
}

/// [`far_quad_weights`] in AVX2 intrinsics: the same IEEE operations in the same order (no FMA),
/// hence the same bits, on all four lanes at once. The compiler's own vectorization of the
/// portable version leaves much of it scalar and spills, at about a third of this speed.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn far_quad_weights_avx2(
    q: &FarQuad,
    xs: [f64; 3],
    ratio2: f64,
) -> ([Lanes; 3], [bool; LANES]) {
    use std::arch::x86_64::*;
    macro_rules! ld {
        ($a:expr) => {
            _mm256_loadu_pd($a.as_ptr())
        };
    }
    let (add, sub, mul) = (_mm256_add_pd, _mm256_sub_pd, _mm256_mul_pd);
    let x = xs.map(|v| _mm256_set1_pd(v));
    let mut r4 = [_mm256_setzero_pd(); 7];
    let mut ha = _mm256_setzero_pd();
    let mut far = _mm256_setzero_pd();
    for k in 0..7 {
        let d = [0, 1, 2].map(|c| sub(ld!(q.nodes[k][c]), x[c]));
        let r2 = add(add(mul(d[0], d[0]), mul(d[1], d[1])), mul(d[2], d[2]));
        if k == 0 {
            let n = [0, 1, 2].map(|c| ld!(q.normal[c]));
            ha = add(add(mul(n[0], d[0]), mul(n[1], d[1])), mul(n[2], d[2]));
            far = _mm256_cmp_pd::<_CMP_LE_OQ>(ld!(q.radius2), mul(_mm256_set1_pd(ratio2), r2));
        }
        r4[k] = mul(r2, r2);
    }
    let (total, mut s) = inverses_of_seven(
        r4,
        |a, b| mul(a, b),
        |a| _mm256_div_pd(_mm256_set1_pd(1.0), a),
    );
    let in_range = _mm256_and_pd(
        _mm256_cmp_pd::<_CMP_GE_OQ>(total, _mm256_set1_pd(PRODUCT_RANGE.0)),
        _mm256_cmp_pd::<_CMP_LE_OQ>(total, _mm256_set1_pd(PRODUCT_RANGE.1)),
    );
    let in_range_mask = _mm256_movemask_pd(in_range);
    if in_range_mask != 0b1111 {
        let mut lanes = [[0.0; LANES]; 7];
        let mut quartic = [[0.0; LANES]; 7];
        for k in 0..7 {
            _mm256_storeu_pd(lanes[k].as_mut_ptr(), s[k]);
            _mm256_storeu_pd(quartic[k].as_mut_ptr(), r4[k]);
        }
        for l in (0..LANES).filter(|&l| in_range_mask & (1 << l) == 0) {
            for k in 0..7 {
                lanes[k][l] = 1.0 / quartic[k][l];
            }
        }
        for k in 0..7 {
            s[k] = ld!(lanes[k]);
        }
    }
    let c = mul(_mm256_set1_pd(WC / 3.0), s[0]);
    let ta = mul(_mm256_set1_pd(QA), add(add(s[1], s[2]), s[3]));
    let tb = mul(_mm256_set1_pd(QB), add(add(s[4], s[5]), s[6]));
    let (wa, wb) = (_mm256_set1_pd(WA), _mm256_set1_pd(WB));
    let (ka, kb) = (
        _mm256_set1_pd(1.0 - 3.0 * QA),
        _mm256_set1_pd(1.0 - 3.0 * QB),
    );
    let mut w = [[0.0; LANES]; 3];
    for (i, wi) in w.iter_mut().enumerate() {
        let a = add(c, mul(wa, add(ta, mul(ka, s[1 + i]))));
        let v = mul(ha, add(a, mul(wb, add(tb, mul(kb, s[4 + i])))));
        _mm256_storeu_pd(wi.as_mut_ptr(), v);
    }
    let far_mask = _mm256_movemask_pd(far);
    (w, [0, 1, 2, 3].map(|l| far_mask & (1 << l) != 0))
}

/// The far-field weights of a run of face groups (a chunk) for one point, AVX2 version.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn far_chunk_avx2(quads: &[FarQuad], xs: [f64; 3], ratio2: f64, buf: &mut FarBuffer) {
    for (g, q) in quads.iter().enumerate() {
        (buf.weights[g], buf.far[g]) = far_quad_weights_avx2(q, xs, ratio2);
    }
}

/// 1/r_k for seven numbers with one division: a product tree (depth 3), one inverse, and back
/// down the tree. Returns the total product (for a range check) and the inverses. Generic over
/// the number type, so the portable and the AVX2 kernel share the exact sequence of operations.
#[inline(always)]
fn inverses_of_seven<T: Copy>(
    r: [T; 7],
    mul: impl Fn(T, T) -> T,
    inv: impl Fn(T) -> T,
) -> (T, [T; 7]) {
    let p01 = mul(r[0], r[1]);
    let p23 = mul(r[2], r[3]);
    let p45 = mul(r[4], r[5]);
    let p0123 = mul(p01, p23);
    let p456 = mul(p45, r[6]);
    let total = mul(p0123, p456);
    let i = inv(total);
    let i0123 = mul(i, p456);
    let i456 = mul(i, p0123);
    let i01 = mul(i0123, p23);
    let i23 = mul(i0123, p01);
    let i45 = mul(i456, r[6]);
    let s = [
        mul(i01, r[1]),
        mul(i01, r[0]),
        mul(i23, r[3]),
        mul(i23, r[2]),
        mul(i45, r[5]),
        mul(i45, r[4]),
        mul(i456, p45),
    ];
    (total, s)
}

/// Per-point scratch for one chunk's far-field weights (reused across points: no allocation in
/// the inner loop).
struct FarBuffer {
    weights: Vec<[Lanes; 3]>,
    far: Vec<[bool; LANES]>,
}

impl FarBuffer {
    fn new() -> Self {
        FarBuffer {
            weights: vec![[[0.0; LANES]; 3]; CHUNK_QUADS],
            far: vec![[false; LANES]; CHUNK_QUADS],
        }
    }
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
/// Errors: as [`mvc_interpolate`]; `CvpError::Argument` ("cage_images") when the images are not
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

/// For every point, `chunk(x, faces range)` over fixed chunks of [`FACE_CHUNK`] faces combined in
/// chunk order with `combine`, starting from `init`. Parallel over points, or over the chunks of
/// each point when there are few points; the same result either way.
fn chunked_face_sums<C, K>(
    points: &[DVec3],
    n_faces: usize,
    chunk: C,
    combine: K,
    init: f64,
) -> Vec<f64>
where
    C: Fn(DVec3, std::ops::Range<usize>) -> f64 + Sync,
    K: Fn(f64, f64) -> f64 + Sync,
{
    let n_chunks = n_faces.div_ceil(FACE_CHUNK);
    let range = |c: usize| c * FACE_CHUNK..((c + 1) * FACE_CHUNK).min(n_faces);
    if parallel_over_faces(points.len()) {
        points
            .iter()
            .map(|&x| {
                let parts: Vec<f64> = (0..n_chunks)
                    .into_par_iter()
                    .map(|c| chunk(x, range(c)))
                    .collect();
                parts.into_iter().fold(init, &combine)
            })
            .collect()
    } else {
        points
            .par_iter()
            .map(|&x| {
                (0..n_chunks)
                    .map(|c| chunk(x, range(c)))
                    .fold(init, &combine)
            })
            .collect()
    }
}

/// Few points (fewer than 4 per thread): parallelize over the faces of each point instead.
fn parallel_over_faces(points: usize) -> bool {
    points < 4 * rayon::current_num_threads()
}

/// Closest point of triangle (a, b, c) to x (Ericson, *Real-Time Collision Detection* §5.1.5):
/// its barycentric coordinates (summing to 1, all ≥ 0) and the point itself.
pub fn closest_point_on_triangle(x: DVec3, a: DVec3, b: DVec3, c: DVec3) -> ([f64; 3], DVec3) {
    let ab = b - a;
    let ac = c - a;
    let ap = x - a;
    let d1 = ab.dot(ap);
    let d2 = ac.dot(ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return ([1.0, 0.0, 0.0], a);
    }
    let bp = x - b;
    let d3 = ab.dot(bp);
    let d4 = ac.dot(bp);
    if d3 >= 0.0 && d4 <= d3 {
        return ([0.0, 1.0, 0.0], b);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return ([1.0 - v, v, 0.0], a + v * ab);
    }
    let cp = x - c;
    let d5 = ab.dot(cp);
    let d6 = ac.dot(cp);
    if d6 >= 0.0 && d5 <= d6 {
        return ([0.0, 0.0, 1.0], c);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return ([1.0 - w, 0.0, w], a + w * ac);
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return ([0.0, 1.0 - w, w], b + w * (c - b));
    }
    let denom = 1.0 / (va + vb + vc);
    let v = vb * denom;
    let w = vc * denom;
    ([1.0 - v - w, v, w], a + ab * v + ac * w)
}

/// Non-empty vertices and faces, finite positions, face indices in range (`CvpError::Mesh`).
fn check_triangle_mesh(name: &str, vertices: &[DVec3], faces: &[[u32; 3]]) -> Result<()> {
    if vertices.is_empty() {
        return Err(CvpError::mesh(name, "vertices", "the mesh has no vertices"));
    }
    if faces.is_empty() {
        return Err(CvpError::mesh(name, "faces", "the mesh has no faces"));
    }
    if let Some(i) = vertices.iter().position(|p| !p.is_finite()) {
        return Err(CvpError::mesh(
            name,
            format!("vertex {i}"),
            format!("position {:?} is not finite", vertices[i].to_array()),
        ));
    }
    let n = vertices.len();
    for (f, face) in faces.iter().enumerate() {
        if let Some(&bad) = face.iter().find(|&&v| v as usize >= n) {
            return Err(CvpError::mesh(
                name,
                format!("face {f}"),
                format!("vertex index {bad} is out of range (the mesh has {n} vertices)"),
            ));
        }
    }
    Ok(())
}

/// One closed, consistently oriented 2-manifold component; the error names the first problem.
/// Contract: faces are valid and repeat no vertex (checked by the caller).
fn require_closed_manifold(name: &str, vertices: &[DVec3], faces: &[[u32; 3]]) -> Result<()> {
    let t = Topology::build(vertices, faces);
    if t.is_closed_manifold() {
        return Ok(());
    }
    if let Some(e) = t.non_manifold_edges.first() {
        return Err(CvpError::mesh(
            name,
            format!("edge ({}, {})", e[0], e[1]),
            "non-manifold: more than two faces share this edge",
        ));
    }
    if let Some(v) = t.non_manifold_vertices.first() {
        return Err(CvpError::mesh(
            name,
            format!("vertex {v}"),
            "non-manifold: the faces around this vertex form more than one fan",
        ));
    }
    if let Some(lp) = t.boundary_loops.first() {
        let shown: Vec<String> = lp.iter().take(6).map(|v| v.to_string()).collect();
        return Err(CvpError::mesh(
            name,
            "boundary",
            format!(
                "not closed: {} boundary loop(s), the first through vertices {}{} (mean value coordinates need a closed cage)",
                t.boundary_loops.len(),
                shown.join(", "),
                if lp.len() > 6 { ", ..." } else { "" }
            ),
        ));
    }
    if let Some(e) = t.misoriented_edges.first() {
        return Err(CvpError::mesh(
            name,
            format!("edge ({}, {})", e[0], e[1]),
            "faces are not consistently oriented across this edge",
        ));
    }
    Err(CvpError::mesh(
        name,
        "faces",
        format!(
            "{} connected components; the cage must be one closed surface",
            t.components.len()
        ),
    ))
}

/// At least one point, all finite (`CvpError::Argument` named `what`).
fn check_points(what: &str, points: &[DVec3]) -> Result<()> {
    if points.is_empty() {
        return Err(CvpError::argument(what, "no points given"));
    }
    if let Some(i) = points.iter().position(|p| !p.is_finite()) {
        return Err(CvpError::argument(
            what,
            format!("point {i} {:?} is not finite", points[i].to_array()),
        ));
    }
    Ok(())
}

/// `dims` ≥ 1 finite values per cage vertex (`CvpError::Argument` "values").
fn check_values(values: &[f64], dims: usize, n_vertices: usize) -> Result<()> {
    if dims == 0 {
        return Err(CvpError::argument("values", "zero columns"));
    }
    if values.len() != n_vertices * dims {
        return Err(CvpError::argument(
            "values",
            format!(
                "{} rows for {n_vertices} cage vertices (one row per vertex is needed)",
                values.len() / dims
            ),
        ));
    }
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(CvpError::argument(
            "values",
            format!(
                "row {} column {} is not finite ({})",
                i / dims,
                i % dims,
                values[i]
            ),
        ));
    }
    Ok(())
}

/// Σ w must be a finite non-zero number for a point off a closed cage; anything else means the
/// point could not be evaluated (reported, never returned as NaN).
fn check_total(point: usize, total: f64) -> Result<()> {
    if total.is_finite() && total != 0.0 {
        Ok(())
    } else {
        Err(CvpError::argument(
            "points",
            format!("point {point}: the mean value weights sum to {total}; cannot normalize"),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(super) use crate::test_meshes::octahedron;

    /// The unit cube [0, 1]³ split into 12 triangles, outward oriented.
    fn cube() -> (Vec<DVec3>, Vec<[u32; 3]>) {
        let p = (0..8)
            .map(|i| DVec3::new((i & 1) as f64, ((i >> 1) & 1) as f64, ((i >> 2) & 1) as f64))
            .collect();
        let quads = [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ];
        let mut f = Vec::new();
        for q in quads {
            f.push([q[0], q[1], q[2]]);
            f.push([q[0], q[2], q[3]]);
        }
        (p, f)
    }

    /// A deterministic pseudo-random sequence in [0, 1) (no dependency for tests).
    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    fn sample_points(n: usize, lo: f64, hi: f64) -> Vec<DVec3> {
        let mut seed = 7;
        (0..n)
            .map(|_| {
                DVec3::new(lcg(&mut seed), lcg(&mut seed), lcg(&mut seed)) * (hi - lo)
                    + DVec3::splat(lo)
            })
            .collect()
    }

    fn reproduce(p: &[DVec3], f: &[[u32; 3]], pts: &[DVec3]) -> (f64, f64) {
        let w = mvc_weights(p, f, pts).unwrap();
        let nv = p.len();
        let mut worst_pos: f64 = 0.0;
        let mut worst_sum: f64 = 0.0;
        for (x, row) in pts.iter().zip(w.chunks(nv)) {
            let y: DVec3 = row.iter().zip(p).map(|(&l, &q)| l * q).sum();
            worst_pos = worst_pos.max((y - *x).length());
            worst_sum = worst_sum.max((row.iter().sum::<f64>() - 1.0).abs());
        }
        (worst_pos, worst_sum)
    }

    #[test]
    fn linear_precision_and_partition_of_unity_on_cube_and_octahedron() {
        for (p, f) in [cube(), octahedron()] {
            // Inside and outside, including points in the cube's face planes outside the faces.
            let pts = sample_points(300, -2.0, 3.0);
            // A face seen nearly edge-on (det[u] → 0) gives its weights as 0/0: an absolute error
            // of ~1e-16 / |det[u]| per weight, which is what bounds the precision outside.
            let (pos, sum) = reproduce(&p, &f, &pts);
            assert!(pos < 1e-9, "linear precision {pos}");
            assert!(sum < 1e-14, "partition of unity {sum}");
        }
    }

    #[test]
    fn far_points_keep_linear_precision() {
        // Every face of these cages takes the quadrature from 20+ diagonals away: this checks the
        // far-field kernel's sign and scale against the closed form's (used next to the cage).
        for (p, f) in [cube(), octahedron()] {
            let mut pts = sample_points(60, -2.0, 3.0);
            for x in pts.iter_mut() {
                *x = *x * 40.0 + DVec3::new(90.0, -70.0, 30.0);
            }
            let (pos, sum) = reproduce(&p, &f, &pts);
            assert!(pos < 1e-9 * 150.0, "linear precision {pos}");
            assert!(sum < 1e-13, "partition of unity {sum}");
        }
    }

    /// 2h ∫_T λ_i / r⁴ dA by Radon's rule on each of n² congruent subtriangles (an independent
    /// composite quadrature, exact to ~(ρ / 2nR)⁶): the reference for the far-field kernel.
    fn composite_far_weights(p: [DVec3; 3], x: DVec3, n: usize) -> [f64; 3] {
        let normal = (p[1] - p[0]).cross(p[2] - p[0]);
        let ha = normal.dot(p[0] - x);
        let rule = [
            ([1.0 / 3.0; 3], WC),
            ([1.0 - 2.0 * QA, QA, QA], WA),
            ([QA, 1.0 - 2.0 * QA, QA], WA),
            ([QA, QA, 1.0 - 2.0 * QA], WA),
            ([1.0 - 2.0 * QB, QB, QB], WB),
            ([QB, 1.0 - 2.0 * QB, QB], WB),
            ([QB, QB, 1.0 - 2.0 * QB], WB),
        ];
        let mut w = [0.0; 3];
        let nf = n as f64;
        // Subtriangles in barycentric lattice coordinates (i, j): up- and down-pointing.
        let mut subs = Vec::new();
        for i in 0..n {
            for j in 0..n - i {
                let b = |a: f64, c: f64| [1.0 - (a + c) / nf, a / nf, c / nf];
                let (i, j) = (i as f64, j as f64);
                subs.push([b(i, j), b(i + 1.0, j), b(i, j + 1.0)]);
                if i + j + 2.0 <= nf {
                    subs.push([b(i + 1.0, j), b(i + 1.0, j + 1.0), b(i, j + 1.0)]);
                }
            }
        }
        for sub in subs {
            for (node, wn) in rule {
                let lam: [f64; 3] = [0, 1, 2].map(|k| (0..3).map(|m| node[m] * sub[m][k]).sum());
                let q = lam[0] * p[0] + lam[1] * p[1] + lam[2] * p[2];
                let r2 = (q - x).length_squared();
                for k in 0..3 {
                    w[k] += ha * wn / (nf * nf) * lam[k] / (r2 * r2);
                }
            }
        }
        w
    }

    #[test]
    fn quadrature_matches_a_composite_rule_beyond_the_opening_ratio() {
        let (p, f) = octahedron();
        let cage = Cage::new("cage", &p, &f).unwrap();
        let mut seed = 11;
        let mut worst: f64 = 0.0;
        for _ in 0..200 {
            let dir = DVec3::new(lcg(&mut seed), lcg(&mut seed), lcg(&mut seed)) - 0.5;
            // At 1–2× the distance where the octahedron's faces (radius √(2/3)) turn far.
            let x = dir.normalize() * (0.8165 / FAR_RATIO + 0.6) * (1.0 + lcg(&mut seed));
            let xs = (x * cage.scale).to_array();
            for (qi, q) in cage.quads.iter().enumerate() {
                let (w, far) = far_quad_weights(q, xs, cage.far_ratio2);
                for l in (0..LANES).filter(|&l| qi * LANES + l < f.len()) {
                    assert!(far[l], "face {} at {x} should be far", qi * LANES + l);
                    let face = f[qi * LANES + l].map(|v| p[v as usize]);
                    let exact = composite_far_weights(face, x, 8);
                    let scale = exact.iter().map(|v| v.abs()).fold(0.0, f64::max);
                    for k in 0..3 {
                        worst = worst.max((w[k][l] - exact[k]).abs() / scale);
                    }
                }
            }
        }
        // 84·(ρ/2R)⁶ ≈ 2e-8 at the opening ratio (measured: 4.2e-8 at worst, relative).
        assert!(
            worst > 0.0 && worst < 1e-7,
            "quadrature vs composite rule: {worst}"
        );
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx2_kernel_gives_the_portable_bits() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            return;
        }
        let (p, f) = octahedron();
        let mut seed = 5;
        for scale in [1e-3, 1.0, 1e4] {
            let q: Vec<DVec3> = p.iter().map(|v| *v * scale).collect();
            let cage = Cage::new("cage", &q, &f).unwrap();
            for _ in 0..100 {
                let x = (DVec3::new(lcg(&mut seed), lcg(&mut seed), lcg(&mut seed)) - 0.5)
                    * 100.0
                    * scale;
                let xs = (x * cage.scale).to_array();
                for quad in &cage.quads {
                    let portable = far_quad_weights(quad, xs, cage.far_ratio2);
                    // SAFETY: AVX2 checked above.
                    let simd = unsafe { far_quad_weights_avx2(quad, xs, cage.far_ratio2) };
                    assert_eq!(portable.1, simd.1);
                    for k in 0..3 {
                        for l in 0..LANES {
                            assert_eq!(portable.0[k][l].to_bits(), simd.0[k][l].to_bits());
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn winding_numbers_match_the_exact_formula_on_every_face() {
        let (p, f) = crate::test_meshes::bumpy_sphere(40);
        let pts = sample_points(300, -1.6, 1.6);
        let got = winding_numbers(&p, &f, &pts).unwrap();
        let mut worst: f64 = 0.0;
        for (x, w) in pts.iter().zip(&got) {
            let exact: f64 = f
                .iter()
                .map(|face| {
                    let [a, b, c] = face.map(|v| p[v as usize] - *x);
                    let (la, lb, lc) = (a.length(), b.length(), c.length());
                    let den = la * lb * lc + a.dot(b) * lc + b.dot(c) * la + c.dot(a) * lb;
                    2.0 * a.dot(b.cross(c)).atan2(den)
                })
                .sum::<f64>()
                / (4.0 * PI);
            worst = worst.max((w - exact).abs());
            assert_eq!(*w > 0.5, exact > 0.5, "{x}");
        }
        // The one-point rule's bound: ~2.5e-3 × Σ|Ω_f| / 4π (about 1 here).
        eprintln!("winding worst {worst}");
        assert!(worst > 0.0 && worst < 2.5e-3, "winding vs exact: {worst}");
    }

    #[test]
    fn weights_are_positive_inside_a_convex_cage() {
        let (p, f) = octahedron();
        let pts = [DVec3::new(0.1, -0.2, 0.3), DVec3::ZERO];
        let w = mvc_weights(&p, &f, &pts).unwrap();
        assert!(w.iter().all(|&v| v > 0.0), "{w:?}");
    }

    #[test]
    fn points_on_vertices_edges_and_faces_give_the_surface_interpolation() {
        let (p, f) = cube();
        let values: Vec<f64> = p.iter().map(|q| q.x * q.x + 3.0 * q.y * q.z).collect();
        // A vertex, an edge midpoint, a face-diagonal point and a face interior point.
        let pts = [
            p[5],
            0.5 * (p[0] + p[1]),
            0.25 * p[0] + 0.75 * p[3],
            0.2 * p[0] + 0.3 * p[2] + 0.5 * p[3],
        ];
        let expected = [
            values[5],
            0.5 * (values[0] + values[1]),
            0.25 * values[0] + 0.75 * values[3],
            0.2 * values[0] + 0.3 * values[2] + 0.5 * values[3],
        ];
        let got = mvc_interpolate(&p, &f, &pts, &values, 1).unwrap();
        for (g, e) in got.iter().zip(expected) {
            assert!((g - e).abs() < 1e-14, "{g} vs {e}");
        }
        let w = mvc_weights(&p, &f, &pts[..1]).unwrap();
        assert_eq!(w[5], 1.0);
        assert_eq!(w.iter().sum::<f64>(), 1.0);
    }

    #[test]
    fn near_surface_points_converge_to_the_surface_interpolation() {
        let (p, f) = octahedron();
        let on = 0.2 * p[0] + 0.3 * p[2] + 0.5 * p[4];
        let n = DVec3::ONE.normalize();
        for eps in [1e-3, 1e-6, 1e-9, 1e-11] {
            let pts = [on + eps * n, on - eps * n];
            let (pos, sum) = reproduce(&p, &f, &pts);
            assert!(pos < 1e-12 && sum < 1e-13, "eps {eps}: {pos} {sum}");
            let w = mvc_weights(&p, &f, &pts).unwrap();
            for row in w.chunks(6) {
                let err = (row[0] - 0.2).abs() + (row[2] - 0.3).abs() + (row[4] - 0.5).abs();
                assert!(err < 10.0 * eps, "eps {eps}: {row:?}");
            }
        }
    }

    #[test]
    fn interpolate_matches_weights_and_is_independent_of_the_path() {
        let (p, f) = octahedron();
        let values: Vec<f64> = p
            .iter()
            .flat_map(|q| [q.x + 2.0 * q.y, q.z * q.z])
            .collect();
        let pts = sample_points(50, -1.5, 1.5);
        let w = mvc_weights(&p, &f, &pts).unwrap();
        let got = mvc_interpolate(&p, &f, &pts, &values, 2).unwrap();
        for (row, g) in w.chunks(6).zip(got.chunks(2)) {
            for d in 0..2 {
                let e: f64 = (0..6).map(|v| row[v] * values[2 * v + d]).sum();
                assert!((e - g[d]).abs() < 1e-13, "{e} vs {}", g[d]);
            }
        }
        // Few points take the parallel-over-faces path; the bits are the same.
        let few = mvc_interpolate(&p, &f, &pts[..1], &values, 2).unwrap();
        assert_eq!(few, got[..2]);
        let few_w = mvc_weights(&p, &f, &pts[..1]).unwrap();
        assert_eq!(few_w, w[..6]);
    }

    #[test]
    fn rejects_open_non_manifold_and_bad_arguments() {
        let (p, f) = octahedron();
        let x = [DVec3::splat(0.1)];
        let e = mvc_weights(&p, &f[..7], &x).unwrap_err();
        assert!(e.to_string().contains("not closed"), "{e}");
        let mut fin = f.clone();
        let mut q = p.clone();
        q.push(DVec3::new(1.0, 1.0, 1.0));
        fin.push([0, 2, 6]);
        fin.push([2, 0, 6]);
        let e = mvc_weights(&q, &fin, &x).unwrap_err();
        assert!(e.to_string().contains("non-manifold"), "{e}");
        let e = mvc_weights(&p, &f, &[DVec3::NAN]).unwrap_err();
        assert!(matches!(e, CvpError::Argument { .. }) && e.to_string().contains("points"));
        assert!(mvc_weights(&p, &f, &[]).is_err());
        assert!(mvc_weights(&[], &[], &x).is_err());
        let e = mvc_interpolate(&p, &f, &x, &[1.0; 5], 1).unwrap_err();
        assert!(e.to_string().contains("values"), "{e}");
        let mut bad = f.clone();
        bad[3] = [0, 1, 9];
        let e = mvc_weights(&p, &bad, &x).unwrap_err();
        assert!(e.to_string().contains("face 3"), "{e}");
    }

    #[test]
    fn volume_map_reproduces_an_affine_map_and_locates_points() {
        let (p, f) = cube();
        let a =
            |q: DVec3| DVec3::new(2.0 * q.x + 0.3 * q.y, q.y - 0.2 * q.z, 0.5 * q.z + q.x) + 1.0;
        let images: Vec<DVec3> = p.iter().map(|&q| a(q)).collect();
        let pts = sample_points(40, -0.5, 1.5);
        let m = volume_map(&p, &f, &images, &pts, &images, &f).unwrap();
        for (x, y) in pts.iter().zip(&m.positions) {
            assert!((a(*x) - *y).length() < 1e-12);
        }
        for (x, inside) in pts.iter().zip(&m.inside) {
            let expected = x.min_element() > 0.0 && x.max_element() < 1.0;
            assert_eq!(*inside, expected, "{x}");
        }
        let d = surface_distances(&p, &f, &[DVec3::new(0.5, 0.5, 3.0), p[2]]).unwrap();
        assert!((d[0] - 2.0).abs() < 1e-15 && d[1] == 0.0, "{d:?}");
    }
}
