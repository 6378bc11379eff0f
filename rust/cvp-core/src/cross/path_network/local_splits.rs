//! Local splits: when a trace finds no way through, the mesh is split locally to make room (a
//! face split, spoke splits, chord splits), within a budget of rounds per path and mesh.

use super::combinatorics::Combinatorics;
use super::network_mesh::NetworkMesh;

/// Local split rounds allowed by default for one path on one mesh before giving up.
pub const SPLIT_ROUNDS: usize = 4;

impl NetworkMesh {
    /// Makes room at feature `f` in sector `after`: a free neighbour in that sector.
    fn make_room(&mut self, comb: &Combinatorics, f: u32, after: Option<u32>) {
        let v = self.feature_vertex[f as usize];
        let slots = self.sector_slots(comb, f, after);
        if slots.is_empty() {
            let q = after.expect("a feature without paths has a non-empty ring");
            let face = self
                .mesh
                .face_with_directed_edge(v, self.slot_vertex(comb, q, f))
                .expect("wedge face after a path");
            self.mesh.split_face(face);
        } else if slots.iter().all(|&s| !self.is_free(s)) {
            for s in slots {
                if !self.is_path_edge(v, s) && self.mesh.is_edge(v, s) {
                    self.mesh.split_edge(v, s);
                }
            }
        }
        self.grow_owner();
    }

    /// Splits every chord: a non-path edge whose two ends are both taken (features or path
    /// vertices). Returns how many were split.
    pub fn split_chords(&mut self) -> usize {
        let mut chords: Vec<(u32, u32)> = Vec::new();
        for t in &self.mesh.faces {
            for k in 0..3 {
                let (a, b) = (t[k].min(t[(k + 1) % 3]), t[k].max(t[(k + 1) % 3]));
                if !self.is_free(a) && !self.is_free(b) && !self.is_path_edge(a, b) {
                    chords.push((a, b));
                }
            }
        }
        chords.sort_unstable();
        chords.dedup();
        for &(a, b) in &chords {
            self.mesh.split_edge(a, b);
        }
        self.grow_owner();
        chords.len()
    }

    pub(super) fn split_for(
        &mut self,
        comb: &Combinatorics,
        a: u32,
        start: Option<u32>,
        b: u32,
        end: Option<u32>,
    ) {
        self.make_room(comb, a, start);
        match end {
            Some(q) => self.make_room(comb, b, Some(q)),
            None if comb.rot[b as usize].is_empty() => self.make_room(comb, b, None),
            None => {
                for q in comb.rot[b as usize].clone() {
                    self.make_room(comb, b, Some(q));
                }
            }
        }
        self.split_chords();
    }
}
