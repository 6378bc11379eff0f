use super::*;
use crate::mesh::{MainComponent, TriMesh, DEFAULT_WELD_TOLERANCE};
use crate::register::{register, RegistrationOptions};
use crate::test_meshes::bumpy_sphere;

fn surface(name: &str, p: Vec<DVec3>, f: Vec<[u32; 3]>) -> PreparedSurface {
    let mesh = TriMesh::new(name, p, f).unwrap();
    PreparedSurface::new(&mesh, DEFAULT_WELD_TOLERANCE, MainComponent::LargestArea).unwrap()
}

/// A vertical chain of three joints through a sphere stretched along z (a "limb"), each vertex
/// dominated by the joint nearest along z; the target is the same mesh scaled by 2.
fn limb() -> (PreparedSurface, PreparedSurface, SourceSkeleton) {
    let (p, f) = bumpy_sphere(16);
    let p: Vec<DVec3> = p.iter().map(|x| DVec3::new(x.x, x.y, 3.0 * x.z)).collect();
    let q: Vec<DVec3> = p.iter().map(|&x| 2.0 * x).collect();
    let (s, t) = (surface("source", p, f.clone()), surface("target", q, f));
    let positions = vec![
        DVec3::new(0.0, 0.0, -2.0),
        DVec3::ZERO,
        DVec3::new(0.0, 0.0, 2.0),
    ];
    let dominant = s
        .main_positions
        .iter()
        .map(|x| {
            (0..3)
                .min_by(|&a, &b| {
                    (x.z - positions[a].z)
                        .abs()
                        .total_cmp(&(x.z - positions[b].z).abs())
                })
                .unwrap() as i32
        })
        .collect();
    let sk = SourceSkeleton {
        names: vec!["root".into(), "knee".into(), "foot".into()],
        parents: vec![-1, 0, 1],
        positions,
        deforming: vec![true; 3],
        dominant,
        up: DVec3::Z,
        facing: DVec3::Y,
    };
    (s, t, sk)
}

fn extreme(s: &PreparedSurface, d: DVec3) -> u32 {
    (0..s.main_positions.len() as u32)
        .max_by(|&a, &b| {
            s.main_positions[a as usize]
                .dot(d)
                .total_cmp(&s.main_positions[b as usize].dot(d))
                .then(b.cmp(&a))
        })
        .unwrap()
}

fn given(s: &PreparedSurface) -> Vec<u32> {
    [
        DVec3::X,
        -DVec3::X,
        DVec3::Z,
        -DVec3::Z,
        DVec3::new(1.0, 1.0, 0.0),
    ]
    .iter()
    .map(|&d| extreme(s, d))
    .collect()
}

#[test]
fn adds_the_tip_and_both_sides_of_the_bend_without_touching_given_pairs() {
    let (s, t, sk) = limb();
    let g = given(&s);
    let names: Vec<String> = (0..g.len()).map(|i| format!("g{i}")).collect();
    let reg = register(&s, &t, &g, &g, &RegistrationOptions::default()).unwrap();
    let opts = CompletionOptions::default();
    let run = || complete_features(&s, &t, &sk, (&g, &g, &names), &reg, &opts).unwrap();
    let c = run();
    let kinds: Vec<(AddedKind, &str)> = c
        .added
        .iter()
        .map(|p| (p.kind, sk.names[p.joint as usize].as_str()))
        .collect();
    // `foot`'s tip is the +z pole, a given pair: skipped for spacing. The bend at `knee` gives
    // its front (+y, the facing) and its back (−y).
    assert!(kinds.contains(&(AddedKind::BendFront, "knee")), "{:?}", c);
    assert!(kinds.contains(&(AddedKind::BendBack, "knee")), "{:?}", c);
    let front = c
        .added
        .iter()
        .find(|p| p.kind == AddedKind::BendFront)
        .unwrap();
    assert!(s.main_positions[front.source as usize].y > 0.9);
    // An affine copy: the registration is exact, so each added target is its source's copy.
    for p in &c.added {
        assert_eq!(p.source, p.target, "{p:?}");
        assert!(!g.contains(&p.source));
    }
    assert!(
        c.skipped.iter().any(|p| p.kind == AddedKind::Tip),
        "{:?}",
        c
    );
    // No vertex twice.
    let mut all: Vec<u32> = g
        .iter()
        .copied()
        .chain(c.added.iter().map(|p| p.source))
        .collect();
    all.sort();
    all.dedup();
    assert_eq!(all.len(), g.len() + c.added.len());
    // Deterministic.
    let again = run();
    assert_eq!(c, again);
}

#[test]
fn mismatched_skeletons_are_argument_errors() {
    let (s, t, mut sk) = limb();
    let g = given(&s);
    let names: Vec<String> = (0..g.len()).map(|i| format!("g{i}")).collect();
    let reg = register(&s, &t, &g, &g, &RegistrationOptions::default()).unwrap();
    let error = |sk: &SourceSkeleton| {
        let opts = CompletionOptions::default();
        complete_features(&s, &t, sk, (&g, &g, &names), &reg, &opts)
            .unwrap_err()
            .to_string()
    };
    sk.dominant[3] = 7;
    let e = error(&sk);
    assert!(e.contains("dominant joint 7 is out of range"), "{e}");
    sk.dominant[3] = 0;
    sk.parents[2] = 5;
    let e = error(&sk);
    assert!(e.contains("parent 5 is out of range"), "{e}");
}
