//! Quadric-error decimation by half-edge collapses (Garland & Heckbert 1997), for the *proxy*
//! meshes that large characters are mapped through (docs/method.md §1.4).
//!
//! A half-edge collapse removes one vertex and moves none, so every vertex of the result is one
//! of the input's: a proxy vertex stands for an input vertex exactly (features stay where they
//! were given, per-vertex data such as skin weights carries over by index). A collapse is made
//! only when the surface stays a 2-manifold of the same topology (the link condition), no face
//! turns over or degenerates into a sliver, and no boundary loop changes (boundary vertices are
//! never removed). Collapses are taken cheapest first by the summed plane quadrics of the faces
//! the removed vertices had; ties go to the lower vertex indices, so the result is deterministic.

use std::cmp::Ordering;

use glam::DVec3;
use rustc_hash::FxHashMap;

use crate::error::{CvpError, Result};

/// Smallest cosine between a face's normal before and after a collapse (about 78°): a larger
/// turn is a fold in the making.
const MIN_NORMAL_COS: f64 = 0.2;
/// Smallest shape quality `4√3·area / Σ edge²` (1 for an equilateral triangle) a collapse may
/// create: slivers make the later path tracing and patch maps ill-conditioned.
const MIN_FACE_QUALITY: f64 = 0.05;

/// Largest valence a collapse may leave its kept vertex with: high-valence fans (which flat
/// regions, where every quadric is zero, would otherwise grow) give the path tracing thin wedges.
const MAX_VALENCE: usize = 12;
/// Weight of the squared edge length (times the removed vertex's area) added to the quadric
/// error: in flat regions, where the quadrics cannot tell collapses apart, short edges go first
/// and the result stays evenly spaced.
const LENGTH_WEIGHT: f64 = 1e-2;

/// A decimated mesh whose vertices are a subset of the input's.
#[derive(Debug, Clone, PartialEq)]
pub struct Decimation {
    /// Input vertex of each kept vertex, ascending.
    pub kept: Vec<u32>,
    /// Faces over the kept vertices (indices into `kept`), in input face order.
    pub faces: Vec<[u32; 3]>,
}

/// Plane quadric `Σ area · (n·x + d)²` as the 10 entries of its symmetric 4 × 4 matrix.
#[derive(Debug, Clone, Copy, Default)]
struct Quadric([f64; 10]);

impl Quadric {
    fn of_plane(n: DVec3, d: f64, w: f64) -> Quadric {
        Quadric([
            w * n.x * n.x,
            w * n.x * n.y,
            w * n.x * n.z,
            w * n.x * d,
            w * n.y * n.y,
            w * n.y * n.z,
            w * n.y * d,
            w * n.z * n.z,
            w * n.z * d,
            w * d * d,
        ])
    }
    fn add(&mut self, o: &Quadric) {
        for (a, b) in self.0.iter_mut().zip(o.0.iter()) {
            *a += b;
        }
    }
    fn error(&self, a: &Quadric, p: DVec3) -> f64 {
        let q: [f64; 10] = std::array::from_fn(|i| self.0[i] + a.0[i]);
        let (x, y, z) = (p.x, p.y, p.z);
        q[0] * x * x
            + 2.0 * q[1] * x * y
            + 2.0 * q[2] * x * z
            + 2.0 * q[3] * x
            + q[4] * y * y
            + 2.0 * q[5] * y * z
            + 2.0 * q[6] * y
            + q[7] * z * z
            + 2.0 * q[8] * z
            + q[9]
    }
}

/// Removable vertices by the cost of their cheapest collapse: a binary min-heap with a position
/// index, so a vertex's key is updated in place (a lazy heap of edge candidates grows stale
/// entries by the million on a 200k-vertex mesh, and popping them dominated the run time).
struct VertexQueue {
    /// (cost, target) of each vertex's cheapest collapse.
    key: Vec<(f64, u32)>,
    heap: Vec<u32>,
    /// Place of each vertex in `heap`, `u32::MAX` when absent.
    pos: Vec<u32>,
}

impl VertexQueue {
    fn new(n: usize) -> Self {
        VertexQueue {
            key: vec![(f64::INFINITY, u32::MAX); n],
            heap: Vec::new(),
            pos: vec![u32::MAX; n],
        }
    }
    /// Cheapest first, then the lower vertex index.
    fn less(&self, a: u32, b: u32) -> bool {
        match self.key[a as usize].0.total_cmp(&self.key[b as usize].0) {
            Ordering::Less => true,
            Ordering::Greater => false,
            Ordering::Equal => a < b,
        }
    }
    fn swap(&mut self, i: usize, j: usize) {
        self.heap.swap(i, j);
        self.pos[self.heap[i] as usize] = i as u32;
        self.pos[self.heap[j] as usize] = j as u32;
    }
    fn up(&mut self, mut i: usize) {
        while i > 0 {
            let parent = (i - 1) / 2;
            if !self.less(self.heap[i], self.heap[parent]) {
                break;
            }
            self.swap(i, parent);
            i = parent;
        }
    }
    fn down(&mut self, mut i: usize) {
        loop {
            let (l, r) = (2 * i + 1, 2 * i + 2);
            let mut m = i;
            if l < self.heap.len() && self.less(self.heap[l], self.heap[m]) {
                m = l;
            }
            if r < self.heap.len() && self.less(self.heap[r], self.heap[m]) {
                m = r;
            }
            if m == i {
                break;
            }
            self.swap(i, m);
            i = m;
        }
    }
    /// Sets `v`'s key; an infinite cost takes it out of the queue.
    fn set(&mut self, v: u32, cost: f64, to: u32) {
        if !cost.is_finite() {
            self.remove(v);
            return;
        }
        self.key[v as usize] = (cost, to);
        let i = self.pos[v as usize];
        if i == u32::MAX {
            self.pos[v as usize] = self.heap.len() as u32;
            self.heap.push(v);
            self.up(self.heap.len() - 1);
        } else {
            self.up(i as usize);
            self.down(self.pos[v as usize] as usize);
        }
    }
    fn remove(&mut self, v: u32) {
        let i = self.pos[v as usize];
        if i == u32::MAX {
            return;
        }
        let i = i as usize;
        let last = self.heap.len() - 1;
        self.swap(i, last);
        self.heap.pop();
        self.pos[v as usize] = u32::MAX;
        if i < self.heap.len() {
            self.down(i);
            self.up(i);
        }
    }
    fn first(&self) -> Option<u32> {
        self.heap.first().copied()
    }
}

fn face_quality(a: DVec3, b: DVec3, c: DVec3) -> f64 {
    let area2 = (b - a).cross(c - a).length();
    let l2 = (b - a).length_squared() + (c - b).length_squared() + (a - c).length_squared();
    if l2 <= 0.0 {
        return 0.0;
    }
    // 4√3 · area / Σ l² with area = area2 / 2.
    2.0 * 3f64.sqrt() * area2 / l2
}

struct Decimator<'a> {
    p: &'a [DVec3],
    faces: Vec<[u32; 3]>,
    face_alive: Vec<bool>,
    vertex_faces: Vec<Vec<u32>>,
    quadric: Vec<Quadric>,
    /// Area of the faces each vertex has absorbed (a third of each of its faces at the start).
    area: Vec<f64>,
    removable: Vec<bool>,
    queue: VertexQueue,
    /// Collapses of a vertex found invalid since its neighbourhood last changed.
    refused: Vec<Vec<u32>>,
}

impl Decimator<'_> {
    fn neighbours(&self, v: u32, out: &mut Vec<u32>) {
        out.clear();
        for &f in &self.vertex_faces[v as usize] {
            for &w in &self.faces[f as usize] {
                if w != v {
                    out.push(w);
                }
            }
        }
        out.sort_unstable();
        out.dedup();
    }

    fn cost(&self, from: u32, to: u32) -> f64 {
        let (f, t) = (from as usize, to as usize);
        self.quadric[f].error(&self.quadric[t], self.p[t])
            + LENGTH_WEIGHT * self.area[f] * self.p[f].distance_squared(self.p[t])
    }

    /// Re-queues `u` by its cheapest collapse not refused since its neighbourhood changed.
    fn update(&mut self, u: u32) {
        if !self.removable[u as usize] {
            return;
        }
        let mut best = (f64::INFINITY, u32::MAX);
        // `u` is interior: each neighbour follows it in exactly one of its faces.
        for &f in &self.vertex_faces[u as usize] {
            let t = self.faces[f as usize];
            let k = t.iter().position(|&x| x == u).unwrap_or(0);
            let w = t[(k + 1) % 3];
            if self.refused[u as usize].contains(&w) {
                continue;
            }
            let c = self.cost(u, w);
            if c < best.0 || (c == best.0 && w < best.1) {
                best = (c, w);
            }
        }
        self.queue.set(u, best.0, best.1);
    }

    /// Brings `w`'s key up to date after `u` collapsed into its neighbour `v`.
    fn relax(&mut self, w: u32, u: u32, v: u32) {
        let wi = w as usize;
        if !self.removable[wi] {
            return;
        }
        let (best, to) = self.queue.key[wi];
        if to == u || to == v || !self.refused[wi].is_empty() || self.queue.pos[wi] == u32::MAX {
            self.refused[wi].clear();
            self.update(w);
            return;
        }
        let c = self.cost(w, v);
        if c < best || (c == best && v < to) {
            self.queue.set(w, c, v);
        }
    }

    /// Whether collapsing `u` into `v` keeps the surface a manifold of the same topology with
    /// no turned-over or sliver face.
    fn can_collapse(&self, u: u32, v: u32, nu: &[u32], nv: &[u32]) -> bool {
        // Faces on the edge and their far corners.
        let mut opposite = [u32::MAX; 2];
        let mut on_edge = 0;
        for &f in &self.vertex_faces[u as usize] {
            let t = self.faces[f as usize];
            if t.contains(&v) {
                if on_edge == 2 {
                    return false;
                }
                opposite[on_edge] = t
                    .into_iter()
                    .find(|&w| w != u && w != v)
                    .unwrap_or(u32::MAX);
                on_edge += 1;
            }
        }
        // `u` is interior (boundary vertices are not removable), so its edges have two faces.
        if on_edge != 2 || opposite[0] == opposite[1] {
            return false;
        }
        // Link condition: the common neighbours are exactly the two far corners.
        let (mut i, mut j, mut common) = (0, 0, 0);
        while i < nu.len() && j < nv.len() {
            match nu[i].cmp(&nv[j]) {
                Ordering::Less => i += 1,
                Ordering::Greater => j += 1,
                Ordering::Equal => {
                    if nu[i] != opposite[0] && nu[i] != opposite[1] {
                        return false;
                    }
                    common += 1;
                    i += 1;
                    j += 1;
                }
            }
        }
        if common != 2 {
            return false;
        }
        // The far corners each lose an edge: none may be left with fewer than three.
        for &w in &opposite {
            if self.vertex_faces[w as usize].len() <= 3 {
                return false;
            }
        }
        let valence = self.vertex_faces[v as usize].len() + self.vertex_faces[u as usize].len() - 4;
        if valence < 3 || valence > MAX_VALENCE.max(self.vertex_faces[v as usize].len()) {
            return false;
        }
        let pv = self.p[v as usize];
        for &f in &self.vertex_faces[u as usize] {
            let t = self.faces[f as usize];
            if t.contains(&v) {
                continue;
            }
            let [a, b, c] = t.map(|w| self.p[w as usize]);
            let before = (b - a).cross(c - a);
            let [a2, b2, c2] = t.map(|w| if w == u { pv } else { self.p[w as usize] });
            let after = (b2 - a2).cross(c2 - a2);
            let (lb, la) = (before.length(), after.length());
            if la <= 0.0 || lb <= 0.0 || before.dot(after) < MIN_NORMAL_COS * lb * la {
                return false;
            }
            if face_quality(a2, b2, c2) < MIN_FACE_QUALITY.min(face_quality(a, b, c)) {
                return false;
            }
        }
        true
    }

    fn collapse(&mut self, u: u32, v: u32) {
        let faces_u = std::mem::take(&mut self.vertex_faces[u as usize]);
        for f in faces_u {
            let t = &mut self.faces[f as usize];
            if t.contains(&v) {
                self.face_alive[f as usize] = false;
                for w in *t {
                    if w != u {
                        self.vertex_faces[w as usize].retain(|&g| g != f);
                    }
                }
            } else {
                for w in t.iter_mut() {
                    if *w == u {
                        *w = v;
                    }
                }
                self.vertex_faces[v as usize].push(f);
            }
        }
        let qu = self.quadric[u as usize];
        self.quadric[v as usize].add(&qu);
        self.area[v as usize] += self.area[u as usize];
        self.removable[u as usize] = false;
        self.queue.remove(u);
    }
}

/// Decimates a triangle mesh to at most `target_vertices` used vertices by half-edge collapses
/// (see the module docs), never removing a vertex in `locked` or on a boundary.
///
/// The mesh must be an edge-manifold (no edge in more than two faces) with no degenerate face;
/// unused vertices are ignored. Stops early, with more vertices than asked, when no allowed
/// collapse is left. Errors name `mesh`.
pub fn decimate(
    mesh: &str,
    positions: &[DVec3],
    faces: &[[u32; 3]],
    target_vertices: usize,
    locked: &[u32],
) -> Result<Decimation> {
    let n = positions.len();
    super::check_face_indices(mesh, faces, n)?;
    if let Some(&v) = locked.iter().find(|&&v| v as usize >= n) {
        return Err(CvpError::Argument {
            item: format!("decimate {mesh}: locked vertex {v}"),
            message: format!("out of range ({n} vertices)"),
        });
    }
    // The collapses touch a vertex's neighbours' quadrics and faces at random: in a mesh whose
    // vertices and faces are stored in no spatial order (refinements append their midpoints,
    // exporters their parts) that is a cache miss each. Renumber both along a Morton curve.
    let vertex_order = morton_order(positions.iter().copied());
    let mut new_of_old = vec![0u32; n];
    for (new, &old) in vertex_order.iter().enumerate() {
        new_of_old[old as usize] = new as u32;
    }
    let face_order = morton_order(faces.iter().map(|t| {
        (positions[t[0] as usize] + positions[t[1] as usize] + positions[t[2] as usize]) / 3.0
    }));
    let p: Vec<DVec3> = vertex_order
        .iter()
        .map(|&v| positions[v as usize])
        .collect();
    let f: Vec<[u32; 3]> = face_order
        .iter()
        .map(|&fi| faces[fi as usize].map(|v| new_of_old[v as usize]))
        .collect();
    let l: Vec<u32> = locked.iter().map(|&v| new_of_old[v as usize]).collect();
    let inner = decimate_in_order(mesh, &p, &f, target_vertices, &l)
        .map_err(|e| renumber_error(e, &vertex_order, &face_order))?;
    // Back to the input's numbering and order.
    let mut kept: Vec<u32> = inner
        .kept
        .iter()
        .map(|&v| vertex_order[v as usize])
        .collect();
    kept.sort_unstable();
    let mut out_of_old = vec![u32::MAX; n];
    for (i, &v) in kept.iter().enumerate() {
        out_of_old[v as usize] = i as u32;
    }
    let mut faces_out: Vec<(u32, [u32; 3])> = inner
        .faces
        .iter()
        .zip(&inner.face_of)
        .map(|(t, &fi)| {
            (
                face_order[fi as usize],
                t.map(|v| out_of_old[vertex_order[inner.kept[v as usize] as usize] as usize]),
            )
        })
        .collect();
    faces_out.sort_unstable_by_key(|&(fi, _)| fi);
    Ok(Decimation {
        kept,
        faces: faces_out.into_iter().map(|(_, t)| t).collect(),
    })
}

/// Indices of `points` sorted along a Morton (Z-order) curve over their bounding box.
fn morton_order(points: impl Iterator<Item = DVec3> + Clone) -> Vec<u32> {
    let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    for x in points.clone() {
        lo = lo.min(x);
        hi = hi.max(x);
    }
    let scale = ((1u64 << 21) - 1) as f64 / (hi - lo).max_element().max(f64::MIN_POSITIVE);
    let spread = |v: u64| {
        // Bits of a 21-bit value moved to every third place.
        let mut x = v & 0x1f_ffff;
        x = (x | x << 32) & 0x1f_0000_0000_ffff;
        x = (x | x << 16) & 0x1f_0000_ff00_00ff;
        x = (x | x << 8) & 0x100f_00f0_0f00_f00f;
        x = (x | x << 4) & 0x10c3_0c30_c30c_30c3;
        x = (x | x << 2) & 0x1249_2492_4924_9249;
        x
    };
    let mut keyed: Vec<(u64, u32)> = points
        .enumerate()
        .map(|(i, x)| {
            let q = ((x - lo) * scale).max(DVec3::ZERO);
            let c = spread(q.x as u64) | spread(q.y as u64) << 1 | spread(q.z as u64) << 2;
            (c, i as u32)
        })
        .collect();
    keyed.sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
}

/// An error from the renumbered mesh, naming the input's vertex or face.
fn renumber_error(e: CvpError, vertex_order: &[u32], face_order: &[u32]) -> CvpError {
    let CvpError::Mesh {
        mesh,
        item,
        message,
    } = e
    else {
        return e;
    };
    let renamed = |prefix: &str, order: &[u32]| {
        item.strip_prefix(prefix)
            .and_then(|k| k.parse::<usize>().ok())
            .and_then(|k| order.get(k))
            .map(|&old| format!("{prefix}{old}"))
    };
    let item = renamed("vertex ", vertex_order)
        .or_else(|| renamed("face ", face_order))
        .or_else(|| {
            let (a, b) = item.strip_prefix("edge ")?.split_once('-')?;
            let (a, b) = (a.parse::<usize>().ok()?, b.parse::<usize>().ok()?);
            let (a, b) = (*vertex_order.get(a)?, *vertex_order.get(b)?);
            Some(format!("edge {}-{}", a.min(b), a.max(b)))
        })
        .unwrap_or(item);
    CvpError::Mesh {
        mesh,
        item,
        message,
    }
}

/// What [`decimate_in_order`] keeps; `face_of` gives each output face's index in its input.
struct InOrder {
    kept: Vec<u32>,
    faces: Vec<[u32; 3]>,
    face_of: Vec<u32>,
}

/// [`decimate`] on a mesh already in a cache-friendly order.
fn decimate_in_order(
    mesh: &str,
    positions: &[DVec3],
    faces: &[[u32; 3]],
    target_vertices: usize,
    locked: &[u32],
) -> Result<InOrder> {
    let n = positions.len();
    if let Some((i, _)) = positions.iter().enumerate().find(|(_, p)| !p.is_finite()) {
        return Err(CvpError::mesh(
            mesh,
            format!("vertex {i}"),
            "position is not finite",
        ));
    }
    let mut vertex_faces: Vec<Vec<u32>> = vec![Vec::new(); n];
    let mut edge_count: FxHashMap<(u32, u32), u32> = FxHashMap::default();
    for (fi, t) in faces.iter().enumerate() {
        if t.iter().any(|&v| v as usize >= n) {
            return Err(CvpError::mesh(
                mesh,
                format!("face {fi}"),
                "vertex index out of range",
            ));
        }
        if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
            return Err(CvpError::mesh(
                mesh,
                format!("face {fi}"),
                "repeats a vertex",
            ));
        }
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            let c = edge_count.entry((a.min(b), a.max(b))).or_insert(0);
            *c += 1;
            if *c > 2 {
                return Err(CvpError::mesh(
                    mesh,
                    format!("edge {}-{}", a.min(b), a.max(b)),
                    "in more than two faces (not a manifold)",
                ));
            }
            vertex_faces[t[k] as usize].push(fi as u32);
        }
    }
    let mut removable: Vec<bool> = vertex_faces.iter().map(|f| !f.is_empty()).collect();
    for (&(a, b), &c) in &edge_count {
        if c == 1 {
            removable[a as usize] = false;
            removable[b as usize] = false;
        }
    }
    for &v in locked {
        if v as usize >= n {
            return Err(CvpError::Argument {
                item: format!("decimate {mesh}: locked vertex {v}"),
                message: format!("out of range ({n} vertices)"),
            });
        }
        removable[v as usize] = false;
    }
    let mut quadric = vec![Quadric::default(); n];
    let mut area = vec![0.0; n];
    for t in faces {
        let [a, b, c] = t.map(|v| positions[v as usize]);
        let cr = (b - a).cross(c - a);
        let len = cr.length();
        if len <= 0.0 {
            continue;
        }
        let nrm = cr / len;
        let q = Quadric::of_plane(nrm, -nrm.dot(a), 0.5 * len);
        for &v in t {
            quadric[v as usize].add(&q);
            area[v as usize] += len / 6.0;
        }
    }
    let mut alive = vertex_faces.iter().filter(|f| !f.is_empty()).count();
    let mut d = Decimator {
        p: positions,
        faces: faces.to_vec(),
        face_alive: vec![true; faces.len()],
        vertex_faces,
        quadric,
        area,
        removable,
        queue: VertexQueue::new(n),
        refused: vec![Vec::new(); n],
    };
    let (mut nu, mut nv) = (Vec::new(), Vec::new());
    for u in 0..n as u32 {
        d.update(u);
    }
    while alive > target_vertices {
        let Some(u) = d.queue.first() else { break };
        let v = d.queue.key[u as usize].1;
        d.neighbours(u, &mut nu);
        d.neighbours(v, &mut nv);
        if !d.can_collapse(u, v, &nu, &nv) {
            d.refused[u as usize].push(v);
            d.update(u);
            continue;
        }
        d.collapse(u, v);
        alive -= 1;
        // Every cost out of and into `v` changed (its quadric grew); a neighbour needs a full
        // re-evaluation only when its best collapse went to `u` or `v` or it had refused one.
        d.update(v);
        d.neighbours(v, &mut nv);
        for &w in &nv {
            d.relax(w, u, v);
        }
    }
    let mut index = vec![u32::MAX; n];
    let mut kept = Vec::with_capacity(alive);
    for (v, f) in d.vertex_faces.iter().enumerate() {
        if !f.is_empty() {
            index[v] = kept.len() as u32;
            kept.push(v as u32);
        }
    }
    let (mut faces, mut face_of) = (Vec::new(), Vec::new());
    for (fi, (t, &a)) in d.faces.iter().zip(&d.face_alive).enumerate() {
        if a {
            faces.push(t.map(|v| index[v as usize]));
            face_of.push(fi as u32);
        }
    }
    Ok(InOrder {
        kept,
        faces,
        face_of,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::topology::Topology;

    /// A UV sphere of `rings` × `segments` quads split into triangles, closed by two poles.
    fn uv_sphere(rings: usize, segments: usize) -> (Vec<DVec3>, Vec<[u32; 3]>) {
        let mut p = vec![DVec3::Z];
        for r in 1..rings {
            let th = std::f64::consts::PI * r as f64 / rings as f64;
            for s in 0..segments {
                let ph = std::f64::consts::TAU * s as f64 / segments as f64;
                // Squash it a little so the quadrics are not all alike.
                p.push(DVec3::new(
                    1.3 * th.sin() * ph.cos(),
                    th.sin() * ph.sin(),
                    th.cos(),
                ));
            }
        }
        p.push(-DVec3::Z);
        let ring = |r: usize, s: usize| (1 + (r - 1) * segments + s % segments) as u32;
        let south = (p.len() - 1) as u32;
        let mut f = Vec::new();
        for s in 0..segments {
            f.push([0, ring(1, s), ring(1, s + 1)]);
            for r in 1..rings - 1 {
                f.push([ring(r, s), ring(r + 1, s), ring(r + 1, s + 1)]);
                f.push([ring(r, s), ring(r + 1, s + 1), ring(r, s + 1)]);
            }
            f.push([ring(rings - 1, s), south, ring(rings - 1, s + 1)]);
        }
        (p, f)
    }

    fn check_manifold_sphere(p: &[DVec3], f: &[[u32; 3]]) {
        let topo = Topology::build(p, f);
        assert!(topo.is_closed_manifold());
        assert!(topo.misoriented_edges.is_empty() && topo.non_manifold_vertices.is_empty());
        let (v, e) = (p.len() as i64, topo.edges.len() as i64);
        assert_eq!(v - e + f.len() as i64, 2, "Euler characteristic");
    }

    #[test]
    fn sphere_stays_a_closed_manifold_sphere_near_its_surface() {
        let (p, f) = uv_sphere(60, 80);
        let locked = [0u32, 1234, 2500];
        let d = decimate("sphere", &p, &f, 500, &locked).unwrap();
        assert_eq!(d.kept.len(), 500);
        assert!(d.kept.windows(2).all(|w| w[0] < w[1]));
        for v in locked {
            assert!(
                d.kept.binary_search(&v).is_ok(),
                "locked vertex {v} removed"
            );
        }
        let q: Vec<DVec3> = d.kept.iter().map(|&v| p[v as usize]).collect();
        check_manifold_sphere(&q, &d.faces);
        // Orientation kept: every face still points outwards (the sphere is convex).
        for t in &d.faces {
            let [a, b, c] = t.map(|v| q[v as usize]);
            let nrm = (b - a).cross(c - a);
            assert!(nrm.dot(a + b + c) > 0.0);
            assert!(face_quality(a, b, c) >= MIN_FACE_QUALITY * 0.999);
        }
        // Face centroids stay close to the ellipsoid (x/1.3)² + y² + z² = 1.
        let worst = d
            .faces
            .iter()
            .map(|t| {
                let c = t.iter().map(|&v| q[v as usize]).sum::<DVec3>() / 3.0;
                1.0 - (DVec3::new(c.x / 1.3, c.y, c.z)).length()
            })
            .fold(0.0, f64::max);
        assert!(worst < 0.03, "centroids sag {worst}");
    }

    #[test]
    fn deterministic_and_boundaries_kept() {
        let (p, mut f) = uv_sphere(40, 48);
        // Open it: drop the faces around the north pole.
        f.retain(|t| !t.contains(&0));
        let a = decimate("open sphere", &p, &f, 300, &[]).unwrap();
        let b = decimate("open sphere", &p, &f, 300, &[]).unwrap();
        assert_eq!(a, b);
        for s in 1..=48u32 {
            assert!(a.kept.binary_search(&s).is_ok(), "rim vertex {s} removed");
        }
        let q: Vec<DVec3> = a.kept.iter().map(|&v| p[v as usize]).collect();
        let topo = Topology::build(&q, &a.faces);
        let boundary = (0..topo.edges.len())
            .filter(|&e| topo.is_boundary_edge(e))
            .count();
        assert_eq!(boundary, 48);
    }

    #[test]
    fn bad_input_is_named() {
        let (p, mut f) = uv_sphere(8, 8);
        f.push(f[3]);
        let e = decimate("doubled", &p, &f, 10, &[])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("doubled") && e.contains("more than two faces"),
            "{e}"
        );
        let (p, f) = uv_sphere(8, 8);
        let e = decimate("s", &p, &f, 10, &[9999]).unwrap_err().to_string();
        assert!(e.contains("locked vertex 9999"), "{e}");
    }
}
