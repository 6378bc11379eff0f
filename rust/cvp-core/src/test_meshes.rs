//! Small meshes shared by the unit tests.

use glam::DVec3;

/// The octahedron with vertices ±X, ±Y, ±Z: closed, genus 0, outward oriented.
pub(crate) fn octahedron() -> (Vec<DVec3>, Vec<[u32; 3]>) {
    let p = vec![
        DVec3::X,
        -DVec3::X,
        DVec3::Y,
        -DVec3::Y,
        DVec3::Z,
        -DVec3::Z,
    ];
    let f = vec![
        [0, 2, 4],
        [2, 1, 4],
        [1, 3, 4],
        [3, 0, 4],
        [2, 0, 5],
        [1, 2, 5],
        [3, 1, 5],
        [0, 3, 5],
    ];
    (p, f)
}

/// A bumpy UV sphere (rows of 2n vertices, the poles repeated, so some faces are degenerate):
/// enough faces for deep trees and far-field rules, and many near-ties.
pub(crate) fn bumpy_sphere(n: usize) -> (Vec<DVec3>, Vec<[u32; 3]>) {
    let mut p = Vec::new();
    for i in 0..=n {
        let t = std::f64::consts::PI * i as f64 / n as f64;
        for j in 0..2 * n {
            let s = std::f64::consts::PI * j as f64 / n as f64;
            let r = 1.0 + 0.1 * (3.0 * t).sin() * (5.0 * s).cos();
            p.push(r * DVec3::new(t.sin() * s.cos(), t.sin() * s.sin(), t.cos()));
        }
    }
    let id = |i: usize, j: usize| (i * 2 * n + j % (2 * n)) as u32;
    let mut f = Vec::new();
    for i in 0..n {
        for j in 0..2 * n {
            f.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            f.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    (p, f)
}
