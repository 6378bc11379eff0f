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
//!   interpolation of its closest point on the triangle, and within that distance of a vertex the
//!   vertex's value. The angle test with a representable ε would snap points as far as ~1e-7 of an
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
//! radius ρ at distance R): ≤ 1.3e-9 per face at the default ratio 0.05, and the errors are
//! smooth and largely cancel over a closed cage; measured linear precision on the real meshes is
//! ≤ 4e-10 × bbox diagonal (see tests/test_mvc.py).
//!
//! Parallelism (rayon) is over points; with fewer than 4 points per thread it is over faces of each
//! point instead. Either way the faces are summed in fixed chunks of [`FACE_CHUNK`] in index order
//! and the chunk sums are combined in chunk order, so results are bit-identical for every thread
//! count.

use std::f64::consts::PI;

use glam::DVec3;
use rayon::prelude::*;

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

/// A cage checked for mean value coordinates, with per-face data shared by every point.
#[derive(Debug, Clone)]
pub struct Cage<'a> {
    vertices: &'a [DVec3],
    faces: &'a [[u32; 3]],
    /// (p_1 − p_0) × (p_2 − p_0) per face and its unit vector.
    normals: Vec<DVec3>,
    unit_normals: Vec<DVec3>,
    /// Far-field data per face (centroid, bounding radius, quadrature nodes).
    far: Vec<FarFace>,
    /// Opening ratio: faces with radius ≤ τ·|x − centroid| take the quadrature.
    far_ratio2: f64,
    /// Vertices used by some face: only those can be snapped to.
    referenced: Vec<bool>,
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

/// A face as the far-field quadrature sees it.
#[derive(Debug, Clone, Copy)]
struct FarFace {
    centroid: DVec3,
    /// Squared distance from the centroid to the farthest vertex.
    radius2: f64,
    /// Quadrature nodes: a-nodes (vertex k weighted 1 − 2a), b-nodes, in vertex order.
    a: [DVec3; 3],
    b: [DVec3; 3],
    /// (p_1 − p_0) × (p_2 − p_0) = 2A n̂, so that 2hA = normal·(p_0 − x).
    normal: DVec3,
    p0: DVec3,
}

impl FarFace {
    fn new(p: [DVec3; 3], normal: DVec3) -> Self {
        let centroid = (p[0] + p[1] + p[2]) / 3.0;
        let radius2 = p
            .iter()
            .map(|q| (*q - centroid).length_squared())
            .fold(0.0, f64::max);
        let node = |t: f64, k: usize| {
            let (j, l) = ((k + 1) % 3, (k + 2) % 3);
            (1.0 - 2.0 * t) * p[k] + t * p[j] + t * p[l]
        };
        FarFace {
            centroid,
            radius2,
            a: [0, 1, 2].map(|k| node(QA, k)),
            b: [0, 1, 2].map(|k| node(QB, k)),
            normal,
            p0: p[0],
        }
    }

    /// w_i = 2h ∫_T λ_i / |p − x|⁴ dA with h = n̂·(p_0 − x), by the 7-point rule: twice the mean
    /// value weight of the face, ∫ over its spherical image of λ_i / r dΩ (dΩ = h dA / r³), the
    /// same scale as the closed form.
    #[inline]
    fn weights(&self, x: DVec3) -> [f64; 3] {
        let ha = self.normal.dot(self.p0 - x);
        let k = |q: DVec3| {
            let r2 = (q - x).length_squared();
            let inv = 1.0 / r2;
            inv * inv
        };
        let c = WC / 3.0 * k(self.centroid);
        let sa = self.a.map(k);
        let sb = self.b.map(k);
        let ta = QA * (sa[0] + sa[1] + sa[2]);
        let tb = QB * (sb[0] + sb[1] + sb[2]);
        [0, 1, 2].map(|i| {
            ha * (c + WA * (ta + (1.0 - 3.0 * QA) * sa[i]) + WB * (tb + (1.0 - 3.0 * QB) * sb[i]))
        })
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

/// The sum over one chunk of faces for `mvc_interpolate`: Σ w f (D values) and Σ w, or the first
/// face of the chunk on which the point lies.
#[derive(Debug, Clone)]
struct Partial {
    on_surface: Option<(usize, [f64; 3])>,
    numerator: Vec<f64>,
    denominator: f64,
}

impl<'a> Cage<'a> {
    /// Checks that `vertices`/`faces` form a closed, consistently oriented, connected 2-manifold
    /// with finite positions and no zero-area face; the error (`CvpError::Mesh` named `name`) names
    /// the first offending item.
    pub fn new(name: &str, vertices: &'a [DVec3], faces: &'a [[u32; 3]]) -> Result<Self> {
        check_triangle_mesh(name, vertices, faces)?;
        let mut normals = Vec::with_capacity(faces.len());
        let mut unit_normals = Vec::with_capacity(faces.len());
        let mut far = Vec::with_capacity(faces.len());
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
            far.push(FarFace::new([a, b, c], n));
            normals.push(n);
            unit_normals.push(n / len);
        }
        require_closed_manifold(name, vertices, faces)?;
        let mut referenced = vec![false; vertices.len()];
        for face in faces {
            for &v in face {
                referenced[v as usize] = true;
            }
        }
        let (lo, hi) = bounding_box(vertices);
        Ok(Cage {
            vertices,
            faces,
            normals,
            unit_normals,
            far,
            far_ratio2: FAR_RATIO * FAR_RATIO,
            referenced,
            tolerance: ON_SURFACE_TOLERANCE * (hi - lo).length(),
        })
    }

    pub fn vertex_count(&self) -> usize {
        self.vertices.len()
    }

    fn chunk_count(&self) -> usize {
        self.faces.len().div_ceil(FACE_CHUNK)
    }

    fn spoke(&self, x: DVec3, v: usize) -> Spoke {
        let r = self.vertices[v] - x;
        let d = r.length();
        Spoke {
            u: if d > 0.0 { r / d } else { DVec3::ZERO },
            d,
        }
    }

    /// The lowest-index used vertex within the tolerance of x, if any (squared distances, no
    /// square roots: this scan is the only per-vertex work of a point).
    fn snapped_vertex(&self, x: DVec3) -> Option<usize> {
        let t2 = self.tolerance * self.tolerance;
        self.vertices
            .iter()
            .zip(&self.referenced)
            .position(|(p, &r)| r && (*p - x).length_squared() <= t2)
    }

    /// The contribution of face `f` to point `x` (see the module docs for the formulas).
    fn face_term(&self, f: usize, x: DVec3) -> FaceTerm {
        let ff = &self.far[f];
        if ff.radius2 <= self.far_ratio2 * (x - ff.centroid).length_squared() {
            return FaceTerm::Weights(ff.weights(x));
        }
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

    /// Σ w f and Σ w over chunk `c` of the faces, stopping at the first face x lies on.
    fn chunk_partial(&self, c: usize, x: DVec3, values: &[f64], dims: usize) -> Partial {
        let mut p = Partial {
            on_surface: None,
            numerator: vec![0.0; dims],
            denominator: 0.0,
        };
        let end = ((c + 1) * FACE_CHUNK).min(self.faces.len());
        for f in c * FACE_CHUNK..end {
            match self.face_term(f, x) {
                FaceTerm::Skip => {}
                FaceTerm::OnSurface(b) => {
                    p.on_surface = Some((f, b));
                    return p;
                }
                FaceTerm::Weights(w) => {
                    for (k, &v) in self.faces[f].iter().enumerate() {
                        let row = &values[v as usize * dims..(v as usize + 1) * dims];
                        for (n, &fv) in p.numerator.iter_mut().zip(row) {
                            *n += w[k] * fv;
                        }
                        p.denominator += w[k];
                    }
                }
            }
        }
        p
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
    fn finish_interpolation(
        &self,
        point: usize,
        partials: impl IntoIterator<Item = Partial>,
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

    /// Interpolates `values` (V × `dims`, row-major) at `x` into `out` with sequential face
    /// chunks (used when parallelizing over points).
    fn interpolate_point(
        &self,
        point: usize,
        x: DVec3,
        values: &[f64],
        dims: usize,
        out: &mut [f64],
    ) -> Result<()> {
        if let Some(v) = self.snapped_vertex(x) {
            out.copy_from_slice(&values[v * dims..(v + 1) * dims]);
            return Ok(());
        }
        let mut partials = Vec::with_capacity(self.chunk_count());
        for c in 0..self.chunk_count() {
            let p = self.chunk_partial(c, x, values, dims);
            let stop = p.on_surface.is_some();
            partials.push(p);
            if stop {
                break;
            }
        }
        self.finish_interpolation(point, partials, values, dims, out)
    }

    /// Same as [`Self::interpolate_point`] with the face chunks evaluated in parallel.
    fn interpolate_point_parallel(
        &self,
        point: usize,
        x: DVec3,
        values: &[f64],
        dims: usize,
        out: &mut [f64],
    ) -> Result<()> {
        if let Some(v) = self.snapped_vertex(x) {
            out.copy_from_slice(&values[v * dims..(v + 1) * dims]);
            return Ok(());
        }
        let partials: Vec<Partial> = (0..self.chunk_count())
            .into_par_iter()
            .map(|c| self.chunk_partial(c, x, values, dims))
            .collect();
        self.finish_interpolation(point, partials, values, dims, out)
    }

    /// One point's normalized weights (a row of V) from its face terms, taken in face order.
    fn finish_weights(
        &self,
        point: usize,
        terms: impl IntoIterator<Item = FaceTerm>,
        row: &mut [f64],
    ) -> Result<()> {
        row.fill(0.0);
        for (f, t) in terms.into_iter().enumerate() {
            match t {
                FaceTerm::Skip => {}
                FaceTerm::OnSurface(b) => {
                    row.fill(0.0);
                    for (k, &v) in self.faces[f].iter().enumerate() {
                        row[v as usize] += b[k];
                    }
                    return Ok(());
                }
                FaceTerm::Weights(w) => {
                    for (k, &v) in self.faces[f].iter().enumerate() {
                        row[v as usize] += w[k];
                    }
                }
            }
        }
        let total: f64 = row.iter().sum();
        check_total(point, total)?;
        for r in row.iter_mut() {
            *r /= total;
        }
        Ok(())
    }

    fn snap_row(v: usize, row: &mut [f64]) {
        row.fill(0.0);
        row[v] = 1.0;
    }
}

/// Mean value coordinates of `points` with respect to the closed cage `vertices`/`faces`: a dense
/// row-major P × V matrix whose rows sum to 1 and reproduce the points (Σ_i λ_i p_i = x).
///
/// Errors: `CvpError::Mesh` ("cage") for an unusable cage (see [`Cage::new`]),
/// `CvpError::Argument` ("points") for no points or a non-finite point.
pub fn mvc_weights(vertices: &[DVec3], faces: &[[u32; 3]], points: &[DVec3]) -> Result<Vec<f64>> {
    let cage = Cage::new("cage", vertices, faces)?;
    check_points("points", points)?;
    let nv = cage.vertex_count();
    let mut out = vec![0.0; points.len() * nv];
    if parallel_over_faces(points.len()) {
        for (p, (x, row)) in points.iter().zip(out.chunks_mut(nv)).enumerate() {
            if let Some(v) = cage.snapped_vertex(*x) {
                Cage::snap_row(v, row);
                continue;
            }
            let terms: Vec<FaceTerm> = (0..faces.len())
                .into_par_iter()
                .map(|f| cage.face_term(f, *x))
                .collect();
            cage.finish_weights(p, terms, row)?;
        }
    } else {
        out.par_chunks_mut(nv)
            .enumerate()
            .try_for_each(|(p, row)| {
                let x = points[p];
                if let Some(v) = cage.snapped_vertex(x) {
                    Cage::snap_row(v, row);
                    return Ok(());
                }
                let terms = (0..faces.len()).map(|f| cage.face_term(f, x));
                cage.finish_weights(p, terms, row)
            })?;
    }
    Ok(out)
}

/// Σ_i λ_i(x) f_i for every point x, where `values` holds one row of `dims` values per cage vertex
/// (row-major V × `dims`); returns P × `dims`, row-major. Never forms the weight matrix: each
/// point accumulates Σ w_i f_i and Σ w_i over the faces.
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
    let cage = Cage::new("cage", vertices, faces)?;
    check_points("points", points)?;
    check_values(values, dims, vertices.len())?;
    cage.interpolate(points, values, dims)
}

/// Points per block of the face-chunk-parallel path (their partial sums are held per chunk).
const POINT_BLOCK: usize = 256;

impl Cage<'_> {
    /// [`mvc_interpolate`] on a checked cage (points and values checked by the caller).
    ///
    /// With many face chunks, blocks of points are evaluated chunk by chunk in parallel, so that
    /// a chunk's face data is read once for the whole block (cache); otherwise parallel over
    /// points. Every point sums its faces chunk by chunk in index order either way: same bits.
    pub fn interpolate(&self, points: &[DVec3], values: &[f64], dims: usize) -> Result<Vec<f64>> {
        let mut out = vec![0.0; points.len() * dims];
        let n_chunks = self.chunk_count();
        if n_chunks >= 2 * rayon::current_num_threads() {
            for (b, (block, out_block)) in points
                .chunks(POINT_BLOCK)
                .zip(out.chunks_mut(POINT_BLOCK * dims))
                .enumerate()
            {
                let snapped: Vec<Option<usize>> =
                    block.par_iter().map(|&x| self.snapped_vertex(x)).collect();
                let per_chunk: Vec<Vec<Partial>> = (0..n_chunks)
                    .into_par_iter()
                    .map(|c| {
                        block
                            .iter()
                            .zip(&snapped)
                            .filter(|(_, s)| s.is_none())
                            .map(|(&x, _)| self.chunk_partial(c, x, values, dims))
                            .collect()
                    })
                    .collect();
                let mut k = 0;
                for (i, row) in out_block.chunks_mut(dims).enumerate() {
                    if let Some(v) = snapped[i] {
                        row.copy_from_slice(&values[v * dims..(v + 1) * dims]);
                        continue;
                    }
                    let partials = per_chunk.iter().map(|ps| ps[k].clone());
                    self.finish_interpolation(b * POINT_BLOCK + i, partials, values, dims, row)?;
                    k += 1;
                }
            }
        } else if parallel_over_faces(points.len()) {
            for (p, (x, row)) in points.iter().zip(out.chunks_mut(dims)).enumerate() {
                self.interpolate_point_parallel(p, *x, values, dims, row)?;
            }
        } else {
            out.par_chunks_mut(dims)
                .enumerate()
                .try_for_each(|(p, row)| self.interpolate_point(p, points[p], values, dims, row))?;
        }
        Ok(out)
    }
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
    if cage_images.len() != cage_vertices.len() {
        return Err(CvpError::argument(
            "cage_images",
            format!(
                "{} images for {} cage vertices (one image per vertex is needed)",
                cage_images.len(),
                cage_vertices.len()
            ),
        ));
    }
    check_points("cage_images", cage_images)?;
    check_triangle_mesh("target", target_vertices, target_faces)?;
    let values: Vec<f64> = cage_images.iter().flat_map(|p| p.to_array()).collect();
    let mapped = mvc_interpolate(cage_vertices, cage_faces, points, &values, 3)?;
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

/// Generalized winding number of each point with respect to the mesh: Σ solid angles / 4π
/// (Van Oosterom & Strackee's formula per face). 1 inside and 0 outside a closed mesh; the sign is
/// taken so that the mesh's own orientation does not matter (its signed volume makes it positive
/// inside).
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
    let solid_angles = |x: DVec3, range: std::ops::Range<usize>| -> f64 {
        faces[range]
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|v| vertices[v as usize] - x);
                let (la, lb, lc) = (a.length(), b.length(), c.length());
                let num = a.dot(b.cross(c));
                let den = la * lb * lc + a.dot(b) * lc + b.dot(c) * la + c.dot(a) * lb;
                2.0 * num.atan2(den)
            })
            .sum()
    };
    let total = chunked_face_sums(points, faces.len(), solid_angles, |acc, v| acc + v, 0.0);
    Ok(total
        .into_iter()
        .map(|s| orientation * s / (4.0 * PI))
        .collect())
}

/// Unsigned distance from each point to the closest point of the mesh's triangles (brute force).
pub fn surface_distances(
    vertices: &[DVec3],
    faces: &[[u32; 3]],
    points: &[DVec3],
) -> Result<Vec<f64>> {
    check_triangle_mesh("target", vertices, faces)?;
    check_points("points", points)?;
    let nearest = |x: DVec3, range: std::ops::Range<usize>| -> f64 {
        faces[range]
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|v| vertices[v as usize]);
                (closest_point_on_triangle(x, a, b, c).1 - x).length_squared()
            })
            .fold(f64::INFINITY, f64::min)
    };
    let d2 = chunked_face_sums(points, faces.len(), nearest, f64::min, f64::INFINITY);
    Ok(d2.into_iter().map(f64::sqrt).collect())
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
