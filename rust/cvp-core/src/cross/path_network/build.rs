//! The network builder: the tree phase, the split phase and the final checks.

use std::cmp::Ordering;

use rayon::prelude::*;

use super::candidates::{
    cell_adjacency, detour_ratio, feature_distances, voronoi_cells, CANDIDATES, MAX_BATCHES,
    STRAIGHT,
};
use super::combinatorics::{Combinatorics, Corner, Region};
use super::guide::{Frames, SourceImage};
use super::network_mesh::{diag, on_both, warm_both, NetworkMesh, Scratch};
use super::trace::{trace_fixed, trace_tree_path, try_diagonal, try_tree_path, TreeTrace};
use crate::error::{CvpError, Result};
use glam::DVec3;
use rustc_hash::FxHashMap;

/// Statistics of the construction.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NetworkStats {
    pub paths_traced: usize,
    pub tree_paths: usize,
    pub split_paths: usize,
    /// Candidate paths traced on both meshes before one was chosen.
    pub candidates_evaluated: usize,
    /// Diagonal candidates skipped because their features were already joined.
    pub rejected_already_joined: usize,
    /// Diagonal candidates skipped because both corners are the same feature.
    pub rejected_same_feature: usize,
    /// Candidates judged and rejected because one mesh has no valid path for them: the
    /// searches only cross free vertices (no crossing or touching of paths and other
    /// features), inside the candidate's region (same side), leaving and entering the sectors
    /// the combinatorics prescribe (same cyclic order).
    pub rejected_no_consistent_path: usize,
    /// Candidates judged valid on both meshes but passed over for a straighter one.
    pub rejected_detour: usize,
    /// Traces that found no way through and triggered local splits, per mesh.
    pub local_splits: [usize; 2],
    /// Chords split after the network was complete (so every patch triangle has a free vertex).
    pub final_chords_split: [usize; 2],
}

/// Builds matching networks on `meshes[0]` (source) and `meshes[1]` (target).
///
/// `names` label features in error messages. Errors: features not connected on a surface, a
/// feature pair that cannot be joined within the local split budget
/// (`NetworkMesh::split_rounds` per path and mesh, by default [`SPLIT_ROUNDS`]), a
/// configuration with no valid diagonal, or a failed final check of the path order.
///
/// [`SPLIT_ROUNDS`]: super::SPLIT_ROUNDS
pub fn build_networks(
    meshes: &mut [NetworkMesh; 2],
    names: &[String],
    image: Option<SourceImage>,
) -> Result<(Combinatorics, NetworkStats)> {
    let order = CandidateOrder::measure(meshes, names)?;
    let mut b = Builder {
        comb: Combinatorics::new(order.features()),
        stats: NetworkStats::default(),
        frames: feature_frames(meshes, &order.dist, image),
        order,
        pool: (0..CANDIDATES).map(|_| Default::default()).collect(),
        names,
    };
    b.tree_phase(meshes)?;
    b.split_phase(meshes)?;
    let Builder {
        comb, mut stats, ..
    } = b;
    stats.paths_traced = comb.ends.len();
    stats.final_chords_split = on_both(meshes, |_, m| m.split_chords());
    check_rotations(meshes, &comb)?;
    Ok((comb, stats))
}

/// What orders the candidates, measured once on the unsplit meshes: per-mesh and combined
/// geodesic distances between the features, and their geodesic Delaunay graphs.
struct CandidateOrder {
    /// Per mesh, edge-graph distances between the features.
    geodesic: [Vec<Vec<f64>>; 2],
    /// Their sum over both meshes.
    dist: Vec<Vec<f64>>,
    /// On how many meshes (0–2) the Voronoi cells of each feature pair touch.
    delaunay: Vec<Vec<u8>>,
}

impl CandidateOrder {
    /// Sets both meshes' length quantum (the source's diagonal × 2⁻²⁴: the target arrives
    /// pulled back onto the source's frame, so the source's size is the common scale) and their
    /// Voronoi cells, then measures. Errors: two features not connected on a surface.
    fn measure(meshes: &mut [NetworkMesh; 2], names: &[String]) -> Result<CandidateOrder> {
        let u = meshes[0].feature_vertex.len();
        let unit = diag(&meshes[0].mesh) * 2f64.powi(-24);
        for m in meshes.iter_mut() {
            m.unit = unit;
        }
        let [(d0, adj0), (d1, adj1)] = on_both(meshes, |_, m| {
            let d = feature_distances(&mut m.mesh, &m.feature_vertex.clone(), unit);
            m.cell = voronoi_cells(&m.mesh, &m.feature_vertex, unit);
            let adj = cell_adjacency(&m.mesh, &m.cell, u);
            (d, adj)
        });
        let dist: Vec<Vec<f64>> = (0..u)
            .map(|i| (0..u).map(|j| d0[i][j] + d1[i][j]).collect())
            .collect();
        let mut delaunay = vec![vec![0u8; u]; u];
        for adj in [adj0, adj1] {
            for i in 0..u {
                for j in 0..u {
                    delaunay[i][j] += u8::from(adj[i][j] > 0);
                }
            }
        }
        if let Some((i, j)) = (0..u)
            .flat_map(|i| (0..u).map(move |j| (i, j)))
            .find(|&(i, j)| !dist[i][j].is_finite())
        {
            return Err(CvpError::argument(
                "features",
                format!(
                    "'{}' and '{}' are not connected on the surface",
                    names[i], names[j]
                ),
            ));
        }
        Ok(CandidateOrder {
            geodesic: [d0, d1],
            dist,
            delaunay,
        })
    }

    fn features(&self) -> usize {
        self.dist.len()
    }

    /// Delaunay class of a pair, lower first: a pair whose Voronoi cells touch on both meshes
    /// before one whose cells touch on one mesh, before one whose cells touch on neither. Paths
    /// along Delaunay edges do not pass by other features, so both networks stay close to the
    /// features' own triangulation instead of detouring around early paths.
    fn tier(&self, i: u32, j: u32) -> u8 {
        2 - self.delaunay[i as usize][j as usize]
    }

    fn combined(&self, i: u32, j: u32) -> f64 {
        self.dist[i as usize][j as usize]
    }
}

/// Feature positions on both meshes, with the combined distances, for the guides.
fn feature_frames(
    meshes: &[NetworkMesh; 2],
    dist: &[Vec<f64>],
    image: Option<SourceImage>,
) -> Frames {
    let feature_positions = |m: &NetworkMesh| -> Vec<DVec3> {
        m.feature_vertex
            .iter()
            .map(|&v| m.mesh.positions[v as usize])
            .collect()
    };
    Frames {
        source: feature_positions(&meshes[0]),
        target: feature_positions(&meshes[1]),
        dist: dist.to_vec(),
        image,
    }
}

/// The state both phases share.
struct Builder<'n> {
    comb: Combinatorics,
    stats: NetworkStats,
    order: CandidateOrder,
    frames: Frames,
    /// Scratch for the candidates traced side by side (one pair per candidate).
    pool: Vec<[Scratch; 2]>,
    names: &'n [String],
}

/// A diagonal candidate: (features already joined, Delaunay tier, combined distance, corners,
/// region index).
type DiagonalCandidate = (bool, u8, f64, Corner, Corner, usize);

impl Builder<'_> {
    /// Tree phase: Prim over the candidate order (Delaunay class, then combined distance); the
    /// first candidate whose consistent paths run straight on both meshes wins (one that must
    /// detour on a mesh to enter the right sector is passed over). Afterwards every feature is
    /// in one tree of paths. Errors as [`trace_tree_path`].
    fn tree_phase(&mut self, meshes: &mut [NetworkMesh; 2]) -> Result<()> {
        let u = self.order.features();
        let dist = &self.order.dist;
        let mut in_tree = vec![false; u];
        let root = (0..u)
            .min_by(|&a, &b| {
                let sa: f64 = dist[a].iter().sum();
                let sb: f64 = dist[b].iter().sum();
                sa.total_cmp(&sb).then(a.cmp(&b))
            })
            .expect("at least one feature");
        in_tree[root] = true;
        // Traces kept between Prim steps (see `keep_untouched_traces`), and a scratch mark per
        // vertex.
        let mut tree_traces: FxHashMap<(u32, u32), TreeTrace> = FxHashMap::default();
        let mut taken: [Vec<bool>; 2] = Default::default();
        for _ in 1..u {
            for (k, m) in meshes.iter().enumerate() {
                taken[k].resize(m.mesh.vertex_count(), false);
            }
            let cands = self.tree_candidates(&in_tree);
            let (leaf, anchor, sector, paths) =
                match self.judge_tree_candidates(meshes, &cands, &mut tree_traces) {
                    Some((_, l, a, s, p)) => (l, a, s, p),
                    None => {
                        let (leaf, anchor) = cands[0];
                        let (sector, paths) = trace_tree_path(
                            meshes,
                            &self.comb,
                            leaf,
                            anchor,
                            self.names,
                            &mut self.stats,
                        )?;
                        // Local splits may have changed the meshes anywhere: no trace is known
                        // valid.
                        tree_traces.clear();
                        (leaf, anchor, sector, paths)
                    }
                };
            let p = self.comb.add_path(leaf, None, anchor, sector);
            keep_untouched_traces(&mut tree_traces, &mut taken, leaf, anchor, &paths);
            for (m, path) in meshes.iter_mut().zip(paths) {
                m.commit(p, path);
            }
            in_tree[leaf as usize] = true;
            self.stats.tree_paths += 1;
        }
        Ok(())
    }

    /// Every (feature outside the tree, feature in it) pair, in candidate order: Delaunay tier,
    /// combined distance, then the pair.
    fn tree_candidates(&self, in_tree: &[bool]) -> Vec<(u32, u32)> {
        let u = in_tree.len();
        let mut cands: Vec<(u32, u32)> = (0..u)
            .filter(|&x| !in_tree[x])
            .flat_map(|x| {
                (0..u)
                    .filter(|&w| in_tree[w])
                    .map(move |w| (x as u32, w as u32))
            })
            .collect();
        let key = |&(a, b): &(u32, u32)| self.order.tier(a, b);
        cands.sort_by(|x, y| {
            key(x)
                .cmp(&key(y))
                .then(
                    self.order
                        .combined(x.0, x.1)
                        .total_cmp(&self.order.combined(y.0, y.1)),
                )
                .then(x.cmp(y))
        });
        cands
    }

    /// Judges the tree candidates in order: the first whose paths run nearly straight on both
    /// meshes wins; a path that must detour to keep the networks consistent is taken only when
    /// no straight one is found (the straightest, then). The ones not yet in `tree_traces` are
    /// traced CANDIDATES at a time, in parallel (each with its own scratch): the same choice as
    /// one after the other. `None`: no candidate in the window has a consistent path.
    fn judge_tree_candidates(
        &mut self,
        meshes: &mut [NetworkMesh; 2],
        cands: &[(u32, u32)],
        tree_traces: &mut FxHashMap<(u32, u32), TreeTrace>,
    ) -> Option<TreeChoice> {
        let mut chosen: Option<TreeChoice> = None;
        let mut judged_valid = 0usize;
        warm_both(meshes);
        let window = &cands[..cands.len().min(CANDIDATES * MAX_BATCHES)];
        let mut next = 0;
        'judge: while next < window.len() {
            let todo: Vec<(u32, u32)> = window[next..]
                .iter()
                .filter(|c| !tree_traces.contains_key(c))
                .take(CANDIDATES)
                .copied()
                .collect();
            let shared = &*meshes;
            // The geodesic distance bounds the target's path length only while the target has
            // no local splits (a split edge can open a shortcut).
            let unsplit = self.stats.local_splits[1] == 0;
            let (comb, frames, geodesic) = (&self.comb, &self.frames, &self.order.geodesic);
            let traced: Vec<_> = todo
                .par_iter()
                .zip(self.pool.par_iter_mut())
                .map(|(&(leaf, anchor), sc)| {
                    let bound = unsplit.then(|| geodesic[1][leaf as usize][anchor as usize]);
                    try_tree_path(shared, sc, comb, frames, leaf, anchor, bound)
                })
                .collect();
            tree_traces.extend(todo.into_iter().zip(traced));
            while next < window.len() && tree_traces.contains_key(&window[next]) {
                let (leaf, anchor) = window[next];
                next += 1;
                if let Some((sector, paths)) = &tree_traces[&(leaf, anchor)].found {
                    self.stats.candidates_evaluated += 1;
                    judged_valid += 1;
                    let detour = detour_ratio(meshes, geodesic, leaf, anchor, paths);
                    if chosen.as_ref().is_none_or(|c| detour < c.0) {
                        chosen = Some((detour, leaf, anchor, *sector, paths.clone()));
                    }
                    if detour <= STRAIGHT {
                        break 'judge;
                    }
                } else {
                    self.stats.rejected_no_consistent_path += 1;
                }
            }
        }
        self.stats.rejected_detour += judged_valid.saturating_sub(usize::from(chosen.is_some()));
        chosen
    }

    /// Split phase: diagonals of regions with more than three corners, unjoined feature pairs
    /// first, then the same order and straightness rule as the tree phase, until every region
    /// is a triangle (3u − 6 paths).
    ///
    /// A diagonal's trace depends only on its region (searches cannot leave it: its sides are
    /// paths) and on the mesh; so a trace stays valid while its region's corners are unchanged
    /// and no local split has touched the mesh. Traces are kept between steps under that key: a
    /// step splits one region, and the other regions' candidates need not be traced again.
    ///
    /// Errors: no valid diagonal, or as [`trace_fixed`].
    fn split_phase(&mut self, meshes: &mut [NetworkMesh; 2]) -> Result<()> {
        let max_paths = 3 * self.order.features() - 6;
        let mut traces: FxHashMap<(Corner, Corner), DiagonalTrace> = FxHashMap::default();
        while self.comb.ends.len() < max_paths {
            let regions = self.comb.regions();
            let cands = self.diagonal_candidates(&regions);
            if cands.is_empty() {
                return Err(CvpError::argument(
                    "features",
                    "no valid diagonal: the feature configuration cannot be triangulated consistently",
                ));
            }
            let (ca, cb, paths) = match self.judge_diagonals(meshes, &regions, &cands, &mut traces)
            {
                Some((_, ca, cb, p)) => (ca, cb, p),
                None => {
                    let (_, _, _, ca, cb, _) = cands[0];
                    let (comb, names) = (&self.comb, self.names);
                    let [r0, r1] = on_both(meshes, |_, m| trace_fixed(m, comb, ca, cb, names));
                    let (p0, n0) = r0?;
                    let (p1, n1) = r1?;
                    self.stats.local_splits[0] += n0;
                    self.stats.local_splits[1] += n1;
                    // Local splits may have changed the meshes anywhere: no trace is known
                    // valid.
                    traces.clear();
                    (ca, cb, [p0, p1])
                }
            };
            let p = self
                .comb
                .add_path(ca.feature, ca.after, cb.feature, cb.after);
            for (m, path) in meshes.iter_mut().zip(paths) {
                m.commit(p, path);
            }
            self.stats.split_paths += 1;
        }
        Ok(())
    }

    /// Every diagonal of every region with more than three corners (corner pairs not adjacent
    /// around the region and not of the same feature), sorted stably by (joined, tier, combined
    /// distance): ties keep region/corner order, so the order is deterministic. Counts the
    /// pairs skipped and the joined ones in the stats.
    fn diagonal_candidates(&mut self, regions: &[Region]) -> Vec<DiagonalCandidate> {
        let mut cands: Vec<DiagonalCandidate> = Vec::new();
        for (ri, reg) in regions.iter().enumerate() {
            let k = reg.corners.len();
            if k <= 3 {
                continue;
            }
            for i in 0..k {
                for j in i + 2..k {
                    if i == 0 && j == k - 1 {
                        continue; // adjacent around the cycle
                    }
                    let (ca, cb) = (reg.corners[i], reg.corners[j]);
                    if ca.feature == cb.feature {
                        self.stats.rejected_same_feature += 1;
                        continue;
                    }
                    let joined = self.comb.connected(ca.feature, cb.feature);
                    if joined {
                        self.stats.rejected_already_joined += 1;
                    }
                    cands.push((
                        joined,
                        self.order.tier(ca.feature, cb.feature),
                        self.order.combined(ca.feature, cb.feature),
                        ca,
                        cb,
                        ri,
                    ));
                }
            }
        }
        cands.sort_by(|a, b| {
            (a.0, a.1, a.2)
                .partial_cmp(&(b.0, b.1, b.2))
                .unwrap_or(Ordering::Equal)
        });
        cands
    }

    /// Judges the diagonals of the best class in order (a second path between two joined
    /// features only when nothing else is left), as if traced one after the other; the ones
    /// without a valid kept trace are traced CANDIDATES at a time, in parallel. Returns the
    /// first straight one, else the least detouring one; `None` when none has a consistent path.
    fn judge_diagonals(
        &mut self,
        meshes: &[NetworkMesh; 2],
        regions: &[Region],
        cands: &[DiagonalCandidate],
        traces: &mut FxHashMap<(Corner, Corner), DiagonalTrace>,
    ) -> Option<(f64, Corner, Corner, [Vec<u32>; 2])> {
        let joined_best = cands[0].0;
        let n_class = cands.iter().take_while(|c| c.0 == joined_best).count();
        let window = &cands[..n_class.min(CANDIDATES * MAX_BATCHES)];
        let valid = |traces: &FxHashMap<_, (Vec<Corner>, _)>, c: &DiagonalCandidate| {
            traces
                .get(&(c.3, c.4))
                .is_some_and(|(corners, _)| *corners == regions[c.5].corners)
        };
        let mut chosen: Option<(f64, Corner, Corner, [Vec<u32>; 2])> = None;
        let mut judged_valid = 0usize;
        let mut next = 0;
        'judge: while next < window.len() {
            let todo: Vec<(Corner, Corner, usize)> = window[next..]
                .iter()
                .filter(|c| !valid(traces, c))
                .take(CANDIDATES)
                .map(|c| (c.3, c.4, c.5))
                .collect();
            let (comb, frames) = (&self.comb, &self.frames);
            let traced: Vec<_> = todo
                .par_iter()
                .zip(self.pool.par_iter_mut())
                .map(|(&(ca, cb, _), sc)| try_diagonal(meshes, sc, comb, frames, ca, cb))
                .collect();
            for (&(ca, cb, ri), t) in todo.iter().zip(traced) {
                traces.insert((ca, cb), (regions[ri].corners.clone(), t));
            }
            while next < window.len() && valid(traces, &window[next]) {
                let (_, _, _, ca, cb, _) = window[next];
                next += 1;
                if let Some(paths) = &traces[&(ca, cb)].1 {
                    self.stats.candidates_evaluated += 1;
                    judged_valid += 1;
                    let detour =
                        detour_ratio(meshes, &self.order.geodesic, ca.feature, cb.feature, paths);
                    if chosen.as_ref().is_none_or(|c| detour < c.0) {
                        chosen = Some((detour, ca, cb, paths.clone()));
                    }
                    if detour <= STRAIGHT {
                        break 'judge;
                    }
                } else {
                    self.stats.rejected_no_consistent_path += 1;
                }
            }
        }
        self.stats.rejected_detour += judged_valid.saturating_sub(usize::from(chosen.is_some()));
        chosen
    }
}

/// Drops the kept tree traces a new path leaf → anchor (`paths`, both meshes) may have changed:
/// a kept trace is still what a new search would find unless its anchor's sectors changed (a
/// path now ends there) or one of its searches reached a vertex the new path takes (a search's
/// answer depends only on the vertices it reached).
///
/// `taken` is a scratch mark per vertex and mesh, all false on entry and on return.
fn keep_untouched_traces(
    tree_traces: &mut FxHashMap<(u32, u32), TreeTrace>,
    taken: &mut [Vec<bool>; 2],
    leaf: u32,
    anchor: u32,
    paths: &[Vec<u32>; 2],
) {
    for (k, path) in paths.iter().enumerate() {
        // Local splits add vertices after the marks were sized: grow them (new vertices false).
        if let Some(&top) = path.iter().max() {
            if taken[k].len() <= top as usize {
                taken[k].resize(top as usize + 1, false);
            }
        }
        for &v in &path[1..path.len() - 1] {
            taken[k][v as usize] = true;
        }
    }
    tree_traces.retain(|&(l, a), t| {
        l != leaf
            && a != anchor
            && (0..2).all(|k| {
                t.touched[k]
                    .iter()
                    .all(|&v| !taken[k].get(v as usize).copied().unwrap_or(false))
            })
    });
    for (k, path) in paths.iter().enumerate() {
        for &v in &path[1..path.len() - 1] {
            taken[k][v as usize] = false;
        }
    }
}

/// A diagonal's trace, kept with the corners of the region it was traced in (its validity key):
/// the paths on both meshes, or `None` when no path was found.
type DiagonalTrace = (Vec<Corner>, Option<[Vec<u32>; 2]>);

/// A tree path candidate: (detour ratio, leaf, anchor, sector at the anchor, paths on both meshes).
type TreeChoice = (f64, u32, u32, Option<u32>, [Vec<u32>; 2]);

/// Loud check: on both meshes, the geometric CCW order of paths around every feature equals the
/// shared rotation system.
fn check_rotations(meshes: &mut [NetworkMesh; 2], comb: &Combinatorics) -> Result<()> {
    for m in meshes.iter_mut() {
        for f in 0..comb.rot.len() as u32 {
            let rot = &comb.rot[f as usize];
            let v = m.feature_vertex[f as usize];
            let ring = m.mesh.ring(v).to_vec();
            let mut order: Vec<(usize, u32)> = rot
                .iter()
                .map(|&p| {
                    (
                        ring.iter()
                            .position(|&r| r == m.slot_vertex(comb, p, f))
                            .unwrap_or(usize::MAX),
                        p,
                    )
                })
                .collect();
            order.sort_unstable();
            let geo: Vec<u32> = order.iter().map(|x| x.1).collect();
            let start = geo
                .iter()
                .position(|&p| Some(&p) == rot.first())
                .unwrap_or(0);
            let rotated: Vec<u32> = geo[start..].iter().chain(&geo[..start]).copied().collect();
            if &rotated != rot || order.iter().any(|x| x.0 == usize::MAX) {
                return Err(CvpError::mesh(
                    &m.name,
                    format!("feature {f}"),
                    "internal check failed: path order around the feature differs from the shared network",
                ));
            }
        }
    }
    Ok(())
}
