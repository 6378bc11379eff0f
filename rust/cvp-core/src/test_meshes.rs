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
