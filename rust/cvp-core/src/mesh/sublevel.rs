//! Sublevel sets of a height function on a mesh: the lowest pass between two vertices, the
//! landmark rule for a crotch (where the legs part: the saddle between the two feet).

use crate::error::{CvpError, Result};

fn find(parent: &mut [u32], mut i: u32) -> u32 {
    while parent[i as usize] != i {
        let up = parent[parent[i as usize] as usize];
        parent[i as usize] = up;
        i = up;
    }
    i
}

/// The vertex at which `a` and `b` first lie in one connected piece when the vertices are
/// added by increasing `height` (ties by index), each edge of `faces` once both its ends are
/// in: the lowest pass between them (a saddle of the height function). `None` when they are
/// never connected (different components).
///
/// Deterministic: the order of vertices is total, and the result does not depend on the order
/// in which the edges joining at one vertex are taken.
///
/// Errors: a face or an end out of range, a non-finite height (named by `mesh`).
pub fn lowest_pass(
    mesh: &str,
    height: &[f64],
    faces: &[[u32; 3]],
    a: u32,
    b: u32,
) -> Result<Option<u32>> {
    let n = height.len();
    super::check_face_indices(mesh, faces, n)?;
    for (what, v) in [("a", a), ("b", b)] {
        if v as usize >= n {
            return Err(CvpError::Argument {
                item: format!("lowest_pass {mesh}: vertex {what} = {v}"),
                message: format!("out of range ({n} vertices)"),
            });
        }
    }
    if let Some(i) = height.iter().position(|h| !h.is_finite()) {
        return Err(CvpError::mesh(
            mesh,
            format!("vertex {i}"),
            "height is not finite",
        ));
    }
    let mut order: Vec<u32> = (0..n as u32).collect();
    order.sort_by(|&i, &j| {
        height[i as usize]
            .total_cmp(&height[j as usize])
            .then(i.cmp(&j))
    });
    let mut rank = vec![0u32; n];
    for (r, &v) in order.iter().enumerate() {
        rank[v as usize] = r as u32;
    }
    // Each edge joins at the later of its two ends: bucket the edges by that vertex.
    let mut start = vec![0usize; n + 1];
    let edges = || {
        faces
            .iter()
            .flat_map(|t| [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])])
    };
    for (i, j) in edges() {
        start[rank[i as usize].max(rank[j as usize]) as usize + 1] += 1;
    }
    for r in 0..n {
        start[r + 1] += start[r];
    }
    let mut fill = start.clone();
    let mut other = vec![0u32; start[n]];
    for (i, j) in edges() {
        let (late, early) = if rank[i as usize] > rank[j as usize] {
            (i, j)
        } else {
            (j, i)
        };
        let r = rank[late as usize] as usize;
        other[fill[r]] = early;
        fill[r] += 1;
    }
    let mut parent: Vec<u32> = (0..n as u32).collect();
    if a == b {
        return Ok(Some(a));
    }
    for (r, &v) in order.iter().enumerate() {
        for &u in &other[start[r]..start[r + 1]] {
            let (ru, rv) = (find(&mut parent, u), find(&mut parent, v));
            if ru != rv {
                parent[ru as usize] = rv;
            }
        }
        if find(&mut parent, a) == find(&mut parent, b) {
            return Ok(Some(v));
        }
    }
    Ok(None)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A strip of quads along x (2 × (k+1) vertices) with heights `h` per column.
    fn strip(h: &[f64]) -> (Vec<f64>, Vec<[u32; 3]>) {
        let k = h.len() as u32;
        let heights: Vec<f64> = h.iter().chain(h.iter()).copied().collect();
        let mut f = Vec::new();
        for i in 0..k - 1 {
            f.push([i, i + 1, k + i + 1]);
            f.push([i, k + i + 1, k + i]);
        }
        (heights, f)
    }

    #[test]
    fn the_pass_between_two_valleys_is_the_lower_ridge_vertex() {
        // Two low ends joined over a ridge of height 3 with a dip to 2 on its far side.
        let (h, f) = strip(&[0.0, 1.0, 3.0, 2.5, 0.5]);
        let pass = lowest_pass("strip", &h, &f, 0, 4).unwrap().unwrap();
        assert_eq!(h[pass as usize], 3.0);
        assert_eq!(pass, 2, "ties go to the lower index");
        assert_eq!(lowest_pass("strip", &h, &f, 3, 3).unwrap(), Some(3));
    }

    #[test]
    fn unconnected_ends_and_errors() {
        let (mut h, f) = strip(&[0.0, 1.0, 2.0]);
        h.push(0.0); // an isolated vertex
        assert_eq!(lowest_pass("strip", &h, &f, 0, 6).unwrap(), None);
        let e = lowest_pass("strip", &h, &f, 0, 70).unwrap_err().to_string();
        assert!(
            e.contains("vertex b = 70") && e.contains("out of range"),
            "{e}"
        );
        let e = lowest_pass("strip", &h, &[[0, 1, 50]], 0, 1)
            .unwrap_err()
            .to_string();
        assert!(e.contains("strip: face 0"), "{e}");
        h[1] = f64::NAN;
        let e = lowest_pass("strip", &h, &f, 0, 2).unwrap_err().to_string();
        assert!(e.contains("vertex 1") && e.contains("not finite"), "{e}");
    }
}
