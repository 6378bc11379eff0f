//! Rest-pose correction (docs/method.md §6.1): per joint, the rotation `C_j` taking the source
//! bone's rest frame to the target's, read off the maps, so that a target modelled in another pose
//! than the source's rest pose (an A-pose under a T-posed rig, arms down, head low) moves like the
//! source instead of adding the pose difference to every frame.
//!
//! Everything here is in the *armature frame* (the source's skin space; the target mapped back by
//! the inverse of the armature similarity). A joint's *ring* is the set of source vertices it
//! drives by more than [`RING_MIN_WEIGHT`], against their surface-map images. A joint's correction
//! is found, in this order:
//!
//! 1. **One deforming child** ([`CorrectionKind::Bone`]): the minimal swing taking the parent's
//!    corrected bone direction onto the mapped one, so every bone points where the source's does
//!    at every key, then the twist about that direction that best turns the ring (each set about
//!    its own centroid, projected onto the plane normal to the bone) onto its image. Without a
//!    usable ring (none, or all on the bone's axis) the twist is the parent's
//!    ([`CorrectionKind::BoneNoRing`]).
//! 2. **No or several deforming children** ([`CorrectionKind::Ring`]): the best rotation (Kabsch)
//!    of the ring (about its centroids) and the child bones' directions, each set normalized to
//!    equal weight: a head, a hand without fingers, a pelvis with its legs and spine.
//! 3. **Nothing to read** ([`CorrectionKind::Parent`]): the parent's correction (identity at the
//!    roots): leaf bones, IK targets and helper bones that drive no vertex.
//!
//! A "deforming child" is a child whose subtree drives some vertex and which lies away from the
//! joint (zero-length bones give no direction). Where the two rest poses agree every correction is
//! the identity up to the maps' noise. Exact bone directions make a chain's joints follow the
//! source's (a foot placed by its own keys stays at the shin's end); the price is that a bone's
//! direction is only as good as the volume map's joints, which on a strongly posed target are off
//! by 1–2 % of the diagonal at short bones (`refine_pose` maps such a target again in one pose).

use glam::{DQuat, DVec3};

use crate::error::{CvpError, Result};
use crate::mesh::fit::rotation_fit_weighted_spread;

/// A ring vertex counts with weight `((w − RING_MIN_WEIGHT) / (1 − RING_MIN_WEIGHT))²` for its
/// weight `w` on the joint: vertices the joint drives alone count fully, those it shares half or
/// less with other joints not at all (they move with a blend of rotations).
pub const RING_MIN_WEIGHT: f64 = 0.5;

/// A ring gives a rotation only where its second principal spread is at least this share of its
/// first (a ring on one line says nothing about the turn about that line).
pub const RING_MIN_SPREAD: f64 = 1e-3;

/// A twist is read off the ring only where the ring's spread about the bone axis is at least this
/// share of its spread overall (rings all on the axis say nothing about twist).
pub const TWIST_MIN_SPREAD: f64 = 0.01;

/// How one joint's correction was found (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CorrectionKind {
    /// Swing onto the one deforming child's mapped direction, twist from the ring.
    Bone,
    /// Swing onto the child's mapped direction, twist from the parent (no usable ring).
    BoneNoRing,
    /// Best rotation of the ring and the child directions.
    Ring,
    /// The parent's correction (identity at a root): nothing to read off the maps.
    Parent,
}

impl CorrectionKind {
    /// The name the façade reports.
    pub fn name(self) -> &'static str {
        match self {
            CorrectionKind::Bone => "bone",
            CorrectionKind::BoneNoRing => "bone_no_ring",
            CorrectionKind::Ring => "ring",
            CorrectionKind::Parent => "parent",
        }
    }
}

/// Per joint, its rest-pose correction: `rotation[j]` takes the source's rest frame of joint `j`
/// onto the target's (armature frame), found by `kind[j]` from `ring_vertices[j]` vertices.
#[derive(Debug, Clone, PartialEq)]
pub struct RestCorrection {
    pub rotation: Vec<DQuat>,
    pub kind: Vec<CorrectionKind>,
    pub ring_vertices: Vec<usize>,
}

impl RestCorrection {
    /// Identity for every joint (what `TransferOptions::rest_correction = false` gives).
    pub fn identity(joints: usize) -> Self {
        RestCorrection {
            rotation: vec![DQuat::IDENTITY; joints],
            kind: vec![CorrectionKind::Parent; joints],
            ring_vertices: vec![0; joints],
        }
    }

    /// Each correction's angle in degrees.
    pub fn angles_degrees(&self) -> Vec<f64> {
        self.rotation
            .iter()
            .map(|q| 2.0 * q.xyz().length().min(1.0).asin().to_degrees())
            .collect()
    }
}

/// The skeleton and surface the corrections are read from, all in the armature frame.
#[derive(Debug, Clone, Copy)]
pub struct RestPoseInput<'a> {
    /// Per joint its parent, `None` at roots (any order; no cycles).
    pub parents: &'a [Option<usize>],
    /// Source joint bind positions.
    pub source_joints: &'a [DVec3],
    /// Mapped (target) joint positions.
    pub target_joints: &'a [DVec3],
    /// Source surface points (raw vertices).
    pub points: &'a [DVec3],
    /// Each point's image on the target, `None` where it has none.
    pub images: &'a [Option<DVec3>],
    /// Each point's influences as (joint, weight), weights summing to 1.
    pub weights: &'a [super::SparseWeights],
}

/// Joints parents-first; an error names a joint on a cycle or a parent out of range.
fn parents_first(parents: &[Option<usize>]) -> Result<Vec<usize>> {
    let n = parents.len();
    let mut depth: Vec<Option<usize>> = vec![None; n];
    for start in 0..n {
        let mut chain = Vec::new();
        let mut j = start;
        loop {
            if depth[j].is_some() {
                break;
            }
            if chain.len() > n {
                return Err(CvpError::argument(
                    format!("rest correction: joint {start}"),
                    "its parents form a cycle",
                ));
            }
            chain.push(j);
            match parents[j] {
                None => break,
                Some(p) if p >= n => {
                    return Err(CvpError::argument(
                        format!("rest correction: joint {j}"),
                        format!("parent {p} is out of range ({n} joints)"),
                    ))
                }
                Some(p) => j = p,
            }
        }
        for &k in chain.iter().rev() {
            if depth[k].is_none() {
                depth[k] = Some(parents[k].map_or(0, |p| depth[p].unwrap_or(0) + 1));
            }
        }
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by_key(|&j| (depth[j].unwrap_or(0), j));
    Ok(order)
}

/// A joint's ring about its own weighted centroids: (source offsets, image offsets, weights), or
/// `None` for fewer than three points.
fn centred_ring(
    input: &RestPoseInput<'_>,
    ring: &[(usize, f64)],
) -> Option<(Vec<DVec3>, Vec<DVec3>, Vec<f64>)> {
    let total: f64 = ring.iter().map(|e| e.1).sum();
    if ring.len() < 3 || total <= 0.0 {
        return None;
    }
    let image = |i: usize| input.images[i].unwrap_or(DVec3::ZERO);
    let cs = ring
        .iter()
        .map(|&(i, w)| input.points[i] * w)
        .sum::<DVec3>()
        / total;
    let ct = ring.iter().map(|&(i, w)| image(i) * w).sum::<DVec3>() / total;
    Some((
        ring.iter().map(|&(i, _)| input.points[i] - cs).collect(),
        ring.iter().map(|&(i, _)| image(i) - ct).collect(),
        ring.iter().map(|e| e.1).collect(),
    ))
}

/// The rotation about unit `axis` that best turns the `from` offsets onto the `to` offsets
/// (weighted, both projected onto the plane normal to `axis`), or `None` where their spread about
/// the axis is below [`TWIST_MIN_SPREAD`] of their spread overall.
fn best_twist(axis: DVec3, from: &[DVec3], to: &[DVec3], weight: &[f64]) -> Option<DQuat> {
    let (mut c, mut s, mut spread, mut total) = (0.0, 0.0, 0.0, 0.0);
    for ((a, b), &w) in from.iter().zip(to).zip(weight) {
        let pa = *a - axis * a.dot(axis);
        let pb = *b - axis * b.dot(axis);
        c += w * pa.dot(pb);
        s += w * pa.cross(pb).dot(axis);
        spread += w * pa.length() * pb.length();
        total += w * a.length() * b.length();
    }
    (total > 0.0 && spread > TWIST_MIN_SPREAD * total && (c != 0.0 || s != 0.0))
        .then(|| DQuat::from_axis_angle(axis, s.atan2(c)))
}

/// Every joint's rest-pose correction (see the module docs). Errors: inputs of unequal lengths,
/// a parent out of range or a cycle. Never NaN: degenerate rings and zero-length bones fall back
/// as described, and the kinds say where.
pub fn rest_corrections(input: &RestPoseInput<'_>) -> Result<RestCorrection> {
    let n = input.parents.len();
    let bad = |item: &str, got: usize, want: usize| {
        Err(CvpError::argument(
            format!("rest correction: {item}"),
            format!("{got} entries, expected {want}"),
        ))
    };
    if input.source_joints.len() != n {
        return bad("source joints", input.source_joints.len(), n);
    }
    if input.target_joints.len() != n {
        return bad("target joints", input.target_joints.len(), n);
    }
    if input.images.len() != input.points.len() {
        return bad("images", input.images.len(), input.points.len());
    }
    if input.weights.len() != input.points.len() {
        return bad("weights", input.weights.len(), input.points.len());
    }
    let order = parents_first(input.parents)?;

    // Rings: per joint, (point index, ring weight).
    let mut rings: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
    let mut drives = vec![false; n];
    for (i, ws) in input.weights.iter().enumerate() {
        for &(j, w) in ws {
            let j = j as usize;
            if j >= n || w <= 0.0 {
                continue;
            }
            drives[j] = true;
            if w > RING_MIN_WEIGHT && input.images[i].is_some() {
                let r = (w - RING_MIN_WEIGHT) / (1.0 - RING_MIN_WEIGHT);
                rings[j].push((i, r * r));
            }
        }
    }
    // A subtree deforms when any joint in it drives a vertex (children before parents).
    let mut deforms = drives;
    for &j in order.iter().rev() {
        if let Some(p) = input.parents[j] {
            deforms[p] |= deforms[j];
        }
    }
    let extent = {
        let (lo, hi) = input
            .source_joints
            .iter()
            .chain(input.points)
            .fold((DVec3::INFINITY, DVec3::NEG_INFINITY), |(lo, hi), p| {
                (lo.min(*p), hi.max(*p))
            });
        if lo.x.is_finite() {
            (hi - lo).length()
        } else {
            1.0
        }
    };
    let min_length = 1e-9 * extent.max(f64::MIN_POSITIVE);
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (j, &parent) in input.parents.iter().enumerate() {
        if let Some(p) = parent {
            let ls = (input.source_joints[j] - input.source_joints[p]).length();
            let lt = (input.target_joints[j] - input.target_joints[p]).length();
            if deforms[j] && ls > min_length && lt > min_length {
                children[p].push(j);
            }
        }
    }

    let mut out = RestCorrection::identity(n);
    for &j in &order {
        let base = input.parents[j].map_or(DQuat::IDENTITY, |p| out.rotation[p]);
        let (sj, tj) = (input.source_joints[j], input.target_joints[j]);
        let ring = centred_ring(input, &rings[j]);
        out.ring_vertices[j] = rings[j].len();
        let (rotation, kind) = if let [c] = children[j][..] {
            let ds = (input.source_joints[c] - sj).normalize();
            let dt = (input.target_joints[c] - tj).normalize();
            let swung = DQuat::from_rotation_arc((base * ds).normalize(), dt) * base;
            let twist = ring.and_then(|(from, to, w)| {
                let turned: Vec<DVec3> = from.iter().map(|a| swung * *a).collect();
                best_twist(dt, &turned, &to, &w)
            });
            match twist {
                Some(twist) => (twist * swung, CorrectionKind::Bone),
                None => (swung, CorrectionKind::BoneNoRing),
            }
        } else {
            let (mut f, mut t, mut w) = (Vec::new(), Vec::new(), Vec::new());
            if let Some((from, to, weight)) = ring {
                let mass: f64 = from
                    .iter()
                    .zip(&to)
                    .zip(&weight)
                    .map(|((a, b), &x)| x * a.length() * b.length())
                    .sum();
                if mass > 0.0 {
                    w.extend(weight.iter().map(|x| x / mass));
                    f.extend(from);
                    t.extend(to);
                }
            }
            for &c in &children[j] {
                let (a, b) = (input.source_joints[c] - sj, input.target_joints[c] - tj);
                f.push(a);
                t.push(b);
                w.push(1.0 / (children[j].len() as f64 * a.length() * b.length()));
            }
            match rotation_fit_weighted_spread(&f, &t, &w, RING_MIN_SPREAD) {
                Some(r) => (DQuat::from_mat3(&r), CorrectionKind::Ring),
                None => (base, CorrectionKind::Parent),
            }
        };
        let rotation = if rotation.is_finite() {
            rotation.normalize()
        } else {
            base
        };
        // One sign per rotation (w ≥ 0), so equal rotations give equal bytes.
        out.rotation[j] = if rotation.w < 0.0 {
            -rotation
        } else {
            rotation
        };
        out.kind[j] = kind;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transfer::SparseWeights;

    /// A chain of three joints along +x (0 at the origin, 1 at x = 1, 2 at x = 2), each driving a
    /// hard-weighted ring of points around its segment (joint 2 the segment beyond it).
    fn chain() -> (
        Vec<Option<usize>>,
        Vec<DVec3>,
        Vec<DVec3>,
        Vec<SparseWeights>,
    ) {
        let parents = vec![None, Some(0), Some(1)];
        let joints = vec![DVec3::ZERO, DVec3::X, 2.0 * DVec3::X];
        let (mut points, mut weights) = (Vec::new(), Vec::new());
        for j in 0..3u16 {
            for k in 0..8 {
                let a = k as f64 * std::f64::consts::TAU / 8.0;
                let x = j as f64 + 0.1 + 0.1 * k as f64;
                points.push(DVec3::new(x, 0.2 * a.cos(), 0.3 * a.sin()));
                weights.push(vec![(j, 1.0)]);
            }
        }
        (parents, joints, points, weights)
    }

    /// The angle between two rotations, accurate near zero (unlike `acos` of a dot product).
    fn gap(a: DQuat, b: DQuat) -> f64 {
        2.0 * (a.conjugate() * b).xyz().length().min(1.0).asin()
    }

    fn run(
        parents: &[Option<usize>],
        sj: &[DVec3],
        tj: &[DVec3],
        points: &[DVec3],
        images: &[DVec3],
        weights: &[SparseWeights],
    ) -> RestCorrection {
        let images: Vec<Option<DVec3>> = images.iter().copied().map(Some).collect();
        rest_corrections(&RestPoseInput {
            parents,
            source_joints: sj,
            target_joints: tj,
            points,
            images: &images,
            weights,
        })
        .unwrap()
    }

    #[test]
    fn one_posed_bone_gives_exactly_its_rotation_with_twist() {
        let (parents, sj, points, weights) = chain();
        // Bone 1 (and its child) turned about joint 1 by a rotation with swing and twist.
        let r = DQuat::from_euler(glam::EulerRot::XYZ, 0.7, -0.4, 1.1);
        let pivot = sj[1];
        let about = |p: DVec3| pivot + r * (p - pivot);
        let tj: Vec<DVec3> = sj
            .iter()
            .enumerate()
            .map(|(j, &p)| if j == 0 { p } else { about(p) })
            .collect();
        let images: Vec<DVec3> = points
            .iter()
            .zip(&weights)
            .map(|(&p, w)| if w[0].0 == 0 { p } else { about(p) })
            .collect();
        let c = run(&parents, &sj, &tj, &points, &images, &weights);
        assert!(gap(c.rotation[0], DQuat::IDENTITY) < 1e-9);
        for j in [1, 2] {
            assert!(
                gap(c.rotation[j], r) < 1e-9,
                "joint {j}: {:?} vs {r:?}",
                c.rotation[j]
            );
        }
        assert_eq!(
            c.kind,
            [
                CorrectionKind::Bone,
                CorrectionKind::Bone,
                CorrectionKind::Ring
            ]
        );
    }

    #[test]
    fn an_unposed_copy_gives_identity_and_a_similarity_is_invisible() {
        let (parents, sj, points, weights) = chain();
        let c = run(&parents, &sj, &sj, &points, &points, &weights);
        assert!(c.angles_degrees().iter().all(|&a| a < 1e-6), "{c:?}");
        // Scaled and moved (the armature frame removes rotation, not size): still identity.
        let m = |p: &DVec3| 1.7 * *p + DVec3::new(0.3, -2.0, 5.0);
        let tj: Vec<DVec3> = sj.iter().map(m).collect();
        let im: Vec<DVec3> = points.iter().map(m).collect();
        let c = run(&parents, &sj, &tj, &points, &im, &weights);
        assert!(c.angles_degrees().iter().all(|&a| a < 1e-6), "{c:?}");
    }

    #[test]
    fn degenerate_rings_and_zero_length_bones_fall_back_without_nan() {
        // Joint 3 sits on joint 2 (zero length) and drives nothing; joint 1 drives nothing either;
        // joint 2's ring is a line on its axis.
        let parents = vec![None, Some(0), Some(1), Some(2)];
        let sj = vec![DVec3::ZERO, DVec3::X, 2.0 * DVec3::X, 2.0 * DVec3::X];
        let points: Vec<DVec3> = (0..5)
            .map(|k| DVec3::new(2.1 + 0.1 * k as f64, 0.0, 0.0))
            .collect();
        let weights: Vec<SparseWeights> = vec![vec![(2, 1.0)]; 5];
        let r = DQuat::from_rotation_z(0.5);
        let tj: Vec<DVec3> = sj.iter().map(|&p| r * p).collect();
        let im: Vec<DVec3> = points.iter().map(|&p| r * p).collect();
        let c = run(&parents, &sj, &tj, &points, &im, &weights);
        assert!(c.rotation.iter().all(|q| q.is_finite()));
        // Joints 0 and 1 swing onto their (turned) bones; 2 has only a collinear ring: parent's.
        assert_eq!(
            c.kind,
            [
                CorrectionKind::BoneNoRing,
                CorrectionKind::BoneNoRing,
                CorrectionKind::Parent,
                CorrectionKind::Parent
            ]
        );
        for q in &c.rotation {
            assert!(gap(*q, r) < 1e-9, "{q:?}");
        }
    }

    #[test]
    fn cycles_and_bad_parents_are_named() {
        let sj = vec![DVec3::ZERO; 2];
        let input = |parents: &'static [Option<usize>]| {
            rest_corrections(&RestPoseInput {
                parents,
                source_joints: &sj,
                target_joints: &sj,
                points: &[],
                images: &[],
                weights: &[],
            })
        };
        let e = input(&[Some(1), Some(0)]).unwrap_err().to_string();
        assert!(e.contains("cycle"), "{e}");
        let e = input(&[None, Some(7)]).unwrap_err().to_string();
        assert!(e.contains("parent 7 is out of range"), "{e}");
    }
}
