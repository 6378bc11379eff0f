//! A refinable copy of a closed surface that remembers where every point came from.
//!
//! The path network needs room to pass: it splits edges and faces (Steiner vertices) and may
//! subdivide uniformly. All of that happens on a [`WorkingMesh`]; each working triangle records the
//! original face it lies in and the barycentric coordinates of its corners in that face, so any
//! point of the working mesh maps back exactly to (original face, barycentrics).

use rustc_hash::FxHashMap;

use glam::DVec3;

/// Original-face id of triangles that cap a filled hole (they belong to no file face).
pub const CAP_FACE: u32 = u32::MAX;
const NO_FACE: u32 = u32::MAX;

#[inline]
pub fn edge_key(a: u32, b: u32) -> u64 {
    ((a.min(b) as u64) << 32) | a.max(b) as u64
}

/// A closed, consistently oriented triangle mesh with incremental adjacency.
///
/// Invariants: every edge has exactly two faces (closed 2-manifold); face orientation is
/// consistent; `vertex_faces[v]` lists exactly the faces containing `v`.
#[derive(Debug, Clone)]
pub struct WorkingMesh {
    pub positions: Vec<DVec3>,
    pub faces: Vec<[u32; 3]>,
    /// Original face of each working face ([`CAP_FACE`] for hole caps).
    pub face_origin: Vec<u32>,
    /// Barycentric coordinates of each corner inside its original face.
    pub corner_bary: Vec<[DVec3; 3]>,
    vertex_faces: Vec<Vec<u32>>,
    edge_faces: FxHashMap<u64, [u32; 2]>,
    ring_cache: Vec<Option<Vec<u32>>>,
    /// Steiner vertices added by edge splits, face splits and subdivision.
    pub steiner_vertices: usize,
}

impl WorkingMesh {
    /// Builds the working copy. `origin[f]` is the original face of face `f` (or [`CAP_FACE`]);
    /// the corners of non-cap faces get unit barycentrics. Contract: closed, oriented manifold.
    pub fn new(positions: Vec<DVec3>, faces: Vec<[u32; 3]>, origin: Vec<u32>) -> WorkingMesh {
        let corner_bary = vec![[DVec3::X, DVec3::Y, DVec3::Z]; faces.len()];
        let mut m = WorkingMesh {
            positions,
            faces,
            face_origin: origin,
            corner_bary,
            vertex_faces: Vec::new(),
            edge_faces: FxHashMap::default(),
            ring_cache: Vec::new(),
            steiner_vertices: 0,
        };
        m.rebuild_adjacency();
        m
    }

    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    fn rebuild_adjacency(&mut self) {
        let n = self.positions.len();
        self.vertex_faces = vec![Vec::new(); n];
        self.edge_faces =
            FxHashMap::with_capacity_and_hasher(self.faces.len() * 3 / 2, Default::default());
        for (f, face) in self.faces.iter().enumerate() {
            for k in 0..3 {
                self.vertex_faces[face[k] as usize].push(f as u32);
                let e = self
                    .edge_faces
                    .entry(edge_key(face[k], face[(k + 1) % 3]))
                    .or_insert([NO_FACE; 2]);
                if e[0] == NO_FACE {
                    e[0] = f as u32;
                } else {
                    e[1] = f as u32;
                }
            }
        }
        self.ring_cache = vec![None; n];
    }

    /// Faces on either side of edge (a, b); `None` when (a, b) is not an edge.
    pub fn edge_faces(&self, a: u32, b: u32) -> Option<[u32; 2]> {
        self.edge_faces.get(&edge_key(a, b)).copied()
    }

    pub fn is_edge(&self, a: u32, b: u32) -> bool {
        self.edge_faces.contains_key(&edge_key(a, b))
    }

    /// The face that traverses a → b (the one on the left of the directed edge).
    pub fn face_with_directed_edge(&self, a: u32, b: u32) -> Option<u32> {
        let [f0, f1] = self.edge_faces(a, b)?;
        [f0, f1].into_iter().find(|&f| {
            f != NO_FACE && {
                let t = self.faces[f as usize];
                (0..3).any(|k| t[k] == a && t[(k + 1) % 3] == b)
            }
        })
    }

    /// The one-ring of `v` in counter-clockwise order (seen from outside), starting at its
    /// smallest neighbour so that the order is deterministic.
    pub fn ring(&mut self, v: u32) -> &[u32] {
        if self.ring_cache[v as usize].is_none() {
            let r = self.compute_ring(v);
            self.ring_cache[v as usize] = Some(r);
        }
        self.ring_cache[v as usize].as_deref().expect("just filled")
    }

    /// Fills the ring cache of `v` if needed (so that [`WorkingMesh::cached_ring`] can borrow).
    pub fn warm_ring(&mut self, v: u32) {
        if self.ring_cache[v as usize].is_none() {
            let r = self.compute_ring(v);
            self.ring_cache[v as usize] = Some(r);
        }
    }

    /// The cached one-ring of `v`; call [`WorkingMesh::warm_ring`] first.
    pub fn cached_ring(&self, v: u32) -> &[u32] {
        self.ring_cache[v as usize]
            .as_deref()
            .expect("warm_ring first")
    }

    /// Like [`WorkingMesh::ring`] without caching (for shared borrows).
    pub fn compute_ring(&self, v: u32) -> Vec<u32> {
        let mut next: Vec<(u32, u32)> = self.vertex_faces[v as usize]
            .iter()
            .map(|&f| {
                let t = self.faces[f as usize];
                let k = t
                    .iter()
                    .position(|&x| x == v)
                    .expect("vertex_faces is exact");
                (t[(k + 1) % 3], t[(k + 2) % 3])
            })
            .collect();
        next.sort_unstable();
        let Some(&(start, _)) = next.first() else {
            return Vec::new();
        };
        let mut ring = Vec::with_capacity(next.len());
        let mut cur = start;
        for _ in 0..next.len() {
            ring.push(cur);
            match next.binary_search_by_key(&cur, |e| e.0) {
                Ok(i) => cur = next[i].1,
                Err(_) => break,
            }
            if cur == start {
                break;
            }
        }
        ring
    }

    fn touch(&mut self, vs: &[u32]) {
        for &v in vs {
            if (v as usize) < self.ring_cache.len() {
                self.ring_cache[v as usize] = None;
            }
        }
    }

    fn add_vertex(&mut self, p: DVec3) -> u32 {
        self.positions.push(p);
        self.vertex_faces.push(Vec::new());
        self.ring_cache.push(None);
        self.steiner_vertices += 1;
        (self.positions.len() - 1) as u32
    }

    fn replace_edge_face(&mut self, a: u32, b: u32, old: u32, new: u32) {
        let e = self
            .edge_faces
            .get_mut(&edge_key(a, b))
            .expect("edge exists");
        for s in e.iter_mut() {
            if *s == old {
                *s = new;
                return;
            }
        }
        panic!("face {old} not on edge ({a}, {b})");
    }

    fn bary_of(&self, f: u32, v: u32) -> DVec3 {
        let t = self.faces[f as usize];
        let k = t.iter().position(|&x| x == v).expect("vertex of face");
        self.corner_bary[f as usize][k]
    }

    /// Splits edge (a, b) at its midpoint; returns the new vertex. Both faces are split in two.
    pub fn split_edge(&mut self, a: u32, b: u32) -> u32 {
        let f1 = self.face_with_directed_edge(a, b).expect("a→b is an edge");
        let f2 = self.face_with_directed_edge(b, a).expect("b→a is an edge");
        let third = |t: [u32; 3]| t.into_iter().find(|&x| x != a && x != b).expect("triangle");
        let (c, d) = (
            third(self.faces[f1 as usize]),
            third(self.faces[f2 as usize]),
        );
        let m = self.add_vertex(0.5 * (self.positions[a as usize] + self.positions[b as usize]));
        let (ba1, bb1, bc1) = (
            self.bary_of(f1, a),
            self.bary_of(f1, b),
            self.bary_of(f1, c),
        );
        let (ba2, bb2, bd2) = (
            self.bary_of(f2, a),
            self.bary_of(f2, b),
            self.bary_of(f2, d),
        );
        let (o1, o2) = (self.face_origin[f1 as usize], self.face_origin[f2 as usize]);
        let f3 = self.faces.len() as u32;
        let f4 = f3 + 1;
        self.faces[f1 as usize] = [a, m, c];
        self.corner_bary[f1 as usize] = [ba1, 0.5 * (ba1 + bb1), bc1];
        self.faces.push([m, b, c]);
        self.corner_bary.push([0.5 * (ba1 + bb1), bb1, bc1]);
        self.face_origin.push(o1);
        self.faces[f2 as usize] = [b, m, d];
        self.corner_bary[f2 as usize] = [bb2, 0.5 * (ba2 + bb2), bd2];
        self.faces.push([m, a, d]);
        self.corner_bary.push([0.5 * (ba2 + bb2), ba2, bd2]);
        self.face_origin.push(o2);

        self.vertex_faces[a as usize].retain(|&f| f != f2);
        self.vertex_faces[a as usize].push(f4);
        self.vertex_faces[b as usize].retain(|&f| f != f1);
        self.vertex_faces[b as usize].push(f3);
        self.vertex_faces[c as usize].push(f3);
        self.vertex_faces[d as usize].push(f4);
        self.vertex_faces[m as usize] = vec![f1, f3, f2, f4];

        self.edge_faces.remove(&edge_key(a, b));
        self.edge_faces.insert(edge_key(a, m), [f1, f4]);
        self.edge_faces.insert(edge_key(m, b), [f3, f2]);
        self.edge_faces.insert(edge_key(m, c), [f1, f3]);
        self.edge_faces.insert(edge_key(m, d), [f2, f4]);
        self.replace_edge_face(b, c, f1, f3);
        self.replace_edge_face(a, d, f2, f4);
        self.touch(&[a, b, c, d, m]);
        m
    }

    /// Splits face `f` at its centroid into three; returns the new vertex.
    pub fn split_face(&mut self, f: u32) -> u32 {
        let [a, b, c] = self.faces[f as usize];
        let [ba, bb, bc] = self.corner_bary[f as usize];
        let o = self.face_origin[f as usize];
        let p =
            (self.positions[a as usize] + self.positions[b as usize] + self.positions[c as usize])
                / 3.0;
        let x = self.add_vertex(p);
        let bx = (ba + bb + bc) / 3.0;
        let f5 = self.faces.len() as u32;
        let f6 = f5 + 1;
        self.faces[f as usize] = [a, b, x];
        self.corner_bary[f as usize] = [ba, bb, bx];
        self.faces.push([b, c, x]);
        self.corner_bary.push([bb, bc, bx]);
        self.face_origin.push(o);
        self.faces.push([c, a, x]);
        self.corner_bary.push([bc, ba, bx]);
        self.face_origin.push(o);
        self.vertex_faces[a as usize].push(f6);
        self.vertex_faces[b as usize].push(f5);
        self.vertex_faces[c as usize].retain(|&g| g != f);
        self.vertex_faces[c as usize].extend([f5, f6]);
        self.vertex_faces[x as usize] = vec![f, f5, f6];
        self.replace_edge_face(b, c, f, f5);
        self.replace_edge_face(c, a, f, f6);
        self.edge_faces.insert(edge_key(a, x), [f, f6]);
        self.edge_faces.insert(edge_key(b, x), [f, f5]);
        self.edge_faces.insert(edge_key(c, x), [f5, f6]);
        self.touch(&[a, b, c, x]);
        x
    }

    /// Midpoint (1→4) subdivision of every face. Returns the midpoint vertex of every old edge,
    /// keyed by [`edge_key`]. The surface does not move: midpoints lie on the old edges.
    pub fn subdivide(&mut self) -> FxHashMap<u64, u32> {
        let mut mid: FxHashMap<u64, u32> =
            FxHashMap::with_capacity_and_hasher(self.faces.len() * 3 / 2, Default::default());
        let old_faces = std::mem::take(&mut self.faces);
        let old_bary = std::mem::take(&mut self.corner_bary);
        let old_origin = std::mem::take(&mut self.face_origin);
        let mut faces = Vec::with_capacity(old_faces.len() * 4);
        let mut bary = Vec::with_capacity(old_faces.len() * 4);
        let mut origin = Vec::with_capacity(old_faces.len() * 4);
        // Midpoints in a deterministic order: by face, then corner.
        for t in &old_faces {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                mid.entry(edge_key(a, b)).or_insert_with(|| {
                    self.positions
                        .push(0.5 * (self.positions[a as usize] + self.positions[b as usize]));
                    self.steiner_vertices += 1;
                    (self.positions.len() - 1) as u32
                });
            }
        }
        for (f, t) in old_faces.iter().enumerate() {
            let [a, b, c] = *t;
            let [ba, bb, bc] = old_bary[f];
            let (ab, bc_, ca) = (
                mid[&edge_key(a, b)],
                mid[&edge_key(b, c)],
                mid[&edge_key(c, a)],
            );
            let (mab, mbc, mca) = (0.5 * (ba + bb), 0.5 * (bb + bc), 0.5 * (bc + ba));
            faces.extend([[a, ab, ca], [ab, b, bc_], [ca, bc_, c], [ab, bc_, ca]]);
            bary.extend([
                [ba, mab, mca],
                [mab, bb, mbc],
                [mca, mbc, bc],
                [mab, mbc, mca],
            ]);
            origin.extend([old_origin[f]; 4]);
        }
        self.faces = faces;
        self.corner_bary = bary;
        self.face_origin = origin;
        self.rebuild_adjacency();
        mid
    }

    /// Position of barycentric point `w` in working face `f`.
    pub fn point_in_face(&self, f: u32, w: DVec3) -> DVec3 {
        let [a, b, c] = self.faces[f as usize].map(|v| self.positions[v as usize]);
        a * w.x + b * w.y + c * w.z
    }

    /// Original (face, barycentrics) of barycentric point `w` in working face `f`.
    pub fn original_location(&self, f: u32, w: DVec3) -> (u32, DVec3) {
        let [b0, b1, b2] = self.corner_bary[f as usize];
        (self.face_origin[f as usize], b0 * w.x + b1 * w.y + b2 * w.z)
    }

    /// A working face containing vertex `v`, and `v`'s barycentric position in it.
    pub fn vertex_location(&self, v: u32) -> (u32, DVec3) {
        let f = *self.vertex_faces[v as usize]
            .iter()
            .min()
            .expect("vertex has faces");
        let k = self.faces[f as usize]
            .iter()
            .position(|&x| x == v)
            .expect("corner");
        let mut w = DVec3::ZERO;
        w[k] = 1.0;
        (f, w)
    }

    /// Checks the closed-manifold invariants (used by tests and debug builds).
    pub fn check_invariants(&self) -> Result<(), String> {
        for (&k, faces) in &self.edge_faces {
            if faces.contains(&NO_FACE) {
                return Err(format!("edge {k:x} has one face"));
            }
        }
        if self.edge_faces.len() * 2 != self.faces.len() * 3 {
            return Err("edge count does not match a closed triangle mesh".into());
        }
        for v in 0..self.positions.len() as u32 {
            let r = self.compute_ring(v);
            if r.len() != self.vertex_faces[v as usize].len() {
                return Err(format!("vertex {v}: one-ring is not a single cycle"));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn octahedron() -> WorkingMesh {
        let (p, f) = crate::test_meshes::octahedron();
        let o = (0..f.len() as u32).collect();
        WorkingMesh::new(p, f, o)
    }

    #[test]
    fn rings_are_ccw_cycles() {
        let mut m = octahedron();
        // Around +Z (vertex 4) seen from outside: +X, +Y, −X, −Y.
        assert_eq!(m.ring(4), &[0, 2, 1, 3]);
        m.check_invariants().unwrap();
    }

    #[test]
    fn splits_keep_the_surface_and_the_origin() {
        let mut m = octahedron();
        let x = m.split_edge(0, 2);
        assert_eq!(m.positions[x as usize], DVec3::new(0.5, 0.5, 0.0));
        let y = m.split_face(0);
        m.check_invariants().unwrap();
        m.subdivide();
        m.check_invariants().unwrap();
        assert_eq!(m.faces.len(), (8 + 2 + 2) * 4);
        // Every working corner is the interpolation of its original face's corners.
        let orig = octahedron();
        for (f, t) in m.faces.iter().enumerate() {
            for (&v, w) in t.iter().zip(m.corner_bary[f]) {
                let o = m.face_origin[f] as usize;
                let [a, b, c] = orig.faces[o].map(|v| orig.positions[v as usize]);
                let p = a * w.x + b * w.y + c * w.z;
                assert!((p - m.positions[v as usize]).length() < 1e-12);
            }
        }
        assert!(y > x && m.steiner_vertices > 2);
    }
}
