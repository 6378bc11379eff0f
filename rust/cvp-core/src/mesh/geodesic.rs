//! Shortest paths along a mesh's edges (Dijkstra), for landmark rules that follow the surface
//! (the crotch is the highest point of the path between the toes).

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use glam::DVec3;

use crate::error::{CvpError, Result};

#[derive(PartialEq)]
struct Entry {
    dist: f64,
    vertex: u32,
}

impl Eq for Entry {}

impl Ord for Entry {
    // A min-heap on distance; equal distances pop the lower vertex first, so the path is a
    // function of the mesh alone.
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .dist
            .total_cmp(&self.dist)
            .then_with(|| other.vertex.cmp(&self.vertex))
    }
}

impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// The vertices of the shortest path from `from` to `to` along the edges of `faces` (edge
/// length = Euclidean distance of its ends), both ends included; empty when `to` cannot be
/// reached from `from`. Ties go to the lower vertex index, so the result is deterministic.
///
/// Errors: a face or an end out of range, a non-finite position (named by `mesh`).
pub fn edge_path(
    mesh: &str,
    positions: &[DVec3],
    faces: &[[u32; 3]],
    from: u32,
    to: u32,
) -> Result<Vec<u32>> {
    let n = positions.len();
    if let Some(fi) = faces
        .iter()
        .position(|t| t.iter().any(|&v| v as usize >= n))
    {
        return Err(CvpError::mesh(
            mesh,
            format!("face {fi}"),
            "vertex index out of range",
        ));
    }
    for (what, v) in [("from", from), ("to", to)] {
        if v as usize >= n {
            return Err(CvpError::Argument {
                item: format!("edge_path {mesh}: {what} vertex {v}"),
                message: format!("out of range ({n} vertices)"),
            });
        }
    }
    if let Some(i) = positions.iter().position(|p| !p.is_finite()) {
        return Err(CvpError::mesh(
            mesh,
            format!("vertex {i}"),
            "position is not finite",
        ));
    }
    // Compressed adjacency: each face edge in both directions, sorted (duplicates from the two
    // faces of an edge are harmless).
    let mut arcs: Vec<(u32, u32)> = Vec::with_capacity(faces.len() * 6);
    for t in faces {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            arcs.push((a, b));
            arcs.push((b, a));
        }
    }
    arcs.sort_unstable();
    arcs.dedup();
    let mut start = vec![0usize; n + 1];
    for &(a, _) in &arcs {
        start[a as usize + 1] += 1;
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
    let mut dist = vec![f64::INFINITY; n];
    let mut prev = vec![u32::MAX; n];
    dist[from as usize] = 0.0;
    let mut heap = BinaryHeap::new();
    heap.push(Entry {
        dist: 0.0,
        vertex: from,
    });
    while let Some(Entry { dist: d, vertex: x }) = heap.pop() {
        if x == to {
            break;
        }
        if d > dist[x as usize] {
            continue;
        }
        for &(_, y) in &arcs[start[x as usize]..start[x as usize + 1]] {
            let nd = d + positions[x as usize].distance(positions[y as usize]);
            if nd < dist[y as usize] {
                dist[y as usize] = nd;
                prev[y as usize] = x;
                heap.push(Entry {
                    dist: nd,
                    vertex: y,
                });
            }
        }
    }
    if !dist[to as usize].is_finite() {
        return Ok(Vec::new());
    }
    let mut path = vec![to];
    while *path.last().unwrap() != from {
        path.push(prev[*path.last().unwrap() as usize]);
    }
    path.reverse();
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(k: u32) -> (Vec<DVec3>, Vec<[u32; 3]>) {
        let mut p = Vec::new();
        for j in 0..=k {
            for i in 0..=k {
                p.push(DVec3::new(i as f64, j as f64, 0.0));
            }
        }
        let mut f = Vec::new();
        for j in 0..k {
            for i in 0..k {
                let a = j * (k + 1) + i;
                f.push([a, a + 1, a + k + 2]);
                f.push([a, a + k + 2, a + k + 1]);
            }
        }
        (p, f)
    }

    #[test]
    fn diagonal_path_on_a_grid_is_straight_and_shortest() {
        let (p, f) = grid(4);
        let path = edge_path("grid", &p, &f, 0, 24).unwrap();
        // The diagonals a → a + k + 2 run corner to corner: 4 steps of √2.
        assert_eq!(path, vec![0, 6, 12, 18, 24]);
        let len: f64 = path
            .windows(2)
            .map(|w| p[w[0] as usize].distance(p[w[1] as usize]))
            .sum();
        assert!((len - 4.0 * 2f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn path_ends_and_errors() {
        let (p, f) = grid(2);
        assert_eq!(edge_path("grid", &p, &f, 4, 4).unwrap(), vec![4]);
        let mut q = p.clone();
        q.push(DVec3::new(9.0, 9.0, 9.0)); // an isolated vertex
        assert!(edge_path("grid", &q, &f, 0, 9).unwrap().is_empty());
        let e = edge_path("grid", &p, &f, 0, 99).unwrap_err().to_string();
        assert!(
            e.contains("to vertex 99") && e.contains("out of range"),
            "{e}"
        );
        let e = edge_path("grid", &p, &[[0, 1, 50]], 0, 1)
            .unwrap_err()
            .to_string();
        assert!(e.contains("grid: face 0"), "{e}");
        q[0].x = f64::NAN;
        let e = edge_path("grid", &q, &f, 0, 1).unwrap_err().to_string();
        assert!(e.contains("vertex 0") && e.contains("not finite"), "{e}");
    }
}
