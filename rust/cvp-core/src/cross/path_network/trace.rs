//! Tracing one candidate on both meshes: without local splits (kept between steps while valid),
//! or, when nothing fits, with local splits until a path is found.

use super::build::NetworkStats;
use super::candidates::{path_length, scale_free};
use super::combinatorics::{Combinatorics, Corner};
use super::guide::{guide_from, Frames};
use super::network_mesh::{diag, on_both, NetworkMesh, Scratch};
use crate::error::{CvpError, Result};

/// A traced path and its length.
pub(super) type Candidate = Option<(f64, Vec<u32>)>;

/// What one tree candidate's trace found, and the vertices its searches depended on.
pub(super) struct TreeTrace {
    pub(super) found: Option<(Option<u32>, [Vec<u32>; 2])>,
    /// Per mesh, every vertex a search of this trace reached (see [`Scratch::touched`]).
    pub(super) touched: [Vec<u32>; 2],
}

/// Traces tree path leaf → anchor without refining: the source first, in each sector of the
/// anchor, then the target guided by it; the common sector with the shortest pair wins.
/// `target_lower_bound` (a length no target path can undercut) lets it skip hopeless sectors.
pub(super) fn try_tree_path(
    meshes: &[NetworkMesh; 2],
    sc: &mut [Scratch; 2],
    comb: &Combinatorics,
    frames: &Frames,
    leaf: u32,
    anchor: u32,
    target_lower_bound: Option<f64>,
) -> TreeTrace {
    let mut touched: [Vec<u32>; 2] = Default::default();
    let sectors: Vec<Option<u32>> = if comb.rot[anchor as usize].is_empty() {
        vec![None]
    } else {
        comb.rot[anchor as usize].iter().map(|&q| Some(q)).collect()
    };
    let [sc0, sc1] = sc;
    let s0 = meshes[0].search(sc0, comb, leaf, None, anchor, None, &sectors);
    touched[0].extend_from_slice(&sc0.touched);
    let mut firsts: Vec<(f64, usize, Vec<u32>)> = Vec::new();
    for (k, &q) in sectors.iter().enumerate() {
        if let Some((l0, p0)) = meshes[0].best_into(sc0, comb, &s0, leaf, anchor, q) {
            firsts.push((l0, k, p0));
        }
    }
    firsts.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let mut best: Option<(f64, usize, [Vec<u32>; 2])> = None;
    for (l0, k, p0) in firsts.into_iter().take(3) {
        // No target path is shorter than the features' geodesic distance (while the target is
        // without local splits: a split can open shortcuts), so a sector whose source path alone leaves
        // no room below the best pair cannot win: its target search is skipped.
        if let (Some(lb), Some(b)) = (target_lower_bound, best.as_ref()) {
            if scale_free(meshes, l0, lb) >= b.0 {
                continue;
            }
        }
        let guide = guide_from(meshes, frames, leaf, anchor, &p0);
        let s1 = meshes[1].search(sc1, comb, leaf, None, anchor, Some(&guide), &sectors[k..=k]);
        touched[1].extend_from_slice(&sc1.touched);
        if let Some((_, p1)) = meshes[1].best_into(sc1, comb, &s1, leaf, anchor, sectors[k]) {
            let score = scale_free(meshes, l0, path_length(&meshes[1], &p1));
            if best.as_ref().is_none_or(|b| score < b.0) {
                best = Some((score, k, [p0, p1]));
            }
        }
    }
    TreeTrace {
        found: best.map(|(_, k, paths)| (sectors[k], paths)),
        touched,
    }
}

/// Traces diagonal ca → cb without refining: the source first, the target guided by it.
pub(super) fn try_diagonal(
    meshes: &[NetworkMesh; 2],
    sc: &mut [Scratch; 2],
    comb: &Combinatorics,
    frames: &Frames,
    ca: Corner,
    cb: Corner,
) -> Option<[Vec<u32>; 2]> {
    let [sc0, sc1] = sc;
    let (_, p0) = meshes[0].best_between(sc0, comb, ca, cb, None)?;
    let guide = guide_from(meshes, frames, ca.feature, cb.feature, &p0);
    let (_, p1) = meshes[1].best_between(sc1, comb, ca, cb, Some(&guide))?;
    Some([p0, p1])
}

pub(super) fn trace_tree_path(
    meshes: &mut [NetworkMesh; 2],
    comb: &Combinatorics,
    leaf: u32,
    anchor: u32,
    names: &[String],
    stats: &mut NetworkStats,
) -> Result<(Option<u32>, [Vec<u32>; 2])> {
    let sectors: Vec<Option<u32>> = if comb.rot[anchor as usize].is_empty() {
        vec![None]
    } else {
        comb.rot[anchor as usize].iter().map(|&q| Some(q)).collect()
    };
    for _round in 0..=meshes[0].split_rounds {
        // Per mesh, per sector: the best (length, path) into that sector.
        let mut options: [Vec<Candidate>; 2] = on_both(meshes, |_, m| {
            m.warm_all_rings();
            let mut sc = std::mem::take(&mut m.scratch);
            let s = m.search(&mut sc, comb, leaf, None, anchor, None, &sectors);
            let found = sectors
                .iter()
                .map(|&q| m.best_into(&sc, comb, &s, leaf, anchor, q))
                .collect();
            m.scratch = sc;
            found
        });
        let mut best: Option<(f64, usize)> = None;
        for (k, _) in sectors.iter().enumerate() {
            if let (Some((l0, _)), Some((l1, _))) = (&options[0][k], &options[1][k]) {
                let score = l0 / diag(&meshes[0].mesh) + l1 / diag(&meshes[1].mesh);
                if best.is_none_or(|(b, _)| score < b) {
                    best = Some((score, k));
                }
            }
        }
        if let Some((_, k)) = best {
            let p0 = options[0][k].take().expect("checked").1;
            let p1 = options[1][k].take().expect("checked").1;
            return Ok((sectors[k], [p0, p1]));
        }
        // Split locally on every mesh on which no sector was reachable (or both when each reaches
        // different sectors).
        let any = |m: usize| options[m].iter().any(Option::is_some);
        let split = [0, 1].map(|m| !any(m) || (any(0) && any(1)));
        on_both(meshes, |k, m| {
            if split[k] {
                m.split_for(comb, leaf, None, anchor, None);
            }
        });
        for (count, split) in stats.local_splits.iter_mut().zip(split) {
            *count += usize::from(split);
        }
    }
    Err(no_path_error(meshes, leaf, anchor, names))
}

/// The path between two fixed corners on one mesh, refining the mesh (at most
/// `split_rounds` times) until one exists; returns it with the number of local split rounds.
pub(super) fn trace_fixed(
    m: &mut NetworkMesh,
    comb: &Combinatorics,
    ca: Corner,
    cb: Corner,
    names: &[String],
) -> Result<(Vec<u32>, usize)> {
    for round in 0..=m.split_rounds {
        m.warm_all_rings();
        let mut sc = std::mem::take(&mut m.scratch);
        let found = m.best_between(&mut sc, comb, ca, cb, None);
        m.scratch = sc;
        if let Some((_, path)) = found {
            return Ok((path, round));
        }
        m.split_for(comb, ca.feature, ca.after, cb.feature, cb.after);
    }
    Err(CvpError::mesh(
        &m.name,
        format!(
            "features '{}' and '{}'",
            names[ca.feature as usize], names[cb.feature as usize]
        ),
        format!(
            "no consistent path found within the local split budget ({} rounds)",
            m.split_rounds
        ),
    ))
}

fn no_path_error(meshes: &[NetworkMesh; 2], a: u32, b: u32, names: &[String]) -> CvpError {
    CvpError::mesh(
        format!("{} / {}", meshes[0].name, meshes[1].name),
        format!(
            "features '{}' and '{}'",
            names[a as usize], names[b as usize]
        ),
        format!(
            "no consistent path found within the local split budget ({} rounds)",
            meshes[0].split_rounds
        ),
    )
}
