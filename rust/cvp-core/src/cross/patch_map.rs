//! Patches of a finished network and their mean value parameterization onto base triangles.
//!
//! Every base triangle has a planar shape (equilateral, or the triangle of its paths' lengths;
//! see [`crate::cross::base_domain`]), corners counter-clockwise. A patch's three paths go onto its
//! sides by arc length; interior vertices solve Floater's mean value system (one sparse LU per
//! patch, patches in parallel). Positive weights and a convex boundary make the map bijective;
//! [`PatchLayout::flipped`] counts the triangles that nevertheless come out with non-positive area
//! (the tests require zero).

use glam::{DVec2, DVec3};
use rayon::prelude::*;

use crate::cross::path_network::{Combinatorics, NetworkMesh, Region};
use crate::error::{CvpError, Result};

/// Corners of the base triangle shape, counter-clockwise.
pub const BASE_CORNERS: [DVec2; 3] = [
    DVec2::new(0.0, 0.0),
    DVec2::new(1.0, 0.0),
    DVec2::new(0.5, 0.866_025_403_784_438_6),
];

/// One patch on one mesh.
#[derive(Debug, Clone)]
pub struct Patch {
    /// Working faces of the patch.
    pub faces: Vec<u32>,
    /// Working vertices of the patch, sorted.
    pub vertices: Vec<u32>,
    /// Parameter of each of `vertices` in the base triangle.
    pub uv: Vec<DVec2>,
    /// How many of `vertices` are interior (not on the patch's three paths).
    pub interior: usize,
}

impl Patch {
    /// Parameter of working vertex `v` (which must belong to the patch).
    pub fn uv_of(&self, v: u32) -> Option<DVec2> {
        self.vertices.binary_search(&v).ok().map(|i| self.uv[i])
    }
}

/// All patches of one mesh.
#[derive(Debug, Clone)]
pub struct PatchLayout {
    pub patches: Vec<Patch>,
    /// Patch of every working face.
    pub face_patch: Vec<u32>,
    /// Triangles with non-positive parameter area.
    pub flipped: usize,
    /// Triangles with (near) zero parameter area relative to their patch.
    pub degenerate: usize,
}

/// Floater's mean value weights of vertex `v` towards its CCW one-ring `ring`:
/// `(tan(δ₋/2) + tan(δ₊/2)) / |p_j − p_v|`, all positive.
pub fn mean_value_weights(positions: &[DVec3], v: u32, ring: &[u32]) -> Vec<f64> {
    let pv = positions[v as usize];
    let d = ring.len();
    (0..d)
        .map(|j| {
            let (prev, cur, next) = (ring[(j + d - 1) % d], ring[j], ring[(j + 1) % d]);
            let e = positions[cur as usize] - pv;
            (tan_half(positions[prev as usize] - pv, e)
                + tan_half(e, positions[next as usize] - pv))
                / e.length().max(1e-300)
        })
        .collect()
}

fn tan_half(a: DVec3, b: DVec3) -> f64 {
    // tan(θ/2) = |a × b| / (|a||b| + a·b): stable for small and large angles.
    let cross = a.cross(b).length();
    let denom = a.length() * b.length() + a.dot(b);
    if denom <= 1e-300 {
        1e12
    } else {
        (cross / denom).min(1e12)
    }
}

/// Labels every working face with its region by flood fill across non-path edges, and checks
/// that each region is one connected set of faces reached from each of its corners.
pub fn label_faces(
    m: &mut NetworkMesh,
    comb: &Combinatorics,
    regions: &[Region],
) -> Result<Vec<u32>> {
    const UNSET: u32 = u32::MAX;
    let nf = m.mesh.faces.len();
    let mut label = vec![UNSET; nf];
    let fail = |what: String| {
        CvpError::mesh(
            &m.name,
            "path network",
            format!("internal check failed: {what}"),
        )
    };
    let mut seeds: Vec<Vec<u32>> = Vec::with_capacity(regions.len());
    for reg in regions {
        let mut s = Vec::new();
        for c in &reg.corners {
            let q = c.after.expect("finished networks name every sector");
            let v = m.feature_vertex[c.feature as usize];
            let slot = m.slot_vertex(comb, q, c.feature);
            s.push(
                m.mesh
                    .face_with_directed_edge(v, slot)
                    .ok_or_else(|| fail("corner wedge missing".into()))?,
            );
        }
        seeds.push(s);
    }
    for (r, s) in seeds.iter().enumerate() {
        let mut stack = vec![s[0]];
        if label[s[0] as usize] != UNSET {
            return Err(fail(format!(
                "region {r} starts inside region {}",
                label[s[0] as usize]
            )));
        }
        label[s[0] as usize] = r as u32;
        while let Some(f) = stack.pop() {
            let t = m.mesh.faces[f as usize];
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                if m.is_path_edge(a, b) {
                    continue;
                }
                let [g0, g1] = m.mesh.edge_faces(a, b).expect("edge of a face");
                let g = if g0 == f { g1 } else { g0 };
                match label[g as usize] {
                    UNSET => {
                        label[g as usize] = r as u32;
                        stack.push(g);
                    }
                    x if x == r as u32 => {}
                    x => {
                        return Err(fail(format!(
                            "regions {r} and {x} touch across a non-path edge"
                        )))
                    }
                }
            }
        }
    }
    if let Some(f) = label.iter().position(|&l| l == UNSET) {
        return Err(fail(format!("face {f} lies in no patch")));
    }
    for (r, s) in seeds.iter().enumerate() {
        if s.iter().any(|&f| label[f as usize] != r as u32) {
            return Err(fail(format!(
                "the corners of region {r} lie in different patches"
            )));
        }
    }
    Ok(label)
}

/// Parameterizes every patch onto its base triangle `shape[r]` (see the module docs). `regions`
/// must all be triangles.
pub fn parameterize(
    m: &mut NetworkMesh,
    comb: &Combinatorics,
    regions: &[Region],
    shape: &[[DVec2; 3]],
) -> Result<PatchLayout> {
    let face_patch = label_faces(m, comb, regions)?;
    let mut faces_of: Vec<Vec<u32>> = vec![Vec::new(); regions.len()];
    for (f, &r) in face_patch.iter().enumerate() {
        faces_of[r as usize].push(f as u32);
    }
    // Rings are cached on the mesh; fill the cache first so that the parallel part only reads.
    let rings: Vec<Vec<u32>> = (0..m.mesh.vertex_count() as u32)
        .map(|v| m.mesh.ring(v).to_vec())
        .collect();
    let mesh = &m.mesh;
    let name = m.name.clone();
    let boundaries: Vec<Vec<(u32, DVec2)>> = regions
        .iter()
        .zip(shape)
        .map(|(reg, corners)| {
            let mut out = Vec::new();
            for (k, &(p, fwd)) in reg.sides.iter().enumerate() {
                let mut verts = m.paths[p as usize].clone();
                if !fwd {
                    verts.reverse();
                }
                let pts: Vec<DVec3> = verts.iter().map(|&v| mesh.positions[v as usize]).collect();
                let total: f64 = pts.windows(2).map(|w| w[0].distance(w[1])).sum();
                let (c0, c1) = (corners[k], corners[(k + 1) % 3]);
                let mut acc = 0.0;
                for i in 0..verts.len() - 1 {
                    if i > 0 {
                        acc += pts[i - 1].distance(pts[i]);
                    }
                    let t = if total > 0.0 {
                        acc / total
                    } else {
                        i as f64 / (verts.len() - 1) as f64
                    };
                    out.push((verts[i], c0.lerp(c1, t)));
                }
            }
            out
        })
        .collect();
    let patches: Vec<Result<Patch>> = faces_of
        .into_par_iter()
        .zip(boundaries.into_par_iter())
        .enumerate()
        .map(|(r, (faces, boundary))| solve_patch(&name, r, mesh, &rings, faces, boundary))
        .collect();
    let patches: Vec<Patch> = patches.into_iter().collect::<Result<_>>()?;
    let mut flipped = 0;
    let mut degenerate = 0;
    for (pi, p) in patches.iter().enumerate() {
        let before = flipped;
        for &f in &p.faces {
            let t = mesh.faces[f as usize];
            let [a, b, c] = t.map(|v| p.uv_of(v).expect("face vertex in patch"));
            let area = 0.5 * (b - a).perp_dot(c - a);
            if area <= 0.0 {
                flipped += 1;
            } else if area < 1e-14 {
                degenerate += 1;
            }
        }
        if std::env::var_os("CVP_DEBUG_FLIPS").is_some() && flipped > before {
            eprintln!(
                "{}: patch {pi}: {} of {} faces flipped, {} interior; region {:?}; path lens {:?}",
                m.name,
                flipped - before,
                p.faces.len(),
                p.interior,
                regions[pi],
                regions[pi]
                    .sides
                    .iter()
                    .map(|s| m.paths[s.0 as usize].len())
                    .collect::<Vec<_>>()
            );
        }
    }
    Ok(PatchLayout {
        patches,
        face_patch,
        flipped,
        degenerate,
    })
}

fn solve_patch(
    name: &str,
    r: usize,
    mesh: &crate::mesh::working_mesh::WorkingMesh,
    rings: &[Vec<u32>],
    faces: Vec<u32>,
    boundary: Vec<(u32, DVec2)>,
) -> Result<Patch> {
    let mut vertices: Vec<u32> = faces.iter().flat_map(|&f| mesh.faces[f as usize]).collect();
    vertices.sort_unstable();
    vertices.dedup();
    let fail = |what: String| {
        CvpError::mesh(
            name,
            format!("patch {r}"),
            format!("internal check failed: {what}"),
        )
    };
    // A disk: V − E + F = 1, and its boundary is exactly the three paths.
    let mut edges: Vec<u64> = faces
        .iter()
        .flat_map(|&f| {
            let t = mesh.faces[f as usize];
            (0..3).map(move |k| crate::mesh::working_mesh::edge_key(t[k], t[(k + 1) % 3]))
        })
        .collect();
    edges.sort_unstable();
    let boundary_edges = edges
        .chunk_by(|a, b| a == b)
        .filter(|c| c.len() == 1)
        .count();
    edges.dedup();
    let euler = vertices.len() as i64 - edges.len() as i64 + faces.len() as i64;
    if euler != 1 || boundary_edges != boundary.len() {
        return Err(fail(format!(
            "not a disk bounded by its three paths (V−E+F = {euler}, {boundary_edges} boundary edges, paths have {})",
            boundary.len()
        )));
    }
    let mut uv = vec![DVec2::NAN; vertices.len()];
    let mut is_boundary = vec![false; vertices.len()];
    let idx = |v: u32| vertices.binary_search(&v).ok();
    for &(v, p) in &boundary {
        let i = idx(v).ok_or_else(|| fail("boundary vertex outside the patch".into()))?;
        uv[i] = p;
        is_boundary[i] = true;
    }
    let interior: Vec<usize> = (0..vertices.len()).filter(|&i| !is_boundary[i]).collect();
    let n = interior.len();
    if n > 0 {
        let mut unknown = vec![usize::MAX; vertices.len()];
        for (k, &i) in interior.iter().enumerate() {
            unknown[i] = k;
        }
        let mut trips = Vec::with_capacity(n * 7);
        let mut rhs = faer::Mat::<f64>::zeros(n, 2);
        for (k, &i) in interior.iter().enumerate() {
            let v = vertices[i];
            let ring = &rings[v as usize];
            let weights = mean_value_weights(&mesh.positions, v, ring);
            let diag: f64 = weights.iter().sum();
            for (&cur, &w) in ring.iter().zip(&weights) {
                let ci = idx(cur).ok_or_else(|| {
                    fail(format!("vertex {v}'s neighbour {cur} is outside the patch"))
                })?;
                if is_boundary[ci] {
                    rhs[(k, 0)] += w * uv[ci].x;
                    rhs[(k, 1)] += w * uv[ci].y;
                } else {
                    trips.push(faer::sparse::Triplet::new(k, unknown[ci], -w));
                }
            }
            trips.push(faer::sparse::Triplet::new(k, k, diag));
        }
        let a = faer::sparse::SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &trips)
            .map_err(|e| fail(format!("sparse matrix: {e:?}")))?;
        let lu = a
            .sp_lu()
            .map_err(|e| fail(format!("LU factorization: {e:?}")))?;
        use faer::linalg::solvers::Solve;
        lu.solve_in_place(rhs.as_mut());
        for (k, &i) in interior.iter().enumerate() {
            uv[i] = DVec2::new(rhs[(k, 0)], rhs[(k, 1)]);
        }
    }
    if uv.iter().any(|p| !p.is_finite()) {
        return Err(fail("non-finite parameter".into()));
    }
    Ok(Patch {
        faces,
        vertices,
        uv,
        interior: n,
    })
}
