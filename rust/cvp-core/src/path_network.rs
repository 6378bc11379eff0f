//! Matching path networks: consistent base domains on two surfaces.
//!
//! Both surfaces get the same network of paths between corresponding features, with the same
//! cyclic order of paths around every feature, so that the two networks cut the surfaces into the
//! same triangles (patches). The construction follows `shared/docs/METHOD.md` §2 and satisfies
//! the Kraevoy–Sheffer rules by design:
//!
//! 1. **Tree phase.** A spanning tree of the features, grown by shortest combined length. Each new
//!    path joins a feature outside the tree to one inside; it enters the tree feature in the same
//!    *sector* (between the same two tree paths) on both meshes. The complement of a tree on a
//!    sphere is one disk, so nothing else can go wrong yet.
//! 2. **Split phase.** Regions with more than three corners are split by diagonals between two
//!    corner occurrences, traced strictly inside the corresponding region on each mesh and entering
//!    each endpoint in the corresponding sector, until every region is a triangle.
//!
//! Which candidate is traced next (the same rules in both phases):
//!
//! - **Geodesic Delaunay first.** Each mesh's geodesic Voronoi cells of the features give its
//!   Delaunay graph. Pairs adjacent on both meshes come before pairs adjacent on one, before the
//!   rest; within a class, by combined geodesic distance. A Delaunay pair's path does not pass by
//!   a third feature, so it cannot end up on different sides of one on the two meshes.
//! - **Stay in the two cells.** A search pays `CELL_PENALTY` (3) times the length of every vertex
//!   outside the Voronoi cells of the path's two features: the path runs where the Delaunay edge
//!   does, on both meshes, whatever their poses.
//! - **Straight, not merely short.** Candidates are traced in batches of `CANDIDATES` (3); the
//!   first (in order) whose paths are at most `STRAIGHT` (1.25) times the features' geodesic distance
//!   on both meshes is taken. A path that must detour to stay consistent is a sign that the pair
//!   sits differently on the two meshes; it is taken only when no straight one is found within
//!   `MAX_BATCHES` (4) batches, and then the least detouring one.
//! - **The target follows the source.** The target's search is guided by the source's path,
//!   carried over by an affine map fitted to the feature pairs near that path (see
//!   `Frames::local_align`).
//!
//! What keeps it fast without changing any choice (each checked to give byte-identical maps):
//! a search stops once the best end slot of every sector its caller wants is settled; traces are
//! kept between steps while nothing they depend on has changed (split phase: the region's
//! corners; tree phase: no new path takes a vertex the trace's searches reached; both dropped
//! after a refinement); a tree candidate skips a sector's target search when the source path plus
//! the target's geodesic distance cannot beat the best pair found.
//!
//! Paths run along mesh edges; they own their interior vertices, so two paths never cross or
//! touch, and no path passes through a feature. When a trace finds no way through, the mesh is
//! refined locally (a face split where a feature's sector has no edge, spoke splits where the
//! sector's neighbours are taken, and splits of every *chord*: a non-path edge between two taken
//! vertices). After one such round every region's free vertices are connected (a chord-free disk
//! triangulation has a connected free subgraph), so the refinement budget is a guard, not a hope.
//!
//! The combinatorial structure ([`Combinatorics`]) is shared; each mesh has its own
//! [`NetworkMesh`] with the geometric realisation.

use rayon::prelude::*;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

use crate::fast_hash::FastMap;

use glam::DVec3;

use crate::error::{CvpError, Result};
use crate::working_mesh::{edge_key, WorkingMesh};

const FREE: u32 = u32::MAX;
const FEATURE: u32 = 1 << 31;
/// Refinement rounds allowed by default for one path on one mesh before giving up.
pub const REFINEMENT_ROUNDS: usize = 4;

/// Shared combinatorics of the two networks.
#[derive(Debug, Clone, Default)]
pub struct Combinatorics {
    /// Features joined by each path, in the path's own direction.
    pub ends: Vec<[u32; 2]>,
    /// Incident paths of every feature in counter-clockwise order (seen from outside).
    pub rot: Vec<Vec<u32>>,
}

/// A corner of a region: a feature and the sector after path `after` (CCW); `None` when the
/// feature has no path yet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Corner {
    pub feature: u32,
    pub after: Option<u32>,
}

/// A face of the combinatorial map: its corners and the directed paths between them
/// (`sides[k]` runs from `corners[k]` to `corners[k + 1]`; `true` = along the path's direction).
#[derive(Debug, Clone)]
pub struct Region {
    pub corners: Vec<Corner>,
    pub sides: Vec<(u32, bool)>,
}

impl Combinatorics {
    pub fn new(features: usize) -> Self {
        Combinatorics {
            ends: Vec::new(),
            rot: vec![Vec::new(); features],
        }
    }

    /// The path before `p` in the CCW order around feature `v`.
    fn pred(&self, v: u32, p: u32) -> u32 {
        let r = &self.rot[v as usize];
        let i = r
            .iter()
            .position(|&x| x == p)
            .expect("path incident to feature");
        r[(i + r.len() - 1) % r.len()]
    }

    /// The path after `p` in the CCW order around feature `v`.
    pub fn succ(&self, v: u32, p: u32) -> u32 {
        let r = &self.rot[v as usize];
        let i = r
            .iter()
            .position(|&x| x == p)
            .expect("path incident to feature");
        r[(i + 1) % r.len()]
    }

    pub fn connected(&self, a: u32, b: u32) -> bool {
        self.ends
            .iter()
            .any(|e| (e[0] == a && e[1] == b) || (e[0] == b && e[1] == a))
    }

    /// Adds path `a → b`, entering `a` in sector `after_a` and `b` in sector `after_b`.
    pub fn add_path(&mut self, a: u32, after_a: Option<u32>, b: u32, after_b: Option<u32>) -> u32 {
        let p = self.ends.len() as u32;
        self.ends.push([a, b]);
        for (v, after) in [(a, after_a), (b, after_b)] {
            let r = &mut self.rot[v as usize];
            match after {
                Some(q) => {
                    let i = r
                        .iter()
                        .position(|&x| x == q)
                        .expect("sector path at feature");
                    r.insert(i + 1, p);
                }
                None => {
                    assert!(
                        r.is_empty(),
                        "a sector must be named once a feature has paths"
                    );
                    r.push(p);
                }
            }
        }
        p
    }

    /// Faces of the map (needs a connected network with at least one path). Faces lie on the left
    /// of their sides, so corners come in counter-clockwise order (seen from outside).
    pub fn regions(&self) -> Vec<Region> {
        let n = self.ends.len();
        let mut seen = vec![false; 2 * n];
        let mut out = Vec::new();
        for start in 0..2 * n {
            if seen[start] {
                continue;
            }
            let (mut p, mut fwd) = ((start / 2) as u32, start % 2 == 0);
            let mut sides = Vec::new();
            let mut heads = Vec::new();
            loop {
                seen[2 * p as usize + usize::from(!fwd)] = true;
                let [a, b] = self.ends[p as usize];
                let head = if fwd { b } else { a };
                // Face on the left: the next side leaves `head` along the path just before `p`
                // in CCW order; the corner between them is the sector after that path.
                let q = self.pred(head, p);
                sides.push((p, fwd));
                heads.push(Corner {
                    feature: head,
                    after: Some(q),
                });
                p = q;
                fwd = self.ends[q as usize][0] == head;
                if 2 * p as usize + usize::from(!fwd) == start {
                    break;
                }
            }
            // sides[k] runs from heads[k - 1] to heads[k].
            let mut corners = Vec::with_capacity(heads.len());
            corners.push(*heads.last().expect("non-empty"));
            corners.extend_from_slice(&heads[..heads.len() - 1]);
            out.push(Region { corners, sides });
        }
        out
    }
}

/// One surface's realisation of the network.
#[derive(Debug, Clone)]
pub struct NetworkMesh {
    pub name: String,
    pub mesh: WorkingMesh,
    pub feature_vertex: Vec<u32>,
    owner: Vec<u32>,
    /// Vertex sequence of every path, in its direction.
    pub paths: Vec<Vec<u32>>,
    path_edges: FastMap<u64, u32>,
    scratch: Scratch,
    /// Length quantum of all path costs (the same on both meshes). Costs are whole multiples of
    /// it, so equal paths tie exactly and ties break by vertex index, not by rounding noise: an
    /// affine copy of a mesh, pulled back, gets exactly the same paths.
    pub unit: f64,
    /// Refinement rounds allowed for one path on this mesh before giving up.
    pub refinement_rounds: usize,
    /// Geodesic Voronoi cell (nearest feature) of every vertex present when the network started;
    /// vertices added by refinement have none. Empty until [`build_networks`] fills it.
    cell: Vec<u32>,
}

/// `x` in whole quanta of `unit` (`unit == 0`: unchanged).
#[inline]
fn quantize(x: f64, unit: f64) -> f64 {
    if unit > 0.0 {
        (x / unit).round()
    } else {
        x
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct HeapItem(f64, u32);
impl Eq for HeapItem {}
impl PartialOrd for HeapItem {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for HeapItem {
    fn cmp(&self, other: &Self) -> Ordering {
        // Min-heap on distance; ties by vertex index for determinism.
        other
            .0
            .total_cmp(&self.0)
            .then_with(|| other.1.cmp(&self.1))
    }
}

/// Result of a constrained search: for every candidate end slot, the total length (∞ when
/// unreachable), and the predecessor tree to rebuild the path.
struct Search {
    end_slots: Vec<u32>,
    total: Vec<f64>,
    direct: Option<f64>,
    /// The scratch epoch holding this search's predecessors.
    epoch: u32,
}

/// Reusable search state; an entry is valid when its stamp equals the current epoch.
#[derive(Debug, Clone, Default)]
struct Scratch {
    epoch: u32,
    stamp: Vec<u32>,
    settled: Vec<u32>,
    dist: Vec<f64>,
    pred: Vec<u32>,
    pen_stamp: Vec<u32>,
    pen: Vec<f64>,
    /// Every vertex the current search stamped (reached as free), in order: the only vertices
    /// whose state the search's answer depends on.
    touched: Vec<u32>,
    /// The search's queue, kept so that its storage is reused.
    heap: BinaryHeap<HeapItem>,
}

impl NetworkMesh {
    pub fn new(name: String, mesh: WorkingMesh, feature_vertex: Vec<u32>) -> NetworkMesh {
        let mut owner = vec![FREE; mesh.vertex_count()];
        for (i, &v) in feature_vertex.iter().enumerate() {
            owner[v as usize] = FEATURE | i as u32;
        }
        NetworkMesh {
            name,
            mesh,
            feature_vertex,
            owner,
            paths: Vec::new(),
            path_edges: FastMap::default(),
            scratch: Scratch::default(),
            unit: 0.0,
            refinement_rounds: REFINEMENT_ROUNDS,
            cell: Vec::new(),
        }
    }

    fn owner(&self, v: u32) -> u32 {
        self.owner.get(v as usize).copied().unwrap_or(FREE)
    }

    fn is_free(&self, v: u32) -> bool {
        self.owner(v) == FREE
    }

    pub fn is_path_edge(&self, a: u32, b: u32) -> bool {
        self.path_edges.contains_key(&edge_key(a, b))
    }

    /// The neighbour of feature `f`'s vertex along path `p`.
    pub(crate) fn slot_vertex(&self, comb: &Combinatorics, p: u32, f: u32) -> u32 {
        let path = &self.paths[p as usize];
        if comb.ends[p as usize][0] == f {
            path[1]
        } else {
            path[path.len() - 2]
        }
    }

    /// Ring neighbours of feature `f` inside the sector after path `after` (CCW order).
    pub fn sector_slots(&mut self, comb: &Combinatorics, f: u32, after: Option<u32>) -> Vec<u32> {
        self.mesh.warm_ring(self.feature_vertex[f as usize]);
        self.sector_slots_warm(comb, f, after)
    }

    /// Fills every vertex's ring cache, so that searches can run on a shared borrow (and so in
    /// parallel). Cheap when the cache is already full: one check per vertex.
    fn warm_all_rings(&mut self) {
        for v in 0..self.mesh.vertex_count() as u32 {
            self.mesh.warm_ring(v);
        }
    }

    /// [`Self::sector_slots`] on a warm ring cache.
    fn sector_slots_warm(&self, comb: &Combinatorics, f: u32, after: Option<u32>) -> Vec<u32> {
        let v = self.feature_vertex[f as usize];
        let ring = self.mesh.cached_ring(v).to_vec();
        let Some(q) = after else { return ring };
        let d = ring.len();
        let pos = |x: u32| {
            ring.iter()
                .position(|&r| r == x)
                .expect("path slot in ring")
        };
        let iq = pos(self.slot_vertex(comb, q, f));
        let next = comb.succ(f, q);
        let inext = pos(self.slot_vertex(comb, next, f));
        let mut out = Vec::new();
        let mut i = (iq + 1) % d;
        while i != inext && i != iq {
            out.push(ring[i]);
            i = (i + 1) % d;
        }
        out
    }

    /// Shortest edge path from feature `a` (leaving into `start`) to feature `b`, through free
    /// vertices only, ending at any free ring neighbour of `b` (reported per end slot). With a
    /// guide, edges far from it cost more. Scratch arrays are reused between searches (stamped),
    /// so a search costs what it visits, not the mesh size.
    ///
    /// `sectors` are the sectors of `b` the caller will ask [`Self::best_into`] about (`None`:
    /// any). The search stops once the best end slot of each is settled and nothing left in the
    /// heap can beat them; slots it did not settle report ∞. This is exact: every settled slot has
    /// its full-search distance and predecessor, and an unsettled one could only be longer than
    /// its sector's best, so `best_into` on those sectors returns what a full search would. It
    /// matters where a slot is walled off by earlier paths: the full search floods the region.
    ///
    /// Contract: every ring is warm ([`Self::warm_all_rings`]). `sc` holds the search's state;
    /// give the same scratch to [`Self::best_into`] before it serves another search.
    #[allow(clippy::too_many_arguments)]
    fn search(
        &self,
        sc: &mut Scratch,
        comb: &Combinatorics,
        a: u32,
        start: Option<u32>,
        b: u32,
        guide: Option<&Guide>,
        sectors: &[Option<u32>],
    ) -> Search {
        let n = self.mesh.vertex_count();
        if sc.stamp.len() < n {
            sc.stamp.resize(n, 0);
            sc.settled.resize(n, 0);
            sc.pen_stamp.resize(n, 0);
            sc.dist.resize(n, 0.0);
            sc.pred.resize(n, u32::MAX);
            sc.pen.resize(n, 1.0);
        }
        sc.epoch = sc.epoch.wrapping_add(1);
        if sc.epoch == 0 {
            sc.stamp.fill(0);
            sc.settled.fill(0);
            sc.pen_stamp.fill(0);
            sc.epoch = 1;
        }
        let epoch = sc.epoch;
        sc.touched.clear();
        let va = self.feature_vertex[a as usize];
        let vb = self.feature_vertex[b as usize];
        let start_slots = self.sector_slots_warm(comb, a, start);
        let end_slots = self.mesh.cached_ring(vb).to_vec();
        let direct = (start_slots.contains(&vb) && !self.is_path_edge(va, vb)).then(|| {
            quantize(
                self.mesh.positions[va as usize].distance(self.mesh.positions[vb as usize]),
                self.unit,
            )
        });
        let end_free: Vec<u32> = end_slots
            .iter()
            .copied()
            .filter(|&v| self.is_free(v))
            .collect();
        let mut remaining = end_free.len();
        // Per wanted sector, its free end slots (indices into `end_free`) and the best total
        // settled so far; sectors without a free slot can never be served and do not count.
        let groups: Vec<Vec<usize>> = sectors
            .iter()
            .map(|&q| {
                let allowed = match q {
                    None => end_slots.clone(),
                    Some(q) => self.sector_slots_warm(comb, b, Some(q)),
                };
                (0..end_free.len())
                    .filter(|&k| allowed.contains(&end_free[k]))
                    .collect::<Vec<usize>>()
            })
            .filter(|g| !g.is_empty())
            .collect();
        let mut group_best = vec![f64::INFINITY; groups.len()];
        let mesh = &self.mesh;
        let owner = &self.owner;
        let free = |v: u32| owner.get(v as usize).copied().unwrap_or(FREE) == FREE;
        let cell = &self.cell;
        // Leaving the two features' Voronoi cells costs more: the path then runs where the
        // geodesic Delaunay edge a–b does, the same place on both meshes whatever their poses.
        let cell_factor = |v: u32| -> f64 {
            match cell.get(v as usize) {
                Some(&c) if c != a && c != b => CELL_PENALTY,
                _ => 1.0,
            }
        };
        let pen = |sc: &mut Scratch, p: glam::DVec3, v: u32| -> f64 {
            match guide {
                None => cell_factor(v),
                Some(g) => {
                    if sc.pen_stamp[v as usize] != epoch {
                        sc.pen_stamp[v as usize] = epoch;
                        sc.pen[v as usize] = g.penalty(p) * cell_factor(v);
                    }
                    sc.pen[v as usize]
                }
            }
        };
        // A*: the straight-line distance to b's ring is a consistent lower bound (every edge
        // costs at least its length), so settled distances stay exact and far regions are skipped.
        let pb = mesh.positions[vb as usize];
        let ring_radius = end_slots
            .iter()
            .map(|&m| mesh.positions[m as usize].distance(pb))
            .fold(0.0, f64::max);
        let unit = self.unit;
        // Shrunk a little and floored so that rounding of the quantized edge costs cannot make it
        // overestimate.
        let h = |p: glam::DVec3| {
            let x = ((p.distance(pb) - ring_radius) * (1.0 - 1e-4)).max(0.0);
            if unit > 0.0 {
                (x / unit).floor()
            } else {
                x
            }
        };
        let mut heap = std::mem::take(&mut sc.heap);
        heap.clear();
        let pa = mesh.positions[va as usize];
        for &s0 in &start_slots {
            if free(s0) {
                let ps = mesh.positions[s0 as usize];
                let d = quantize(pa.distance(ps) * pen(sc, ps, s0), unit);
                if sc.stamp[s0 as usize] != epoch || d < sc.dist[s0 as usize] {
                    if sc.stamp[s0 as usize] != epoch {
                        sc.touched.push(s0);
                    }
                    sc.stamp[s0 as usize] = epoch;
                    sc.dist[s0 as usize] = d;
                    sc.pred[s0 as usize] = va;
                    heap.push(HeapItem(d + h(ps), s0));
                }
            }
        }
        // The largest of the sectors' best totals, once every sector has one.
        let mut bound = f64::INFINITY;
        while let Some(HeapItem(key, u)) = heap.pop() {
            if sc.settled[u as usize] == epoch {
                continue;
            }
            // Keys never decrease (consistent heuristic) and lower-bound every later slot's
            // total, so once one exceeds each sector's best no sector's answer can change.
            if key > bound {
                break;
            }
            sc.settled[u as usize] = epoch;
            let d = sc.dist[u as usize];
            if let Some(k) = end_free.iter().position(|&m| m == u) {
                remaining -= 1;
                if remaining == 0 {
                    break;
                }
                let t = d + quantize(mesh.positions[u as usize].distance(pb), unit);
                for (g, best) in groups.iter().zip(group_best.iter_mut()) {
                    if g.contains(&k) && t < *best {
                        *best = t;
                    }
                }
                if !group_best.is_empty() && group_best.iter().all(|x| x.is_finite()) {
                    bound = group_best.iter().copied().fold(0.0, f64::max);
                }
            }
            let pu = mesh.positions[u as usize];
            for &w in mesh.cached_ring(u) {
                if !free(w) || sc.settled[w as usize] == epoch {
                    continue;
                }
                let pw = mesh.positions[w as usize];
                let nd = d + quantize(pu.distance(pw) * pen(sc, pw, w), unit);
                if sc.stamp[w as usize] != epoch || nd < sc.dist[w as usize] {
                    if sc.stamp[w as usize] != epoch {
                        sc.touched.push(w);
                    }
                    sc.stamp[w as usize] = epoch;
                    sc.dist[w as usize] = nd;
                    sc.pred[w as usize] = u;
                    heap.push(HeapItem(nd + h(pw), w));
                }
            }
        }
        sc.heap = heap;
        let total = end_slots
            .iter()
            .map(|&m| {
                if free(m) && sc.settled[m as usize] == epoch {
                    sc.dist[m as usize] + quantize(mesh.positions[m as usize].distance(pb), unit)
                } else {
                    f64::INFINITY
                }
            })
            .collect();
        Search {
            end_slots,
            total,
            direct,
            epoch,
        }
    }

    fn rebuild(&self, sc: &Scratch, s: &Search, a: u32, b: u32, end: Option<u32>) -> Vec<u32> {
        assert_eq!(
            s.epoch, sc.epoch,
            "a search is rebuilt before the next one starts"
        );
        let (va, vb) = (
            self.feature_vertex[a as usize],
            self.feature_vertex[b as usize],
        );
        let Some(m) = end else { return vec![va, vb] };
        let mut rev = vec![vb, m];
        let mut cur = m;
        while cur != va {
            let p = sc.pred[cur as usize];
            rev.push(p);
            cur = p;
        }
        rev.reverse();
        rev
    }

    /// Best path into sector `target` of `b` (any sector when `None` and `b` has no path).
    /// Returns (length, vertex sequence).
    /// The best path from corner `ca` into the sector after `cb.after` at `cb`'s feature,
    /// searched with `guide` (see [`NetworkMesh::search`] and [`NetworkMesh::best_into`]).
    fn best_between(
        &self,
        sc: &mut Scratch,
        comb: &Combinatorics,
        ca: Corner,
        cb: Corner,
        guide: Option<&Guide>,
    ) -> Option<(f64, Vec<u32>)> {
        let s = self.search(
            sc,
            comb,
            ca.feature,
            ca.after,
            cb.feature,
            guide,
            &[cb.after],
        );
        self.best_into(sc, comb, &s, ca.feature, cb.feature, cb.after)
    }

    fn best_into(
        &self,
        sc: &Scratch,
        comb: &Combinatorics,
        s: &Search,
        a: u32,
        b: u32,
        target: Option<u32>,
    ) -> Option<(f64, Vec<u32>)> {
        let allowed: Vec<u32> = match target {
            None => s.end_slots.clone(),
            Some(q) => self.sector_slots_warm(comb, b, Some(q)),
        };
        let va = self.feature_vertex[a as usize];
        let mut best: Option<(f64, Option<u32>)> = None;
        if let Some(d) = s.direct {
            if allowed.contains(&va) {
                best = Some((d, None));
            }
        }
        for (k, &m) in s.end_slots.iter().enumerate() {
            let t = s.total[k];
            if t.is_finite() && allowed.contains(&m) && best.is_none_or(|(bt, _)| t < bt) {
                best = Some((t, Some(m)));
            }
        }
        best.map(|(t, end)| (t, self.rebuild(sc, s, a, b, end)))
    }

    fn commit(&mut self, p: u32, verts: Vec<u32>) {
        debug_assert_eq!(self.paths.len(), p as usize);
        for w in verts.windows(2) {
            self.path_edges.insert(edge_key(w[0], w[1]), p);
        }
        for &v in &verts[1..verts.len() - 1] {
            if self.owner.len() <= v as usize {
                self.owner.resize(self.mesh.vertex_count(), FREE);
            }
            self.owner[v as usize] = p;
        }
        self.paths.push(verts);
    }

    fn grow_owner(&mut self) {
        self.owner.resize(self.mesh.vertex_count(), FREE);
    }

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

    fn refine_for(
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
    /// Traces that found no way through and triggered refinement, per mesh.
    pub refinements: [usize; 2],
    /// Chords split after the network was complete (so every patch triangle has a free vertex).
    pub final_chords_split: [usize; 2],
}

/// Cost factor of a path vertex outside the Voronoi cells of the path's two features.
const CELL_PENALTY: f64 = 3.0;

/// Geodesic Voronoi cells of the features: the nearest feature of every vertex (edge-graph
/// distances in quanta of `unit`; ties go to the lower feature index, so the labels do not
/// depend on the heap's order).
fn voronoi_cells(mesh: &WorkingMesh, features: &[u32], unit: f64) -> Vec<u32> {
    let n = mesh.vertex_count();
    let mut dist = vec![f64::INFINITY; n];
    let mut cell = vec![u32::MAX; n];
    let mut heap = BinaryHeap::new();
    for (i, &v) in features.iter().enumerate() {
        dist[v as usize] = 0.0;
        cell[v as usize] = i as u32;
        heap.push(HeapItem(0.0, v));
    }
    let mut done = vec![false; n];
    while let Some(HeapItem(d, u)) = heap.pop() {
        if done[u as usize] {
            continue;
        }
        done[u as usize] = true;
        let pu = mesh.positions[u as usize];
        let cu = cell[u as usize];
        for &w in mesh.cached_ring(u) {
            if done[w as usize] {
                continue;
            }
            let nd = d + quantize(pu.distance(mesh.positions[w as usize]), unit);
            let wi = w as usize;
            if nd < dist[wi] || (nd == dist[wi] && cu < cell[wi]) {
                dist[wi] = nd;
                cell[wi] = cu;
                heap.push(HeapItem(nd, w));
            }
        }
    }
    cell
}

/// Number of mesh edges between the Voronoi cells of each pair of features (symmetric): the
/// geodesic Delaunay graph of the features, with the length of each shared border.
fn cell_adjacency(mesh: &WorkingMesh, cell: &[u32], u: usize) -> Vec<Vec<u32>> {
    let mut adj = vec![vec![0u32; u]; u];
    for t in &mesh.faces {
        for k in 0..3 {
            let (x, y) = (t[k] as usize, t[(k + 1) % 3] as usize);
            // Each edge is seen from its two faces: count it once.
            if x < y {
                let (cx, cy) = (cell[x], cell[y]);
                if cx != cy && cx != u32::MAX && cy != u32::MAX {
                    adj[cx as usize][cy as usize] += 1;
                    adj[cy as usize][cx as usize] += 1;
                }
            }
        }
    }
    adj
}

/// Geodesic (edge-graph) distances between all features on one mesh.
fn feature_distances(mesh: &mut WorkingMesh, features: &[u32], unit: f64) -> Vec<Vec<f64>> {
    use rayon::prelude::*;
    let n = mesh.vertex_count();
    for v in 0..n as u32 {
        mesh.warm_ring(v);
    }
    let mesh = &*mesh;
    // Feature index of each vertex (usize::MAX: none); a plain table, as it is read per settle.
    let mut index = vec![usize::MAX; n];
    for (i, &v) in features.iter().enumerate() {
        index[v as usize] = i;
    }
    // One independent Dijkstra per feature: parallel, and identical for any thread count. The
    // distances are symmetric to the bit (whole quanta summed along the same edges), so the run
    // from feature i stops once it has reached every feature after i; the rest is mirrored.
    let nf = features.len();
    let rows: Vec<Vec<f64>> = features
        .par_iter()
        .enumerate()
        .map(|(me, &src)| {
            let mut dist = vec![f64::INFINITY; n];
            let mut row = vec![f64::INFINITY; nf];
            let mut heap = BinaryHeap::new();
            dist[src as usize] = 0.0;
            heap.push(HeapItem(0.0, src));
            let mut missing = nf - me;
            while let Some(HeapItem(d, u)) = heap.pop() {
                if d > dist[u as usize] {
                    continue;
                }
                let i = index[u as usize];
                if i != usize::MAX && i >= me {
                    row[i] = d;
                    missing -= 1;
                    if missing == 0 {
                        break;
                    }
                }
                let pu = mesh.positions[u as usize];
                for &w in mesh.cached_ring(u) {
                    let nd = d + quantize(pu.distance(mesh.positions[w as usize]), unit);
                    if nd < dist[w as usize] {
                        dist[w as usize] = nd;
                        heap.push(HeapItem(nd, w));
                    }
                }
            }
            row
        })
        .collect();
    // Row i holds the distances to features ≥ i; mirror them into the rows after it.
    (0..nf)
        .map(|i| (0..nf).map(|j| rows[i.min(j)][i.max(j)]).collect())
        .collect()
}

fn diag(mesh: &WorkingMesh) -> f64 {
    let (lo, hi) = crate::mesh::bounding_box(&mesh.positions);
    (hi - lo).length().max(f64::MIN_POSITIVE)
}

/// Builds matching networks on `meshes[0]` (source) and `meshes[1]` (target).
///
/// `names` label features in error messages. Errors: a feature pair that cannot be joined within
/// the refinement budget (`NetworkMesh::refinement_rounds` per path and mesh, by default
/// [`REFINEMENT_ROUNDS`]).
pub fn build_networks(
    meshes: &mut [NetworkMesh; 2],
    names: &[String],
) -> Result<(Combinatorics, NetworkStats)> {
    let u = meshes[0].feature_vertex.len();
    let mut comb = Combinatorics::new(u);
    let mut stats = NetworkStats::default();
    // One length quantum for both meshes (the target arrives pulled back onto the source's
    // frame, so the source's size is the common scale).
    let unit = diag(&meshes[0].mesh) * 2f64.powi(-24);
    for m in meshes.iter_mut() {
        m.unit = unit;
    }
    // Per mesh: geodesic distances between the features and their Voronoi cells.
    let [(d0, adj0), (d1, adj1)] = on_both(meshes, |_, m| {
        let d = feature_distances(&mut m.mesh, &m.feature_vertex.clone(), unit);
        m.cell = voronoi_cells(&m.mesh, &m.feature_vertex, unit);
        let adj = cell_adjacency(&m.mesh, &m.cell, u);
        (d, adj)
    });
    // Combined geodesic distances order the candidates.
    let geodesic = [d0.clone(), d1.clone()];
    let dist: Vec<Vec<f64>> = (0..u)
        .map(|i| (0..u).map(|j| d0[i][j] + d1[i][j]).collect())
        .collect();
    // Geodesic Delaunay edges: a pair whose Voronoi cells touch on both meshes is tried before
    // one whose cells touch on one mesh, before one whose cells touch on neither. Paths along
    // Delaunay edges do not pass by other features, so both networks stay close to the features'
    // own triangulation instead of detouring around early paths.
    let mut delaunay = vec![vec![0u8; u]; u];
    for adj in [adj0, adj1] {
        for i in 0..u {
            for j in 0..u {
                delaunay[i][j] += u8::from(adj[i][j] > 0);
            }
        }
    }
    let tier = |i: u32, j: u32| 2 - delaunay[i as usize][j as usize];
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

    let feature_positions = |m: &NetworkMesh| -> Vec<DVec3> {
        m.feature_vertex
            .iter()
            .map(|&v| m.mesh.positions[v as usize])
            .collect()
    };
    let frames = Frames {
        source: feature_positions(&meshes[0]),
        target: feature_positions(&meshes[1]),
        dist: dist.clone(),
    };

    // Scratch for the candidates traced side by side (one pair per candidate).
    let mut pool: Vec<[Scratch; 2]> = (0..CANDIDATES).map(|_| Default::default()).collect();

    // Tree phase: Prim over the candidate order (Delaunay class, then combined distance); the
    // first candidate whose consistent paths run straight on both meshes wins (one that must
    // detour on a mesh to enter the right sector is passed over).
    let mut in_tree = vec![false; u];
    let root = (0..u)
        .min_by(|&a, &b| {
            let sa: f64 = dist[a].iter().sum();
            let sb: f64 = dist[b].iter().sum();
            sa.total_cmp(&sb).then(a.cmp(&b))
        })
        .expect("at least one feature");
    in_tree[root] = true;
    // Traces kept between Prim steps (see the retain below), and a scratch mark per vertex.
    let mut tree_traces: FastMap<(u32, u32), TreeTrace> = FastMap::default();
    let mut taken: [Vec<bool>; 2] = Default::default();
    for _ in 1..u {
        for (k, m) in meshes.iter().enumerate() {
            taken[k].resize(m.mesh.vertex_count(), false);
        }
        let mut cands: Vec<(u32, u32)> = (0..u)
            .filter(|&x| !in_tree[x])
            .flat_map(|x| {
                (0..u)
                    .filter(|&w| in_tree[w])
                    .map(move |w| (x as u32, w as u32))
            })
            .collect();
        let key = |&(a, b): &(u32, u32)| tier(a, b);
        cands.sort_by(|x, y| {
            key(x)
                .cmp(&key(y))
                .then(dist[x.0 as usize][x.1 as usize].total_cmp(&dist[y.0 as usize][y.1 as usize]))
                .then(x.cmp(y))
        });
        // Candidates are judged in order: the first whose paths run nearly straight on both
        // meshes wins; a path that must detour to keep the networks consistent is taken only
        // when no straight one is found (the straightest, then). The ones not yet traced are
        // traced CANDIDATES at a time, in parallel (each with its own scratch): the same choice
        // as one after the other.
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
            // not been refined (a split edge can open a shortcut).
            let unrefined = stats.refinements[1] == 0;
            let traced: Vec<_> = todo
                .par_iter()
                .zip(pool.par_iter_mut())
                .map(|(&(leaf, anchor), sc)| {
                    let bound = unrefined.then(|| geodesic[1][leaf as usize][anchor as usize]);
                    try_tree_path(shared, sc, &comb, &frames, leaf, anchor, bound)
                })
                .collect();
            tree_traces.extend(todo.into_iter().zip(traced));
            while next < window.len() && tree_traces.contains_key(&window[next]) {
                let (leaf, anchor) = window[next];
                next += 1;
                if let Some((sector, paths)) = &tree_traces[&(leaf, anchor)].found {
                    stats.candidates_evaluated += 1;
                    judged_valid += 1;
                    let detour = detour_ratio(meshes, &geodesic, leaf, anchor, paths);
                    if chosen.as_ref().is_none_or(|c| detour < c.0) {
                        chosen = Some((detour, leaf, anchor, *sector, paths.clone()));
                    }
                    if detour <= STRAIGHT {
                        break 'judge;
                    }
                } else {
                    stats.rejected_no_consistent_path += 1;
                }
            }
        }
        stats.rejected_detour += judged_valid.saturating_sub(usize::from(chosen.is_some()));
        let (leaf, anchor, sector, paths) = match chosen {
            Some((_, l, a, s, p)) => (l, a, s, p),
            None => {
                let (leaf, anchor) = cands[0];
                let (sector, paths) =
                    trace_tree_path(meshes, &comb, leaf, anchor, names, &mut stats)?;
                // Refinement may have changed the meshes anywhere: no trace is known valid.
                tree_traces.clear();
                (leaf, anchor, sector, paths)
            }
        };
        let p = comb.add_path(leaf, None, anchor, sector);
        // A kept trace is still what a new search would find unless its anchor's sectors changed
        // (a path now ends there) or one of its searches reached a vertex the new path takes: a
        // search's answer depends only on the vertices it reached.
        for (k, path) in paths.iter().enumerate() {
            for &v in &path[1..path.len() - 1] {
                taken[k][v as usize] = true;
            }
        }
        tree_traces.retain(|&(l, a), t| {
            l != leaf
                && a != anchor
                && (0..2).all(|k| t.touched[k].iter().all(|&v| !taken[k][v as usize]))
        });
        for (k, path) in paths.iter().enumerate() {
            for &v in &path[1..path.len() - 1] {
                taken[k][v as usize] = false;
            }
        }
        for (m, path) in meshes.iter_mut().zip(paths) {
            m.commit(p, path);
        }
        in_tree[leaf as usize] = true;
        stats.tree_paths += 1;
    }

    // Split phase: diagonals of regions with more than three corners, unjoined feature pairs
    // first, then the same order and straightness rule as the tree phase.
    //
    // A diagonal's trace depends only on its region (searches cannot leave it: its sides are
    // paths) and on the mesh; so a trace stays valid while its region's corners are unchanged and
    // no refinement has touched the mesh. Traces are kept between steps under that key: a step
    // splits one region, and the other regions' candidates need not be traced again.
    let max_paths = 3 * u - 6;
    let mut traces: FastMap<(Corner, Corner), DiagonalTrace> = FastMap::default();
    while comb.ends.len() < max_paths {
        let regions = comb.regions();
        let mut cands: Vec<(bool, u8, f64, Corner, Corner, usize)> = Vec::new();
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
                        stats.rejected_same_feature += 1;
                        continue;
                    }
                    let joined = comb.connected(ca.feature, cb.feature);
                    if joined {
                        stats.rejected_already_joined += 1;
                    }
                    cands.push((
                        joined,
                        tier(ca.feature, cb.feature),
                        dist[ca.feature as usize][cb.feature as usize],
                        ca,
                        cb,
                        ri,
                    ));
                }
            }
        }
        if cands.is_empty() {
            return Err(CvpError::argument(
                "features",
                "no valid diagonal: the feature configuration cannot be triangulated consistently",
            ));
        }
        // Stable sort keeps region/corner order for ties: deterministic.
        cands.sort_by(|a, b| {
            (a.0, a.1, a.2)
                .partial_cmp(&(b.0, b.1, b.2))
                .unwrap_or(Ordering::Equal)
        });
        // A second path between two joined features only when nothing else is left.
        let joined_best = cands[0].0;
        let n_class = cands.iter().take_while(|c| c.0 == joined_best).count();
        let window = &cands[..n_class.min(CANDIDATES * MAX_BATCHES)];
        let valid = |traces: &FastMap<_, (Vec<Corner>, _)>,
                     c: &(bool, u8, f64, Corner, Corner, usize)| {
            traces
                .get(&(c.3, c.4))
                .is_some_and(|(corners, _)| *corners == regions[c.5].corners)
        };
        // Judged in order, as if traced one after the other; the ones not yet traced are traced
        // CANDIDATES at a time, in parallel.
        let mut chosen: Option<(f64, Corner, Corner, [Vec<u32>; 2])> = None;
        let mut judged_valid = 0usize;
        let mut next = 0;
        'judge: while next < window.len() {
            let todo: Vec<(Corner, Corner, usize)> = window[next..]
                .iter()
                .filter(|c| !valid(&traces, c))
                .take(CANDIDATES)
                .map(|c| (c.3, c.4, c.5))
                .collect();
            let shared = &*meshes;
            let traced: Vec<_> = todo
                .par_iter()
                .zip(pool.par_iter_mut())
                .map(|(&(ca, cb, _), sc)| try_diagonal(shared, sc, &comb, &frames, ca, cb))
                .collect();
            for (&(ca, cb, ri), t) in todo.iter().zip(traced) {
                traces.insert((ca, cb), (regions[ri].corners.clone(), t));
            }
            while next < window.len() && valid(&traces, &window[next]) {
                let (_, _, _, ca, cb, _) = window[next];
                next += 1;
                if let Some(paths) = &traces[&(ca, cb)].1 {
                    stats.candidates_evaluated += 1;
                    judged_valid += 1;
                    let detour = detour_ratio(meshes, &geodesic, ca.feature, cb.feature, paths);
                    if chosen.as_ref().is_none_or(|c| detour < c.0) {
                        chosen = Some((detour, ca, cb, paths.clone()));
                    }
                    if detour <= STRAIGHT {
                        break 'judge;
                    }
                } else {
                    stats.rejected_no_consistent_path += 1;
                }
            }
        }
        stats.rejected_detour += judged_valid.saturating_sub(usize::from(chosen.is_some()));
        let (ca, cb, paths) = match chosen {
            Some((_, ca, cb, p)) => (ca, cb, p),
            None => {
                let (_, _, _, ca, cb, _) = cands[0];
                let [r0, r1] = on_both(meshes, |_, m| trace_fixed(m, &comb, ca, cb, names));
                let (p0, n0) = r0?;
                let (p1, n1) = r1?;
                stats.refinements[0] += n0;
                stats.refinements[1] += n1;
                // Refinement may have changed the meshes anywhere: no trace is known valid.
                traces.clear();
                (ca, cb, [p0, p1])
            }
        };
        let p = comb.add_path(ca.feature, ca.after, cb.feature, cb.after);
        for (m, path) in meshes.iter_mut().zip(paths) {
            m.commit(p, path);
        }
        stats.split_paths += 1;
    }
    stats.paths_traced = comb.ends.len();
    stats.final_chords_split = on_both(meshes, |_, m| m.split_chords());
    check_rotations(meshes, &comb)?;
    Ok((comb, stats))
}

fn warm_both(meshes: &mut [NetworkMesh; 2]) {
    on_both(meshes, |_, m| m.warm_all_rings());
}

/// Runs `work(k, mesh k)` on both meshes side by side. The two meshes share nothing mutable,
/// so the results are those of running them one after the other.
fn on_both<R: Send>(
    meshes: &mut [NetworkMesh; 2],
    work: impl Fn(usize, &mut NetworkMesh) -> R + Sync,
) -> [R; 2] {
    let [m0, m1] = meshes;
    let (r0, r1) = rayon::join(|| work(0, m0), || work(1, m1));
    [r0, r1]
}

/// A diagonal's trace, kept with the corners of the region it was traced in (its validity key):
/// the paths on both meshes, or `None` when no path was found.
type DiagonalTrace = (Vec<Corner>, Option<[Vec<u32>; 2]>);

/// A tree path candidate: (detour ratio, leaf, anchor, sector at the anchor, paths on both meshes).
type TreeChoice = (f64, u32, u32, Option<u32>, [Vec<u32>; 2]);

/// A traced path and its length.
type Candidate = Option<(f64, Vec<u32>)>;

/// Where the source's path runs, carried into the target's space by the least-squares affine
/// map of the feature pairs. The target's search pays extra for straying from it, so both paths
/// pass the same features on the same side (the tree phase alone cannot tell sides apart).
pub struct Guide {
    points: Vec<DVec3>,
    scale: f64,
    /// Bounding ball (centre, radius) of each run of [`GUIDE_RUN`] segments, for pruning.
    runs: Vec<(DVec3, f64)>,
    /// The run that held the closest segment at the previous query: searched first, since the
    /// search asks about neighbouring vertices one after another.
    hint: std::cell::Cell<usize>,
}

/// Extra cost per unit of distance from the guide, in units of `Guide::scale`.
const GUIDE_WEIGHT: f64 = 4.0;
const GUIDE_CAP: f64 = 8.0;
/// Segments per bounding ball of the guide.
const GUIDE_RUN: usize = 8;

impl Guide {
    fn new(points: Vec<DVec3>, scale: f64) -> Self {
        let segments = points.len().saturating_sub(1);
        let runs = (0..segments.div_ceil(GUIDE_RUN))
            .map(|r| {
                let run = &points[r * GUIDE_RUN..((r + 1) * GUIDE_RUN + 1).min(points.len())];
                let (lo, hi) = crate::mesh::bounding_box(run);
                let centre = 0.5 * (lo + hi);
                let radius = run.iter().map(|q| q.distance(centre)).fold(0.0, f64::max);
                (centre, radius)
            })
            .collect();
        Guide {
            points,
            scale,
            runs,
            hint: std::cell::Cell::new(0),
        }
    }

    /// 1 + GUIDE_WEIGHT · min(distance to the guide polyline / scale, GUIDE_CAP).
    ///
    /// The same value as a scan of every segment: runs of segments whose bounding ball lies
    /// farther than the best distance so far (or than the cap, with a 1 % margin, beyond which
    /// every distance gives the same penalty) are skipped. The margin of 1e-9 × scale keeps the
    /// ball test a true lower bound under rounding.
    fn penalty(&self, p: DVec3) -> f64 {
        let mut best = if self.points.len() == 1 {
            p.distance(self.points[0])
        } else {
            1.01 * GUIDE_CAP * self.scale
        };
        let margin = 1e-9 * self.scale;
        let run_distance = |r: usize| -> f64 {
            let end = ((r + 1) * GUIDE_RUN + 1).min(self.points.len());
            let mut d = f64::INFINITY;
            for w in self.points[r * GUIDE_RUN..end].windows(2) {
                let (a, b) = (w[0], w[1]);
                let ab = b - a;
                let t = if ab.length_squared() > 0.0 {
                    ((p - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                d = d.min(p.distance(a + t * ab));
            }
            d
        };
        let hint = self.hint.get().min(self.runs.len().saturating_sub(1));
        let mut best_run = hint;
        if !self.runs.is_empty() {
            let d = run_distance(hint);
            if d < best {
                best = d;
            }
        }
        for (r, &(centre, radius)) in self.runs.iter().enumerate() {
            if r == hint || p.distance(centre) - radius - margin >= best {
                continue;
            }
            let d = run_distance(r);
            if d < best {
                best = d;
                best_run = r;
            }
        }
        self.hint.set(best_run);
        1.0 + GUIDE_WEIGHT * (best / self.scale).min(GUIDE_CAP)
    }
}

/// Least-squares affine map `x ↦ M·x + t` taking `from` onto `to` (identity when degenerate).
pub fn affine_fit(from: &[DVec3], to: &[DVec3]) -> glam::DAffine3 {
    affine_fit_weighted(from, to, &vec![1.0; from.len()])
}

/// Weighted least-squares affine map taking `from` onto `to` (identity when degenerate).
pub fn affine_fit_weighted(from: &[DVec3], to: &[DVec3], weight: &[f64]) -> glam::DAffine3 {
    let mut xtx = glam::DMat4::ZERO;
    let mut xty = [DVec3::ZERO; 4];
    for ((f, t), &wt) in from.iter().zip(to).zip(weight) {
        let x = glam::DVec4::new(f.x, f.y, f.z, 1.0);
        for (r, xr) in x.to_array().iter().enumerate() {
            *xtx.col_mut(r) += x * (*xr * wt);
            xty[r] += *t * (*xr * wt);
        }
    }
    if xtx.determinant().abs() < 1e-300 {
        return glam::DAffine3::IDENTITY;
    }
    let inv = xtx.inverse();
    // W (4×3) = inv · XᵀY; rows of W are the coefficients of x, y, z and 1.
    let mut w = [DVec3::ZERO; 4];
    for (r, wr) in w.iter_mut().enumerate() {
        for (k, xk) in xty.iter().enumerate() {
            *wr += *xk * inv.col(k)[r];
        }
    }
    glam::DAffine3::from_mat3_translation(glam::DMat3::from_cols(w[0], w[1], w[2]), w[3])
}

/// Feature positions on both meshes and their combined geodesic distances: what a guide needs
/// to carry a source path into the target's space.
pub struct Frames {
    source: Vec<DVec3>,
    target: Vec<DVec3>,
    dist: Vec<Vec<f64>>,
}

impl Frames {
    /// The affine map of the feature pairs near path `a`–`b`: each pair weighs
    /// exp(−(its geodesic distance to the nearer end / the path's)²), floored so that the fit
    /// stays well posed. A global fit cannot follow a limb posed differently on the two meshes
    /// (arms down on one, out on the other); a fit around the path can.
    fn local_align(&self, a: u32, b: u32) -> glam::DAffine3 {
        let (a, b) = (a as usize, b as usize);
        let sigma = self.dist[a][b].max(f64::MIN_POSITIVE);
        let weight: Vec<f64> = (0..self.source.len())
            .map(|i| {
                let m = self.dist[a][i].min(self.dist[b][i]) / sigma;
                (-m * m).exp().max(LOCAL_FIT_FLOOR)
            })
            .collect();
        affine_fit_weighted(&self.source, &self.target, &weight)
    }
}

/// Smallest weight of a feature pair in a path's local fit.
const LOCAL_FIT_FLOOR: f64 = 1e-2;

fn guide_from(meshes: &[NetworkMesh; 2], frames: &Frames, a: u32, b: u32, path: &[u32]) -> Guide {
    let align = frames.local_align(a, b);
    let points = path
        .iter()
        .map(|&v| align.transform_point3(meshes[0].mesh.positions[v as usize]))
        .collect();
    Guide::new(points, 0.02 * diag(&meshes[1].mesh))
}

/// How many candidates are traced side by side.
const CANDIDATES: usize = 3;
/// Batches of candidates traced before the straightest so far is taken.
const MAX_BATCHES: usize = 4;
/// A candidate whose paths are at most this much longer than the features' geodesic distance,
/// on both meshes, is taken without looking further.
const STRAIGHT: f64 = 1.25;

/// The larger over both meshes of (path length / geodesic distance between its features).
fn detour_ratio(
    meshes: &[NetworkMesh; 2],
    geodesic: &[Vec<Vec<f64>>; 2],
    a: u32,
    b: u32,
    paths: &[Vec<u32>; 2],
) -> f64 {
    (0..2)
        .map(|k| path_length(&meshes[k], &paths[k]) / geodesic[k][a as usize][b as usize].max(1.0))
        .fold(0.0, f64::max)
}

/// Combined length of a pair of paths. Both meshes share one quantum and (the target pulled
/// back onto the source) one scale, so the lengths add up directly and ties stay exact.
fn scale_free(_meshes: &[NetworkMesh; 2], l0: f64, l1: f64) -> f64 {
    l0 + l1
}

/// Traces tree path leaf → anchor on both meshes without refining; the best common sector.
/// Length of a path in the mesh's quanta (see [`NetworkMesh::unit`]).
fn path_length(m: &NetworkMesh, path: &[u32]) -> f64 {
    path.windows(2)
        .map(|w| {
            quantize(
                m.mesh.positions[w[0] as usize].distance(m.mesh.positions[w[1] as usize]),
                m.unit,
            )
        })
        .sum()
}

/// What one tree candidate's trace found, and the vertices its searches depended on.
struct TreeTrace {
    found: Option<(Option<u32>, [Vec<u32>; 2])>,
    /// Per mesh, every vertex a search of this trace reached (see [`Scratch::touched`]).
    touched: [Vec<u32>; 2],
}

/// Traces tree path leaf → anchor without refining: the source first, in each sector of the
/// anchor, then the target guided by it; the common sector with the shortest pair wins.
/// `target_lower_bound` (a length no target path can undercut) lets it skip hopeless sectors.
fn try_tree_path(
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
        // unrefined: refinement can open shortcuts), so a sector whose source path alone leaves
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
fn try_diagonal(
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

fn trace_tree_path(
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
    for _round in 0..=meshes[0].refinement_rounds {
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
        // Refine every mesh on which no sector was reachable (or both when each reaches
        // different sectors).
        let any = |m: usize| options[m].iter().any(Option::is_some);
        let refine = [0, 1].map(|m| !any(m) || (any(0) && any(1)));
        on_both(meshes, |k, m| {
            if refine[k] {
                m.refine_for(comb, leaf, None, anchor, None);
            }
        });
        for (count, refined) in stats.refinements.iter_mut().zip(refine) {
            *count += usize::from(refined);
        }
    }
    Err(no_path_error(meshes, leaf, anchor, names))
}

/// The path between two fixed corners on one mesh, refining the mesh (at most
/// `refinement_rounds` times) until one exists; returns it with the number of refinements.
fn trace_fixed(
    m: &mut NetworkMesh,
    comb: &Combinatorics,
    ca: Corner,
    cb: Corner,
    names: &[String],
) -> Result<(Vec<u32>, usize)> {
    for round in 0..=m.refinement_rounds {
        m.warm_all_rings();
        let mut sc = std::mem::take(&mut m.scratch);
        let found = m.best_between(&mut sc, comb, ca, cb, None);
        m.scratch = sc;
        if let Some((_, path)) = found {
            return Ok((path, round));
        }
        m.refine_for(comb, ca.feature, ca.after, cb.feature, cb.after);
    }
    Err(CvpError::mesh(
        &m.name,
        format!(
            "features '{}' and '{}'",
            names[ca.feature as usize], names[cb.feature as usize]
        ),
        format!(
            "no consistent path found within the refinement budget ({} rounds)",
            m.refinement_rounds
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
            "no consistent path found within the refinement budget ({} rounds)",
            meshes[0].refinement_rounds
        ),
    )
}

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

/// Positions of a path's vertices.
pub fn path_polyline(m: &NetworkMesh, p: u32) -> Vec<DVec3> {
    m.paths[p as usize]
        .iter()
        .map(|&v| m.mesh.positions[v as usize])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn octahedron_mesh() -> WorkingMesh {
        let (p, f) = crate::test_meshes::octahedron();
        let n = f.len();
        let mut m = WorkingMesh::new(p, f, (0..n as u32).collect());
        for v in 0..m.vertex_count() as u32 {
            m.warm_ring(v);
        }
        m
    }

    #[test]
    fn voronoi_cells_of_the_octahedron_vertices_give_its_edges() {
        let m = octahedron_mesh();
        let features: Vec<u32> = (0..6).collect();
        let cell = voronoi_cells(&m, &features, 0.0);
        assert_eq!(cell, features, "every feature is in its own cell");
        let adj = cell_adjacency(&m, &cell, 6);
        for (i, row) in adj.iter().enumerate() {
            for (j, &count) in row.iter().enumerate() {
                // Vertices 2k and 2k + 1 are opposite (±X, ±Y, ±Z): the only non-edges.
                let expected = u32::from(i != j && i / 2 != j / 2);
                assert_eq!(count, expected, "cells {i} and {j}");
            }
        }
    }

    #[test]
    fn voronoi_ties_go_to_the_lower_feature() {
        let m = octahedron_mesh();
        // +Z (4) is one edge from both +X (0) and +Y (2): the lower index wins, whatever the
        // order in which the features are listed.
        let cell = voronoi_cells(&m, &[2, 0], 0.0);
        assert_eq!(cell[4], 0, "feature 0 is vertex 2, listed first");
        let cell = voronoi_cells(&m, &[0, 2], 0.0);
        assert_eq!(cell[4], 0, "feature 0 is vertex 0, listed first");
    }

    #[test]
    fn weighted_affine_fit_recovers_an_exact_map_for_any_weights() {
        let map = glam::DAffine3::from_mat3_translation(
            glam::DMat3::from_cols(
                DVec3::new(1.2, 0.1, -0.3),
                DVec3::new(0.2, 0.8, 0.1),
                DVec3::new(-0.1, 0.4, 1.5),
            ),
            DVec3::new(0.5, -2.0, 3.0),
        );
        let from: Vec<DVec3> = (0..9)
            .map(|i| {
                let t = i as f64;
                DVec3::new(t.sin(), (1.7 * t).cos(), 0.3 * t - 1.0)
            })
            .collect();
        let to: Vec<DVec3> = from.iter().map(|&p| map.transform_point3(p)).collect();
        for weight in [vec![1.0; 9], (0..9).map(|i| 1e-2 + i as f64).collect()] {
            let fit = affine_fit_weighted(&from, &to, &weight);
            for &p in &from {
                let e = fit.transform_point3(p) - map.transform_point3(p);
                assert!(e.length() < 1e-12, "error {e}");
            }
        }
        // A path's local fit is one of these: exact too.
        let frames = Frames {
            source: from.clone(),
            target: to.clone(),
            dist: (0..9)
                .map(|i| (0..9).map(|j| (i as f64 - j as f64).abs()).collect())
                .collect(),
        };
        let fit = frames.local_align(2, 3);
        assert!((fit.transform_point3(from[7]) - to[7]).length() < 1e-12);
    }
}
