//! Combinatorial topology of a triangle soup: edges, components, boundaries, manifoldness, genus.
//!
//! Everything here is purely combinatorial (indices only), except component areas. Faces that
//! repeat a vertex index must be removed by the caller (see [`crate::mesh::surface`]); they have no
//! well-defined edges.

use glam::DVec3;
#[cfg(feature = "solve")]
use rayon::slice::ParallelSliceMut;

/// Union-find with path halving; deterministic (the smaller index becomes the root).
#[derive(Debug, Clone)]
pub struct UnionFind {
    parent: Vec<u32>,
}

impl UnionFind {
    pub fn new(n: usize) -> Self {
        UnionFind {
            parent: (0..n as u32).collect(),
        }
    }

    pub fn find(&mut self, mut x: u32) -> u32 {
        while self.parent[x as usize] != x {
            let grand = self.parent[self.parent[x as usize] as usize];
            self.parent[x as usize] = grand;
            x = grand;
        }
        x
    }

    pub fn union(&mut self, a: u32, b: u32) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
            self.parent[hi as usize] = lo;
        }
    }
}

/// Per-component summary.
#[derive(Debug, Clone, PartialEq)]
pub struct ComponentInfo {
    pub faces: usize,
    pub vertices: usize,
    pub edges: usize,
    pub boundary_loops: usize,
    /// V − E + F of the component.
    pub euler_characteristic: i64,
    /// (2 − χ − b) / 2 for an orientable manifold component, `None` otherwise.
    pub genus: Option<i64>,
    pub area: f64,
    /// No boundary edges.
    pub closed: bool,
    /// No non-manifold edge or vertex.
    pub manifold: bool,
    /// Every interior edge is traversed in opposite directions by its two faces.
    pub consistently_oriented: bool,
}

/// Edge adjacency of a triangle mesh plus everything the later stages check.
#[derive(Debug, Clone)]
pub struct Topology {
    pub vertex_count: usize,
    /// Undirected edges as `(min, max)`, sorted.
    pub edges: Vec<[u32; 2]>,
    /// For each face, the edges `(v0 v1)`, `(v1 v2)`, `(v2 v0)` as indices into `edges`.
    pub face_edges: Vec<[u32; 3]>,
    /// CSR adjacency edge → incident faces.
    edge_face_offsets: Vec<u32>,
    edge_face_list: Vec<u32>,
    /// Component id of each face (components numbered by their smallest face).
    pub component_of_face: Vec<u32>,
    pub components: Vec<ComponentInfo>,
    /// Closed boundary loops as vertex cycles, oriented like the faces' half-edges.
    pub boundary_loops: Vec<Vec<u32>>,
    /// Component id of each boundary loop.
    pub boundary_loop_component: Vec<u32>,
    /// Edges with more than two incident faces.
    pub non_manifold_edges: Vec<[u32; 2]>,
    /// Vertices whose incident faces form more than one edge-connected fan.
    pub non_manifold_vertices: Vec<u32>,
    /// Edges whose two faces traverse them in the same direction.
    pub misoriented_edges: Vec<[u32; 2]>,
}

impl Topology {
    /// Builds the adjacency of `faces` over `vertex_count` vertices.
    ///
    /// Contract: every index `< vertex_count` and no face repeats an index (panics otherwise:
    /// callers validate first). `positions` is used only for component areas.
    pub fn build(positions: &[DVec3], faces: &[[u32; 3]]) -> Topology {
        let vertex_count = positions.len();
        let nf = faces.len();
        debug_assert!(faces
            .iter()
            .all(|f| f[0] != f[1] && f[1] != f[2] && f[0] != f[2]));

        // Undirected edges by sorting the 3F half-edge keys.
        let mut keyed: Vec<(u64, u32)> = Vec::with_capacity(3 * nf);
        for (f, face) in faces.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = (face[k], face[(k + 1) % 3]);
                let key = ((a.min(b) as u64) << 32) | a.max(b) as u64;
                keyed.push((key, (3 * f + k) as u32));
            }
        }
        // The keys are distinct (each carries its half-edge): both sorts give the same order.
        #[cfg(feature = "solve")]
        keyed.par_sort_unstable();
        #[cfg(not(feature = "solve"))]
        keyed.sort_unstable();
        let mut edges = Vec::new();
        let mut face_edges = vec![[0u32; 3]; nf];
        let mut edge_face_offsets = vec![0u32];
        let mut edge_face_list = Vec::with_capacity(3 * nf);
        let mut i = 0;
        while i < keyed.len() {
            let key = keyed[i].0;
            let e = edges.len() as u32;
            edges.push([(key >> 32) as u32, key as u32]);
            while i < keyed.len() && keyed[i].0 == key {
                let he = keyed[i].1 as usize;
                face_edges[he / 3][he % 3] = e;
                edge_face_list.push((he / 3) as u32);
                i += 1;
            }
            edge_face_offsets.push(edge_face_list.len() as u32);
        }

        let mut topo = Topology {
            vertex_count,
            edges,
            face_edges,
            edge_face_offsets,
            edge_face_list,
            component_of_face: Vec::new(),
            components: Vec::new(),
            boundary_loops: Vec::new(),
            boundary_loop_component: Vec::new(),
            non_manifold_edges: Vec::new(),
            non_manifold_vertices: Vec::new(),
            misoriented_edges: Vec::new(),
        };
        topo.classify_edges(faces);
        topo.find_non_manifold_vertices(faces);
        topo.find_components(positions, faces);
        topo.trace_boundary_loops(faces);
        topo.summarize_components(faces);
        topo
    }

    /// Faces incident to edge `e`.
    pub fn edge_faces(&self, e: usize) -> &[u32] {
        &self.edge_face_list
            [self.edge_face_offsets[e] as usize..self.edge_face_offsets[e + 1] as usize]
    }

    pub fn is_boundary_edge(&self, e: usize) -> bool {
        self.edge_faces(e).len() == 1
    }

    /// True when the whole mesh is one closed, consistently oriented 2-manifold component.
    pub fn is_closed_manifold(&self) -> bool {
        self.components.len() == 1
            && self.non_manifold_edges.is_empty()
            && self.non_manifold_vertices.is_empty()
            && self.misoriented_edges.is_empty()
            && self.boundary_loops.is_empty()
    }

    fn classify_edges(&mut self, faces: &[[u32; 3]]) {
        for e in 0..self.edges.len() {
            let inc = self.edge_faces(e);
            if inc.len() > 2 {
                self.non_manifold_edges.push(self.edges[e]);
            } else if inc.len() == 2 {
                let [a, b] = self.edges[e];
                let forward = |f: u32| {
                    let face = faces[f as usize];
                    (0..3).any(|k| face[k] == a && face[(k + 1) % 3] == b)
                };
                if forward(inc[0]) == forward(inc[1]) {
                    self.misoriented_edges.push(self.edges[e]);
                }
            }
        }
    }

    fn find_non_manifold_vertices(&mut self, faces: &[[u32; 3]]) {
        // Vertex → incident faces (CSR).
        let mut counts = vec![0u32; self.vertex_count + 1];
        for face in faces {
            for &v in face {
                counts[v as usize + 1] += 1;
            }
        }
        for v in 0..self.vertex_count {
            counts[v + 1] += counts[v];
        }
        let mut fill = counts.clone();
        let mut list = vec![0u32; 3 * faces.len()];
        for (f, face) in faces.iter().enumerate() {
            for &v in face {
                list[fill[v as usize] as usize] = f as u32;
                fill[v as usize] += 1;
            }
        }
        // Faces around v are fans joined through shared edges containing v.
        let mut local: Vec<(u32, usize)> = Vec::new();
        for v in 0..self.vertex_count {
            let inc = &list[counts[v] as usize..counts[v + 1] as usize];
            if inc.len() < 2 {
                continue;
            }
            local.clear();
            let mut uf = UnionFind::new(inc.len());
            for (slot, &f) in inc.iter().enumerate() {
                let face = faces[f as usize];
                for k in 0..3 {
                    let e = self.face_edges[f as usize][k];
                    let [a, b] = self.edges[e as usize];
                    if (a == v as u32 || b == v as u32) && face.contains(&(v as u32)) {
                        match local.iter().find(|(le, _)| *le == e) {
                            Some(&(_, first)) => uf.union(first as u32, slot as u32),
                            None => local.push((e, slot)),
                        }
                    }
                }
            }
            let mut roots: Vec<u32> = (0..inc.len() as u32).map(|s| uf.find(s)).collect();
            roots.sort_unstable();
            roots.dedup();
            if roots.len() > 1 {
                self.non_manifold_vertices.push(v as u32);
            }
        }
    }

    fn find_components(&mut self, _positions: &[DVec3], faces: &[[u32; 3]]) {
        let mut uf = UnionFind::new(self.vertex_count);
        for face in faces {
            uf.union(face[0], face[1]);
            uf.union(face[1], face[2]);
        }
        let mut id_of_root = vec![u32::MAX; self.vertex_count];
        let mut next = 0u32;
        self.component_of_face = faces
            .iter()
            .map(|face| {
                let r = uf.find(face[0]) as usize;
                if id_of_root[r] == u32::MAX {
                    id_of_root[r] = next;
                    next += 1;
                }
                id_of_root[r]
            })
            .collect();
        self.components = vec![
            ComponentInfo {
                faces: 0,
                vertices: 0,
                edges: 0,
                boundary_loops: 0,
                euler_characteristic: 0,
                genus: None,
                area: 0.0,
                closed: true,
                manifold: true,
                consistently_oriented: true,
            };
            next as usize
        ];
        for (f, face) in faces.iter().enumerate() {
            let c = &mut self.components[self.component_of_face[f] as usize];
            c.faces += 1;
            let [a, b, cpos] = face.map(|v| _positions[v as usize]);
            c.area += 0.5 * (b - a).cross(cpos - a).length();
        }
    }

    fn trace_boundary_loops(&mut self, faces: &[[u32; 3]]) {
        // Boundary half-edges a→b, grouped by their start vertex (sorted for determinism).
        let mut half: Vec<(u32, u32, u32)> = Vec::new(); // (a, b, face)
        for e in 0..self.edges.len() {
            if self.is_boundary_edge(e) {
                let f = self.edge_faces(e)[0];
                let face = faces[f as usize];
                let [x, y] = self.edges[e];
                let fwd = (0..3).any(|k| face[k] == x && face[(k + 1) % 3] == y);
                let (a, b) = if fwd { (x, y) } else { (y, x) };
                half.push((a, b, f));
            }
        }
        half.sort_unstable();
        let mut used = vec![false; half.len()];
        let first_from = |v: u32, half: &[(u32, u32, u32)]| half.partition_point(|h| h.0 < v);
        for start in 0..half.len() {
            if used[start] {
                continue;
            }
            used[start] = true;
            let mut lp = vec![half[start].0];
            let comp = self.component_of_face[half[start].2 as usize];
            let mut cur = half[start].1;
            let mut guard = 0usize;
            while cur != half[start].0 && guard <= half.len() {
                guard += 1;
                lp.push(cur);
                let mut i = first_from(cur, &half);
                let mut next = None;
                while i < half.len() && half[i].0 == cur {
                    if !used[i] {
                        next = Some(i);
                        break;
                    }
                    i += 1;
                }
                match next {
                    Some(i) => {
                        used[i] = true;
                        cur = half[i].1;
                    }
                    None => break, // only on non-manifold boundaries; the loop stays open
                }
            }
            self.boundary_loops.push(lp);
            self.boundary_loop_component.push(comp);
        }
    }

    fn summarize_components(&mut self, faces: &[[u32; 3]]) {
        let nc = self.components.len();
        let mut seen_vertex = vec![u32::MAX; self.vertex_count];
        for (f, face) in faces.iter().enumerate() {
            let c = self.component_of_face[f];
            for &v in face {
                if seen_vertex[v as usize] != c {
                    seen_vertex[v as usize] = c;
                    self.components[c as usize].vertices += 1;
                }
            }
        }
        let mut bad_edge = vec![false; nc];
        let mut bad_orient = vec![false; nc];
        for e in 0..self.edges.len() {
            let (n_inc, f0) = (self.edge_faces(e).len(), self.edge_faces(e)[0]);
            let c = self.component_of_face[f0 as usize] as usize;
            self.components[c].edges += 1;
            if n_inc == 1 {
                self.components[c].closed = false;
            }
            if n_inc > 2 {
                bad_edge[c] = true;
            }
        }
        for e in &self.misoriented_edges {
            let idx = self
                .edges
                .binary_search(e)
                .expect("misoriented edge is an edge");
            bad_orient[self.component_of_face[self.edge_faces(idx)[0] as usize] as usize] = true;
        }
        for &v in &self.non_manifold_vertices {
            if seen_vertex[v as usize] != u32::MAX {
                bad_edge[seen_vertex[v as usize] as usize] = true;
            }
        }
        for &c in &self.boundary_loop_component {
            self.components[c as usize].boundary_loops += 1;
        }
        for (c, info) in self.components.iter_mut().enumerate() {
            info.manifold = !bad_edge[c];
            info.consistently_oriented = !bad_orient[c];
            info.euler_characteristic =
                info.vertices as i64 - info.edges as i64 + info.faces as i64;
            let twice_genus = 2 - info.euler_characteristic - info.boundary_loops as i64;
            info.genus = (info.manifold
                && info.consistently_oriented
                && twice_genus >= 0
                && twice_genus % 2 == 0)
                .then_some(twice_genus / 2);
        }
    }
}

/// Closes every boundary loop with a fan around a new vertex at the loop's centroid
/// (a single triangle for a loop of three). New faces follow the orientation of their neighbours.
///
/// Returns the new positions (old ones first, unchanged) and faces (old ones first, unchanged),
/// so indices into the input stay valid. Contract: `loops` are the boundary loops of `faces` as
/// returned by [`Topology::build`].
pub fn fill_holes(
    positions: &[DVec3],
    faces: &[[u32; 3]],
    loops: &[Vec<u32>],
) -> (Vec<DVec3>, Vec<[u32; 3]>) {
    let mut p = positions.to_vec();
    let mut f = faces.to_vec();
    for lp in loops {
        let n = lp.len();
        if n < 3 {
            continue;
        }
        // Boundary half-edges run a→b in their face; the cap must run b→a.
        if n == 3 {
            f.push([lp[2], lp[1], lp[0]]);
            continue;
        }
        let centroid = lp.iter().map(|&v| positions[v as usize]).sum::<DVec3>() / n as f64;
        let c = p.len() as u32;
        p.push(centroid);
        for k in 0..n {
            f.push([lp[(k + 1) % n], lp[k], c]);
        }
    }
    (p, f)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An octahedron: closed, genus 0, 6 vertices, 12 edges, 8 faces.
    pub(crate) use crate::test_meshes::octahedron;

    #[test]
    fn octahedron_is_a_closed_sphere() {
        let (p, f) = octahedron();
        let t = Topology::build(&p, &f);
        assert_eq!(t.edges.len(), 12);
        assert!(t.is_closed_manifold());
        assert_eq!(t.components[0].euler_characteristic, 2);
        assert_eq!(t.components[0].genus, Some(0));
    }

    #[test]
    fn open_mesh_has_a_loop_and_filling_closes_it() {
        let (p, mut f) = octahedron();
        f.truncate(4); // upper half: a square hole around the equator
        let t = Topology::build(&p, &f);
        assert_eq!(t.boundary_loops.len(), 1);
        assert_eq!(t.boundary_loops[0].len(), 4);
        assert_eq!(t.components[0].genus, Some(0));
        assert!(!t.components[0].closed);
        let (p2, f2) = fill_holes(&p, &f, &t.boundary_loops);
        let t2 = Topology::build(&p2, &f2);
        assert!(t2.is_closed_manifold(), "{:?}", t2.misoriented_edges);
        assert_eq!(t2.components[0].genus, Some(0));
    }

    #[test]
    fn detects_non_manifold_edge_vertex_and_orientation() {
        let (mut p, mut f) = octahedron();
        // A fin on edge (0, 2): three faces on one edge.
        p.push(DVec3::new(1.0, 1.0, 1.0));
        f.push([0, 2, 6]);
        let t = Topology::build(&p, &f);
        assert_eq!(t.non_manifold_edges, vec![[0, 2]]);
        assert!(!t.components[0].manifold);

        // Two tetrahedra sharing only vertex 0: a non-manifold vertex, one component.
        let p: Vec<DVec3> = (0..7)
            .map(|i| DVec3::new(i as f64, (i * i) as f64, (i % 3) as f64))
            .collect();
        let tet = |a: u32, b: u32, c: u32, d: u32| vec![[a, b, c], [a, c, d], [a, d, b], [b, d, c]];
        let mut f = tet(0, 1, 2, 3);
        f.extend(tet(0, 4, 5, 6));
        let t = Topology::build(&p, &f);
        assert_eq!(t.non_manifold_vertices, vec![0]);
        assert_eq!(t.components.len(), 1);
        assert!(t.non_manifold_edges.is_empty());

        // Flip one face: its three edges become misoriented.
        let (p, mut f) = octahedron();
        f[0] = [0, 4, 2];
        let t = Topology::build(&p, &f);
        assert_eq!(t.misoriented_edges.len(), 3);
        assert_eq!(t.components[0].genus, None);
    }

    #[test]
    fn counts_components() {
        let (p, f) = octahedron();
        let mut p2 = p.clone();
        p2.extend(p.iter().map(|q| *q + DVec3::splat(5.0)));
        let mut f2 = f.clone();
        f2.extend(f.iter().map(|face| face.map(|v| v + 6)));
        let t = Topology::build(&p2, &f2);
        assert_eq!(t.components.len(), 2);
        assert_eq!(t.component_of_face[8], 1);
    }
}
