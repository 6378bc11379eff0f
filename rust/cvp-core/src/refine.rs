//! Map refinement support: closest points on a mesh, searched only near a known surface point.
//!
//! The surface map composed from two patch parameterizations is consistent but carries the
//! discretization noise of both networks (paths are edge paths on different triangulations).
//! The refinement stage (Python `cvp_rs.cross`) aligns one surface onto the other with a smooth
//! displacement field and re-projects each vertex onto the other surface. The projection must
//! stay *local*, on the sheet of surface the map already chose (two fingers or two legs are
//! close in space but far along the surface), so it searches the faces reachable from the
//! current image face through shared vertices, within a radius of the current image point.

use glam::DVec3;
use rayon::prelude::*;

use crate::error::{CvpError, Result};
use crate::mvc::closest_point_on_triangle;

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

/// For every query `i`: the closest point to `queries[i]` among the faces of the mesh that are
/// connected to `start_face[i]` through faces whose bounding sphere comes within `radius` of
/// `start_point[i]`. Returns (face, barycentrics) per query; ties keep the lower face index, so
/// the result does not depend on the thread count.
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
    let out = (0..n)
        .into_par_iter()
        .map_init(
            || (vec![u32::MAX; faces.len()], Vec::<u32>::new()),
            |(stamp, queue), i| {
                let stamp_id = i as u32;
                queue.clear();
                queue.push(start_face[i]);
                stamp[start_face[i] as usize] = stamp_id;
                let mut best = (f64::INFINITY, u32::MAX, [0.0; 3]);
                let mut head = 0;
                while head < queue.len() {
                    let fi = queue[head];
                    head += 1;
                    let [a, b, c] = faces[fi as usize].map(|v| positions[v as usize]);
                    let (bary, p) = closest_point_on_triangle(queries[i], a, b, c);
                    let d = p.distance_squared(queries[i]);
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
                                queue.push(g);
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

    #[test]
    fn stays_on_the_sheet_it_starts_on() {
        let (p, f) = folded();
        // A query between the sheets, nearer the upper one, started on the lower sheet with a
        // small radius: the answer stays on the lower sheet; with a large radius it may cross.
        let q = DVec3::new(0.2, 0.5, 0.06);
        let near =
            local_closest_points(&p, &f, &[0], &[DVec3::new(0.2, 0.5, 0.0)], &[q], 0.3).unwrap();
        assert!(
            near[0].0 <= 1,
            "stayed on the lower sheet: face {}",
            near[0].0
        );
        let far =
            local_closest_points(&p, &f, &[0], &[DVec3::new(0.2, 0.5, 0.0)], &[q], 5.0).unwrap();
        assert!(far[0].0 >= 4, "reached the upper sheet: face {}", far[0].0);
        let (fi, bary) = far[0];
        let [a, b, c] = f[fi as usize].map(|v| p[v as usize]);
        let x = a * bary[0] + b * bary[1] + c * bary[2];
        assert!((x - DVec3::new(0.2, 0.5, 0.1)).length() < 1e-12);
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
