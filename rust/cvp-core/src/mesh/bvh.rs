//! A bounding volume hierarchy over a mesh's triangles, for exact closest-point queries.
//!
//! Axis-aligned boxes, split at the median centroid along the longest axis of the centroids'
//! box, leaves of at most [`LEAF_SIZE`] faces. A query descends nearer child first and prunes
//! every box farther than the best distance found so far, so it returns exactly what a scan of
//! all faces returns (the same face on ties: the lowest index), in O(log F) for points near the
//! surface instead of O(F).
//!
//! Every box (a node's and, for a cheap test before the exact one, each face's) is its corners'
//! box grown by a few ulps of its coordinates, so it contains every point
//! [`closest_point_on_triangle`] can return for its faces, rounding included. A box's computed
//! distance is then never larger than the computed distance of a face inside it, pruning never
//! drops the closest face, and the answer is the scan's whatever the tree: [`FaceBvh::refit`]
//! moves the vertices of a built tree without rebuilding it.

use glam::DVec3;

use crate::mesh::triangle::closest_point_on_triangle;

/// Faces per leaf.
pub const LEAF_SIZE: usize = 8;

#[derive(Debug, Clone, Copy)]
struct Node {
    lo: DVec3,
    hi: DVec3,
    /// Leaf: faces `order[start..start + count]`. Inner node: children `start` and `start + 1`,
    /// `count` = 0.
    start: u32,
    count: u32,
}

/// The closest point of a mesh to a query point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClosestPoint {
    pub face: u32,
    /// Barycentric coordinates on `face` (summing to 1, all ≥ 0).
    pub bary: [f64; 3],
    pub distance: f64,
}

/// A BVH over `faces` of `vertices` (copied: the tree owns what it needs).
#[derive(Debug, Clone)]
pub struct FaceBvh {
    nodes: Vec<Node>,
    /// Face indices in leaf order.
    order: Vec<u32>,
    /// Triangle corners in leaf order.
    corners: Vec<[DVec3; 3]>,
    /// Each face's (grown) box, in leaf order.
    face_boxes: Vec<[DVec3; 2]>,
}

/// Depth bound of the traversal stack: median splits give depth ⌈log₂(F / LEAF_SIZE)⌉ + 1, and
/// the stack holds at most one entry per level plus one.
const STACK: usize = 64;

impl FaceBvh {
    /// Builds the tree. Contract: at least one face, indices in range, finite positions (checked
    /// by the caller).
    pub fn new(vertices: &[DVec3], faces: &[[u32; 3]]) -> Self {
        let tri: Vec<[DVec3; 3]> = faces
            .iter()
            .map(|f| f.map(|v| vertices[v as usize]))
            .collect();
        let centroids: Vec<DVec3> = tri.iter().map(|t| (t[0] + t[1] + t[2]) / 3.0).collect();
        let mut order: Vec<u32> = (0..faces.len() as u32).collect();
        let mut nodes = vec![Node {
            lo: DVec3::ZERO,
            hi: DVec3::ZERO,
            start: 0,
            count: 0,
        }];
        // (node, range of `order`) still to build; children are allocated in pairs.
        let mut todo = vec![(0usize, 0usize, faces.len())];
        while let Some((n, a, b)) = todo.pop() {
            if b - a <= LEAF_SIZE {
                nodes[n].start = a as u32;
                nodes[n].count = (b - a) as u32;
                continue;
            }
            let (clo, chi) = bounds(order[a..b].iter().map(|&f| centroids[f as usize]));
            let axis = (chi - clo).max_position();
            let mid = a + (b - a) / 2;
            // Ties broken by face index, so the tree does not depend on the sort's internals.
            order[a..b].select_nth_unstable_by(mid - a, |&f, &g| {
                centroids[f as usize][axis]
                    .total_cmp(&centroids[g as usize][axis])
                    .then(f.cmp(&g))
            });
            let left = nodes.len();
            nodes.push(nodes[n]);
            nodes.push(nodes[n]);
            nodes[n].start = left as u32;
            nodes[n].count = 0;
            todo.push((left, a, mid));
            todo.push((left + 1, mid, b));
        }
        let corners = order.iter().map(|&f| tri[f as usize]).collect();
        let mut bvh = FaceBvh {
            nodes,
            order,
            corners,
            face_boxes: Vec::new(),
        };
        bvh.fit_boxes();
        bvh
    }

    /// The tree of `self` over the same faces with the vertices moved to `vertices` (same count
    /// and faces as at [`Self::new`]): only the boxes are recomputed. Queries answer exactly as
    /// on a tree built anew (module docs), only possibly slower if the vertices moved far.
    pub fn refit(&mut self, vertices: &[DVec3], faces: &[[u32; 3]]) {
        for (c, &f) in self.corners.iter_mut().zip(&self.order) {
            *c = faces[f as usize].map(|v| vertices[v as usize]);
        }
        self.fit_boxes();
    }

    /// Face and node boxes from `corners`: children come after their parent in `nodes`, so one
    /// pass from the back fits every child before its parent.
    fn fit_boxes(&mut self) {
        self.face_boxes = self.corners.iter().map(grown_bounds).collect();
        for n in (0..self.nodes.len()).rev() {
            let node = self.nodes[n];
            let (lo, hi) = if node.count > 0 {
                let range = node.start as usize..(node.start + node.count) as usize;
                self.face_boxes[range].iter().fold(
                    (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
                    |(lo, hi), b| (lo.min(b[0]), hi.max(b[1])),
                )
            } else {
                let (l, r) = (
                    self.nodes[node.start as usize],
                    self.nodes[node.start as usize + 1],
                );
                (l.lo.min(r.lo), l.hi.max(r.hi))
            };
            self.nodes[n].lo = lo;
            self.nodes[n].hi = hi;
        }
    }

    /// The closest point of the mesh to `x`: the face with the smallest distance, the lowest
    /// index among equals (as a scan of all faces in order would give).
    pub fn closest_point(&self, x: DVec3) -> ClosestPoint {
        self.search(x, f64::INFINITY)
    }

    /// [`Self::closest_point`] of every point, in parallel with the `solve` feature (the result
    /// does not depend on the thread count: each query is independent).
    pub fn closest_points(&self, points: &[DVec3]) -> Vec<ClosestPoint> {
        #[cfg(feature = "solve")]
        {
            use rayon::prelude::*;
            points.par_iter().map(|&x| self.closest_point(x)).collect()
        }
        #[cfg(not(feature = "solve"))]
        points.iter().map(|&x| self.closest_point(x)).collect()
    }

    /// [`Self::closest_point`] when it is at most `radius` from `x`, else `None`; boxes
    /// farther than `radius` are never opened, so far queries cost little (non-rigid ICP
    /// rejects matches beyond a bound anyway).
    pub fn closest_point_within(&self, x: DVec3, radius: f64) -> Option<ClosestPoint> {
        let best = self.search(x, radius * radius);
        (best.face != u32::MAX).then_some(best)
    }

    /// The search, with boxes and faces farther than √`bound2` left out.
    fn search(&self, x: DVec3, bound2: f64) -> ClosestPoint {
        let mut best = ClosestPoint {
            face: u32::MAX,
            bary: [1.0, 0.0, 0.0],
            distance: f64::INFINITY,
        };
        let mut best2 = bound2;
        let mut stack = [0u32; STACK];
        let mut top = 1;
        while top > 0 {
            top -= 1;
            let node = self.nodes[stack[top] as usize];
            if box_distance2(node.lo, node.hi, x) > best2 {
                continue;
            }
            if node.count > 0 {
                let range = node.start as usize..(node.start + node.count) as usize;
                for i in range {
                    let [lo, hi] = self.face_boxes[i];
                    if box_distance2(lo, hi, x) > best2 {
                        continue;
                    }
                    let [a, b, c] = self.corners[i];
                    let (bary, q) = closest_point_on_triangle(x, a, b, c);
                    let d2 = (q - x).length_squared();
                    let face = self.order[i];
                    if d2 < best2 || (d2 == best2 && face < best.face) {
                        best2 = d2;
                        best = ClosestPoint {
                            face,
                            bary,
                            distance: 0.0,
                        };
                    }
                }
                continue;
            }
            let (l, r) = (node.start, node.start + 1);
            let dl = box_distance2(self.nodes[l as usize].lo, self.nodes[l as usize].hi, x);
            let dr = box_distance2(self.nodes[r as usize].lo, self.nodes[r as usize].hi, x);
            // Nearer child last, so it is popped first.
            let (first, second) = if dl <= dr { (l, r) } else { (r, l) };
            stack[top] = second;
            stack[top + 1] = first;
            top += 2;
        }
        best.distance = best2.sqrt();
        best
    }
}

fn bounds(points: impl Iterator<Item = DVec3>) -> (DVec3, DVec3) {
    points.fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(p), hi.max(p)),
    )
}

/// A triangle's box grown by 2⁻⁴⁰ of its largest coordinate magnitude per axis (and the
/// smallest normal number): [`closest_point_on_triangle`]'s result, a + v·(b − a) + w·(c − a)
/// with v, w ≥ 0 and v + w ≤ 1 up to rounding, is off the exact box by a few ulps of those
/// coordinates at most, far less than that margin.
fn grown_bounds(t: &[DVec3; 3]) -> [DVec3; 2] {
    let (lo, hi) = bounds(t.iter().copied());
    let grow = lo.abs().max(hi.abs()) * (2.0f64).powi(-40) + DVec3::splat(f64::MIN_POSITIVE);
    [lo - grow, hi + grow]
}

/// Squared distance from x to the box [lo, hi] (0 inside).
fn box_distance2(lo: DVec3, hi: DVec3, x: DVec3) -> f64 {
    let d = (lo - x).max(x - hi).max(DVec3::ZERO);
    d.length_squared()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_meshes::bumpy_sphere;

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn closest_points_equal_a_scan_of_all_faces() {
        let (p, f) = bumpy_sphere(24);
        // A tree built on other positions (a twisted, stretched copy) and refitted answers as
        // one built on `p`.
        let other: Vec<DVec3> = p
            .iter()
            .map(|q| DVec3::new(q.x * 3.0 + q.y * q.z, q.y - 2.0 * q.x, q.z * 0.5))
            .collect();
        let mut refitted = FaceBvh::new(&other, &f);
        refitted.refit(&p, &f);
        for bvh in [FaceBvh::new(&p, &f), refitted] {
            scan_check(&bvh, &p, &f);
        }
    }

    fn scan_check(bvh: &FaceBvh, p: &[DVec3], f: &[[u32; 3]]) {
        let mut seed = 3;
        for k in 0..500 {
            let x = DVec3::new(lcg(&mut seed), lcg(&mut seed), lcg(&mut seed)) * 3.0 - 1.5;
            // Also points exactly on vertices (ties between all faces around them).
            let x = if k % 10 == 0 { p[k % p.len()] } else { x };
            let got = bvh.closest_point(x);
            let mut want = (f64::INFINITY, u32::MAX, [0.0; 3]);
            for (i, face) in f.iter().enumerate() {
                let [a, b, c] = face.map(|v| p[v as usize]);
                let (bary, q) = closest_point_on_triangle(x, a, b, c);
                let d2 = (q - x).length_squared();
                if d2 < want.0 {
                    want = (d2, i as u32, bary);
                }
            }
            assert_eq!(got.face, want.1, "point {x}");
            assert_eq!(got.bary, want.2);
            assert_eq!(got.distance, want.0.sqrt());
            // The bounded query agrees inside its radius and says None outside.
            for r in [0.05, 0.2, 1.0] {
                let within = bvh.closest_point_within(x, r);
                if got.distance <= r {
                    assert_eq!(within, Some(got));
                } else {
                    assert_eq!(within, None);
                }
            }
        }
    }
}
