//! Animation transfer (docs/method.md §6): the source's joints, binding weights and UVs given to the
//! target through a [`CrossMap`].
//!
//! The output skeleton lives under one *armature* frame: the similarity that best aligns the
//! source's features with the target's ([`similarity_fit`]). Inside it every joint takes its bind
//! position from the volume map and its bind orientation from the source's, turned by the joint's
//! rest-pose correction ([`rest_pose`]: the rotation taking the source bone's rest frame onto the
//! target's), so that the source's rotation keys, copied unchanged, give every bone the source's
//! world orientation at every key whatever pose the target was modelled in.

mod joints_inside;
pub mod rest_pose;
mod uv_seams;
mod weights;

pub use crate::mesh::fit::{similarity_fit, similarity_fit_weighted};
pub use rest_pose::{rest_corrections, CorrectionKind, RestCorrection, RestPoseInput};
pub use uv_seams::{split_uv_seams, uv_charts, SeamSplit};
pub use weights::{interpolate_weights, source_weights, top_k, SparseWeights};

use glam::{DMat3, DMat4, DVec2, DVec3};

use crate::cross::{CrossMap, SurfacePoints};
use crate::error::{CvpError, Result};
use crate::io::features::FeaturePairs;
use crate::io::Rig;
use crate::mesh::PreparedSurface;
use crate::volume::{surface_cage, Cage, SurfaceCage};

/// The rigged source as the transfer reads it: its raw (file-order) mesh in skin space, the
/// skinning, the skeleton's inverse bind matrices and its first UV set.
#[derive(Debug, Clone, Copy)]
pub struct TransferSource<'a> {
    pub positions: &'a [DVec3],
    pub faces: &'a [[u32; 3]],
    /// Up to 8 influences per vertex.
    pub joints: &'a [[u16; 8]],
    pub weights: &'a [[f32; 8]],
    /// Per joint: skin space → joint space at bind.
    pub inverse_bind_matrices: &'a [DMat4],
    /// Per joint its parent joint, `None` at roots.
    pub parents: &'a [Option<usize>],
    /// TEXCOORD_0 per vertex, or `None` when no part has UVs.
    pub uv0: Option<&'a [[f32; 2]]>,
    /// The surface the cross map was built on.
    pub surface: &'a PreparedSurface,
}

impl<'a> TransferSource<'a> {
    /// The view of a loaded rig (`inverse_bind_matrices` and `parents` collected from its
    /// skeleton by the caller, who owns them).
    pub fn from_rig(
        rig: &'a Rig,
        inverse_bind_matrices: &'a [DMat4],
        parents: &'a [Option<usize>],
        surface: &'a PreparedSurface,
    ) -> Self {
        TransferSource {
            parents,
            positions: &rig.positions,
            faces: &rig.faces,
            joints: &rig.joints,
            weights: &rig.weights,
            inverse_bind_matrices,
            uv0: rig
                .parts
                .iter()
                .any(|p| p.uv_sets > 0)
                .then_some(&rig.uvs[0][..]),
            surface,
        }
    }
}

/// Both directions of a surface map, on the raw vertices and raw faces (as a [`CrossMap`] holds
/// them).
#[derive(Debug, Clone, Copy)]
pub struct SurfaceMaps<'a> {
    /// Image of every target vertex on the source's faces.
    pub target_to_source: &'a SurfacePoints,
    /// Image of every source vertex on the target's faces.
    pub source_to_target: &'a SurfacePoints,
}

impl<'a> From<&'a CrossMap> for SurfaceMaps<'a> {
    fn from(c: &'a CrossMap) -> Self {
        SurfaceMaps {
            target_to_source: &c.target_to_source,
            source_to_target: &c.source_to_target,
        }
    }
}

/// The static target: its raw mesh (file order, file coordinates) and the surface the cross map
/// was built on.
#[derive(Debug, Clone, Copy)]
pub struct TransferTarget<'a> {
    pub positions: &'a [DVec3],
    pub faces: &'a [[u32; 3]],
    pub surface: &'a PreparedSurface,
}

/// Tunables of the transfer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TransferOptions {
    /// Influences kept per vertex: 4 (one JOINTS_0/WEIGHTS_0 set) or 8 (two sets).
    pub max_influences: usize,
    /// Turn each bind frame by its rest-pose correction ([`rest_pose`]); `false` keeps the
    /// source's bind orientations (right only for a target in the source's rest pose).
    pub rest_correction: bool,
}

impl Default for TransferOptions {
    fn default() -> Self {
        TransferOptions {
            max_influences: 4,
            rest_correction: true,
        }
    }
}

/// Everything a glTF writer needs for the transferred rig.
#[derive(Debug, Clone, PartialEq)]
pub struct TransferResult {
    /// Target space ← armature space (a similarity).
    pub armature: DMat4,
    /// Joint bind positions in target space, through the volume map.
    pub joints: Vec<DVec3>,
    /// Whether each mapped joint lies inside the target's closed main surface.
    pub joint_inside: Vec<bool>,
    /// Each mapped joint's distance to the target's closed main surface.
    pub joint_distance: Vec<f64>,
    /// Joints inside the source that the volume map put outside the target, moved inside
    /// (to their own depth in the source below the target's closest surface point), ascending.
    pub joints_moved_inside: Vec<u32>,
    /// Joint bind matrices in armature space: the source's bind rotation and scale turned by the
    /// rest-pose correction (`C_j · B_j`), at the mapped position.
    pub bind: Vec<DMat4>,
    /// Per joint, the rotation taking the source's rest frame onto the target's (armature
    /// frame), and how it was found.
    pub rest_correction: RestCorrection,
    /// `max_influences` joints and weights per target vertex, row-major (a seam copy takes its
    /// vertex's: see `vertex_of_output`).
    pub weight_joints: Vec<u16>,
    pub weights: Vec<f32>,
    pub max_influences: usize,
    /// Per output vertex (target vertices, then seam copies), its UV; `None` without source UVs.
    pub uv: Option<Vec<[f32; 2]>>,
    /// Output faces (the target's, with seam-straddling corners moved to copies).
    pub faces: Vec<[u32; 3]>,
    /// Per output vertex, the target vertex it copies (identity for the first N).
    pub vertex_of_output: Vec<u32>,
    /// Target vertices copied along UV seams.
    pub uv_seam_vertices_split: usize,
    /// Target vertices off the main surface (they took their nearest main vertex's weights).
    pub vertices_off_main_surface: usize,
}

/// Every input the transfer indexes is checked first, so a bad one is named instead of panicking.
fn check_lengths(
    source: &TransferSource<'_>,
    target: &TransferTarget<'_>,
    pairs: &FeaturePairs,
    cross: SurfaceMaps<'_>,
) -> Result<()> {
    let n = source.positions.len();
    let bad = |item: &str, got: usize, want: usize| {
        Err(CvpError::argument(
            format!("transfer: {item}"),
            format!("{got} entries, expected {want}"),
        ))
    };
    if source.joints.len() != n {
        return bad("source joints", source.joints.len(), n);
    }
    if source.weights.len() != n {
        return bad("source weights", source.weights.len(), n);
    }
    if source.parents.len() != source.inverse_bind_matrices.len() {
        return bad(
            "source joint parents",
            source.parents.len(),
            source.inverse_bind_matrices.len(),
        );
    }
    if let Some(uv) = source.uv0 {
        if uv.len() != n {
            return bad("source uv0", uv.len(), n);
        }
    }
    if cross.source_to_target.face.len() != n {
        return bad(
            "cross map source_to_target",
            cross.source_to_target.face.len(),
            n,
        );
    }
    if cross.target_to_source.face.len() != target.positions.len() {
        return bad(
            "cross map target_to_source",
            cross.target_to_source.face.len(),
            target.positions.len(),
        );
    }
    for (label, surf, n_raw) in [
        ("source", source.surface, n),
        ("target", target.surface, target.positions.len()),
    ] {
        if surf.raw_vertex_count != n_raw {
            return bad(
                &format!("{label} surface ({})", surf.name),
                surf.raw_vertex_count,
                n_raw,
            );
        }
    }
    let u = pairs.raw_vertex[0].len();
    if u < crate::io::features::MIN_PAIRS || pairs.raw_vertex[1].len() != u {
        return Err(CvpError::argument(
            "transfer: pairs",
            format!(
                "{u} source / {} target feature vertices; at least {} matching pairs are needed",
                pairs.raw_vertex[1].len(),
                crate::io::features::MIN_PAIRS
            ),
        ));
    }
    for (label, raw, count) in [
        ("source", &pairs.raw_vertex[0], n),
        ("target", &pairs.raw_vertex[1], target.positions.len()),
    ] {
        if let Some(v) = raw.iter().find(|&&v| v as usize >= count) {
            return Err(CvpError::argument(
                format!("transfer: {label} feature vertex {v}"),
                format!("is out of range ({count} vertices)"),
            ));
        }
    }
    if let Some(j) = source
        .inverse_bind_matrices
        .iter()
        .position(|m| !m.is_finite() || m.determinant().abs() < 1e-300)
    {
        return Err(CvpError::argument(
            format!("transfer: inverse bind matrix of joint {j}"),
            "is singular or not finite",
        ));
    }
    let joints = source.inverse_bind_matrices.len();
    if let Some((v, j)) = source.joints.iter().enumerate().find_map(|(v, js)| {
        js.iter()
            .zip(&source.weights[v])
            .find(|(&j, &w)| w != 0.0 && j as usize >= joints)
            .map(|(&j, _)| (v, j))
    }) {
        return Err(CvpError::argument(
            format!("transfer: source vertex {v}"),
            format!("joint {j} is out of range ({joints} joints)"),
        ));
    }
    Ok(())
}

/// Rounds of reweighting in [`robust_armature`].
pub const ARMATURE_ROUNDS: usize = 10;

/// The armature: starting from `init` (the feature pairs' similarity), the similarity that best
/// aligns the source's surface `from` with its images `to` where most of the body agrees on it,
/// by iteratively reweighted least squares (Cauchy weights 1 / (1 + (r / m)²), m the median
/// residual). On a target in another pose than the source's rest pose (arms down, head low) a fit
/// to all points is turned and shrunk by the limbs that moved (the knight's arms down: 3°, its
/// run: 52° and ×0.63); this one follows the part that did not, so the clips play upright and
/// at size. Where the two poses agree it stays near the plain fit.
pub fn robust_armature(init: DMat4, from: &[DVec3], to: &[DVec3]) -> DMat4 {
    let mut armature = init;
    if from.len() < 4 || from.len() != to.len() {
        return armature;
    }
    for _ in 0..ARMATURE_ROUNDS {
        let residual: Vec<f64> = from
            .iter()
            .zip(to)
            .map(|(x, y)| (armature.transform_point3(*x) - *y).length())
            .collect();
        let mut sorted = residual.clone();
        sorted.sort_by(f64::total_cmp);
        let median = sorted[sorted.len() / 2];
        if !(median > 0.0 && median.is_finite()) {
            break;
        }
        let weight: Vec<f64> = residual
            .iter()
            .map(|&r| 1.0 / (1.0 + (r / median).powi(2)))
            .collect();
        armature = similarity_fit_weighted(from, to, &weight);
    }
    armature
}

/// Images of `points`' positions on `onto`'s raw mesh.
fn image_positions(
    points: &SurfacePoints,
    positions: &[DVec3],
    faces: &[[u32; 3]],
) -> Vec<Option<DVec3>> {
    points
        .face
        .iter()
        .zip(&points.bary)
        .map(|(&f, b)| {
            (f >= 0).then(|| {
                let t = faces[f as usize];
                positions[t[0] as usize] * b[0]
                    + positions[t[1] as usize] * b[1]
                    + positions[t[2] as usize] * b[2]
            })
        })
        .collect()
}

/// The volume map's cage: the source's closed main surface, each main vertex going to its
/// surface-map image on the target.
fn cage_of(
    source: &TransferSource<'_>,
    target: &TransferTarget<'_>,
    maps: SurfaceMaps<'_>,
) -> Result<SurfaceCage> {
    let raw_images = image_positions(maps.source_to_target, target.positions, target.faces);
    let mut images = Vec::with_capacity(source.surface.main_positions.len());
    for (m, r) in source.surface.raw_of_main_vertex().into_iter().enumerate() {
        images.push(raw_images[r as usize].ok_or_else(|| {
            CvpError::mesh(
                &source.surface.name,
                format!("main vertex {m} (file vertex {r})"),
                "has no image on the target: the volume map needs every main vertex mapped",
            )
        })?);
    }
    surface_cage(source.surface, &images)
}

/// Gives the target the source's joints, weights and UVs through `maps` (a cross map built on
/// `source.surface` and `target.surface` with `pairs`: `(&cross_map).into()`).
///
/// Joints go through the volume map (3D mean value coordinates of the source's closed main
/// surface, [`Cage::map_points`]); weights and UVs through the target → source surface map, on
/// the source's raw faces (they live on the file's vertices). A target vertex off the main
/// surface takes its nearest main vertex's weights and a zero UV. Errors: lengths that do not
/// match, a joint index out of range, `max_influences` other than 4 or 8, and the volume map's
/// errors (a cage that is not closed and manifold).
///
/// ```
/// use cvp_core::cross::{cross_parameterize, CrossParamOptions};
/// use cvp_core::io::features::FeaturePairs;
/// use cvp_core::mesh::{MainComponent, PreparedSurface, TriMesh, DEFAULT_WELD_TOLERANCE};
/// use cvp_core::transfer::{transfer, TransferOptions, TransferSource, TransferTarget};
/// use glam::{DMat4, DVec3};
/// let positions = vec![DVec3::X, -DVec3::X, DVec3::Y, -DVec3::Y, DVec3::Z, -DVec3::Z];
/// let faces = vec![
///     [0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4],
///     [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5],
/// ];
/// let shifted: Vec<DVec3> = positions.iter().map(|&p| 2.0 * p + DVec3::Z).collect();
/// let prepare = |name: &str, p: &[DVec3]| {
///     let mesh = TriMesh::new(name, p.to_vec(), faces.clone())?;
///     PreparedSurface::new(&mesh, DEFAULT_WELD_TOLERANCE, MainComponent::LargestArea)
/// };
/// let (ss, ts) = (prepare("source", &positions)?, prepare("target", &shifted)?);
/// let features: Vec<u32> = (0..6).collect();
/// let names: Vec<String> = (0..6).map(|i| format!("f{i}")).collect();
/// let cross = cross_parameterize(&ss, &ts, &features, &features, &names, &CrossParamOptions::default())?;
/// // One joint at the centre, every vertex bound to it.
/// let (ibm, parents) = ([DMat4::IDENTITY], [None]);
/// let (joints, weights) = (vec![[0u16; 8]; 6], vec![[1.0f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]; 6]);
/// let source = TransferSource {
///     positions: &positions, faces: &faces, joints: &joints, weights: &weights,
///     inverse_bind_matrices: &ibm, parents: &parents, uv0: None, surface: &ss,
/// };
/// let target = TransferTarget { positions: &shifted, faces: &faces, surface: &ts };
/// let pairs = FeaturePairs { names, raw_vertex: [features.clone(), features.clone()], ..Default::default() };
/// let r = transfer(&source, &target, &pairs, (&cross).into(), &TransferOptions::default())?;
/// // The joint lands at the centre of the moved, scaled copy, inside it.
/// assert!(r.joints[0].distance(DVec3::Z) < 1e-9 && r.joint_inside[0]);
/// assert_eq!(&r.weights[..4], &[1.0, 0.0, 0.0, 0.0]);
/// # Ok::<(), cvp_core::CvpError>(())
/// ```
pub fn transfer(
    source: &TransferSource<'_>,
    target: &TransferTarget<'_>,
    pairs: &FeaturePairs,
    maps: SurfaceMaps<'_>,
    opts: &TransferOptions,
) -> Result<TransferResult> {
    if opts.max_influences != 4 && opts.max_influences != 8 {
        return Err(CvpError::argument(
            "max_influences",
            format!("must be 4 or 8, not {}", opts.max_influences),
        ));
    }
    check_lengths(source, target, pairs, maps)?;
    let bind_src: Vec<DMat4> = source
        .inverse_bind_matrices
        .iter()
        .map(|m| m.inverse())
        .collect();
    let bind_positions: Vec<DVec3> = bind_src.iter().map(|m| m.w_axis.truncate()).collect();

    let sc = cage_of(source, target, maps)?;
    let (tv, tf) = target.surface.closed_main()?;
    let cage = Cage::new(&source.surface.name, &sc.vertices, &sc.faces)?;
    let mut vm = cage.map_points(&sc.images, &bind_positions, &tv, &tf)?;

    let feats =
        |pos: &[DVec3], raw: &[u32]| raw.iter().map(|&v| pos[v as usize]).collect::<Vec<_>>();
    let by_features = similarity_fit(
        &feats(source.positions, &pairs.raw_vertex[0]),
        &feats(target.positions, &pairs.raw_vertex[1]),
    );
    let armature = if opts.rest_correction {
        robust_armature(by_features, &sc.vertices, &sc.images)
    } else {
        by_features
    };
    let (sv, sf) = source.surface.closed_main()?;
    let joints_moved_inside = joints_inside::keep_joints_inside(
        (&sv, &sf),
        (&tv, &tf),
        &bind_positions,
        armature.x_axis.truncate().length(),
        &mut vm.positions,
        &mut vm.inside,
        &mut vm.distance,
    )?;
    let inv_arm = armature.inverse();
    let target_joints: Vec<DVec3> = vm
        .positions
        .iter()
        .map(|&p| inv_arm.transform_point3(p))
        .collect();
    let dense = source_weights(source.joints, source.weights);
    let rest_correction = if opts.rest_correction {
        let images: Vec<Option<DVec3>> =
            image_positions(maps.source_to_target, target.positions, target.faces)
                .into_iter()
                .map(|p| p.map(|p| inv_arm.transform_point3(p)))
                .collect();
        rest_corrections(&RestPoseInput {
            parents: source.parents,
            source_joints: &bind_positions,
            target_joints: &target_joints,
            points: source.positions,
            images: &images,
            weights: &dense,
        })?
    } else {
        RestCorrection::identity(bind_src.len())
    };
    let bind = bind_src
        .iter()
        .zip(&target_joints)
        .zip(&rest_correction.rotation)
        .map(|((m, &p), &c)| {
            let linear = DMat3::from_quat(c) * DMat3::from_mat4(*m);
            DMat4::from_mat3_translation(linear, p)
        })
        .collect();

    let t2s = maps.target_to_source;
    let (target_weights, off_main) =
        interpolate_weights(&dense, source.faces, t2s, target.positions);
    let (weight_joints, weights) = top_k(&target_weights, opts.max_influences);

    let n = target.positions.len();
    let (uv, faces, vertex_of_output, seams) = match source.uv0 {
        None => (None, target.faces.to_vec(), (0..n as u32).collect(), 0),
        Some(uv0) => {
            let as_f64 = |t: [f32; 2]| DVec2::new(t[0] as f64, t[1] as f64);
            let interpolated: Vec<DVec2> = t2s
                .face
                .iter()
                .zip(&t2s.bary)
                .map(|(&f, b)| {
                    if f < 0 {
                        return DVec2::ZERO;
                    }
                    let t = source.faces[f as usize];
                    as_f64(uv0[t[0] as usize]) * b[0]
                        + as_f64(uv0[t[1] as usize]) * b[1]
                        + as_f64(uv0[t[2] as usize]) * b[2]
                })
                .collect();
            let s = split_uv_seams(
                target.faces,
                t2s,
                source.positions,
                source.faces,
                uv0,
                interpolated,
            );
            let uv = s.uv.iter().map(|p| [p.x as f32, p.y as f32]).collect();
            (Some(uv), s.faces, s.vertex_of_output, s.copies)
        }
    };
    Ok(TransferResult {
        armature,
        joints: vm.positions,
        joint_inside: vm.inside,
        joint_distance: vm.distance,
        joints_moved_inside,
        bind,
        rest_correction,
        weight_joints,
        weights,
        max_influences: opts.max_influences,
        uv,
        faces,
        vertex_of_output,
        uv_seam_vertices_split: seams,
        vertices_off_main_surface: off_main,
    })
}
