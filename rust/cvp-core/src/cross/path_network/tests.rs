use glam::DVec3;

use super::candidates::{cell_adjacency, voronoi_cells};
use super::*;
use crate::mesh::working_mesh::WorkingMesh;

fn octahedron_mesh() -> WorkingMesh {
    let (p, f) = crate::test_meshes::octahedron();
    let n = f.len();
    let mut m = WorkingMesh::new(p, f, (0..n as u32).collect());
    for v in 0..m.vertex_count() as u32 {
        m.warm_ring(v);
    }
    m
}

#[test]
fn voronoi_cells_of_the_octahedron_vertices_give_its_edges() {
    let m = octahedron_mesh();
    let features: Vec<u32> = (0..6).collect();
    let cell = voronoi_cells(&m, &features, 0.0);
    assert_eq!(cell, features, "every feature is in its own cell");
    let adj = cell_adjacency(&m, &cell, 6);
    for (i, row) in adj.iter().enumerate() {
        for (j, &count) in row.iter().enumerate() {
            // Vertices 2k and 2k + 1 are opposite (±X, ±Y, ±Z): the only non-edges.
            let expected = u32::from(i != j && i / 2 != j / 2);
            assert_eq!(count, expected, "cells {i} and {j}");
        }
    }
}

#[test]
fn voronoi_ties_go_to_the_lower_feature() {
    let m = octahedron_mesh();
    // +Z (4) is one edge from both +X (0) and +Y (2): the lower index wins, whatever the
    // order in which the features are listed.
    let cell = voronoi_cells(&m, &[2, 0], 0.0);
    assert_eq!(cell[4], 0, "feature 0 is vertex 2, listed first");
    let cell = voronoi_cells(&m, &[0, 2], 0.0);
    assert_eq!(cell[4], 0, "feature 0 is vertex 0, listed first");
}

#[test]
fn weighted_affine_fit_recovers_an_exact_map_for_any_weights() {
    let map = glam::DAffine3::from_mat3_translation(
        glam::DMat3::from_cols(
            DVec3::new(1.2, 0.1, -0.3),
            DVec3::new(0.2, 0.8, 0.1),
            DVec3::new(-0.1, 0.4, 1.5),
        ),
        DVec3::new(0.5, -2.0, 3.0),
    );
    let from: Vec<DVec3> = (0..9)
        .map(|i| {
            let t = i as f64;
            DVec3::new(t.sin(), (1.7 * t).cos(), 0.3 * t - 1.0)
        })
        .collect();
    let to: Vec<DVec3> = from.iter().map(|&p| map.transform_point3(p)).collect();
    for weight in [vec![1.0; 9], (0..9).map(|i| 1e-2 + i as f64).collect()] {
        let fit = affine_fit_weighted(&from, &to, &weight);
        for &p in &from {
            let e = fit.transform_point3(p) - map.transform_point3(p);
            assert!(e.length() < 1e-12, "error {e}");
        }
    }
    // A path's local fit is one of these: exact too.
    let frames = Frames {
        source: from.clone(),
        target: to.clone(),
        dist: (0..9)
            .map(|i| (0..9).map(|j| (i as f64 - j as f64).abs()).collect())
            .collect(),
        image: None,
    };
    let fit = frames.local_align(2, 3);
    assert!((fit.transform_point3(from[7]) - to[7]).length() < 1e-12);
}
