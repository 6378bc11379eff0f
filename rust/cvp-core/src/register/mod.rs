//! Landmark-constrained non-rigid registration of the source surface onto the target: a dense
//! first guess of the correspondence from a few feature pairs.
//!
//! Its job is the gross correspondence (which limb is which, where the armpit is), from as few
//! as 4 (typically 8) pairs, across the proportion changes of real character pairs. Stages:
//!
//! 1. **Normalization.** Source and target are each centred and scaled by their main bbox
//!    diagonal, so every weight and distance below is relative (the target's diagonal is the
//!    unit of all reported distances).
//! 2. **Thin-plate-spline warp** ([`tps`]) of the source by the landmark pairs: an affine fit
//!    plus the least-bending interpolation of the pairs. An affine copy is reproduced exactly
//!    here already.
//! 3. **Optimal-step non-rigid ICP** ([`nicp`], Amberg et al. 2007) on the warped source, the
//!    *template*: per-vertex affine maps with a stiffness term over the edges, annealed from
//!    stiff to loose over [`RegistrationOptions::stiffness`]; at each step correspondences are
//!    recomputed ([`matching`]) in both directions (source vertex → target surface and target
//!    vertex → deformed source surface) and accepted only with compatible normals, off the
//!    boundary and within a distance bound that shrinks geometrically from
//!    `max_distance_start` to `max_distance_end` over the stages; the pairs are a heavily
//!    weighted term (`landmark_weight`), so they land on their partners up to a small residual
//!    (reported).
//!
//! Design decisions: the per-vertex affine (not per-node rotations as in embedded deformation)
//! keeps every step one linear solve with a fixed pattern, so the symbolic Cholesky
//! factorization is reused across all steps. Data weights are vertex areas over the total area
//! (each direction sums to 1), which makes the stiffness schedule independent of the mesh
//! resolution to first order. Only `mesh` is used, so the stage can run before `cross`.
//! Determinism: correspondences are found in parallel but each depends only on its own point;
//! all sums and the solves are sequential.

pub mod matching;
pub mod nicp;
pub mod tps;

use glam::DVec3;

use crate::error::{CvpError, Result};
use crate::mesh::bvh::FaceBvh;
use crate::mesh::PreparedSurface;
use matching::{vertex_areas, vertex_normals, Acceptance, MatchSurface};
use nicp::{NicpSystem, StepTerms};
use tps::ThinPlateSpline;

/// Parameters of [`register`]. Distances are relative to the target's main bbox diagonal.
#[derive(Debug, Clone, PartialEq)]
pub struct RegistrationOptions {
    /// Stiffness α of each stage, decreasing (stiff → loose).
    pub stiffness: Vec<f64>,
    /// Most NICP steps per stage (a stage also ends when no vertex moves more than
    /// `convergence`).
    pub steps_per_stage: usize,
    /// Weight β² of each landmark pair (the data terms weigh 1 in total per direction).
    pub landmark_weight: f64,
    /// Weight of the target → source data term relative to the source → target one (0 turns
    /// it off: plain one-sided NICP).
    pub backward_weight: f64,
    /// Smallest cosine between the normals of a point and its match for the match to count.
    pub min_normal_cos: f64,
    /// Distance bound of the first stage.
    pub max_distance_start: f64,
    /// Distance bound of the last stage.
    pub max_distance_end: f64,
    /// Most target vertices pulling on the source per step (the target → source term): a
    /// target with more vertices is sampled with a fixed stride (every k-th vertex in file
    /// order, weights renormalized), which keeps a 7k-vertex target's step cheap.
    pub backward_samples: usize,
    /// γ of Amberg's G = diag(1, 1, 1, γ): the stiffness of the translations against the
    /// linear parts.
    pub gamma: f64,
    /// A stage ends early when no vertex moved more than this in its last step.
    pub convergence: f64,
    /// The warp keeps the landmarks' affine fit only when it preserves orientation and its
    /// condition number is at most this; otherwise its linear part is the best similarity
    /// (few landmarks near one plane fix the depth axis badly).
    pub max_anisotropy: f64,
}

impl Default for RegistrationOptions {
    fn default() -> Self {
        RegistrationOptions {
            stiffness: vec![1.0, 0.5, 0.25, 0.12, 0.06, 0.03, 0.015, 0.008],
            steps_per_stage: 3,
            landmark_weight: 10.0,
            backward_weight: 1.0,
            backward_samples: 1500,
            min_normal_cos: 0.5,
            max_distance_start: 0.3,
            max_distance_end: 0.05,
            gamma: 1.0,
            convergence: 1e-4,
            max_anisotropy: 4.0,
        }
    }
}

impl RegistrationOptions {
    /// Errors (`CvpError::Argument` naming the option) for values outside their domain.
    pub fn validate(&self) -> Result<()> {
        let bad = |item: &str, msg: String| Err(CvpError::argument(item, msg));
        if self.stiffness.is_empty() {
            return bad("stiffness", "no stage: give at least one stiffness".into());
        }
        if let Some(a) = self
            .stiffness
            .iter()
            .find(|a| !(a.is_finite() && **a > 0.0))
        {
            return bad("stiffness", format!("must be positive and finite, not {a}"));
        }
        if self.backward_samples == 0 {
            return bad("backward_samples", "must be at least 1".into());
        }
        if self.steps_per_stage == 0 {
            return bad("steps_per_stage", "must be at least 1".into());
        }
        for (item, v) in [
            ("landmark_weight", self.landmark_weight),
            ("max_distance_start", self.max_distance_start),
            ("max_distance_end", self.max_distance_end),
            ("gamma", self.gamma),
            ("max_anisotropy", self.max_anisotropy),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(item, format!("must be positive and finite, not {v}"));
            }
        }
        if !(self.backward_weight.is_finite() && self.backward_weight >= 0.0) {
            return bad(
                "backward_weight",
                format!("must be ≥ 0 and finite, not {}", self.backward_weight),
            );
        }
        if !(self.convergence.is_finite() && self.convergence >= 0.0) {
            return bad(
                "convergence",
                format!("must be ≥ 0 and finite, not {}", self.convergence),
            );
        }
        if !(-1.0..=1.0).contains(&self.min_normal_cos) {
            return bad(
                "min_normal_cos",
                format!("must be in [-1, 1], not {}", self.min_normal_cos),
            );
        }
        Ok(())
    }
}

/// What the registration did.
#[derive(Debug, Clone, PartialEq)]
pub struct RegistrationStats {
    /// Stages run (= `stiffness.len()`).
    pub stages: usize,
    /// NICP steps (linear solves) over all stages.
    pub steps: usize,
    /// Largest distance of a source landmark from its target partner, relative to the target's
    /// diagonal.
    pub landmark_residual_max: f64,
    /// Mean and largest distance of the registered source vertices from the target surface,
    /// relative to the target's diagonal.
    pub mean_distance: f64,
    pub max_distance: f64,
    /// Share of source vertices (sampled target vertices) whose match was accepted in the last step.
    pub accepted_forward: f64,
    pub accepted_backward: f64,
    /// Whether the warp kept the landmarks' affine fit (else its linear part is the
    /// similarity: the affine fit mirrored or was more anisotropic than `max_anisotropy`).
    pub affine_prealignment: bool,
}

/// The registered source.
#[derive(Debug, Clone, PartialEq)]
pub struct Registration {
    /// The source's main-surface vertices, deformed onto the target (target coordinates).
    pub positions: Vec<DVec3>,
    /// Per source main vertex, the closest point of its registered position on the target's
    /// main surface: (target main face, barycentrics). A landmark's is its partner vertex.
    pub closest: Vec<(u32, [f64; 3])>,
    pub stats: RegistrationStats,
}

/// Registers `source`'s main surface onto `target`'s, with `source_features[i]` (main-surface
/// vertex) corresponding to `target_features[i]`.
///
/// Errors: `CvpError::Argument` for mismatched lengths, fewer than 4 pairs, an index out of
/// range, a source vertex used twice, coplanar source landmarks or invalid options;
/// `CvpError::Mesh` when a step's system is singular. Never panics on valid surfaces.
pub fn register(
    source: &PreparedSurface,
    target: &PreparedSurface,
    source_features: &[u32],
    target_features: &[u32],
    opts: &RegistrationOptions,
) -> Result<Registration> {
    opts.validate()?;
    check_pairs(source, target, source_features, target_features)?;
    let (sn, tn) = (Normalization::of(source), Normalization::of(target));
    let src: Vec<DVec3> = source.main_positions.iter().map(|&p| sn.to(p)).collect();
    let tgt: Vec<DVec3> = target.main_positions.iter().map(|&p| tn.to(p)).collect();
    let s_land: Vec<DVec3> = source_features.iter().map(|&v| src[v as usize]).collect();
    let t_land: Vec<DVec3> = target_features.iter().map(|&v| tgt[v as usize]).collect();
    let full = ThinPlateSpline::fit(&s_land, &t_land, "pairs")?;
    let lin = full.linear();
    let affine_prealignment =
        lin.determinant() > 0.0 && tps::condition_number(lin) <= opts.max_anisotropy;
    let tps = if affine_prealignment {
        full
    } else {
        let sim = tps::similarity_fit(&s_land, &t_land);
        ThinPlateSpline::fit_with_linear(&s_land, &t_land, sim, "pairs")?
    };
    let template: Vec<DVec3> = src.iter().map(|&p| tps.apply(p)).collect();

    let sfaces = &source.main_faces;
    let mut system = NicpSystem::new(template.len(), sfaces, &source.name)?;
    let target_surface = MatchSurface::new(&tgt, &target.main_faces, boundary_flags(target));
    let source_boundary = boundary_flags(source);
    let stride = tgt.len().div_ceil(opts.backward_samples);
    let samples: Vec<usize> = (0..tgt.len()).step_by(stride).collect();
    let t_area = vertex_areas(&tgt, &target.main_faces);
    let sample_weight = normalized(samples.iter().map(|&j| t_area[j]).collect());
    let sample_points: Vec<DVec3> = samples.iter().map(|&j| tgt[j]).collect();
    let sample_normals: Vec<DVec3> = samples.iter().map(|&j| target_surface.normals[j]).collect();
    let s_area = normalized(vertex_areas(&template, sfaces));
    let landmarks: Vec<(u32, DVec3)> = source_features
        .iter()
        .copied()
        .zip(t_land.iter().copied())
        .collect();

    let stages = opts.stiffness.len();
    let mut x = template.clone();
    let mut steps = 0;
    let (mut acc_f, mut acc_b) = (0.0, 0.0);
    // The deformed source's tree: built once, refitted to each step's positions.
    let mut deformed_bvh: Option<FaceBvh> = None;
    for (s, &alpha) in opts.stiffness.iter().enumerate() {
        let t = if stages > 1 {
            s as f64 / (stages - 1) as f64
        } else {
            1.0
        };
        let rule = Acceptance {
            max_distance: opts.max_distance_start
                * (opts.max_distance_end / opts.max_distance_start).powf(t),
            min_normal_cos: opts.min_normal_cos,
        };
        for _ in 0..opts.steps_per_stage {
            let normals = vertex_normals(&x, sfaces);
            let fwd = target_surface.match_points(&x, &normals, rule);
            let forward: Vec<(f64, DVec3)> = fwd
                .iter()
                .zip(&s_area)
                .map(|(m, &w)| m.map_or((0.0, DVec3::ZERO), |m| (w, m.point)))
                .collect();
            acc_f = fwd.iter().filter(|m| m.is_some()).count() as f64 / x.len() as f64;
            let mut backward = Vec::new();
            if opts.backward_weight > 0.0 {
                let bvh = match deformed_bvh.take() {
                    Some(mut bvh) => {
                        bvh.refit(&x, sfaces);
                        bvh
                    }
                    None => FaceBvh::new(&x, sfaces),
                };
                let deformed = MatchSurface::with_bvh(bvh, &x, sfaces, source_boundary.clone());
                let bwd = deformed.match_points(&sample_points, &sample_normals, rule);
                deformed_bvh = Some(deformed.bvh);
                acc_b = bwd.iter().filter(|m| m.is_some()).count() as f64 / samples.len() as f64;
                for (k, m) in bwd.iter().enumerate() {
                    if let Some(m) = m {
                        let f = sfaces[m.closest.face as usize];
                        backward.push((
                            f,
                            m.closest.bary,
                            opts.backward_weight * sample_weight[k],
                            sample_points[k],
                        ));
                    }
                }
            }
            let terms = StepTerms {
                alpha2: alpha * alpha,
                gamma2: opts.gamma * opts.gamma,
                forward: &forward,
                backward: &backward,
                landmarks: &landmarks,
                beta2: opts.landmark_weight,
            };
            let next = system.step(&template, &terms, &source.name)?;
            steps += 1;
            let moved = x
                .iter()
                .zip(&next)
                .fold(0.0f64, |m, (a, b)| m.max((*a - *b).length()));
            x = next;
            if moved <= opts.convergence {
                break;
            }
        }
    }

    let landmark_residual_max = landmarks
        .iter()
        .fold(0.0f64, |m, &(v, t)| m.max((x[v as usize] - t).length()));
    let mut closest: Vec<(u32, [f64; 3])> = {
        use rayon::prelude::*;
        x.par_iter()
            .map(|&p| {
                let cp = target_surface.bvh.closest_point(p);
                (cp.face, cp.bary)
            })
            .collect()
    };
    let dist: Vec<f64> = x
        .iter()
        .zip(&closest)
        .map(|(&p, &(f, b))| {
            let cp = crate::mesh::bvh::ClosestPoint {
                face: f,
                bary: b,
                distance: 0.0,
            };
            (p - target_surface.point(&cp)).length()
        })
        .collect();
    let corner = corner_faces(target);
    for (&s, &t) in source_features.iter().zip(target_features) {
        closest[s as usize] = corner[t as usize];
    }
    let n = dist.len() as f64;
    let stats = RegistrationStats {
        stages,
        steps,
        landmark_residual_max,
        mean_distance: dist.iter().sum::<f64>() / n,
        max_distance: dist.iter().fold(0.0, |m: f64, &d| m.max(d)),
        accepted_forward: acc_f,
        accepted_backward: acc_b,
        affine_prealignment,
    };
    Ok(Registration {
        positions: x.iter().map(|&p| tn.from(p)).collect(),
        closest,
        stats,
    })
}

/// Errors for pairs `register` cannot use (see there).
fn check_pairs(
    source: &PreparedSurface,
    target: &PreparedSurface,
    sf: &[u32],
    tf: &[u32],
) -> Result<()> {
    if sf.len() != tf.len() {
        return Err(CvpError::argument(
            "source_features/target_features",
            format!(
                "{} source and {} target features; they must pair up",
                sf.len(),
                tf.len()
            ),
        ));
    }
    if sf.len() < 4 {
        return Err(CvpError::argument(
            "pairs",
            format!(
                "{} landmark pairs; the registration needs at least 4",
                sf.len()
            ),
        ));
    }
    for (item, f, s) in [
        ("source_features", sf, source),
        ("target_features", tf, target),
    ] {
        let n = s.main_positions.len();
        if let Some((i, v)) = f.iter().enumerate().find(|(_, &v)| v as usize >= n) {
            return Err(CvpError::argument(
                format!("{item}[{i}]"),
                format!(
                    "vertex {v} is out of range ('{}' has {n} main vertices)",
                    s.name
                ),
            ));
        }
    }
    let mut seen = rustc_hash::FxHashMap::default();
    for (i, &v) in sf.iter().enumerate() {
        if let Some(j) = seen.insert(v, i) {
            return Err(CvpError::argument(
                format!("source_features[{i}]"),
                format!(
                    "vertex {v} is already feature {j}; one source vertex cannot go to two places"
                ),
            ));
        }
    }
    Ok(())
}

/// Centring and scaling by the main bbox diagonal.
struct Normalization {
    centre: DVec3,
    scale: f64,
}

impl Normalization {
    fn of(s: &PreparedSurface) -> Self {
        let (lo, hi) = crate::mesh::bounding_box(&s.main_positions);
        let d = s.main_bbox_diagonal();
        Normalization {
            centre: (lo + hi) * 0.5,
            scale: if d > 0.0 { d } else { 1.0 },
        }
    }
    fn to(&self, p: DVec3) -> DVec3 {
        (p - self.centre) / self.scale
    }
    fn from(&self, p: DVec3) -> DVec3 {
        p * self.scale + self.centre
    }
}

/// Main-surface vertices on a boundary loop.
fn boundary_flags(s: &PreparedSurface) -> Vec<bool> {
    let mut b = vec![false; s.main_positions.len()];
    for l in &s.main_boundary_loops {
        for &v in l {
            b[v as usize] = true;
        }
    }
    b
}

/// `w` scaled to sum to 1 (uniform when it sums to 0).
fn normalized(w: Vec<f64>) -> Vec<f64> {
    let total: f64 = w.iter().sum();
    let n = w.len() as f64;
    if total > 0.0 {
        w.into_iter().map(|x| x / total).collect()
    } else {
        vec![1.0 / n; w.len()]
    }
}

/// Per main vertex, a (face, barycentrics) naming the vertex itself (its first face).
fn corner_faces(s: &PreparedSurface) -> Vec<(u32, [f64; 3])> {
    let mut out = vec![(u32::MAX, [0.0; 3]); s.main_positions.len()];
    for (f, face) in s.main_faces.iter().enumerate().rev() {
        for k in 0..3 {
            let mut b = [0.0; 3];
            b[k] = 1.0;
            out[face[k] as usize] = (f as u32, b);
        }
    }
    out
}

#[cfg(test)]
mod tests;
