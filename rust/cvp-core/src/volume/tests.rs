use std::f64::consts::PI;

use glam::DVec3;

use super::cage::*;
use super::far_field::*;
use super::*;
use crate::error::CvpError;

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
fn far_points_keep_linear_precision() {
    // Every face of these cages takes the quadrature from 20+ diagonals away: this checks the
    // far-field kernel's sign and scale against the closed form's (used next to the cage).
    for (p, f) in [cube(), octahedron()] {
        let mut pts = sample_points(60, -2.0, 3.0);
        for x in pts.iter_mut() {
            *x = *x * 40.0 + DVec3::new(90.0, -70.0, 30.0);
        }
        let (pos, sum) = reproduce(&p, &f, &pts);
        assert!(pos < 1e-9 * 150.0, "linear precision {pos}");
        assert!(sum < 1e-13, "partition of unity {sum}");
    }
}

/// 2h ∫_T λ_i / r⁴ dA by Radon's rule on each of n² congruent subtriangles (an independent
/// composite quadrature, exact to ~(ρ / 2nR)⁶): the reference for the far-field kernel.
fn composite_far_weights(p: [DVec3; 3], x: DVec3, n: usize) -> [f64; 3] {
    let normal = (p[1] - p[0]).cross(p[2] - p[0]);
    let ha = normal.dot(p[0] - x);
    let rule = [
        ([1.0 / 3.0; 3], WC),
        ([1.0 - 2.0 * QA, QA, QA], WA),
        ([QA, 1.0 - 2.0 * QA, QA], WA),
        ([QA, QA, 1.0 - 2.0 * QA], WA),
        ([1.0 - 2.0 * QB, QB, QB], WB),
        ([QB, 1.0 - 2.0 * QB, QB], WB),
        ([QB, QB, 1.0 - 2.0 * QB], WB),
    ];
    let mut w = [0.0; 3];
    let nf = n as f64;
    // Subtriangles in barycentric lattice coordinates (i, j): up- and down-pointing.
    let mut subs = Vec::new();
    for i in 0..n {
        for j in 0..n - i {
            let b = |a: f64, c: f64| [1.0 - (a + c) / nf, a / nf, c / nf];
            let (i, j) = (i as f64, j as f64);
            subs.push([b(i, j), b(i + 1.0, j), b(i, j + 1.0)]);
            if i + j + 2.0 <= nf {
                subs.push([b(i + 1.0, j), b(i + 1.0, j + 1.0), b(i, j + 1.0)]);
            }
        }
    }
    for sub in subs {
        for (node, wn) in rule {
            let lam: [f64; 3] = [0, 1, 2].map(|k| (0..3).map(|m| node[m] * sub[m][k]).sum());
            let q = lam[0] * p[0] + lam[1] * p[1] + lam[2] * p[2];
            let r2 = (q - x).length_squared();
            for k in 0..3 {
                w[k] += ha * wn / (nf * nf) * lam[k] / (r2 * r2);
            }
        }
    }
    w
}

#[test]
fn quadrature_matches_a_composite_rule_beyond_the_opening_ratio() {
    let (p, f) = octahedron();
    let cage = Cage::new("cage", &p, &f).unwrap();
    let mut seed = 11;
    let mut worst: f64 = 0.0;
    for _ in 0..200 {
        let dir = DVec3::new(lcg(&mut seed), lcg(&mut seed), lcg(&mut seed)) - 0.5;
        // At 1–2× the distance where the octahedron's faces (radius √(2/3)) turn far.
        let x = dir.normalize() * (0.8165 / FAR_RATIO + 0.6) * (1.0 + lcg(&mut seed));
        let xs = (x * cage.scale).to_array();
        for (qi, q) in cage.quads.iter().enumerate() {
            let (w, far) = far_quad_weights(q, xs, cage.far_ratio2);
            for l in (0..LANES).filter(|&l| qi * LANES + l < f.len()) {
                assert!(far[l], "face {} at {x} should be far", qi * LANES + l);
                let face = f[qi * LANES + l].map(|v| p[v as usize]);
                let exact = composite_far_weights(face, x, 8);
                let scale = exact.iter().map(|v| v.abs()).fold(0.0, f64::max);
                for k in 0..3 {
                    worst = worst.max((w[k][l] - exact[k]).abs() / scale);
                }
            }
        }
    }
    // 84·(ρ/2R)⁶ ≈ 2e-8 at the opening ratio (measured: 4.2e-8 at worst, relative).
    assert!(
        worst > 0.0 && worst < 1e-7,
        "quadrature vs composite rule: {worst}"
    );
}

#[cfg(target_arch = "x86_64")]
#[test]
fn avx2_kernel_gives_the_portable_bits() {
    if !std::arch::is_x86_feature_detected!("avx2") {
        return;
    }
    let (p, f) = octahedron();
    let mut seed = 5;
    for scale in [1e-3, 1.0, 1e4] {
        let q: Vec<DVec3> = p.iter().map(|v| *v * scale).collect();
        let cage = Cage::new("cage", &q, &f).unwrap();
        for _ in 0..100 {
            let x =
                (DVec3::new(lcg(&mut seed), lcg(&mut seed), lcg(&mut seed)) - 0.5) * 100.0 * scale;
            let xs = (x * cage.scale).to_array();
            for quad in &cage.quads {
                let portable = far_quad_weights(quad, xs, cage.far_ratio2);
                // SAFETY: AVX2 checked above.
                let simd = unsafe { far_quad_weights_avx2(quad, xs, cage.far_ratio2) };
                assert_eq!(portable.1, simd.1);
                for k in 0..3 {
                    for l in 0..LANES {
                        assert_eq!(portable.0[k][l].to_bits(), simd.0[k][l].to_bits());
                    }
                }
            }
        }
    }
}

#[test]
fn winding_numbers_match_the_exact_formula_on_every_face() {
    let (p, f) = crate::test_meshes::bumpy_sphere(40);
    let pts = sample_points(300, -1.6, 1.6);
    let got = winding_numbers(&p, &f, &pts).unwrap();
    let mut worst: f64 = 0.0;
    for (x, w) in pts.iter().zip(&got) {
        let exact: f64 = f
            .iter()
            .map(|face| {
                let [a, b, c] = face.map(|v| p[v as usize] - *x);
                let (la, lb, lc) = (a.length(), b.length(), c.length());
                let den = la * lb * lc + a.dot(b) * lc + b.dot(c) * la + c.dot(a) * lb;
                2.0 * a.dot(b.cross(c)).atan2(den)
            })
            .sum::<f64>()
            / (4.0 * PI);
        worst = worst.max((w - exact).abs());
        assert_eq!(*w > 0.5, exact > 0.5, "{x}");
    }
    // The one-point rule's bound: ~2.5e-3 × Σ|Ω_f| / 4π (about 1 here).
    eprintln!("winding worst {worst}");
    assert!(worst > 0.0 && worst < 2.5e-3, "winding vs exact: {worst}");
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
    let a = |q: DVec3| DVec3::new(2.0 * q.x + 0.3 * q.y, q.y - 0.2 * q.z, 0.5 * q.z + q.x) + 1.0;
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
