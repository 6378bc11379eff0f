use super::*;
use crate::mesh::{MainComponent, TriMesh, DEFAULT_WELD_TOLERANCE};
use crate::test_meshes::bumpy_sphere;

fn surface(name: &str, p: Vec<DVec3>, f: Vec<[u32; 3]>) -> PreparedSurface {
    let mesh = TriMesh::new(name, p, f).unwrap();
    PreparedSurface::new(&mesh, DEFAULT_WELD_TOLERANCE, MainComponent::LargestArea).unwrap()
}

/// The bumpy sphere and a copy of it with every raw position moved by `warp` (same
/// connectivity, so main vertex i of one is main vertex i of the other).
fn pair(warp: impl Fn(DVec3) -> DVec3) -> (PreparedSurface, PreparedSurface) {
    let (p, f) = bumpy_sphere(16);
    let q = p.iter().map(|&x| warp(x)).collect();
    let (s, t) = (surface("source", p, f.clone()), surface("target", q, f));
    assert_eq!(s.main_positions.len(), t.main_positions.len());
    (s, t)
}

/// 8 landmarks spread over the sphere: the extreme vertices along ± each axis and two more.
fn features(s: &PreparedSurface) -> Vec<u32> {
    let dirs = [
        DVec3::X,
        -DVec3::X,
        DVec3::Y,
        -DVec3::Y,
        DVec3::Z,
        -DVec3::Z,
        DVec3::new(1.0, 1.0, 1.0),
        DVec3::new(-1.0, 1.0, -1.0),
    ];
    dirs.iter()
        .map(|d| {
            (0..s.main_positions.len() as u32)
                .max_by(|&a, &b| {
                    s.main_positions[a as usize]
                        .dot(*d)
                        .total_cmp(&s.main_positions[b as usize].dot(*d))
                })
                .unwrap()
        })
        .collect()
}

#[test]
fn an_affine_copy_is_registered_exactly() {
    let aff = |p: DVec3| {
        DVec3::new(
            1.7 * p.x + 0.4 * p.y - 0.2 * p.z + 3.0,
            -0.3 * p.x + 0.8 * p.y,
            0.5 * p.x + 1.2 * p.z - 1.0,
        )
    };
    let (s, t) = pair(aff);
    let f = features(&s);
    let r = register(&s, &t, &f, &f, &RegistrationOptions::default()).unwrap();
    let diag = t.main_bbox_diagonal();
    let err = r
        .positions
        .iter()
        .zip(&t.main_positions)
        .fold(0.0f64, |m, (a, b)| m.max((*a - *b).length()));
    assert!(
        err <= 1e-9 * diag,
        "affine copy: max error {} of the diagonal",
        err / diag
    );
    assert!(r.stats.landmark_residual_max <= 1e-9);
    assert_eq!(
        r.stats.stages,
        RegistrationOptions::default().stiffness.len()
    );
}

#[test]
fn a_smooth_non_rigid_copy_is_registered_closely_and_landmarks_land() {
    // A bend and a bulge the landmarks' warp cannot reproduce exactly.
    let warp = |p: DVec3| DVec3::new(p.x + 0.3 * p.z * p.z, p.y * (1.0 + 0.3 * p.x), 1.4 * p.z);
    let (s, t) = pair(warp);
    let f = features(&s);
    let r = register(&s, &t, &f, &f, &RegistrationOptions::default()).unwrap();
    let diag = t.main_bbox_diagonal();
    let err: Vec<f64> = r
        .positions
        .iter()
        .zip(&t.main_positions)
        .map(|(a, b)| (*a - *b).length() / diag)
        .collect();
    let mean = err.iter().sum::<f64>() / err.len() as f64;
    let max = err.iter().fold(0.0f64, |m, &e| m.max(e));
    eprintln!("non-rigid copy: mean {mean:.5} max {max:.5} {:?}", r.stats);
    assert!(r.stats.mean_distance < 2e-3, "{:?}", r.stats);
    // Measured: mean 1.00 %, max 3.67 % from the true positions (the rest is tangential
    // sliding, which no closest-point term sees), 0.085 % mean from the surface.
    assert!(mean < 0.015 && max < 0.05, "mean {mean} max {max}");
    assert!(r.stats.landmark_residual_max < 1e-3, "{:?}", r.stats);
    // Closest points are on the target and a landmark's is its partner vertex.
    for (&v, &(face, b)) in f.iter().zip(f.iter().map(|&v| &r.closest[v as usize])) {
        let fc = t.main_faces[face as usize];
        let k = b.iter().position(|&x| x == 1.0).unwrap();
        assert_eq!(fc[k], v);
    }
}

#[test]
fn the_result_does_not_depend_on_the_thread_count() {
    let warp = |p: DVec3| DVec3::new(p.x + 0.3 * p.z * p.z, p.y, 1.4 * p.z);
    let (s, t) = pair(warp);
    let f = features(&s);
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| register(&s, &t, &f, &f, &RegistrationOptions::default()).unwrap())
    };
    let (a, b) = (run(1), run(2));
    assert_eq!(a, b);
}

#[test]
fn bad_pairs_and_options_are_named_errors() {
    let (s, t) = pair(|p| p * 2.0);
    let f = features(&s);
    let opts = RegistrationOptions::default();
    let msg = |r: Result<Registration>| r.unwrap_err().to_string();
    assert!(msg(register(&s, &t, &f[..3], &f[..3], &opts)).contains("at least 4"));
    assert!(msg(register(&s, &t, &f, &f[..7], &opts)).contains("8 source and 7 target"));
    let mut out = f.clone();
    out[2] = s.main_positions.len() as u32;
    assert!(msg(register(&s, &t, &out, &f, &opts)).starts_with("source_features[2]"));
    assert!(msg(register(&s, &t, &f, &out, &opts)).starts_with("target_features[2]"));
    let mut dup = f.clone();
    dup[3] = dup[0];
    assert!(msg(register(&s, &t, &dup, &f, &opts)).contains("already feature 0"));
    for (o, item) in [
        (
            RegistrationOptions {
                stiffness: vec![],
                ..opts.clone()
            },
            "stiffness",
        ),
        (
            RegistrationOptions {
                stiffness: vec![1.0, f64::NAN],
                ..opts.clone()
            },
            "stiffness",
        ),
        (
            RegistrationOptions {
                steps_per_stage: 0,
                ..opts.clone()
            },
            "steps_per_stage",
        ),
        (
            RegistrationOptions {
                landmark_weight: 0.0,
                ..opts.clone()
            },
            "landmark_weight",
        ),
        (
            RegistrationOptions {
                min_normal_cos: 2.0,
                ..opts.clone()
            },
            "min_normal_cos",
        ),
        (
            RegistrationOptions {
                backward_weight: -1.0,
                ..opts.clone()
            },
            "backward_weight",
        ),
    ] {
        assert!(
            msg(register(&s, &t, &f, &f, &o)).starts_with(item),
            "{item}"
        );
    }
}
