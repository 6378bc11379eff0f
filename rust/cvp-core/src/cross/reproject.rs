//! Reprojection of the surface map: closest points on a mesh, searched only near a known surface
//! point, and [`reproject_map`], which uses them.
//!
//! The surface map composed from two patch parameterizations is consistent but carries the
//! discretization noise of both networks (paths are edge paths on different triangulations).
//! [`reproject_map`] (exposed to Python as `_core.reproject_map`; the whole stage is `cross::map_reprojection`) aligns one surface
//! onto the other with a smooth displacement field and re-projects each vertex onto the other
//! surface. The projection must
//! stay *local*, on the sheet of surface the map already chose (two fingers or two legs are
//! close in space but far along the surface), so it searches the faces reachable from the
//! current image face through shared vertices, within a radius of the current image point.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use glam::DVec3;
use rayon::prelude::*;

use crate::error::{CvpError, Result};
use crate::mesh::triangle::closest_point_on_triangle;

/// A face waiting in the best-first search, smallest distance bound first (then lowest face).
#[derive(Clone, Copy, PartialEq)]
struct Candidate {
    bound: f64,
    face: u32,
}

impl Eq for Candidate {}

impl Ord for Candidate {
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .bound
            .total_cmp(&self.bound)
            .then_with(|| other.face.cmp(&self.face))
    }
}

impl PartialOrd for Candidate {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// Faces around each vertex (CSR), for walking the surface from face to face.
struct VertexFaces {
    start: Vec<usize>,
    faces: Vec<u32>,
}

impl VertexFaces {
    fn new(n_vertices: usize, faces: &[[u32; 3]]) -> Self {
        let mut count = vec![0usize; n_vertices + 1];
        for f in faces {
            for &v in f {
                count[v as usize + 1] += 1;
            }
        }
        for i in 0..n_vertices {
            count[i + 1] += count[i];
        }
        let mut fill = count.clone();
        let mut out = vec![0u32; count[n_vertices]];
        for (fi, f) in faces.iter().enumerate() {
            for &v in f {
                out[fill[v as usize]] = fi as u32;
                fill[v as usize] += 1;
            }
        }
        VertexFaces {
            start: count,
            faces: out,
        }
    }

    fn around(&self, v: u32) -> &[u32] {
        &self.faces[self.start[v as usize]..self.start[v as usize + 1]]
    }
}

/// For every query `i`: the closest point to `queries[i]` found by walking the surface from
/// `start_face[i]`, through faces whose bounding sphere comes within `radius` of
/// `start_point[i]`, best first: a face is only reached through faces that could still hold a
/// closer point than the best found, so the walk never crosses a gap that is farther than the
/// surface it started on (a fold, the next finger). Returns (face, barycentrics) per query; ties keep the lower face index, so
/// the result does not depend on the thread count. The region is searched best first and the
/// search stops once no face left can be closer, so a query near its start visits few faces.
///
/// Errors (`CvpError::Argument`) for mismatched lengths, a start face out of range, a non-finite
/// query, or a radius that is not positive and finite.
pub fn local_closest_points(
    positions: &[DVec3],
    faces: &[[u32; 3]],
    start_face: &[u32],
    start_point: &[DVec3],
    queries: &[DVec3],
    radius: f64,
) -> Result<Vec<(u32, [f64; 3])>> {
    let n = queries.len();
    if start_face.len() != n || start_point.len() != n {
        return Err(CvpError::argument(
            "local_closest_points",
            format!(
                "{} queries but {} start faces and {} start points",
                n,
                start_face.len(),
                start_point.len()
            ),
        ));
    }
    if !(radius.is_finite() && radius > 0.0) {
        return Err(CvpError::argument(
            "local_closest_points",
            format!("radius must be positive and finite, not {radius}"),
        ));
    }
    if let Some(i) = start_face.iter().position(|&f| f as usize >= faces.len()) {
        return Err(CvpError::argument(
            "local_closest_points",
            format!(
                "query {i}: start face {} is out of range ({} faces)",
                start_face[i],
                faces.len()
            ),
        ));
    }
    if let Some(i) = queries.iter().position(|q| !q.is_finite()) {
        return Err(CvpError::argument(
            "local_closest_points",
            format!("query {i} is not finite"),
        ));
    }
    Ok(SurfaceWalker::new(positions, faces).closest_points(
        start_face,
        start_point,
        queries,
        radius,
    ))
}

/// The smallest sphere holding triangle (a, b, c): centred on the longest edge's midpoint when
/// the triangle is right or obtuse there, else its circumsphere. The radius is measured back to
/// the corners, so the sphere holds them whatever the rounding; a degenerate triangle gets the
/// sphere around its longest edge. The walks bound a face's distance by this sphere, and a
/// tighter sphere lets them stop sooner (the centroid's sphere can be twice as wide).
fn smallest_enclosing_sphere([a, b, c]: [DVec3; 3]) -> (DVec3, f64) {
    let holds = |centre: DVec3| {
        let r = centre
            .distance(a)
            .max(centre.distance(b))
            .max(centre.distance(c));
        (centre, r)
    };
    // The corner opposite each edge; the edge is the longest when its squared length wins.
    let edges = [(b, c, a), (c, a, b), (a, b, c)];
    let (p, q, opposite) = edges
        .into_iter()
        .max_by(|x, y| {
            x.0.distance_squared(x.1)
                .total_cmp(&y.0.distance_squared(y.1))
        })
        .expect("three edges");
    // Right or obtuse at the opposite corner: the longest edge's sphere holds it.
    if (p - opposite).dot(q - opposite) <= 0.0 {
        return holds((p + q) / 2.0);
    }
    let (u, v) = (b - a, c - a);
    let w = u.cross(v);
    let w2 = w.length_squared();
    if w2.partial_cmp(&0.0) != Some(Ordering::Greater) {
        return holds((p + q) / 2.0);
    }
    holds(a + (u.length_squared() * v.cross(w) + v.length_squared() * w.cross(u)) / (2.0 * w2))
}

/// A surface prepared for repeated local closest-point walks (see [`local_closest_points`]):
/// the faces around each vertex and each face's bounding sphere.
pub struct SurfaceWalker<'a> {
    positions: &'a [DVec3],
    faces: &'a [[u32; 3]],
    incident: VertexFaces,
    spheres: Vec<(DVec3, f64)>,
}

impl<'a> SurfaceWalker<'a> {
    /// Contract: every face index is below `positions.len()`.
    pub fn new(positions: &'a [DVec3], faces: &'a [[u32; 3]]) -> Self {
        let incident = VertexFaces::new(positions.len(), faces);
        let spheres = faces
            .iter()
            .map(|f| smallest_enclosing_sphere(f.map(|v| positions[v as usize])))
            .collect();
        SurfaceWalker {
            positions,
            faces,
            incident,
            spheres,
        }
    }

    /// [`local_closest_points`] on this surface; contract: arguments already checked there.
    pub fn closest_points(
        &self,
        start_face: &[u32],
        start_point: &[DVec3],
        queries: &[DVec3],
        radius: f64,
    ) -> Vec<(u32, [f64; 3])> {
        let (positions, faces, incident, spheres) =
            (self.positions, self.faces, &self.incident, &self.spheres);
        // Best-first: faces in order of a lower bound of their distance to the query (bounding
        // sphere), so the search stops as soon as no unvisited face can be closer than the best.
        (0..queries.len())
            .into_par_iter()
            .map_init(
                || (vec![u32::MAX; faces.len()], BinaryHeap::<Candidate>::new()),
                |(stamp, heap), i| {
                    let stamp_id = i as u32;
                    let q = queries[i];
                    let bound = |g: u32| {
                        let (centre, r) = spheres[g as usize];
                        (centre.distance(q) - r).max(0.0)
                    };
                    heap.clear();
                    heap.push(Candidate {
                        bound: bound(start_face[i]),
                        face: start_face[i],
                    });
                    stamp[start_face[i] as usize] = stamp_id;
                    let mut best = (f64::INFINITY, u32::MAX, [0.0; 3]);
                    while let Some(Candidate {
                        bound: lb,
                        face: fi,
                    }) = heap.pop()
                    {
                        if lb * lb > best.0 {
                            break;
                        }
                        let [a, b, c] = faces[fi as usize].map(|v| positions[v as usize]);
                        let (bary, p) = closest_point_on_triangle(q, a, b, c);
                        let d = p.distance_squared(q);
                        if d < best.0 || (d == best.0 && fi < best.1) {
                            best = (d, fi, bary);
                        }
                        for &v in &faces[fi as usize] {
                            for &g in incident.around(v) {
                                if stamp[g as usize] == stamp_id {
                                    continue;
                                }
                                stamp[g as usize] = stamp_id;
                                let (centre, r) = spheres[g as usize];
                                // |centre − start| − r > radius, without the square root.
                                let reach = radius + r;
                                if centre.distance_squared(start_point[i]) > reach * reach {
                                    continue;
                                }
                                // A face that cannot beat the best now never will (the best
                                // only improves): popping it would end the walk, so it is
                                // not queued at all. The same answer, far fewer heap entries.
                                let lb = bound(g);
                                if lb * lb <= best.0 {
                                    heap.push(Candidate { bound: lb, face: g });
                                }
                            }
                        }
                    }
                    (best.1, best.2)
                },
            )
            .collect()
    }
}

/// The result of [`reproject_map`].
#[derive(Debug, Clone)]
pub struct ReprojectedMap {
    /// Per vertex of the mapped surface, its image: a face of the surface mapped onto...
    pub face: Vec<u32>,
    /// ...and barycentrics in it.
    pub bary: Vec<[f64; 3]>,
    /// Per round, the largest accepted move of an image.
    pub round_max_move: Vec<f64>,
}

/// Sorted unique undirected edges (lower index first) of a triangle list: the order
/// `numpy.unique` gives, which [`smooth_over_edges`]' summation order follows.
pub fn mesh_edges(faces: &[[u32; 3]]) -> Vec<[u32; 2]> {
    let mut e: Vec<[u32; 2]> = faces
        .iter()
        .flat_map(|t| {
            (0..3).map(move |k| {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                [a.min(b), a.max(b)]
            })
        })
        .collect();
    e.sort_unstable();
    e.dedup();
    e
}

/// The map's reprojection: re-projects the images of one surface's vertices onto the other,
/// locally, `rounds` times.
///
/// The composed surface map is consistent but carries the discretization noise of both path
/// networks. Each round fits the best affine map x ↦ image (least squares over all vertices),
/// smooths the residual displacement (image − affine image) over `frm`'s edges (`smoothing`
/// low-pass steps, [`smooth_over_edges`]), and moves each image to the point of `onto` closest
/// to affine image − smoothed residual, walking from the current image within `radius`
/// ([`SurfaceWalker::closest_points`]), so no image jumps to a neighbouring limb. `fixed`
/// vertices (features) keep their images; a move longer than `radius` is refused (big faces can
/// hold a closest point beyond the walk's reach).
///
/// `frm` / `frm_faces`: the surface whose vertices are mapped; `onto` / `onto_faces`: the
/// surface they map onto; `face` / `bary`: their current images on it.
///
/// Errors (`CvpError::Argument`) for mismatched lengths, indices out of range, a radius that is
/// not positive and finite, or a surface whose vertices are affinely degenerate (all on a plane).
#[allow(clippy::too_many_arguments)]
pub fn reproject_map(
    frm: &[DVec3],
    frm_faces: &[[u32; 3]],
    onto: &[DVec3],
    onto_faces: &[[u32; 3]],
    face: &[u32],
    bary: &[[f64; 3]],
    fixed: &[bool],
    rounds: usize,
    smoothing: usize,
    radius: f64,
) -> Result<ReprojectedMap> {
    let n = frm.len();
    // The item keeps the Python function's name, which callers see in the message.
    let bad = |what: String| CvpError::argument("reproject_map", what);
    if face.len() != n || bary.len() != n || fixed.len() != n {
        return Err(bad(format!(
            "{n} vertices but {} image faces, {} barycentrics and {} fixed flags",
            face.len(),
            bary.len(),
            fixed.len()
        )));
    }
    if !(radius.is_finite() && radius > 0.0) {
        return Err(bad(format!(
            "radius must be positive and finite, not {radius}"
        )));
    }
    if let Some(i) = face.iter().position(|&f| f as usize >= onto_faces.len()) {
        return Err(bad(format!(
            "vertex {i}: image face {} is out of range ({} faces)",
            face[i],
            onto_faces.len()
        )));
    }
    for (what, m, faces) in [("mapped", n, frm_faces), ("target", onto.len(), onto_faces)] {
        if let Some(t) = faces.iter().find(|t| t.iter().any(|&v| v as usize >= m)) {
            return Err(bad(format!(
                "{what} surface: face {t:?} is out of range ({m} vertices)"
            )));
        }
    }
    let edges = mesh_edges(frm_faces);
    let walker = SurfaceWalker::new(onto, onto_faces);
    let point = |f: u32, b: &[f64; 3]| {
        let [p, q, r] = onto_faces[f as usize].map(|v| onto[v as usize]);
        p * b[0] + q * b[1] + r * b[2]
    };
    // Centred homogeneous coordinates [x − mean, 1]: their Gram matrix is fixed for all rounds.
    let mean = frm.iter().copied().sum::<DVec3>() / n.max(1) as f64;
    let hom: Vec<[f64; 4]> = frm
        .iter()
        .map(|&x| {
            let c = x - mean;
            [c.x, c.y, c.z, 1.0]
        })
        .collect();
    let mut gram = [[0.0; 4]; 4];
    for h in &hom {
        for i in 0..4 {
            for j in 0..4 {
                gram[i][j] += h[i] * h[j];
            }
        }
    }
    let mut face = face.to_vec();
    let mut bary = bary.to_vec();
    let mut round_max_move = Vec::with_capacity(rounds);
    for _ in 0..rounds {
        let p: Vec<DVec3> = face.iter().zip(&bary).map(|(&f, b)| point(f, b)).collect();
        let mut rhs = [[0.0; 3]; 4];
        for (h, q) in hom.iter().zip(&p) {
            for i in 0..4 {
                for (k, qk) in q.to_array().into_iter().enumerate() {
                    rhs[i][k] += h[i] * qk;
                }
            }
        }
        let sol = solve4(gram, rhs).ok_or_else(|| {
            bad("the mapped surface's vertices lie on a plane: no affine fit".to_string())
        })?;
        let ax: Vec<DVec3> = hom
            .iter()
            .map(|h| {
                let mut out = [0.0; 3];
                for (k, o) in out.iter_mut().enumerate() {
                    *o = (0..4).map(|i| h[i] * sol[i][k]).sum();
                }
                DVec3::from_array(out)
            })
            .collect();
        let residual: Vec<f64> = ax
            .iter()
            .zip(&p)
            .flat_map(|(a, q)| (*a - *q).to_array())
            .collect();
        let smooth = smooth_over_edges(&residual, 3, &edges, smoothing)?;
        let query: Vec<DVec3> = ax
            .iter()
            .zip(smooth.chunks_exact(3))
            .map(|(a, s)| *a - DVec3::new(s[0], s[1], s[2]))
            .collect();
        let found = walker.closest_points(&face, &p, &query, radius);
        let mut max_move: f64 = 0.0;
        for (i, (nf, nb)) in found.into_iter().enumerate() {
            let moved = point(nf, &nb).distance(p[i]);
            if fixed[i] || moved > radius {
                continue;
            }
            max_move = max_move.max(moved);
            face[i] = nf;
            bary[i] = nb;
        }
        round_max_move.push(max_move);
    }
    Ok(ReprojectedMap {
        face,
        bary,
        round_max_move,
    })
}

/// Solves the 4×4 system `a · x = b` (three right-hand sides) by Gaussian elimination with
/// partial pivoting; `None` when `a` is singular to working precision.
#[allow(clippy::needless_range_loop)] // index loops read as the textbook elimination
fn solve4(mut a: [[f64; 4]; 4], mut b: [[f64; 3]; 4]) -> Option<[[f64; 3]; 4]> {
    let scale = a.iter().flatten().fold(0.0f64, |m, x| m.max(x.abs()));
    for col in 0..4 {
        let piv = (col..4).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        // (Also catches NaN: a comparison with NaN is false.)
        if a[piv][col].abs().partial_cmp(&(1e-13 * scale)) != Some(Ordering::Greater) {
            return None;
        }
        a.swap(col, piv);
        b.swap(col, piv);
        for r in col + 1..4 {
            let f = a[r][col] / a[col][col];
            for c in col..4 {
                a[r][c] -= f * a[col][c];
            }
            for k in 0..3 {
                b[r][k] -= f * b[col][k];
            }
        }
    }
    let mut x = [[0.0; 3]; 4];
    for r in (0..4).rev() {
        for k in 0..3 {
            let s: f64 = (r + 1..4).map(|c| a[r][c] * x[c][k]).sum();
            x[r][k] = (b[r][k] - s) / a[r][r];
        }
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A strip of two unit squares folded into a U: two sheets 0.1 apart, joined at x = 1.
    fn folded() -> (Vec<DVec3>, Vec<[u32; 3]>) {
        let p = vec![
            DVec3::new(0.0, 0.0, 0.0),
            DVec3::new(1.0, 0.0, 0.0),
            DVec3::new(1.0, 1.0, 0.0),
            DVec3::new(0.0, 1.0, 0.0),
            DVec3::new(1.0, 0.0, 0.1),
            DVec3::new(1.0, 1.0, 0.1),
            DVec3::new(0.0, 0.0, 0.1),
            DVec3::new(0.0, 1.0, 0.1),
        ];
        let f = vec![
            [0, 1, 2],
            [0, 2, 3],
            [1, 4, 5],
            [1, 5, 2],
            [4, 6, 7],
            [4, 7, 5],
        ];
        (p, f)
    }

    fn point(p: &[DVec3], f: &[[u32; 3]], (fi, bary): (u32, [f64; 3])) -> DVec3 {
        let [a, b, c] = f[fi as usize].map(|v| p[v as usize]);
        a * bary[0] + b * bary[1] + c * bary[2]
    }

    #[test]
    fn stays_on_the_sheet_it_starts_on() {
        let (p, f) = folded();
        // Between the sheets, nearer the upper one, started on the lower one: the upper sheet is
        // only reachable through the far wall, so the answer stays on the lower sheet, even with
        // a radius that covers everything.
        let q = DVec3::new(0.2, 0.5, 0.06);
        for radius in [0.3, 5.0] {
            let r = local_closest_points(&p, &f, &[0], &[DVec3::new(0.2, 0.5, 0.0)], &[q], radius)
                .unwrap();
            assert!(
                r[0].0 <= 1,
                "radius {radius}: left the lower sheet (face {})",
                r[0].0
            );
            assert!((point(&p, &f, r[0]) - DVec3::new(0.2, 0.5, 0.0)).length() < 1e-12);
        }
    }

    #[test]
    fn enclosing_spheres_hold_the_corners_and_are_smallest() {
        let s3 = 3f64.sqrt();
        // Equilateral: the circumsphere, radius side / √3.
        let (c, r) =
            smallest_enclosing_sphere([DVec3::ZERO, DVec3::X, DVec3::new(0.5, s3 / 2.0, 0.0)]);
        assert!(
            (r - 1.0 / s3).abs() < 1e-12 && (c - DVec3::new(0.5, s3 / 6.0, 0.0)).length() < 1e-12
        );
        // Obtuse: the longest edge's sphere, half as wide as the centroid's would need.
        let t = [
            DVec3::ZERO,
            DVec3::new(10.0, 0.0, 0.0),
            DVec3::new(5.0, 0.5, 0.0),
        ];
        let (c, r) = smallest_enclosing_sphere(t);
        assert!((r - 5.0).abs() < 1e-12 && (c - DVec3::new(5.0, 0.0, 0.0)).length() < 1e-12);
        // Degenerate (collinear) and random triangles: every corner inside.
        let mut seed = 7u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let mut tris = vec![[DVec3::ZERO, DVec3::X, DVec3::X * 3.0]];
        for _ in 0..1000 {
            tris.push([0, 1, 2].map(|_| DVec3::new(rnd(), rnd(), rnd())));
        }
        for t in tris {
            let (c, r) = smallest_enclosing_sphere(t);
            assert!(t.iter().all(|p| p.distance(c) <= r), "{t:?}");
            let longest = (0..3)
                .map(|k| t[k].distance(t[(k + 1) % 3]))
                .fold(0.0, f64::max);
            assert!(r >= longest / 2.0 - 1e-12 && r.is_finite());
        }
    }

    #[test]
    fn walks_to_the_closest_point_across_faces() {
        let (p, f) = folded();
        // Started at one corner of the lower sheet, the query sits above the opposite corner.
        let q = DVec3::new(0.9, 0.9, 0.01);
        let r =
            local_closest_points(&p, &f, &[1], &[DVec3::new(0.1, 0.8, 0.0)], &[q], 2.0).unwrap();
        assert!((point(&p, &f, r[0]) - DVec3::new(0.9, 0.9, 0.0)).length() < 1e-12);
        // The wall at x = 1 is reached when it is the closest surface.
        let q = DVec3::new(1.02, 0.5, 0.05);
        let r =
            local_closest_points(&p, &f, &[0], &[DVec3::new(0.9, 0.5, 0.0)], &[q], 2.0).unwrap();
        assert!((point(&p, &f, r[0]) - DVec3::new(1.0, 0.5, 0.05)).length() < 1e-12);
        // A radius too small to reach the wall keeps the answer on the sheet.
        let r =
            local_closest_points(&p, &f, &[0], &[DVec3::new(0.1, 0.5, 0.0)], &[q], 0.05).unwrap();
        assert!(r[0].0 <= 1);
    }

    /// A map of a surface onto itself: (positions, faces, image faces, image barycentrics).
    type SelfMap = (Vec<DVec3>, Vec<[u32; 3]>, Vec<u32>, Vec<[f64; 3]>);

    /// The bumpy sphere, each vertex's own position as (an incident face, one-hot barycentrics).
    fn sphere_onto_itself() -> SelfMap {
        let (p, f) = crate::test_meshes::bumpy_sphere(16);
        let mut face = vec![u32::MAX; p.len()];
        let mut bary = vec![[0.0; 3]; p.len()];
        for (fi, t) in f.iter().enumerate() {
            for k in 0..3 {
                if face[t[k] as usize] == u32::MAX {
                    face[t[k] as usize] = fi as u32;
                    bary[t[k] as usize][k] = 1.0;
                }
            }
        }
        (p, f, face, bary)
    }

    fn mean_error(q: &[DVec3], p: &[DVec3]) -> f64 {
        q.iter().zip(p).map(|(a, b)| a.distance(*b)).sum::<f64>() / p.len() as f64
    }

    fn image(p: &[DVec3], f: &[[u32; 3]], face: &[u32], bary: &[[f64; 3]]) -> Vec<DVec3> {
        face.iter()
            .zip(bary)
            .map(|(&fi, &b)| point(p, f, (fi, b)))
            .collect()
    }

    #[test]
    fn reproject_map_keeps_an_exact_map() {
        let (p, f, face, bary) = sphere_onto_itself();
        let fixed = vec![false; p.len()];
        let r = reproject_map(&p, &f, &p, &f, &face, &bary, &fixed, 4, 5, 0.3).unwrap();
        let got = image(&p, &f, &r.face, &r.bary);
        let worst = got
            .iter()
            .zip(&p)
            .map(|(a, b)| a.distance(*b))
            .fold(0.0, f64::max);
        assert!(worst < 1e-12, "an exact map moved by {worst}");
        assert_eq!(r.round_max_move.len(), 4);
    }

    #[test]
    fn reproject_map_removes_most_of_a_noisy_offset_and_keeps_fixed_images() {
        let (p, f, _, _) = sphere_onto_itself();
        // Each image pushed off its vertex into one of its faces, picked at random with random
        // weights (noise, not an affine offset): a fixed LCG, so the test is reproducible.
        let mut state = 12345u64;
        let mut rand = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let incident = VertexFaces::new(p.len(), &f);
        let (mut face, mut bary) = (Vec::new(), Vec::new());
        for i in 0..p.len() {
            let around = incident.around(i as u32);
            let fi = around[(rand() * around.len() as f64) as usize % around.len()];
            let own = f[fi as usize]
                .iter()
                .position(|&v| v as usize == i)
                .unwrap();
            let (s, t) = (0.3 * rand(), 0.3 * rand());
            let mut b = [s, t, 0.0];
            b[2] = 1.0 - s - t;
            b.swap(2, own);
            face.push(fi);
            bary.push(b);
        }
        let mut fixed = vec![false; p.len()];
        fixed[40] = true;
        let before = image(&p, &f, &face, &bary);
        let r = reproject_map(&p, &f, &p, &f, &face, &bary, &fixed, 6, 5, 0.3).unwrap();
        let after = image(&p, &f, &r.face, &r.bary);
        eprintln!(
            "mean image error {} -> {}",
            mean_error(&before, &p),
            mean_error(&after, &p)
        );
        // Measured 0.051 -> 0.0059.
        assert!(mean_error(&after, &p) < 0.25 * mean_error(&before, &p));
        assert_eq!((r.face[40], r.bary[40]), (face[40], bary[40]));
        assert!(r.round_max_move.iter().all(|&m| m <= 0.3));
    }

    #[test]
    fn reproject_map_rejects_bad_arguments() {
        let (p, f, face, bary) = sphere_onto_itself();
        let fixed = vec![false; p.len()];
        assert!(reproject_map(&p, &f, &p, &f, &face[1..], &bary, &fixed, 1, 1, 0.3).is_err());
        assert!(reproject_map(&p, &f, &p, &f, &face, &bary, &fixed, 1, 1, 0.0).is_err());
        let mut far = face.clone();
        far[3] = f.len() as u32;
        assert!(reproject_map(&p, &f, &p, &f, &far, &bary, &fixed, 1, 1, 0.3).is_err());
        // All mapped vertices on a plane: no affine fit.
        let flat: Vec<DVec3> = p.iter().map(|q| DVec3::new(q.x, q.y, 0.0)).collect();
        let e = reproject_map(&flat, &f, &p, &f, &face, &bary, &fixed, 1, 1, 0.3).unwrap_err();
        assert!(e.to_string().contains("plane"), "{e}");
    }

    #[test]
    fn solve4_solves_and_detects_singular_systems() {
        let a = [
            [4.0, 1.0, 0.0, 2.0],
            [1.0, 3.0, 1.0, 0.0],
            [0.0, 1.0, 5.0, 1.0],
            [2.0, 0.0, 1.0, 6.0],
        ];
        let x = [
            [1.0, -2.0, 0.5],
            [0.0, 1.0, 3.0],
            [2.0, 2.0, -1.0],
            [-1.0, 0.0, 4.0],
        ];
        let mut b = [[0.0; 3]; 4];
        for i in 0..4 {
            for k in 0..3 {
                b[i][k] = (0..4).map(|j| a[i][j] * x[j][k]).sum();
            }
        }
        let got = solve4(a, b).unwrap();
        for i in 0..4 {
            for k in 0..3 {
                assert!((got[i][k] - x[i][k]).abs() < 1e-12);
            }
        }
        let mut s = a;
        s[3] = s[0];
        assert!(solve4(s, b).is_none());
    }

    #[test]
    fn rejects_bad_arguments() {
        let (p, f) = folded();
        let s = [DVec3::ZERO];
        assert!(local_closest_points(&p, &f, &[9], &s, &s, 1.0).is_err());
        assert!(local_closest_points(&p, &f, &[0], &s, &s, 0.0).is_err());
        assert!(local_closest_points(&p, &f, &[0], &s, &[DVec3::NAN], 1.0).is_err());
        assert!(local_closest_points(&p, &f, &[0, 0], &s, &s, 1.0).is_err());
    }
}

/// `iterations` steps of v ← v/2 + (mean of the neighbours)/2 for a field of `dims` values per
/// vertex (row-major, `n` rows), neighbours given by undirected `edges`: a low-pass filter.
///
/// Each vertex sums its neighbours in the order they appear in the directed list
/// [a → b for every edge, then b → a], starting from 0, exactly as `numpy.bincount` does over
/// that list; so this gives the bits of the numpy formulation (`numpy_lowpass` in tests/test_cross.py),
/// in parallel over vertices and whatever the thread count.
///
/// Errors (`CvpError::Argument`) for a values length that is not `n · dims` or an edge end out
/// of range.
pub fn smooth_over_edges(
    values: &[f64],
    dims: usize,
    edges: &[[u32; 2]],
    iterations: usize,
) -> Result<Vec<f64>> {
    if dims == 0 || values.len() % dims != 0 {
        return Err(CvpError::argument(
            "smooth_over_edges",
            format!("{} values do not form rows of {dims}", values.len()),
        ));
    }
    let n = values.len() / dims;
    if let Some(e) = edges
        .iter()
        .find(|e| e[0] as usize >= n || e[1] as usize >= n)
    {
        return Err(CvpError::argument(
            "smooth_over_edges",
            format!("edge ({}, {}) is out of range ({n} vertices)", e[0], e[1]),
        ));
    }
    // Directed list: a→b for all edges, then b→a; grouped by destination, stably.
    let directed = || {
        edges
            .iter()
            .map(|e| (e[0], e[1]))
            .chain(edges.iter().map(|e| (e[1], e[0])))
    };
    let mut start = vec![0usize; n + 1];
    for (_, dst) in directed() {
        start[dst as usize + 1] += 1;
    }
    for v in 0..n {
        start[v + 1] += start[v];
    }
    let mut fill = start.clone();
    let mut sources = vec![0u32; start[n]];
    for (src, dst) in directed() {
        sources[fill[dst as usize]] = src;
        fill[dst as usize] += 1;
    }
    // Degrees counted by source, as bincount(src) does (the same counts: the list is symmetric).
    let inv_deg: Vec<f64> = (0..n)
        .map(|v| 1.0 / ((start[v + 1] - start[v]).max(1) as f64))
        .collect();
    let mut v = values.to_vec();
    let mut next = vec![0.0; v.len()];
    for _ in 0..iterations {
        next.par_chunks_mut(dims).enumerate().for_each(|(i, row)| {
            for (k, out) in row.iter_mut().enumerate() {
                let mut total = 0.0;
                for &s in &sources[start[i]..start[i + 1]] {
                    total += v[s as usize * dims + k];
                }
                *out = 0.5 * v[i * dims + k] + 0.5 * total * inv_deg[i];
            }
        });
        std::mem::swap(&mut v, &mut next);
    }
    Ok(v)
}

#[cfg(test)]
mod smoothing_tests {
    use super::*;

    #[test]
    fn smoothing_keeps_constants_and_damps_a_spike() {
        // A path 0-1-2-3-4 with a spike in the middle.
        let edges = [[0, 1], [1, 2], [2, 3], [3, 4]];
        let flat = smooth_over_edges(&[2.0; 5], 1, &edges, 3).unwrap();
        assert!(flat.iter().all(|&x| x == 2.0), "{flat:?}");
        let spike = smooth_over_edges(&[0.0, 0.0, 1.0, 0.0, 0.0], 1, &edges, 1).unwrap();
        assert_eq!(spike, vec![0.0, 0.25, 0.5, 0.25, 0.0]);
        assert!(smooth_over_edges(&[0.0; 5], 2, &edges, 1).is_err());
        assert!(smooth_over_edges(&[0.0; 4], 1, &edges, 1).is_err());
    }
}
