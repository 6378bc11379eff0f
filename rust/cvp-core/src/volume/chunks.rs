//! Sums over fixed face chunks, parallel over points or over chunks: the same bits for every
//! thread count.

use glam::DVec3;
use rayon::prelude::*;

use super::cage::FACE_CHUNK;

/// For every point, `chunk(x, faces range)` over fixed chunks of [`FACE_CHUNK`] faces combined in
/// chunk order with `combine`, starting from `init`. Parallel over points, or over the chunks of
/// each point when there are few points; the same result either way.
pub(super) fn chunked_face_sums<C, K>(
    points: &[DVec3],
    n_faces: usize,
    chunk: C,
    combine: K,
    init: f64,
) -> Vec<f64>
where
    C: Fn(DVec3, std::ops::Range<usize>) -> f64 + Sync,
    K: Fn(f64, f64) -> f64 + Sync,
{
    let n_chunks = n_faces.div_ceil(FACE_CHUNK);
    let range = |c: usize| c * FACE_CHUNK..((c + 1) * FACE_CHUNK).min(n_faces);
    if parallel_over_faces(points.len()) {
        points
            .iter()
            .map(|&x| {
                let parts: Vec<f64> = (0..n_chunks)
                    .into_par_iter()
                    .map(|c| chunk(x, range(c)))
                    .collect();
                parts.into_iter().fold(init, &combine)
            })
            .collect()
    } else {
        points
            .par_iter()
            .map(|&x| {
                (0..n_chunks)
                    .map(|c| chunk(x, range(c)))
                    .fold(init, &combine)
            })
            .collect()
    }
}

/// Few points (fewer than 4 per thread): parallelize over the faces of each point instead.
pub(super) fn parallel_over_faces(points: usize) -> bool {
    points < 4 * rayon::current_num_threads()
}
