//! Cross-parameterization of two genus-0 surfaces through matching path networks.
//!
//! Pipeline: prepared main surfaces (holes capped) → working copies subdivided until there is room
//! for the paths → [`crate::cross::path_network`] → [`crate::cross::patch_map`] on both → point location
//! ([`crate::cross::surface_map`]) composed both ways. Results are reported on the files' own vertices
//! and faces.

use std::time::Instant;

use glam::DVec3;

use crate::cross::base_domain::BaseDomain;
use crate::cross::map_reprojection::{
    reproject_cross_map, MapReprojectionStats, ReprojectionOptions,
};
use crate::cross::migration_smoothing::{initial_points, smooth, SmoothingStats};
use crate::cross::patch_map::{parameterize, PatchLayout};
use crate::cross::path_network::{build_networks, NetworkMesh, NetworkStats, SourceImage};
use crate::cross::surface_map::{map_vertices, Locator, WorkingPoint};
use crate::error::{CvpError, Result};
use crate::mesh::surface::PreparedSurface;
use crate::mesh::working_mesh::{WorkingMesh, CAP_FACE};

/// Tunables of the construction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CrossParamOptions {
    /// Working copies are midpoint-subdivided until they have at least this many vertices...
    pub min_working_vertices: usize,
    /// ...but at most this many times.
    pub max_subdivisions: usize,
    /// Shape of the base triangles.
    pub base_shape: BaseShape,
    /// Gauss–Seidel sweeps of smoothing with vertex migration (0, the default, disables it: on
    /// the shared remeshing test it does not yet lower the map error; see [`crate::cross::migration_smoothing`]).
    pub migration_smoothing_sweeps: usize,
    /// Local split rounds allowed per path and mesh before the network gives up with an
    /// error naming the two features.
    pub split_rounds: usize,
    /// The last stage: reprojection of the composed map and its inverse
    /// ([`crate::cross::map_reprojection`]); `rounds: 0` returns the maps as composed.
    pub reprojection: ReprojectionOptions,
}

impl Default for CrossParamOptions {
    fn default() -> Self {
        CrossParamOptions {
            min_working_vertices: 1500,
            max_subdivisions: 3,
            migration_smoothing_sweeps: 0,
            base_shape: BaseShape::Equilateral,
            split_rounds: crate::cross::path_network::SPLIT_ROUNDS,
            reprojection: ReprojectionOptions::default(),
        }
    }
}

/// Planar shape given to every base triangle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BaseShape {
    /// All equilateral.
    Equilateral,
    /// Side lengths from the mean over both meshes of the paths' lengths (each mesh's lengths
    /// normalized by their sum; see [`crate::cross::base_domain::triangle_from_sides`]). The patch maps
    /// are affine-invariant, so this changes only smoothing.
    PathLengths,
}

fn base_shapes(
    nets: &[NetworkMesh; 2],
    regions: &[crate::cross::path_network::Region],
    shape: BaseShape,
) -> Vec<[glam::DVec2; 3]> {
    if shape == BaseShape::Equilateral {
        return vec![crate::cross::base_domain::EQUILATERAL; regions.len()];
    }
    let n_paths = nets[0].paths.len();
    let mut len = vec![0.0f64; n_paths];
    for n in nets {
        let l: Vec<f64> = n
            .paths
            .iter()
            .map(|p| {
                p.windows(2)
                    .map(|w| {
                        n.mesh.positions[w[0] as usize].distance(n.mesh.positions[w[1] as usize])
                    })
                    .sum()
            })
            .collect();
        let total: f64 = l.iter().sum::<f64>().max(f64::MIN_POSITIVE);
        for (acc, x) in len.iter_mut().zip(l) {
            *acc += 0.5 * x / total * n_paths as f64;
        }
    }
    regions
        .iter()
        .map(|r| {
            let [a, b, c] = [0, 1, 2].map(|k| len[r.sides[k].0 as usize]);
            crate::cross::base_domain::triangle_from_sides(a, b, c)
        })
        .collect()
}

/// Points on a mesh's original faces: `face[i] < 0` when the point has no image (its vertex is
/// not on the main surface).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SurfacePoints {
    pub face: Vec<i64>,
    pub bary: Vec<[f64; 3]>,
}

/// Per-mesh summary of parameter distortion: |log2| of each triangle's area ratio
/// (parameter share of its patch / surface share of its patch).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Distortion {
    pub area_log2_median: f64,
    pub area_log2_p95: f64,
    pub area_log2_max: f64,
}

#[derive(Debug, Clone, PartialEq, Default)]
pub struct CrossStats {
    pub network: NetworkStats,
    pub subdivisions: [usize; 2],
    pub working_vertices: [usize; 2],
    pub steiner_vertices: [usize; 2],
    pub flipped_triangles: [usize; 2],
    pub degenerate_triangles: [usize; 2],
    /// Vertices whose image landed in a capped hole and was moved to the hole's rim.
    pub images_in_filled_holes: [usize; 2],
    /// The least-squares affine map of the source's features onto the target's has a negative
    /// determinant: the pairs describe a mirror image (front/back or left/right swapped on one
    /// side). No orientation-preserving map can honour them; the result will be twisted.
    pub features_mirrored: bool,
    /// Smoothing with vertex migration, per mesh.
    pub migration_smoothing: [SmoothingStats; 2],
    /// Per mesh: smoothing was undone because it left flipped triangles (the patch maps are used).
    pub migration_smoothing_reverted: [bool; 2],
    pub distortion: [Distortion; 2],
    /// Per mesh, per base triangle: its patch's share of the surface area (capped holes left
    /// out). A patch much larger on one mesh than on the other is where the correspondence is
    /// least pinned down: a feature pair inside it would help most.
    pub patch_area_share: [Vec<f64>; 2],
    /// What the reprojection did to each direction.
    pub reprojection: MapReprojectionStats,
    /// (stage, seconds) in pipeline order.
    pub times: Vec<(String, f64)>,
}

/// The consistent surface parameterization of a source and a target.
#[derive(Debug, Clone)]
pub struct CrossMap {
    /// Base triangles as feature indices, counter-clockwise seen from outside; identical on both.
    pub base_triangles: Vec<[u32; 3]>,
    /// Features joined by each base edge (path).
    pub path_ends: Vec<[u32; 2]>,
    /// Per base edge, the traced polyline on the source (index 0) and the target (index 1).
    pub paths: [Vec<Vec<DVec3>>; 2],
    /// Patch of every original face of the source / target (−1 outside the main surface); a face
    /// cut by a path takes the patch holding most of its area.
    pub face_patch: [Vec<i32>; 2],
    /// Image of every original target vertex on the source's original faces.
    pub target_to_source: SurfacePoints,
    /// Image of every original source vertex on the target's original faces.
    pub source_to_target: SurfacePoints,
    pub stats: CrossStats,
}

struct Side<'a> {
    surf: &'a PreparedSurface,
    features: &'a [u32],
    label: &'static str,
}

fn check_inputs(s: &Side<'_>, names: &[String]) -> Result<()> {
    let n = s.surf.main_positions.len();
    if s.features.len() != names.len() {
        return Err(CvpError::argument(
            "features",
            "one name per feature pair is required",
        ));
    }
    for (i, &f) in s.features.iter().enumerate() {
        if f as usize >= n {
            return Err(CvpError::argument(
                format!("feature '{}' ({})", names[i], s.label),
                format!("main-surface vertex {f} is out of range ({n} vertices)"),
            ));
        }
    }
    for i in 0..s.features.len() {
        for j in 0..i {
            if s.features[i] == s.features[j] {
                return Err(CvpError::argument(
                    format!("features '{}' and '{}' ({})", names[j], names[i], s.label),
                    format!("coincide on {} (the same surface vertex)", s.surf.name),
                ));
            }
        }
    }
    s.surf.require_manifold(true)
}

fn working_copy(surf: &PreparedSurface, opts: &CrossParamOptions) -> Result<(WorkingMesh, usize)> {
    let (p, f) = surf.closed_main()?;
    let n_main = surf.main_faces.len();
    let origin = (0..f.len())
        .map(|i| if i < n_main { i as u32 } else { CAP_FACE })
        .collect();
    let mut mesh = WorkingMesh::new(p, f, origin);
    let mut levels = 0;
    while mesh.vertex_count() < opts.min_working_vertices && levels < opts.max_subdivisions {
        mesh.subdivide();
        levels += 1;
    }
    mesh.check_invariants().map_err(|e| {
        CvpError::mesh(
            &surf.name,
            "closed main surface",
            format!("not a closed 2-manifold after repair: {e}"),
        )
    })?;
    Ok((mesh, levels))
}

/// Share of the (uncapped) surface area in each patch, in patch order.
fn patch_area_share(mesh: &WorkingMesh, layout: &PatchLayout) -> Vec<f64> {
    let mut area = vec![0.0; layout.patches.len()];
    for (f, t) in mesh.faces.iter().enumerate() {
        if mesh.face_origin[f] == CAP_FACE {
            continue;
        }
        let [a, b, c] = t.map(|v| mesh.positions[v as usize]);
        area[layout.face_patch[f] as usize] += 0.5 * (b - a).cross(c - a).length();
    }
    let total: f64 = area.iter().sum();
    if total > 0.0 {
        for x in &mut area {
            *x /= total;
        }
    }
    area
}

fn distortion(mesh: &WorkingMesh, layout: &PatchLayout) -> Distortion {
    let mut logs = Vec::with_capacity(mesh.faces.len());
    for p in &layout.patches {
        let areas: Vec<(f64, f64)> = p
            .faces
            .iter()
            .map(|&f| {
                let t = mesh.faces[f as usize];
                let [a, b, c] = t.map(|v| mesh.positions[v as usize]);
                let [ua, ub, uc] = t.map(|v| p.uv_of(v).expect("vertex in patch"));
                (
                    0.5 * (b - a).cross(c - a).length(),
                    0.5 * (ub - ua).perp_dot(uc - ua),
                )
            })
            .collect();
        let (s3, s2) = areas
            .iter()
            .fold((0.0, 0.0), |acc, x| (acc.0 + x.0, acc.1 + x.1));
        for (a3, a2) in areas {
            if a3 > 0.0 && a2 > 0.0 {
                logs.push(((a2 / s2) / (a3 / s3)).log2().abs());
            }
        }
    }
    logs.sort_by(f64::total_cmp);
    let q = |t: f64| {
        logs.get(((logs.len() as f64 - 1.0) * t).round() as usize)
            .copied()
            .unwrap_or(0.0)
    };
    Distortion {
        area_log2_median: q(0.5),
        area_log2_p95: q(0.95),
        area_log2_max: q(1.0),
    }
}

/// The vertex of `surf`'s boundary loops (the rims of its capped holes) nearest `p` (ties: the
/// first in loop order); None without holes.
fn nearest_rim_vertex(surf: &PreparedSurface, p: DVec3) -> Option<u32> {
    let mut best: Option<(f64, u32)> = None;
    for &v in surf.main_boundary_loops.iter().flatten() {
        let d = surf.main_positions[v as usize].distance_squared(p);
        if best.is_none_or(|(b, _)| d < b) {
            best = Some((d, v));
        }
    }
    best.map(|(_, v)| v)
}

/// Converts working points of `into` to points on its original (file) faces. An image in a
/// capped hole goes to a rim vertex of the hole (counted in `caps`).
fn to_original(
    into: &PreparedSurface,
    mesh: &WorkingMesh,
    pts: &[WorkingPoint],
    caps: &mut usize,
) -> Vec<(i64, [f64; 3])> {
    let n_main = into.main_positions.len() as u32;
    // A main face (and corner) for each main vertex, for images that land on a cap.
    let mut vertex_face = vec![(u32::MAX, 0usize); into.main_positions.len()];
    for (f, t) in into.main_faces.iter().enumerate() {
        for (k, &v) in t.iter().enumerate() {
            if vertex_face[v as usize].0 == u32::MAX {
                vertex_face[v as usize] = (f as u32, k);
            }
        }
    }
    pts.iter()
        .map(|wp| {
            let (mut face, mut bary) = mesh.original_location(wp.face, wp.bary);
            if face == CAP_FACE {
                *caps += 1;
                let t = mesh.faces[wp.face as usize];
                // The rim vertex of the point's triangle with the largest weight; a triangle
                // inside a subdivided cap has none (all its corners are cap vertices), so then
                // the rim vertex nearest the point.
                let rim = (0..3)
                    .filter(|&k| t[k] < n_main)
                    .max_by(|&a, &b| wp.bary[a].total_cmp(&wp.bary[b]).then(b.cmp(&a)))
                    .map(|k| t[k])
                    .or_else(|| nearest_rim_vertex(into, mesh.point_in_face(wp.face, wp.bary)))
                    .expect("a capped surface has a boundary loop");
                let (f, corner) = vertex_face[rim as usize];
                face = f;
                bary = DVec3::ZERO;
                bary[corner] = 1.0;
            }
            (
                into.raw_face_of_main_face[face as usize] as i64,
                bary.to_array(),
            )
        })
        .collect()
}

fn on_raw_vertices(from: &PreparedSurface, mapped: &[(i64, [f64; 3])]) -> SurfacePoints {
    let mut out = SurfacePoints::default();
    for m in from.main_vertex_of_raw() {
        if m < 0 {
            out.face.push(-1);
            out.bary.push([0.0; 3]);
        } else {
            let (f, b) = mapped[m as usize];
            out.face.push(f);
            out.bary.push(b);
        }
    }
    out
}

fn raw_face_patch(surf: &PreparedSurface, mesh: &WorkingMesh, layout: &PatchLayout) -> Vec<i32> {
    let mut shares: Vec<Vec<(u32, f64)>> = vec![Vec::new(); surf.main_faces.len()];
    for (f, t) in mesh.faces.iter().enumerate() {
        let o = mesh.face_origin[f];
        if o == CAP_FACE {
            continue;
        }
        let [a, b, c] = t.map(|v| mesh.positions[v as usize]);
        let area = 0.5 * (b - a).cross(c - a).length();
        let p = layout.face_patch[f];
        let s = &mut shares[o as usize];
        match s.iter_mut().find(|x| x.0 == p) {
            Some(x) => x.1 += area,
            None => s.push((p, area)),
        }
    }
    let mut out = vec![-1i32; surf.raw_face_count];
    for (mf, s) in shares.iter().enumerate() {
        let best = s
            .iter()
            .max_by(|x, y| x.1.total_cmp(&y.1).then(y.0.cmp(&x.0)))
            .map_or(-1, |x| x.0 as i32);
        out[surf.raw_face_of_main_face[mf] as usize] = best;
    }
    out
}

/// Builds the consistent surface parameterization of `source` and `target`.
///
/// `source_features[i]` and `target_features[i]` are main-surface vertex indices of pair `i`,
/// named `names[i]`. Errors: fewer than 4 pairs, features that coincide, a main surface that is
/// not a 2-manifold, different genera or a genus other than 0, and a configuration for which no
/// consistent network is found within the local split budget.
///
/// ```
/// use cvp_core::cross::{cross_parameterize, CrossParamOptions};
/// use cvp_core::mesh::{MainComponent, PreparedSurface, TriMesh, DEFAULT_WELD_TOLERANCE};
/// use glam::DVec3;
/// let positions = vec![DVec3::X, -DVec3::X, DVec3::Y, -DVec3::Y, DVec3::Z, -DVec3::Z];
/// let faces = vec![
///     [0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4],
///     [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5],
/// ];
/// let prepare = |name: &str, scale: f64| {
///     let p = positions.iter().map(|&x| x * scale).collect();
///     let mesh = TriMesh::new(name, p, faces.clone())?;
///     PreparedSurface::new(&mesh, DEFAULT_WELD_TOLERANCE, MainComponent::LargestArea)
/// };
/// let (source, target) = (prepare("source", 1.0)?, prepare("target", 2.0)?);
/// // Every vertex is a feature, matched to the same vertex of the scaled copy.
/// let features: Vec<u32> = (0..6).collect();
/// let names: Vec<String> = (0..6).map(|i| format!("f{i}")).collect();
/// let opts = CrossParamOptions::default();
/// let map = cross_parameterize(&source, &target, &features, &features, &names, &opts)?;
/// // Six features on a sphere: 2·6 − 4 base triangles joined by 3·6 − 6 paths.
/// assert_eq!(map.base_triangles.len(), 8);
/// assert_eq!(map.path_ends.len(), 12);
/// assert_eq!(map.target_to_source.face.len(), 6);
/// # Ok::<(), cvp_core::CvpError>(())
/// ```
pub fn cross_parameterize(
    source: &PreparedSurface,
    target: &PreparedSurface,
    source_features: &[u32],
    target_features: &[u32],
    names: &[String],
    opts: &CrossParamOptions,
) -> Result<CrossMap> {
    cross_parameterize_guided(
        source,
        target,
        source_features,
        target_features,
        names,
        opts,
        None,
    )
}

/// [`cross_parameterize`] with a dense first guess of the correspondence: `guide[i]` is where
/// source main vertex `i` goes, in target coordinates (e.g. [`crate::register::register`]'s
/// positions). The target's paths then follow the source's paths carried over by the guess
/// instead of by affine fits of the nearby pairs, so a path cannot take another way round a
/// limb than the guess says (the wrong homotopy class of greedy insertion). Errors as
/// [`cross_parameterize`], and an argument error when `guide` does not have one finite point
/// per source main vertex.
pub fn cross_parameterize_guided(
    source: &PreparedSurface,
    target: &PreparedSurface,
    source_features: &[u32],
    target_features: &[u32],
    names: &[String],
    opts: &CrossParamOptions,
    guide: Option<&[DVec3]>,
) -> Result<CrossMap> {
    if let Some(g) = guide {
        if g.len() != source.main_positions.len() {
            return Err(CvpError::argument(
                "guide",
                format!(
                    "{} points for {} source main-surface vertices",
                    g.len(),
                    source.main_positions.len()
                ),
            ));
        }
        if let Some(i) = g.iter().position(|p| !p.is_finite()) {
            return Err(CvpError::argument(
                "guide",
                format!("point {i} is not finite"),
            ));
        }
    }
    let mut times = Vec::new();
    let t0 = Instant::now();
    let u = source_features.len();
    if u < 4 || target_features.len() != u {
        return Err(CvpError::argument(
            "features",
            format!(
                "{u} source / {} target features; at least 4 matching pairs are needed",
                target_features.len()
            ),
        ));
    }
    let sides = [
        Side {
            surf: source,
            features: source_features,
            label: "source",
        },
        Side {
            surf: target,
            features: target_features,
            label: "target",
        },
    ];
    for s in &sides {
        check_inputs(s, names)?;
    }
    let (gs, gt) = (source.main_info().genus, target.main_info().genus);
    if gs != gt {
        return Err(CvpError::mesh(
            format!("{} / {}", source.name, target.name),
            "genus",
            format!("the main surfaces differ in genus (source {gs:?}, target {gt:?}); they cannot be mapped onto each other"),
        ));
    }
    if gs != Some(0) {
        return Err(CvpError::mesh(
            &source.name,
            "genus",
            format!("genus {gs:?} is not supported: the path network needs genus-0 (sphere-like) surfaces"),
        ));
    }
    let (wm0, l0) = working_copy(source, opts)?;
    let (mut wm1, l1) = working_copy(target, opts)?;
    // Work on the target in the source's frame: pulled back by the least-squares affine map of
    // the features. Paths, angles and lengths then compare like for like, and an affine copy of
    // the source maps exactly onto it. A mirroring or degenerate fit is not used.
    let src_pts: Vec<DVec3> = source_features
        .iter()
        .map(|&v| source.main_positions[v as usize])
        .collect();
    let tgt_pts: Vec<DVec3> = target_features
        .iter()
        .map(|&v| target.main_positions[v as usize])
        .collect();
    let fit = crate::cross::path_network::affine_fit(&src_pts, &tgt_pts);
    let near_identity = (fit.matrix3 - glam::DMat3::IDENTITY)
        .abs()
        .to_cols_array()
        .iter()
        .all(|&x| x < 1e-9)
        && fit.translation.length() < 1e-9 * target.main_info().area.sqrt().max(f64::MIN_POSITIVE);
    let proper = fit.matrix3.determinant() > 1e-12 * fit.matrix3.col(0).length().powi(3);
    let features_mirrored = fit.matrix3.determinant() < 0.0;
    // Identical frames stay bit-identical (rounding would break ties between equal paths).
    let align = if proper && !near_identity {
        fit
    } else {
        glam::DAffine3::IDENTITY
    };
    let pull_back = align.inverse();
    for p in wm1.positions.iter_mut() {
        *p = pull_back.transform_point3(*p);
    }
    let mut nets = [
        NetworkMesh::new(
            format!("{} (source)", source.name),
            wm0,
            source_features.to_vec(),
        ),
        NetworkMesh::new(
            format!("{} (target)", target.name),
            wm1,
            target_features.to_vec(),
        ),
    ];
    times.push(("prepare".to_string(), t0.elapsed().as_secs_f64()));

    let t = Instant::now();
    for n in nets.iter_mut() {
        n.split_rounds = opts.split_rounds;
    }
    let image = guide.map(|g| SourceImage {
        main_faces: source.main_faces.clone(),
        positions: g.iter().map(|&p| pull_back.transform_point3(p)).collect(),
    });
    let (comb, net_stats) = build_networks(&mut nets, names, image)?;
    let regions = comb.regions();
    if regions.len() != 2 * u - 4
        || regions.iter().any(|r| r.corners.len() != 3)
        || comb.ends.len() != 3 * u - 6
    {
        return Err(CvpError::mesh(
            &source.name,
            "path network",
            format!(
                "internal check failed: {} paths and {} regions are not a triangulation of {u} features",
                comb.ends.len(),
                regions.len()
            ),
        ));
    }
    times.push(("path network".to_string(), t.elapsed().as_secs_f64()));

    let t = Instant::now();
    let shapes = base_shapes(&nets, &regions, opts.base_shape);
    let mut layouts = Vec::with_capacity(2);
    for n in nets.iter_mut() {
        layouts.push(parameterize(n, &comb, &regions, &shapes)?);
    }
    times.push(("patch maps".to_string(), t.elapsed().as_secs_f64()));

    let t = Instant::now();
    let base = BaseDomain::new(&regions, shapes);
    let mut points = Vec::with_capacity(2);
    let mut feature_of = Vec::with_capacity(2);
    let mut smoothing = [SmoothingStats::default(); 2];
    let mut reverted = [false; 2];
    for (k, n) in nets.iter_mut().enumerate() {
        let mut fo = vec![u32::MAX; n.mesh.vertex_count()];
        for (i, &v) in n.feature_vertex.iter().enumerate() {
            fo[v as usize] = i as u32;
        }
        let initial = initial_points(&n.mesh, &layouts[k], &base);
        let mut pts = initial.clone();
        if opts.migration_smoothing_sweeps > 0 {
            smoothing[k] = smooth(
                &mut n.mesh,
                &base,
                &mut pts,
                &fo,
                opts.migration_smoothing_sweeps,
                1e-6,
            );
            if smoothing[k].flipped > 0 {
                pts = initial;
                reverted[k] = true;
            }
        }
        points.push(pts);
        feature_of.push(fo);
    }
    times.push(("smoothing".to_string(), t.elapsed().as_secs_f64()));

    let t = Instant::now();
    // The two directions are independent: each locates one mesh's points in the other's
    // parameterization, so they run side by side (the same result on any thread count).
    let locate = |from: usize, into: &PreparedSurface, pairs: &[(u32, u32)]| {
        let to = 1 - from;
        let locator = Locator::new(&nets[to].mesh, &base, &points[to], &feature_of[to]);
        let n_from = [source, target][from].main_positions.len();
        let mapped = map_vertices(&points[from], n_from, &locator, &nets[to].mesh, pairs);
        let mut caps = 0;
        let orig = to_original(into, &nets[to].mesh, &mapped, &mut caps);
        (orig, caps)
    };
    let pairs: Vec<(u32, u32)> = source_features
        .iter()
        .copied()
        .zip(target_features.iter().copied())
        .collect();
    let swapped: Vec<(u32, u32)> = pairs.iter().map(|&(a, b)| (b, a)).collect();
    let ((s2t_orig, cap_t), (t2s_orig, cap_s)) =
        rayon::join(|| locate(0, target, &pairs), || locate(1, source, &swapped));
    let caps = [cap_s, cap_t];
    times.push(("surface map".to_string(), t.elapsed().as_secs_f64()));

    let t = Instant::now();
    let s2t_composed = on_raw_vertices(source, &s2t_orig);
    let t2s_composed = on_raw_vertices(target, &t2s_orig);
    let (target_to_source, source_to_target, reprojection) = reproject_cross_map(
        source,
        target,
        source_features,
        target_features,
        &t2s_composed,
        &s2t_composed,
        &opts.reprojection,
    )?;
    if opts.reprojection.rounds > 0 {
        times.push(("reprojection".to_string(), t.elapsed().as_secs_f64()));
    }

    let stats = CrossStats {
        network: net_stats,
        subdivisions: [l0, l1],
        working_vertices: [nets[0].mesh.vertex_count(), nets[1].mesh.vertex_count()],
        steiner_vertices: [nets[0].mesh.steiner_vertices, nets[1].mesh.steiner_vertices],
        flipped_triangles: [layouts[0].flipped, layouts[1].flipped],
        degenerate_triangles: [layouts[0].degenerate, layouts[1].degenerate],
        images_in_filled_holes: caps,
        features_mirrored,
        migration_smoothing: smoothing,
        migration_smoothing_reverted: reverted,
        distortion: [
            distortion(&nets[0].mesh, &layouts[0]),
            distortion(&nets[1].mesh, &layouts[1]),
        ],
        patch_area_share: [
            patch_area_share(&nets[0].mesh, &layouts[0]),
            patch_area_share(&nets[1].mesh, &layouts[1]),
        ],
        reprojection,
        times,
    };
    Ok(CrossMap {
        base_triangles: regions
            .iter()
            .map(|r| [0, 1, 2].map(|k| r.corners[k].feature))
            .collect(),
        path_ends: comb.ends.clone(),
        paths: [
            (0..comb.ends.len() as u32)
                .map(|p| crate::cross::path_network::path_polyline(&nets[0], p))
                .collect(),
            (0..comb.ends.len() as u32)
                .map(|p| {
                    let mut line: Vec<DVec3> =
                        crate::cross::path_network::path_polyline(&nets[1], p)
                            .into_iter()
                            .map(|x| align.transform_point3(x))
                            .collect();
                    // The ends are features: exactly the target's own positions.
                    let [a, b] = comb.ends[p as usize];
                    let n = line.len();
                    line[0] = target.main_positions[target_features[a as usize] as usize];
                    line[n - 1] = target.main_positions[target_features[b as usize] as usize];
                    line
                })
                .collect(),
        ],
        face_patch: [
            raw_face_patch(source, &nets[0].mesh, &layouts[0]),
            raw_face_patch(target, &nets[1].mesh, &layouts[1]),
        ],
        target_to_source,
        source_to_target,
        stats,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{MainComponent, TriMesh, DEFAULT_WELD_TOLERANCE};
    use crate::test_meshes::bumpy_sphere;

    /// A point inside a subdivided cap, in a triangle with no rim corner, goes to the nearest
    /// rim vertex (this was the "a cap triangle touches its hole's rim" panic).
    #[test]
    fn an_image_deep_in_a_subdivided_cap_goes_to_the_nearest_rim_vertex() {
        let (p, f) = bumpy_sphere(12);
        // Open the sphere: drop the faces around the north pole (vertex 0 ring).
        let keep: Vec<[u32; 3]> = f
            .iter()
            .copied()
            .filter(|t| t.iter().all(|&v| p[v as usize].z < 0.8))
            .collect();
        let s = surface("open", p, keep);
        assert_eq!(s.main_boundary_loops.len(), 1);
        let (mut mesh, _) = working_copy(&s, &CrossParamOptions::default()).unwrap();
        mesh.subdivide();
        let n_main = s.main_positions.len() as u32;
        let deep = (0..mesh.faces.len())
            .find(|&f| {
                mesh.face_origin[f] == CAP_FACE && mesh.faces[f].iter().all(|&v| v >= n_main)
            })
            .expect("a cap triangle without a rim corner") as u32;
        let w = DVec3::splat(1.0 / 3.0);
        let at = mesh.point_in_face(deep, w);
        let mut caps = 0;
        let out = to_original(
            &s,
            &mesh,
            &[WorkingPoint {
                face: deep,
                bary: w,
            }],
            &mut caps,
        );
        assert_eq!(caps, 1);
        let (raw_face, bary) = out[0];
        let main_face = s.main_face_of_raw[raw_face as usize] as usize;
        let corner = (0..3).find(|&k| bary[k] == 1.0).unwrap();
        let v = s.main_faces[main_face][corner];
        assert_eq!(Some(v), nearest_rim_vertex(&s, at));
        assert!(s.main_boundary_loops[0].contains(&v));
    }

    fn surface(name: &str, p: Vec<DVec3>, f: Vec<[u32; 3]>) -> PreparedSurface {
        let mesh = TriMesh::new(name, p, f).unwrap();
        PreparedSurface::new(&mesh, DEFAULT_WELD_TOLERANCE, MainComponent::LargestArea).unwrap()
    }

    /// An affine copy, guided by its exact image: the same paths and maps as the affine guide
    /// (both carry every source path onto the copy exactly). A guide of the wrong size is refused.
    #[test]
    fn an_exact_guide_on_an_affine_copy_changes_nothing_and_a_bad_one_is_refused() {
        let (p, f) = bumpy_sphere(12);
        let map = |x: DVec3| DVec3::new(2.0 * x.x + 0.3 * x.y, 0.5 * x.y, 1.5 * x.z) + DVec3::X;
        let q: Vec<DVec3> = p.iter().map(|&x| map(x)).collect();
        let (s, t) = (surface("source", p, f.clone()), surface("target", q, f));
        let feats: Vec<u32> = [0u32, 30, 60, 90, 120, 150, 200, 250]
            .iter()
            .map(|&v| v.min(s.main_positions.len() as u32 - 1))
            .collect();
        let names: Vec<String> = (0..feats.len()).map(|i| format!("f{i}")).collect();
        let opts = CrossParamOptions::default();
        let plain = cross_parameterize(&s, &t, &feats, &feats, &names, &opts).unwrap();
        let guide: Vec<DVec3> = s.main_positions.iter().map(|&x| map(x)).collect();
        let guided =
            cross_parameterize_guided(&s, &t, &feats, &feats, &names, &opts, Some(&guide)).unwrap();
        assert_eq!(plain.base_triangles, guided.base_triangles);
        assert_eq!(plain.paths, guided.paths);
        assert_eq!(plain.target_to_source, guided.target_to_source);
        let e = cross_parameterize_guided(&s, &t, &feats, &feats, &names, &opts, Some(&guide[1..]))
            .unwrap_err();
        assert!(e.to_string().contains("points for"), "{e}");
    }
}
