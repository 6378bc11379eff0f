//! One mesh's realisation of the network: which vertices the paths own, and the constrained
//! shortest-path search (Dijkstra/A* through free vertices, between prescribed sectors).

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use glam::DVec3;

use super::candidates::CELL_PENALTY;
use super::combinatorics::{Combinatorics, Corner};
use super::guide::Guide;
use super::local_splits::SPLIT_ROUNDS;
use crate::mesh::working_mesh::{edge_key, WorkingMesh};
use rustc_hash::FxHashMap;

const FREE: u32 = u32::MAX;
const FEATURE: u32 = 1 << 31;

/// One surface's realisation of the network.
#[derive(Debug, Clone)]
pub struct NetworkMesh {
    pub name: String,
    pub mesh: WorkingMesh,
    pub feature_vertex: Vec<u32>,
    owner: Vec<u32>,
    /// Vertex sequence of every path, in its direction.
    pub paths: Vec<Vec<u32>>,
    path_edges: FxHashMap<u64, u32>,
    pub(super) scratch: Scratch,
    /// Length quantum of all path costs (the same on both meshes). Costs are whole multiples of
    /// it, so equal paths tie exactly and ties break by vertex index, not by rounding noise: an
    /// affine copy of a mesh, pulled back, gets exactly the same paths.
    pub unit: f64,
    /// Local split rounds allowed for one path on this mesh before giving up.
    pub split_rounds: usize,
    /// Geodesic Voronoi cell (nearest feature) of every vertex present when the network started;
    /// vertices added by local splits have none. Empty until [`build_networks`] fills it.
    pub(super) cell: Vec<u32>,
}

/// `x` in whole quanta of `unit` (`unit == 0`: unchanged).
#[inline]
pub(super) fn quantize(x: f64, unit: f64) -> f64 {
    if unit > 0.0 {
        (x / unit).round()
    } else {
        x
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct HeapItem(pub(super) f64, pub(super) u32);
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
pub(super) struct Search {
    end_slots: Vec<u32>,
    total: Vec<f64>,
    direct: Option<f64>,
    /// The scratch epoch holding this search's predecessors.
    epoch: u32,
}

/// Reusable search state; an entry is valid when its stamp equals the current epoch.
#[derive(Debug, Clone, Default)]
pub(super) struct Scratch {
    epoch: u32,
    stamp: Vec<u32>,
    settled: Vec<u32>,
    pub(super) dist: Vec<f64>,
    pub(super) pred: Vec<u32>,
    pen_stamp: Vec<u32>,
    pen: Vec<f64>,
    /// Every vertex the current search stamped (reached as free), in order: the only vertices
    /// whose state the search's answer depends on.
    pub(super) touched: Vec<u32>,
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
            path_edges: FxHashMap::default(),
            scratch: Scratch::default(),
            unit: 0.0,
            split_rounds: SPLIT_ROUNDS,
            cell: Vec::new(),
        }
    }

    fn owner(&self, v: u32) -> u32 {
        self.owner.get(v as usize).copied().unwrap_or(FREE)
    }

    pub(super) fn is_free(&self, v: u32) -> bool {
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
    pub(super) fn warm_all_rings(&mut self) {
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
    pub(super) fn search(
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

    /// The best path from corner `ca` into the sector after `cb.after` at `cb`'s feature,
    /// searched with `guide` (see [`NetworkMesh::search`] and [`NetworkMesh::best_into`]).
    pub(super) fn best_between(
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

    /// Best path of search `s` into sector `target` of `b` (any sector when `None` and `b` has
    /// no path). Returns (length, vertex sequence).
    pub(super) fn best_into(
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

    pub(super) fn commit(&mut self, p: u32, verts: Vec<u32>) {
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

    pub(super) fn grow_owner(&mut self) {
        self.owner.resize(self.mesh.vertex_count(), FREE);
    }
}

pub(super) fn diag(mesh: &WorkingMesh) -> f64 {
    let (lo, hi) = crate::mesh::bounding_box(&mesh.positions);
    (hi - lo).length().max(f64::MIN_POSITIVE)
}

pub(super) fn warm_both(meshes: &mut [NetworkMesh; 2]) {
    on_both(meshes, |_, m| m.warm_all_rings());
}

/// Runs `work(k, mesh k)` on both meshes side by side. The two meshes share nothing mutable,
/// so the results are those of running them one after the other.
pub(super) fn on_both<R: Send>(
    meshes: &mut [NetworkMesh; 2],
    work: impl Fn(usize, &mut NetworkMesh) -> R + Sync,
) -> [R; 2] {
    let [m0, m1] = meshes;
    let (r0, r1) = rayon::join(|| work(0, m0), || work(1, m1));
    [r0, r1]
}

/// Positions of a path's vertices.
pub fn path_polyline(m: &NetworkMesh, p: u32) -> Vec<DVec3> {
    m.paths[p as usize]
        .iter()
        .map(|&v| m.mesh.positions[v as usize])
        .collect()
}
