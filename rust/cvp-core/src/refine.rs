//! Map refinement support: closest points on a mesh, searched only near a known surface point.
//!
//! The surface map composed from two patch parameterizations is consistent but carries the
//! discretization noise of both networks (paths are edge paths on different triangulations).
//! The refinement stage (Python `cvp_rs.cross`) aligns one surface onto the other with a smooth
//! displacement field and re-projects each vertex onto the other surface. The projection must
//! stay *local*, on the sheet of surface the map already chose (two fingers or two legs are
//! close in space but far along the surface), so it searches the faces reachable from the
//! current image face through shared vertices, within a radius of the current image point.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use glam::DVec3;
use rayon::prelude::*;

use crate::error::{CvpError, Result};
use crate::mvc::closest_point_on_triangle;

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
    let incident = VertexFaces::new(positions.len(), faces);
    let spheres: Vec<(DVec3, f64)> = faces
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|v| positions[v as usize]);
            let centre = (a + b + c) / 3.0;
            let r = centre
                .distance(a)
                .max(centre.distance(b))
                .max(centre.distance(c));
            (centre, r)
        })
        .collect();
    // Best-first: faces in order of a lower bound of their distance to the query (bounding
    // sphere), so the search stops as soon as no unvisited face can be closer than the best.
    let out = (0..n)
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
                            if centre.distance(start_point[i]) - r <= radius {
                                heap.push(Candidate {
                                    bound: bound(g),
                                    face: g,
                                });
                            }
                        }
                    }
                }
                (best.1, best.2)
            },
        )
        .collect();
    Ok(out)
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
/// that list; so this gives the bits of the numpy formulation (`cvp_rs.cross._smooth_numpy`),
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
