//! Binding weights carried through the surface map, cut to the strongest few per vertex.

use glam::DVec3;

use crate::cross::SurfacePoints;

/// A vertex's weights as (joint, weight) in increasing joint order, summing to 1 (or empty).
pub type SparseWeights = Vec<(u16, f64)>;

/// Per source vertex, its (up to 8) influences merged by joint and normalized to sum 1 (in f64;
/// a vertex whose weights sum to 0 keeps none).
pub fn source_weights(joints: &[[u16; 8]], weights: &[[f32; 8]]) -> Vec<SparseWeights> {
    joints
        .iter()
        .zip(weights)
        .map(|(j, w)| {
            let mut acc: SparseWeights = Vec::with_capacity(8);
            for (&jj, &ww) in j.iter().zip(w) {
                if ww == 0.0 {
                    continue;
                }
                match acc.binary_search_by_key(&jj, |e| e.0) {
                    Ok(i) => acc[i].1 += ww as f64,
                    Err(i) => acc.insert(i, (jj, ww as f64)),
                }
            }
            let total: f64 = acc.iter().map(|e| e.1).sum();
            if total > 0.0 {
                for e in acc.iter_mut() {
                    e.1 /= total;
                }
            }
            acc
        })
        .collect()
}

/// Weights at every image point: Σ_k bary_k · weights(corner_k), summed in corner order, on
/// `faces` of the source (raw faces: weights live on the file's vertices). Vertices without an
/// image (`face < 0`) take the weights of the nearest vertex that has one (ties: the lower
/// index), so nothing is dropped; they are counted in the second return value.
pub fn interpolate_weights(
    source: &[SparseWeights],
    faces: &[[u32; 3]],
    images: &SurfacePoints,
    target_positions: &[DVec3],
) -> (Vec<SparseWeights>, usize) {
    let mut out: Vec<SparseWeights> = images
        .face
        .iter()
        .zip(&images.bary)
        .map(|(&f, b)| {
            if f < 0 {
                return Vec::new();
            }
            let mut acc: SparseWeights = Vec::new();
            for (k, &v) in faces[f as usize].iter().enumerate() {
                for &(j, w) in &source[v as usize] {
                    match acc.binary_search_by_key(&j, |e| e.0) {
                        Ok(i) => acc[i].1 += b[k] * w,
                        Err(i) => acc.insert(i, (j, b[k] * w)),
                    }
                }
            }
            acc
        })
        .collect();
    let with_image: Vec<usize> = (0..out.len()).filter(|&v| images.face[v] >= 0).collect();
    let without: Vec<usize> = (0..out.len()).filter(|&v| images.face[v] < 0).collect();
    for &v in &without {
        let x = target_positions[v];
        let nearest = with_image.iter().copied().min_by(|&a, &b| {
            let (da, db) = (target_positions[a] - x, target_positions[b] - x);
            let da = da.x * da.x + da.y * da.y + da.z * da.z;
            let db = db.x * db.x + db.y * db.y + db.z * db.z;
            da.total_cmp(&db).then(a.cmp(&b))
        });
        if let Some(n) = nearest {
            out[v] = out[n].clone();
        }
    }
    (out, without.len())
}

/// The strongest `k` influences of every vertex, renormalized to sum 1 in f32: (joints, weights)
/// row-major, `k` per vertex. Ties keep the lower joint; weights below 1e-6 are dropped; unused
/// slots are joint 0 with weight 0; the f32 rounding residue goes onto the largest slot, so each
/// row sums to 1 within f32 rounding (glTF's tolerance is far wider). A vertex with no weight at all gets joint 0
/// with weight 1.
pub fn top_k(weights: &[SparseWeights], k: usize) -> (Vec<u16>, Vec<f32>) {
    let mut joints = Vec::with_capacity(weights.len() * k);
    let mut out = Vec::with_capacity(weights.len() * k);
    for w in weights {
        let mut order: Vec<(u16, f64)> = w.clone();
        order.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        let mut slot: Vec<(u16, f64)> = (0..k)
            .map(|i| order.get(i).copied().unwrap_or((0, 0.0)))
            .map(|(j, x)| (j, if x.max(0.0) < 1e-6 { 0.0 } else { x.max(0.0) }))
            .collect();
        let total: f64 = slot.iter().map(|e| e.1).sum();
        let mut w32: Vec<f32> = slot
            .iter()
            .map(|e| {
                if total > 0.0 {
                    (e.1 / total) as f32
                } else {
                    0.0
                }
            })
            .collect();
        let sum32: f32 = w32.iter().sum();
        w32[0] += 1.0f32 - sum32;
        for (s, &x) in slot.iter_mut().zip(&w32) {
            joints.push(if x > 0.0 { s.0 } else { 0 });
            out.push(x);
        }
    }
    (joints, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn top_k_keeps_the_strongest_and_sums_to_one() {
        let w = vec![
            vec![(0, 0.1), (3, 0.4), (5, 0.4), (7, 0.05), (9, 0.05)],
            vec![],
            vec![(2, 1.0)],
        ];
        let (j, x) = top_k(&w, 4);
        assert_eq!(&j[..4], &[3, 5, 0, 7]);
        assert_eq!(x[..4].iter().sum::<f32>(), 1.0);
        assert_eq!(&j[4..8], &[0; 4]);
        assert_eq!(&x[4..8], &[1.0, 0.0, 0.0, 0.0]);
        assert_eq!(
            (&j[8..12], &x[8..12]),
            (&[2u16, 0, 0, 0][..], &[1.0f32, 0.0, 0.0, 0.0][..])
        );
    }

    #[test]
    fn source_weights_merge_repeated_joints() {
        let j = [[4, 4, 1, 0, 0, 0, 0, 0]];
        let w = [[0.25, 0.25, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0]];
        assert_eq!(source_weights(&j, &w), vec![vec![(1, 0.5), (4, 0.5)]]);
    }
}
