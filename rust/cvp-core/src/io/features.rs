//! Feature pairs: the user's corresponding points, snapped onto the two main surfaces.
//!
//! The `cvp-features/1` JSON format is read by the callers (the Python façade, the `transfer`
//! example); what they read is checked and snapped here, so every caller gets the same pairs and
//! the same errors.

use glam::{DMat4, DVec3};

use crate::error::{CvpError, Result};
use crate::mesh::PreparedSurface;

/// A position endpoint must lie within this fraction of the main surface's bbox diagonal of one
/// of its vertices.
pub const SNAP_TOLERANCE: f64 = 0.01;
/// The fewest pairs the path network can work with (a tetrahedron's four corners).
pub const MIN_PAIRS: usize = 4;

/// One end of a feature pair, as a user gives it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Endpoint {
    /// A vertex index in the file's own vertex order (for glTF: the skinned primitives' POSITION
    /// data concatenated in document order). May be any integer: out-of-range values are
    /// reported, not wrapped.
    Vertex(i64),
    /// A position: for a source rig in its POSITION space, for a target in its file's
    /// coordinates. It is moved by the side's `to_surface` transform before snapping.
    Position(DVec3),
}

/// One mesh's side of the pairs, with what snapping needs to know about it.
#[derive(Debug, Clone, Copy)]
pub struct FeatureSide<'a> {
    /// The prepared surface the features must lie on (its main component).
    pub surface: &'a PreparedSurface,
    /// Endpoints in pair order.
    pub endpoints: &'a [Endpoint],
    /// Endpoint positions → the surface's frame (a rig's `mesh_to_skin`; identity for meshes).
    pub to_surface: DMat4,
    /// `"source"` or `"target"`, used in messages.
    pub label: &'a str,
}

/// U feature pairs, each end on a vertex of its mesh's main surface.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FeaturePairs {
    pub names: Vec<String>,
    /// Raw (file-order) vertex of each end, `[source, target]`.
    pub raw_vertex: [Vec<u32>; 2],
    /// The same vertices as main-surface indices (what [`crate::cross::cross_parameterize`]
    /// takes).
    pub main_vertex: [Vec<u32>; 2],
    /// How far a position endpoint was from the vertex it snapped to (0 for vertex endpoints).
    pub snap_distance: [Vec<f64>; 2],
}

impl FeaturePairs {
    pub fn len(&self) -> usize {
        self.names.len()
    }

    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }
}

/// Checks the pairs and snaps every endpoint onto its main surface.
///
/// `file` names where the pairs came from in every message. Errors (`CvpError::Feature`): fewer
/// than [`MIN_PAIRS`] pairs, a name used twice, endpoint counts that differ from the names, a
/// vertex index out of range or off the main surface, a non-finite position, a position farther
/// than [`SNAP_TOLERANCE`] × the bbox diagonal from every main-surface vertex, and two pairs that
/// use the same vertex on one side (after snapping). Checks run in the order the Python façade
/// has always reported them: names and count, then the source side, then the target side.
pub fn snap_feature_pairs(
    file: &str,
    names: &[String],
    source: FeatureSide<'_>,
    target: FeatureSide<'_>,
) -> Result<FeaturePairs> {
    for (i, name) in names.iter().enumerate() {
        if names[..i].contains(name) {
            return Err(CvpError::feature(
                file,
                format!("pair {i}"),
                format!("name '{name}' is used twice"),
            ));
        }
    }
    for side in [&source, &target] {
        if side.endpoints.len() != names.len() {
            return Err(CvpError::feature(
                file,
                side.label,
                format!(
                    "{} endpoints for {} pair names",
                    side.endpoints.len(),
                    names.len()
                ),
            ));
        }
    }
    if names.len() < MIN_PAIRS {
        return Err(CvpError::feature(
            file,
            "pairs",
            format!(
                "{} pairs; at least {MIN_PAIRS} are needed (15-30 recommended)",
                names.len()
            ),
        ));
    }
    let mut out = FeaturePairs {
        names: names.to_vec(),
        ..FeaturePairs::default()
    };
    for (k, side) in [source, target].iter().enumerate() {
        let (raw, main, dist) = snap_side(file, names, side)?;
        out.raw_vertex[k] = raw;
        out.main_vertex[k] = main;
        out.snap_distance[k] = dist;
    }
    Ok(out)
}

type Snapped = (Vec<u32>, Vec<u32>, Vec<f64>);

/// Snaps one side's endpoints and checks that no two share a vertex.
fn snap_side(file: &str, names: &[String], side: &FeatureSide<'_>) -> Result<Snapped> {
    let surf = side.surface;
    let main_of_raw = surf.main_vertex_of_raw();
    let raw_of_main = surf.raw_of_main_vertex();
    let tol = SNAP_TOLERANCE * surf.main_bbox_diagonal();
    let n_raw = surf.raw_vertex_count;
    let mesh = &surf.name;
    let (mut raw, mut main, mut dist) = (Vec::new(), Vec::new(), Vec::new());
    for (name, e) in names.iter().zip(side.endpoints) {
        let item = format!("pair '{name}' {}", side.label);
        let (r, m, d) = match *e {
            Endpoint::Vertex(v) => {
                if v < 0 || v as usize >= n_raw {
                    return Err(CvpError::feature(
                        file,
                        item,
                        format!("vertex index {v} is out of range ({mesh} has {n_raw} vertices)"),
                    ));
                }
                let m = main_of_raw[v as usize];
                if m < 0 {
                    return Err(CvpError::feature(
                        file,
                        item,
                        format!("vertex {v} is not on the main surface of {mesh}"),
                    ));
                }
                (v as u32, m as u32, 0.0)
            }
            Endpoint::Position(p) => {
                if !p.is_finite() {
                    return Err(CvpError::feature(
                        file,
                        item,
                        format!("position {} is not finite", fmt_point(p)),
                    ));
                }
                let x = side.to_surface.transform_point3(p);
                let (m, d2) = nearest_vertex(&surf.main_positions, x);
                let d = d2.sqrt();
                if d > tol {
                    return Err(CvpError::feature(
                        file,
                        item,
                        format!(
                            "position {} is {d:.4} from the nearest vertex of {mesh}'s main surface \
                             (more than {:.0}% of its bbox diagonal, {tol:.4}); wrong mesh or coordinates?",
                            fmt_point(p),
                            SNAP_TOLERANCE * 100.0
                        ),
                    ));
                }
                (raw_of_main[m], m as u32, d)
            }
        };
        raw.push(r);
        main.push(m);
        dist.push(d);
    }
    for i in 0..main.len() {
        if let Some(j) = (0..i).find(|&j| main[j] == main[i]) {
            return Err(CvpError::feature(
                file,
                format!("pairs '{}' and '{}'", names[j], names[i]),
                format!(
                    "both use {} vertex {} of {mesh} (after snapping)",
                    side.label, raw_of_main[main[i] as usize]
                ),
            ));
        }
    }
    Ok((raw, main, dist))
}

/// The main-surface vertex nearest to `x` (ties: the lower index) and its squared distance.
fn nearest_vertex(positions: &[DVec3], x: DVec3) -> (usize, f64) {
    let mut best = (0, f64::INFINITY);
    for (i, p) in positions.iter().enumerate() {
        let d = *p - x;
        let d2 = d.x * d.x + d.y * d.y + d.z * d.z;
        if d2 < best.1 {
            best = (i, d2);
        }
    }
    best
}

/// A point as the JSON wrote it: `[x, y, z]` with Rust's shortest round-trip formatting.
fn fmt_point(p: DVec3) -> String {
    format!("[{:?}, {:?}, {:?}]", p.x, p.y, p.z)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::MainComponent;
    use crate::mesh::TriMesh;

    fn octahedron() -> PreparedSurface {
        let (p, f) = crate::test_meshes::octahedron();
        let m = TriMesh::new("oct", p, f).unwrap();
        PreparedSurface::new(&m, 1e-6, MainComponent::LargestArea).unwrap()
    }

    fn names(n: usize) -> Vec<String> {
        (0..n).map(|i| format!("f{i}")).collect()
    }

    fn side<'a>(s: &'a PreparedSurface, e: &'a [Endpoint], label: &'a str) -> FeatureSide<'a> {
        FeatureSide {
            surface: s,
            endpoints: e,
            to_surface: DMat4::IDENTITY,
            label,
        }
    }

    #[test]
    fn positions_snap_to_the_nearest_vertex_and_indices_pass_through() {
        let s = octahedron();
        let src = [
            Endpoint::Position(DVec3::new(1.001, 0.0, 0.0)),
            Endpoint::Vertex(1),
            Endpoint::Vertex(2),
            Endpoint::Vertex(4),
        ];
        let tgt = [0, 1, 2, 5].map(Endpoint::Vertex);
        let fp = snap_feature_pairs(
            "p.json",
            &names(4),
            side(&s, &src, "source"),
            side(&s, &tgt, "target"),
        )
        .unwrap();
        assert_eq!(fp.raw_vertex[0], vec![0, 1, 2, 4]);
        assert_eq!(fp.raw_vertex[1], vec![0, 1, 2, 5]);
        let raw_of_main = s.raw_of_main_vertex();
        for k in 0..2 {
            let back: Vec<u32> = fp.main_vertex[k]
                .iter()
                .map(|&m| raw_of_main[m as usize])
                .collect();
            assert_eq!(back, fp.raw_vertex[k]);
        }
        assert!((fp.snap_distance[0][0] - 0.001).abs() < 1e-12);
        assert_eq!(fp.snap_distance[0][1], 0.0);
    }

    #[test]
    fn bad_pairs_are_named() {
        let s = octahedron();
        let ok = [0, 1, 2, 4].map(Endpoint::Vertex);
        let cases: Vec<(Vec<Endpoint>, &str)> = vec![
            (
                vec![Endpoint::Vertex(9), ok[1], ok[2], ok[3]],
                "pair 'f0' source: vertex index 9 is out of range",
            ),
            (
                vec![Endpoint::Vertex(-1), ok[1], ok[2], ok[3]],
                "vertex index -1 is out of range",
            ),
            (
                vec![Endpoint::Position(DVec3::splat(5.0)), ok[1], ok[2], ok[3]],
                "from the nearest vertex",
            ),
            (
                vec![
                    Endpoint::Position(DVec3::new(f64::NAN, 0.0, 0.0)),
                    ok[1],
                    ok[2],
                    ok[3],
                ],
                "is not finite",
            ),
            (
                vec![ok[0], ok[1], ok[2], ok[0]],
                "pairs 'f0' and 'f3': both use source vertex 0",
            ),
        ];
        for (src, want) in cases {
            let e = snap_feature_pairs(
                "p.json",
                &names(4),
                side(&s, &src, "source"),
                side(&s, &ok, "target"),
            )
            .unwrap_err();
            assert!(matches!(e, CvpError::Feature { .. }), "{e}");
            let msg = e.to_string();
            assert!(msg.starts_with("p.json: ") && msg.contains(want), "{msg}");
        }
        let three = &ok[..3];
        let e = snap_feature_pairs(
            "p.json",
            &names(3),
            side(&s, three, "source"),
            side(&s, three, "target"),
        )
        .unwrap_err();
        assert!(e.to_string().contains("3 pairs; at least 4"), "{e}");
        let mut dup = names(4);
        dup[2] = "f0".into();
        let e = snap_feature_pairs(
            "p.json",
            &dup,
            side(&s, &ok, "source"),
            side(&s, &ok, "target"),
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("pair 2: name 'f0' is used twice"),
            "{e}"
        );
    }
}
