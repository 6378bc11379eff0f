//! Welding render vertices by position.
//!
//! Render meshes duplicate vertices along UV and normal seams; the maps need one vertex per
//! surface point. Welding keeps both directions of the correspondence so every result can be
//! reported on the file's own vertices.

use rustc_hash::FxHashMap;

use glam::DVec3;

/// The result of [`weld_by_position`].
#[derive(Debug, Clone, PartialEq)]
pub struct Weld {
    /// For each raw vertex, its welded vertex.
    pub welded_of_raw: Vec<u32>,
    /// For each welded vertex, the first raw vertex (in file order) that was merged into it.
    pub raw_of_welded: Vec<u32>,
    /// Welded positions: the position of that first raw vertex.
    pub positions: Vec<DVec3>,
}

impl Weld {
    pub fn welded_count(&self) -> usize {
        self.positions.len()
    }

    /// Re-indexes faces onto welded vertices.
    pub fn remap_faces(&self, faces: &[[u32; 3]]) -> Vec<[u32; 3]> {
        faces
            .iter()
            .map(|f| f.map(|v| self.welded_of_raw[v as usize]))
            .collect()
    }
}

/// Merges vertices closer than `tolerance` (Euclidean) to an earlier vertex.
///
/// Contract: a vertex joins the *earliest* welded vertex within `tolerance` of it (greedy, in file
/// order), so the result is deterministic and welded vertex `k` is represented by the `k`-th new
/// position met in file order. `tolerance == 0` merges exactly equal positions only. Runs in
/// expected O(n) using a hash grid with cells of size `tolerance`.
pub fn weld_by_position(positions: &[DVec3], tolerance: f64) -> Weld {
    let mut welded_of_raw = Vec::with_capacity(positions.len());
    let mut raw_of_welded = Vec::new();
    let mut welded_positions: Vec<DVec3> = Vec::new();
    if tolerance > 0.0 {
        let cell = |p: DVec3| -> [i64; 3] { (p / tolerance).floor().to_array().map(|c| c as i64) };
        let mut grid: FxHashMap<[i64; 3], Vec<u32>> = FxHashMap::default();
        for (i, &p) in positions.iter().enumerate() {
            let c = cell(p);
            let mut found: Option<u32> = None;
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        if let Some(list) = grid.get(&[c[0] + dx, c[1] + dy, c[2] + dz]) {
                            for &w in list {
                                if welded_positions[w as usize].distance(p) <= tolerance
                                    && found.is_none_or(|f| w < f)
                                {
                                    found = Some(w);
                                }
                            }
                        }
                    }
                }
            }
            let w = found.unwrap_or_else(|| {
                let w = welded_positions.len() as u32;
                welded_positions.push(p);
                raw_of_welded.push(i as u32);
                grid.entry(c).or_default().push(w);
                w
            });
            welded_of_raw.push(w);
        }
    } else {
        let mut exact: FxHashMap<[u64; 3], u32> = FxHashMap::default();
        for (i, &p) in positions.iter().enumerate() {
            // -0.0 and 0.0 are the same point.
            let key = (p + DVec3::ZERO)
                .to_array()
                .map(|c| if c == 0.0 { 0 } else { c.to_bits() });
            let w = *exact.entry(key).or_insert_with(|| {
                welded_positions.push(p);
                raw_of_welded.push(i as u32);
                (welded_positions.len() - 1) as u32
            });
            welded_of_raw.push(w);
        }
    }
    Weld {
        welded_of_raw,
        raw_of_welded,
        positions: welded_positions,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn welds_within_tolerance_and_keeps_both_maps() {
        let p = vec![
            DVec3::ZERO,
            DVec3::X,
            DVec3::new(1e-9, 0.0, 0.0),
            DVec3::new(1.0, 1e-9, 0.0),
            DVec3::Y,
        ];
        let w = weld_by_position(&p, 1e-6);
        assert_eq!(w.welded_of_raw, vec![0, 1, 0, 1, 2]);
        assert_eq!(w.raw_of_welded, vec![0, 1, 4]);
        for (raw, &wv) in w.welded_of_raw.iter().enumerate() {
            assert!(w.positions[wv as usize].distance(p[raw]) <= 1e-6);
        }
        let exact = weld_by_position(&p, 0.0);
        assert_eq!(exact.welded_count(), 5);
    }
}
