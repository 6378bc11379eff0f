//! Which candidate is traced next: geodesic Voronoi cells and their Delaunay graph, feature
//! distances, and how much a traced pair of paths detours.

use std::collections::BinaryHeap;

use super::network_mesh::{quantize, HeapItem, NetworkMesh};
use crate::mesh::working_mesh::WorkingMesh;

/// Cost factor of a path vertex outside the Voronoi cells of the path's two features.
pub(super) const CELL_PENALTY: f64 = 3.0;

/// Geodesic Voronoi cells of the features: the nearest feature of every vertex (edge-graph
/// distances in quanta of `unit`; ties go to the lower feature index, so the labels do not
/// depend on the heap's order).
pub(super) fn voronoi_cells(mesh: &WorkingMesh, features: &[u32], unit: f64) -> Vec<u32> {
    let n = mesh.vertex_count();
    let mut dist = vec![f64::INFINITY; n];
    let mut cell = vec![u32::MAX; n];
    let mut heap = BinaryHeap::new();
    for (i, &v) in features.iter().enumerate() {
        dist[v as usize] = 0.0;
        cell[v as usize] = i as u32;
        heap.push(HeapItem(0.0, v));
    }
    let mut done = vec![false; n];
    while let Some(HeapItem(d, u)) = heap.pop() {
        if done[u as usize] {
            continue;
        }
        done[u as usize] = true;
        let pu = mesh.positions[u as usize];
        let cu = cell[u as usize];
        for &w in mesh.cached_ring(u) {
            if done[w as usize] {
                continue;
            }
            let nd = d + quantize(pu.distance(mesh.positions[w as usize]), unit);
            let wi = w as usize;
            if nd < dist[wi] || (nd == dist[wi] && cu < cell[wi]) {
                dist[wi] = nd;
                cell[wi] = cu;
                heap.push(HeapItem(nd, w));
            }
        }
    }
    cell
}

/// Number of mesh edges between the Voronoi cells of each pair of features (symmetric): the
/// geodesic Delaunay graph of the features, with the length of each shared border.
pub(super) fn cell_adjacency(mesh: &WorkingMesh, cell: &[u32], u: usize) -> Vec<Vec<u32>> {
    let mut adj = vec![vec![0u32; u]; u];
    for t in &mesh.faces {
        for k in 0..3 {
            let (x, y) = (t[k] as usize, t[(k + 1) % 3] as usize);
            // Each edge is seen from its two faces: count it once.
            if x < y {
                let (cx, cy) = (cell[x], cell[y]);
                if cx != cy && cx != u32::MAX && cy != u32::MAX {
                    adj[cx as usize][cy as usize] += 1;
                    adj[cy as usize][cx as usize] += 1;
                }
            }
        }
    }
    adj
}

/// Geodesic (edge-graph) distances between all features on one mesh.
pub(super) fn feature_distances(
    mesh: &mut WorkingMesh,
    features: &[u32],
    unit: f64,
) -> Vec<Vec<f64>> {
    use rayon::prelude::*;
    let n = mesh.vertex_count();
    for v in 0..n as u32 {
        mesh.warm_ring(v);
    }
    let mesh = &*mesh;
    // Feature index of each vertex (usize::MAX: none); a plain table, as it is read per settle.
    let mut index = vec![usize::MAX; n];
    for (i, &v) in features.iter().enumerate() {
        index[v as usize] = i;
    }
    // One independent Dijkstra per feature: parallel, and identical for any thread count. The
    // distances are symmetric to the bit (whole quanta summed along the same edges), so the run
    // from feature i stops once it has reached every feature after i; the rest is mirrored.
    let nf = features.len();
    let rows: Vec<Vec<f64>> = features
        .par_iter()
        .enumerate()
        .map(|(me, &src)| {
            let mut dist = vec![f64::INFINITY; n];
            let mut row = vec![f64::INFINITY; nf];
            let mut heap = BinaryHeap::new();
            dist[src as usize] = 0.0;
            heap.push(HeapItem(0.0, src));
            let mut missing = nf - me;
            while let Some(HeapItem(d, u)) = heap.pop() {
                if d > dist[u as usize] {
                    continue;
                }
                let i = index[u as usize];
                if i != usize::MAX && i >= me {
                    row[i] = d;
                    missing -= 1;
                    if missing == 0 {
                        break;
                    }
                }
                let pu = mesh.positions[u as usize];
                for &w in mesh.cached_ring(u) {
                    let nd = d + quantize(pu.distance(mesh.positions[w as usize]), unit);
                    if nd < dist[w as usize] {
                        dist[w as usize] = nd;
                        heap.push(HeapItem(nd, w));
                    }
                }
            }
            row
        })
        .collect();
    // Row i holds the distances to features ≥ i; mirror them into the rows after it.
    (0..nf)
        .map(|i| (0..nf).map(|j| rows[i.min(j)][i.max(j)]).collect())
        .collect()
}

/// How many candidates are traced side by side.
pub(super) const CANDIDATES: usize = 3;
/// Batches of candidates traced before the straightest so far is taken.
pub(super) const MAX_BATCHES: usize = 4;
/// A candidate whose paths are at most this much longer than the features' geodesic distance,
/// on both meshes, is taken without looking further.
pub(super) const STRAIGHT: f64 = 1.25;

/// The larger over both meshes of (path length / geodesic distance between its features).
pub(super) fn detour_ratio(
    meshes: &[NetworkMesh; 2],
    geodesic: &[Vec<Vec<f64>>; 2],
    a: u32,
    b: u32,
    paths: &[Vec<u32>; 2],
) -> f64 {
    (0..2)
        .map(|k| path_length(&meshes[k], &paths[k]) / geodesic[k][a as usize][b as usize].max(1.0))
        .fold(0.0, f64::max)
}

/// Combined length of a pair of paths. Both meshes share one quantum and (the target pulled
/// back onto the source) one scale, so the lengths add up directly and ties stay exact.
pub(super) fn scale_free(_meshes: &[NetworkMesh; 2], l0: f64, l1: f64) -> f64 {
    l0 + l1
}

/// Length of a path in the mesh's quanta (see [`NetworkMesh::unit`]).
pub(super) fn path_length(m: &NetworkMesh, path: &[u32]) -> f64 {
    path.windows(2)
        .map(|w| {
            quantize(
                m.mesh.positions[w[0] as usize].distance(m.mesh.positions[w[1] as usize]),
                m.unit,
            )
        })
        .sum()
}
