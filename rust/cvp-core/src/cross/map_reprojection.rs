//! The last stage of the cross-parameterization: reprojection of the composed map, then the
//! other direction as its inverse.
//!
//! The map composed through the base domain is consistent but carries the discretization noise
//! of both path networks. The target → source direction is reprojected (see
//! [`crate::cross::reproject::reproject_map`]: a smoothed alignment, then local closest points); the source →
//! target direction is then recomputed as the inverse of the reprojected map (each source vertex
//! located on the target laid onto the source), so both directions agree.

use glam::DVec3;

use crate::cross::reproject::{local_closest_points, reproject_map};
use crate::cross::SurfacePoints;
use crate::error::Result;
use crate::mesh::PreparedSurface;

/// Tunables of the reprojection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReprojectionOptions {
    /// Rounds of reprojection (0 turns the stage off: the composed maps are returned as they are).
    pub rounds: usize,
    /// Low-pass steps applied to the displacement field in each round.
    pub lowpass_steps: usize,
    /// How far (× the source's bbox diagonal) an image may move from where it was.
    pub radius: f64,
}

impl Default for ReprojectionOptions {
    fn default() -> Self {
        ReprojectionOptions {
            rounds: 6,
            lowpass_steps: 5,
            radius: 0.03,
        }
    }
}

/// What the reprojection of the target → source map did (distances × the source's diagonal).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ReprojectionStats {
    pub rounds: usize,
    pub lowpass_steps: usize,
    pub radius: f64,
    pub moved_mean: f64,
    pub moved_max: f64,
    pub last_round_move_max: f64,
}

/// What the inversion for the source → target map did (distances × the target's diagonal).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct InversionStats {
    /// Source vertices that took the inverse image.
    pub inverted: usize,
    /// Source vertices that kept their composed image (features, and vertices over a fold or a
    /// gap of the laid-down target).
    pub kept: usize,
    pub moved_mean: f64,
    pub moved_max: f64,
}

/// The stage's statistics; `None` where a direction was left as composed (stage off, or a
/// vertex without an image).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MapReprojectionStats {
    pub target_to_source: Option<ReprojectionStats>,
    pub source_to_target: Option<InversionStats>,
}

/// Images of a surface's main vertices, on the other surface's main faces.
struct MainImages {
    face: Vec<u32>,
    bary: Vec<[f64; 3]>,
}

/// Reads raw-vertex images (`points`, on `onto`'s raw faces) at `frm`'s main vertices; `None`
/// when one of them has no image.
fn main_images(
    frm: &PreparedSurface,
    onto: &PreparedSurface,
    points: &SurfacePoints,
) -> Option<MainImages> {
    let raw = frm.raw_of_main_vertex();
    let mut face = Vec::with_capacity(raw.len());
    let mut bary = Vec::with_capacity(raw.len());
    for &r in &raw {
        let f = points.face[r as usize];
        if f < 0 {
            return None;
        }
        face.push(onto.main_face_of_raw[f as usize] as u32);
        bary.push(points.bary[r as usize]);
    }
    Some(MainImages { face, bary })
}

/// Writes main-vertex images back onto `frm`'s raw vertices (raw faces of `onto`); vertices
/// off the main surface keep what `old` had.
fn on_raw_vertices(
    frm: &PreparedSurface,
    onto: &PreparedSurface,
    images: &MainImages,
    old: &SurfacePoints,
) -> SurfacePoints {
    let mut out = old.clone();
    for (r, m) in frm.main_vertex_of_raw().into_iter().enumerate() {
        if m >= 0 {
            let m = m as usize;
            out.face[r] = onto.raw_face_of_main_face[images.face[m] as usize] as i64;
            out.bary[r] = images.bary[m];
        }
    }
    out
}

/// Σ_k bary[k] · corners[k], summed in corner order.
fn interpolate(corners: [DVec3; 3], bary: [f64; 3]) -> DVec3 {
    corners[0] * bary[0] + corners[1] * bary[1] + corners[2] * bary[2]
}

fn point_on(positions: &[DVec3], faces: &[[u32; 3]], face: u32, bary: [f64; 3]) -> DVec3 {
    let t = faces[face as usize];
    interpolate(t.map(|v| positions[v as usize]), bary)
}

fn mean_max(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut sum, mut max, mut n) = (0.0, 0.0f64, 0usize);
    for v in values {
        sum += v;
        max = max.max(v);
        n += 1;
    }
    (if n > 0 { sum / n as f64 } else { 0.0 }, max)
}

/// Reprojects `target_to_source`, then replaces `source_to_target` by its inverse.
///
/// `source_features` / `target_features` are main-surface vertices; their images stay exact.
/// Returns the two maps (on raw vertices and raw faces, as the composition gave them) and what
/// was done. A direction in which some main vertex has no image is returned unchanged.
pub fn reproject_cross_map(
    source: &PreparedSurface,
    target: &PreparedSurface,
    source_features: &[u32],
    target_features: &[u32],
    target_to_source: &SurfacePoints,
    source_to_target: &SurfacePoints,
    opts: &ReprojectionOptions,
) -> Result<(SurfacePoints, SurfacePoints, MapReprojectionStats)> {
    let mut stats = MapReprojectionStats::default();
    let Some(start) = main_images(target, source, target_to_source).filter(|_| opts.rounds > 0)
    else {
        return Ok((target_to_source.clone(), source_to_target.clone(), stats));
    };
    let diag_s = source.main_bbox_diagonal();
    let mut fixed = vec![false; target.main_positions.len()];
    for &f in target_features {
        fixed[f as usize] = true;
    }
    let refined = reproject_map(
        &target.main_positions,
        &target.main_faces,
        &source.main_positions,
        &source.main_faces,
        &start.face,
        &start.bary,
        &fixed,
        opts.rounds,
        opts.lowpass_steps,
        opts.radius * diag_s,
    )?;
    let on_source =
        |f: u32, b: [f64; 3]| point_on(&source.main_positions, &source.main_faces, f, b);
    let (moved_mean, moved_max) = mean_max((0..start.face.len()).map(|m| {
        on_source(refined.face[m], refined.bary[m])
            .distance(on_source(start.face[m], start.bary[m]))
            / diag_s
    }));
    stats.target_to_source = Some(ReprojectionStats {
        rounds: opts.rounds,
        lowpass_steps: opts.lowpass_steps,
        radius: opts.radius,
        moved_mean,
        moved_max,
        last_round_move_max: refined.round_max_move.last().copied().unwrap_or(0.0) / diag_s,
    });
    let fwd = MainImages {
        face: refined.face,
        bary: refined.bary,
    };
    let t2s = on_raw_vertices(target, source, &fwd, target_to_source);
    let (s2t, inv) = invert(
        source,
        target,
        source_features,
        &fwd,
        source_to_target,
        opts.radius,
    )?;
    stats.source_to_target = inv;
    Ok((t2s, s2t, stats))
}

/// The inverse of `fwd` (the target's main vertices on the source) as a map source → target.
///
/// The target's main surface is laid onto the source by `fwd`; each source main vertex is
/// located on that laid-down copy, walking from its previous image (`old`) within `radius` ×
/// the source's diagonal. Features keep their images, and so does a vertex whose closest point
/// on the laid-down copy is farther than the radius (the copy folds or leaves a gap there).
fn invert(
    source: &PreparedSurface,
    target: &PreparedSurface,
    source_features: &[u32],
    fwd: &MainImages,
    old: &SurfacePoints,
    radius: f64,
) -> Result<(SurfacePoints, Option<InversionStats>)> {
    let Some(prev) = main_images(source, target, old) else {
        return Ok((old.clone(), None));
    };
    let laid: Vec<DVec3> = (0..fwd.face.len())
        .map(|m| {
            point_on(
                &source.main_positions,
                &source.main_faces,
                fwd.face[m],
                fwd.bary[m],
            )
        })
        .collect();
    let on_laid = |f: u32, b: [f64; 3]| point_on(&laid, &target.main_faces, f, b);
    let start_pt: Vec<DVec3> = (0..prev.face.len())
        .map(|m| on_laid(prev.face[m], prev.bary[m]))
        .collect();
    let reach = radius * source.main_bbox_diagonal();
    let found = local_closest_points(
        &laid,
        &target.main_faces,
        &prev.face,
        &start_pt,
        &source.main_positions,
        reach,
    )?;
    let mut fixed = vec![false; source.main_positions.len()];
    for &f in source_features {
        fixed[f as usize] = true;
    }
    let mut inv = MainImages {
        face: Vec::with_capacity(found.len()),
        bary: Vec::with_capacity(found.len()),
    };
    for (m, &(f, b)) in found.iter().enumerate() {
        let gap = on_laid(f, b).distance(source.main_positions[m]);
        if fixed[m] || gap > reach {
            fixed[m] = true;
            inv.face.push(prev.face[m]);
            inv.bary.push(prev.bary[m]);
        } else {
            inv.face.push(f);
            inv.bary.push(b);
        }
    }
    let kept = fixed.iter().filter(|&&x| x).count();
    let diag_t = target.main_bbox_diagonal();
    let on_target =
        |f: u32, b: [f64; 3]| point_on(&target.main_positions, &target.main_faces, f, b);
    let (moved_mean, moved_max) = mean_max((0..inv.face.len()).map(|m| {
        on_target(inv.face[m], inv.bary[m]).distance(on_target(prev.face[m], prev.bary[m])) / diag_t
    }));
    let out = on_raw_vertices(source, target, &inv, old);
    Ok((
        out,
        Some(InversionStats {
            inverted: fixed.len() - kept,
            kept,
            moved_mean,
            moved_max,
        }),
    ))
}
