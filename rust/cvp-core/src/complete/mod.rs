//! Automatic completion of a sparse feature set: pairs added where the paper's base domain
//! needs them, read off the source's skeleton and carried to the target by a dense first guess
//! of the correspondence ([`crate::register`]).
//!
//! An animator marks a few points (head, hands, elbows, knees, crotch); the path network then
//! has large base triangles whose patches can slide around a limb. The source's skeleton says
//! where more pairs belong, and the registration says where they land on the target:
//!
//! 1. **Limb tips**: beyond every deforming joint without deforming children (toes, finger
//!    tips, tail tip, ears): the vertex it dominates farthest along its bone.
//! 2. **Junctions**: where a joint with two or more deforming children branches (hips → legs,
//!    chest → arms and neck): for each child, the vertex of the child's *ring* nearest the
//!    branching joint: the armpit, the groin, the neck's root. A joint's ring is the surface
//!    around it: vertices dominated by it, its parent or its children, near the plane through
//!    it across the limb.
//! 3. **Bends**: at every joint inside a chain (one deforming child: knees, elbows, wrists,
//!    ankles, the spine): the front-most and back-most vertices of its ring, front being the
//!    character's facing made perpendicular to the bone (its up where the bone points forward).
//!
//! Candidates are taken in that order (then by joint index; front before back). One is skipped,
//! with its reason, when its source vertex is within `spacing` × the source's diagonal of a pair
//! already there (given or added), when the registration leaves it farther than `max_distance`
//! × the target's diagonal from the target surface, or when its target vertex is taken or
//! within `spacing` × the target's diagonal of one. Given pairs are never moved or dropped.
//! Every choice is a deterministic function of the inputs (ties to the lower vertex index).

use glam::DVec3;

use crate::error::{CvpError, Result};
use crate::io::features::FeaturePairs;
use crate::mesh::surface::PreparedSurface;
use crate::register::{register, Registration, RegistrationOptions};

mod skeleton;
pub use skeleton::{foot_joints, name_tokens, skeleton_frame};

/// The source's skeleton in the coordinates of its prepared surface.
#[derive(Debug, Clone)]
pub struct SourceSkeleton {
    pub names: Vec<String>,
    /// Parent joint of each joint, −1 for a root.
    pub parents: Vec<i32>,
    /// Bind position of each joint (same coordinates as the surface's `main_positions`).
    pub positions: Vec<DVec3>,
    /// Whether a joint has weight on some vertex.
    pub deforming: Vec<bool>,
    /// Per source main-surface vertex, its dominant joint (−1: none).
    pub dominant: Vec<i32>,
    /// The character's up and facing directions (unit, perpendicular).
    pub up: DVec3,
    pub facing: DVec3,
}

/// Tunables of the completion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CompletionOptions {
    /// Smallest distance between two pairs, relative to each mesh's bbox diagonal.
    pub spacing: f64,
    /// Largest distance of a registered source vertex from the target surface, relative to the
    /// target's diagonal, for it to be used.
    pub max_distance: f64,
    /// Bones shorter than this (relative to the source's diagonal) add no pair (fingers).
    pub min_bone: f64,
    pub tips: bool,
    pub junctions: bool,
    pub bends: bool,
}

impl Default for CompletionOptions {
    fn default() -> Self {
        CompletionOptions {
            spacing: 0.05,
            max_distance: 0.03,
            min_bone: 0.03,
            tips: true,
            junctions: true,
            bends: true,
        }
    }
}

/// Which rule proposed a pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AddedKind {
    Tip,
    Junction,
    BendFront,
    BendBack,
}

impl AddedKind {
    fn suffix(self) -> &'static str {
        match self {
            AddedKind::Tip => "tip",
            AddedKind::Junction => "junction",
            AddedKind::BendFront => "front",
            AddedKind::BendBack => "back",
        }
    }
}

/// A pair the completion proposed: taken (in [`Completion::added`]) or skipped.
#[derive(Debug, Clone, PartialEq)]
pub struct ProposedPair {
    pub name: String,
    pub kind: AddedKind,
    /// The joint the rule read it from.
    pub joint: u32,
    /// Source main-surface vertex.
    pub source: u32,
    /// Target main-surface vertex (u32::MAX when skipped before one was chosen).
    pub target: u32,
    /// Why it was added (`"limb tip beyond Foot.L"`) or why it was skipped.
    pub reason: String,
}

/// The completed feature set's new pairs, and the proposals that were skipped.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Completion {
    pub added: Vec<ProposedPair>,
    pub skipped: Vec<ProposedPair>,
}

struct Bones<'a> {
    sk: &'a SourceSkeleton,
    children: Vec<Vec<u32>>,
}

impl<'a> Bones<'a> {
    fn new(sk: &'a SourceSkeleton) -> Self {
        let mut children = vec![Vec::new(); sk.parents.len()];
        for (j, &p) in sk.parents.iter().enumerate() {
            if p >= 0 && sk.deforming[j] && sk.deforming[p as usize] {
                children[p as usize].push(j as u32);
            }
        }
        Bones { sk, children }
    }

    /// The deforming parent of `j`, when `j` deforms too.
    fn parent(&self, j: usize) -> Option<usize> {
        let p = self.sk.parents[j];
        (p >= 0 && self.sk.deforming[j] && self.sk.deforming[p as usize]).then_some(p as usize)
    }
}

/// The ring of joint `j` (parent `p`): main vertices dominated by `p`, `j` or a child of `j`,
/// within 0.2 × the bone length of the plane through `j` across the limb (its normal the mean
/// of the bone in and the bones out), and within 1.5 bone lengths of `j`. Returns the vertices
/// and the plane's normal.
fn ring(bones: &Bones<'_>, surf: &PreparedSurface, j: usize, p: usize) -> (Vec<u32>, DVec3) {
    let jp = &bones.sk.positions;
    let bone = jp[j] - jp[p];
    let len = bone.length();
    let mut axis = bone / len;
    let out: DVec3 = bones.children[j]
        .iter()
        .map(|&c| (jp[c as usize] - jp[j]).normalize_or_zero())
        .sum::<DVec3>();
    if !bones.children[j].is_empty() {
        let out = out / bones.children[j].len() as f64;
        if out.length() > 0.3 {
            axis = (axis + out.normalize()).normalize_or(axis);
        }
    }
    let mut region = vec![p as i32, j as i32];
    region.extend(bones.children[j].iter().map(|&c| c as i32));
    let verts = surf
        .main_positions
        .iter()
        .enumerate()
        .filter(|&(v, &x)| {
            region.contains(&bones.sk.dominant[v])
                && ((x - jp[j]).dot(axis)).abs() < 0.2 * len
                && x.distance(jp[j]) < 1.5 * len
        })
        .map(|(v, _)| v as u32)
        .collect();
    (verts, axis)
}

/// The vertex of `verts` maximizing `score` (ties: the lower index).
fn arg_max(verts: &[u32], score: impl Fn(u32) -> f64) -> Option<u32> {
    let mut best: Option<(f64, u32)> = None;
    for &v in verts {
        let s = score(v);
        if best.is_none_or(|(b, _)| s > b) {
            best = Some((s, v));
        }
    }
    best.map(|(_, v)| v)
}

/// Candidate pairs in the order they are considered: (kind, joint, source main vertex, reason).
fn proposals(
    sk: &SourceSkeleton,
    surf: &PreparedSurface,
    opts: &CompletionOptions,
) -> Vec<(AddedKind, u32, u32, String)> {
    let bones = Bones::new(sk);
    let diag = surf.main_bbox_diagonal();
    let jp = &sk.positions;
    let name = |j: usize| sk.names[j].as_str();
    let mut tips = Vec::new();
    let mut junctions = Vec::new();
    let mut bends = Vec::new();
    for j in 0..sk.parents.len() {
        let Some(p) = bones.parent(j) else { continue };
        let bone = jp[j] - jp[p];
        if bone.length() < opts.min_bone * diag {
            continue;
        }
        if opts.tips && bones.children[j].is_empty() {
            let dir = bone.normalize();
            let own: Vec<u32> = (0..surf.main_positions.len() as u32)
                .filter(|&v| sk.dominant[v as usize] == j as i32)
                .collect();
            if let Some(v) = arg_max(&own, |v| (surf.main_positions[v as usize] - jp[j]).dot(dir)) {
                tips.push((
                    AddedKind::Tip,
                    j as u32,
                    v,
                    format!("limb tip beyond {}", name(j)),
                ));
            }
        }
        if opts.junctions && bones.children[p].len() >= 2 {
            let (r, _) = ring(&bones, surf, j, p);
            if let Some(v) = arg_max(&r, |v| -surf.main_positions[v as usize].distance(jp[p])) {
                junctions.push((
                    AddedKind::Junction,
                    j as u32,
                    v,
                    format!("junction of {} with {}", name(j), name(p)),
                ));
            }
        }
        if opts.bends && bones.children[j].len() == 1 {
            let (r, axis) = ring(&bones, surf, j, p);
            let mut d1 = sk.facing - sk.facing.dot(axis) * axis;
            if d1.length() < 0.3 {
                d1 = sk.up - sk.up.dot(axis) * axis;
            }
            let d1 = d1.normalize_or_zero();
            if d1 == DVec3::ZERO {
                continue;
            }
            for (kind, sign, side) in [
                (AddedKind::BendFront, 1.0, "front"),
                (AddedKind::BendBack, -1.0, "back"),
            ] {
                let score = |v: u32| sign * (surf.main_positions[v as usize] - jp[j]).dot(d1);
                if let Some(v) = arg_max(&r, score) {
                    bends.push((
                        kind,
                        j as u32,
                        v,
                        format!("{side} of the bend at {}", name(j)),
                    ));
                }
            }
        }
    }
    tips.into_iter().chain(junctions).chain(bends).collect()
}

fn check_skeleton(sk: &SourceSkeleton, surf: &PreparedSurface) -> Result<()> {
    let n = sk.parents.len();
    if sk.names.len() != n || sk.positions.len() != n || sk.deforming.len() != n {
        return Err(CvpError::argument(
            "skeleton",
            format!(
                "{} names, {} parents, {} positions, {} deforming flags: one of each per joint",
                sk.names.len(),
                n,
                sk.positions.len(),
                sk.deforming.len()
            ),
        ));
    }
    if let Some(j) = sk.parents.iter().position(|&p| p >= n as i32 || p < -1) {
        return Err(CvpError::argument(
            "skeleton",
            format!("joint {j}'s parent {} is out of range", sk.parents[j]),
        ));
    }
    if sk.dominant.len() != surf.main_positions.len() {
        return Err(CvpError::argument(
            "skeleton",
            format!(
                "{} dominant joints for {} source main-surface vertices",
                sk.dominant.len(),
                surf.main_positions.len()
            ),
        ));
    }
    if let Some(v) = sk.dominant.iter().position(|&d| d >= n as i32 || d < -1) {
        return Err(CvpError::argument(
            "skeleton",
            format!(
                "vertex {v}'s dominant joint {} is out of range",
                sk.dominant[v]
            ),
        ));
    }
    if !(sk.up.is_finite() && sk.facing.is_finite()) || sk.positions.iter().any(|p| !p.is_finite())
    {
        return Err(CvpError::argument(
            "skeleton",
            "non-finite position or direction",
        ));
    }
    Ok(())
}

/// Completes the feature set `given_source[i]` ↔ `given_target[i]` (main-surface vertices,
/// named `given_names[i]`) of `source` and `target` from the source's skeleton `sk` and the
/// registration `reg` of `source` onto `target` (see the module docs for the rules).
///
/// Errors (`CvpError::Argument`): a skeleton whose arrays do not match each other or the
/// surface, a registration of another size, invalid options, given vertices out of range.
pub fn complete_features(
    source: &PreparedSurface,
    target: &PreparedSurface,
    sk: &SourceSkeleton,
    given: (&[u32], &[u32], &[String]),
    reg: &Registration,
    opts: &CompletionOptions,
) -> Result<Completion> {
    check_skeleton(sk, source)?;
    let (gs, gt, names) = given;
    if gs.len() != gt.len() || gs.len() != names.len() {
        return Err(CvpError::argument(
            "features",
            "one source vertex, target vertex and name per given pair",
        ));
    }
    if reg.positions.len() != source.main_positions.len() {
        return Err(CvpError::argument(
            "registration",
            format!(
                "{} registered vertices for {} source main-surface vertices",
                reg.positions.len(),
                source.main_positions.len()
            ),
        ));
    }
    for (k, v) in [
        ("spacing", opts.spacing),
        ("max_distance", opts.max_distance),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(CvpError::argument(
                k,
                format!("must be a finite non-negative number, not {v}"),
            ));
        }
    }
    let (ns, nt) = (source.main_positions.len(), target.main_positions.len());
    if let Some(i) = (0..gs.len()).find(|&i| gs[i] as usize >= ns || gt[i] as usize >= nt) {
        return Err(CvpError::argument(
            format!("feature '{}'", names[i]),
            "main-surface vertex out of range",
        ));
    }
    let (ds, dt) = (source.main_bbox_diagonal(), target.main_bbox_diagonal());
    let mut taken_s: Vec<u32> = gs.to_vec();
    let mut taken_t: Vec<u32> = gt.to_vec();
    let mut used_names: Vec<String> = names.to_vec();
    let mut out = Completion::default();
    for (kind, joint, v, why) in proposals(sk, source, opts) {
        let base = format!("{}.{}", sk.names[joint as usize], kind.suffix());
        let mut pair = ProposedPair {
            name: base.clone(),
            kind,
            joint,
            source: v,
            target: u32::MAX,
            reason: why,
        };
        let near = |taken: &[u32], pos: &[DVec3], x: DVec3, limit: f64| {
            taken.iter().any(|&t| pos[t as usize].distance(x) < limit)
        };
        let sx = source.main_positions[v as usize];
        if near(&taken_s, &source.main_positions, sx, opts.spacing * ds) {
            pair.reason = format!(
                "source vertex within {} of the diagonal of a pair",
                opts.spacing
            );
            out.skipped.push(pair);
            continue;
        }
        let (face, bary) = reg.closest[v as usize];
        let corners = target.main_faces[face as usize];
        let k = (0..3)
            .max_by(|&a, &b| bary[a].total_cmp(&bary[b]).then(b.cmp(&a)))
            .unwrap_or(0);
        let tv = corners[k];
        pair.target = tv;
        let on_target: DVec3 = (0..3)
            .map(|c| target.main_positions[corners[c] as usize] * bary[c])
            .sum();
        let miss = reg.positions[v as usize].distance(on_target);
        if miss > opts.max_distance * dt {
            pair.reason = format!(
                "the registration leaves it {:.3} of the diagonal from the target (more than {})",
                miss / dt,
                opts.max_distance
            );
            out.skipped.push(pair);
            continue;
        }
        let tx = target.main_positions[tv as usize];
        if taken_t.contains(&tv) || near(&taken_t, &target.main_positions, tx, opts.spacing * dt) {
            pair.reason = format!(
                "target vertex within {} of the diagonal of a pair",
                opts.spacing
            );
            out.skipped.push(pair);
            continue;
        }
        let mut name = base.clone();
        let mut n = 2;
        while used_names.contains(&name) {
            name = format!("{base}#{n}");
            n += 1;
        }
        pair.name = name.clone();
        used_names.push(name);
        taken_s.push(v);
        taken_t.push(tv);
        out.added.push(pair);
    }
    Ok(out)
}

impl Completion {
    /// `given` followed by the added pairs (raw vertices through the surfaces' main-vertex maps,
    /// snap distance 0): the feature set a transfer uses.
    pub fn extend(
        &self,
        given: &FeaturePairs,
        source: &PreparedSurface,
        target: &PreparedSurface,
    ) -> FeaturePairs {
        let mut out = given.clone();
        let raw = [source.raw_of_main_vertex(), target.raw_of_main_vertex()];
        for p in &self.added {
            out.names.push(p.name.clone());
            for (k, v) in [p.source, p.target].into_iter().enumerate() {
                out.raw_vertex[k].push(raw[k][v as usize]);
                out.main_vertex[k].push(v);
                out.snap_distance[k].push(0.0);
            }
        }
        out
    }
}

/// A feature set is taken for a mirror image when its least-squares affine fit has det < 0 *and*
/// the best mirrored similarity misses the pairs at least this many times less (RMS) than the
/// best proper one. On the test data: the Knight file 1.52, the Fox file with its l_/r_ targets
/// swapped 1.16; the sound files 0.67–0.86 (nearly coplanar sparse pairs can give det < 0 without
/// being mirrored, so the determinant alone is not enough).
pub const MIRROR_MARGIN: f64 = 1.1;

/// Whether pairs describe a mirror image of the source, and by how much.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MirrorCheck {
    pub mirrored: bool,
    /// RMS miss of the best proper similarity over that of the best mirrored one.
    pub ratio: f64,
}

/// Checks whether `source[i]` ↔ `target[i]` describe a mirror image ([`MIRROR_MARGIN`]). Such
/// pairs have one side's front/back or left/right swapped: no orientation-preserving map honours
/// them, and completing them would spread the mirror over every added pair.
pub fn mirror_check(source: &[DVec3], target: &[DVec3]) -> MirrorCheck {
    use crate::mesh::fit::{affine_fit, similarity_fit};
    let rms = |src: &[DVec3]| {
        let m = similarity_fit(src, target);
        let sum: f64 = src
            .iter()
            .zip(target)
            .map(|(&a, &b)| m.transform_point3(a).distance_squared(b))
            .sum();
        (sum / src.len().max(1) as f64).sqrt()
    };
    let reflected: Vec<DVec3> = source.iter().map(|p| DVec3::new(-p.x, p.y, p.z)).collect();
    let (proper, mirrored) = (rms(source), rms(&reflected));
    let ratio = if mirrored > 0.0 {
        proper / mirrored
    } else {
        1.0
    };
    let det = affine_fit(source, target).matrix3.determinant();
    MirrorCheck {
        mirrored: det < 0.0 && ratio >= MIRROR_MARGIN,
        ratio,
    }
}

/// The registration a completion runs: [`RegistrationOptions::default`] with one NICP step per
/// stage (8 steps instead of up to 24). The completion snaps its pairs to vertices at least 5 %
/// of the diagonal apart and the path guide needs the gross correspondence, so the default's
/// extra steps (measured on CesiumMan → SMPL: registered positions within 0.4 % mean, 1 % at the
/// 95th percentile of the default's) cost more than they give: 0.87 s → 0.32 s there.
pub fn completion_registration() -> RegistrationOptions {
    RegistrationOptions {
        steps_per_stage: 1,
        ..RegistrationOptions::default()
    }
}

/// [`register`]s `source` onto `target` through the given pairs (`reg_opts`), then
/// [`complete_features`] from that registration: what a transfer does first. Returns both (the
/// registration's positions guide the path network:
/// [`crate::cross::cross_parameterize_guided`]). Errors of either.
pub fn register_and_complete(
    source: &PreparedSurface,
    target: &PreparedSurface,
    sk: &SourceSkeleton,
    given: (&[u32], &[u32], &[String]),
    reg_opts: &RegistrationOptions,
    opts: &CompletionOptions,
) -> Result<(Registration, Completion)> {
    let reg = register(source, target, given.0, given.1, reg_opts)?;
    let c = complete_features(source, target, sk, given, &reg, opts)?;
    Ok((reg, c))
}

#[cfg(test)]
mod tests;
