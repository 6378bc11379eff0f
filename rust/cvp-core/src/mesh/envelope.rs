//! A closed, manifold, genus-0 *envelope* around a character made of pieces (docs/method.md §2.3).
//!
//! Robots, mannequins and armoured characters are many separate parts; no single component stands
//! for the character, but the maps need one closed genus-0 surface. The envelope is a voxel
//! *closing* of all the parts (the region no ball of radius `closing` coming from outside can
//! reach, in the manner of alpha wrapping), grown from its deepest voxel by adding only *simple*
//! voxels (digital topology, 6-connected solid / 26-connected outside), so the grown solid is
//! always a topological ball: a handle is cut at its thinnest place instead of being kept. Its
//! boundary faces become a quad mesh whose vertices are split where the solid touches itself
//! only along an edge or at a corner (so every edge has two faces and every vertex one fan), then
//! Taubin smoothing takes the voxel steps off without shrinking it.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, VecDeque};

use glam::DVec3;

use crate::error::{CvpError, Result};
use crate::mesh::bvh::FaceBvh;
use crate::mesh::topology::{Topology, UnionFind};
use crate::mesh::tri_mesh::bounding_box;
use crate::mesh::triangle::closest_point_on_triangle;

/// Tunables of [`build_envelope`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnvelopeOptions {
    /// Voxels along the longest side of the parts' bounding box (the envelope has about
    /// `resolution²` vertices for a character).
    pub resolution: usize,
    /// Closing radius in voxels: gaps between parts narrower than about twice this are bridged.
    pub closing_voxels: f64,
    /// Taubin smoothing passes (each one shrinking and one inflating step).
    pub smoothing_iterations: usize,
}

impl Default for EnvelopeOptions {
    fn default() -> Self {
        EnvelopeOptions {
            resolution: 96,
            closing_voxels: 1.0,
            smoothing_iterations: 12,
        }
    }
}

/// The envelope and how well it fits the parts.
#[derive(Debug, Clone, PartialEq)]
pub struct Envelope {
    pub positions: Vec<DVec3>,
    pub faces: Vec<[u32; 3]>,
    /// Edge length of the voxels.
    pub voxel_size: f64,
    /// Largest and mean distance from an envelope vertex to the nearest part.
    pub max_distance_to_parts: f64,
    pub mean_distance_to_parts: f64,
    /// Largest distance from a part's vertex to the envelope.
    pub max_distance_from_parts: f64,
    /// Solid voxels left out of the grown ball: cuts through handles and pieces too far
    /// (more than twice the closing radius) from the rest.
    pub voxels_left_out: usize,
    /// Voxels of the grown solid.
    pub voxels_inside: usize,
}

/// A regular grid of voxels over a padded bounding box.
struct Grid {
    n: [usize; 3],
    origin: DVec3,
    h: f64,
}

impl Grid {
    fn len(&self) -> usize {
        self.n[0] * self.n[1] * self.n[2]
    }
    fn index(&self, x: usize, y: usize, z: usize) -> usize {
        x + self.n[0] * (y + self.n[1] * z)
    }
    fn coords(&self, i: usize) -> [usize; 3] {
        [
            i % self.n[0],
            (i / self.n[0]) % self.n[1],
            i / (self.n[0] * self.n[1]),
        ]
    }
    fn center(&self, x: usize, y: usize, z: usize) -> DVec3 {
        self.origin + DVec3::new(x as f64 + 0.5, y as f64 + 0.5, z as f64 + 0.5) * self.h
    }
    /// The voxel range (inclusive) whose centres can lie within `r` of the box `lo..hi`.
    fn range(&self, lo: DVec3, hi: DVec3, r: f64) -> [[usize; 2]; 3] {
        let mut out = [[0; 2]; 3];
        for a in 0..3 {
            let l = ((lo[a] - r - self.origin[a]) / self.h - 0.5)
                .floor()
                .max(0.0) as usize;
            let u = ((hi[a] + r - self.origin[a]) / self.h - 0.5)
                .ceil()
                .max(0.0) as usize;
            out[a] = [l.min(self.n[a] - 1), u.min(self.n[a] - 1)];
        }
        out
    }
    /// The 26 neighbours of voxel `i` inside the grid (the padding keeps solid voxels off the
    /// grid's border, so every solid voxel has all of them).
    fn neighbours26(&self, i: usize) -> impl Iterator<Item = usize> + '_ {
        let [x, y, z] = self.coords(i);
        let n = self.n;
        (0..27).filter_map(move |k| {
            let (dx, dy, dz) = (k % 3, (k / 3) % 3, k / 9);
            if k == 13 {
                return None;
            }
            let (xx, yy, zz) = (
                (x + dx).checked_sub(1)?,
                (y + dy).checked_sub(1)?,
                (z + dz).checked_sub(1)?,
            );
            (xx < n[0] && yy < n[1] && zz < n[2]).then(|| xx + n[0] * (yy + n[1] * zz))
        })
    }
}

/// Builds the envelope of the triangle soup `positions`/`faces` (every part together; open
/// parts are capped first so a wide opening does not let the outside in). Errors: no faces,
/// indices out of range, non-finite positions, options out of range, and a grown solid whose
/// surface is not one closed genus-0 manifold (a bug: it is a ball by construction).
///
/// ```
/// use cvp_core::mesh::envelope::{build_envelope, EnvelopeOptions};
/// use glam::DVec3;
/// // Two octahedra 0.2 apart: one envelope around both.
/// let mut positions = Vec::new();
/// let mut faces = Vec::new();
/// for shift in [-1.1, 1.1] {
///     let o = positions.len() as u32;
///     for p in [DVec3::X, -DVec3::X, DVec3::Y, -DVec3::Y, DVec3::Z, -DVec3::Z] {
///         positions.push(p + DVec3::X * shift);
///     }
///     for f in [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]] {
///         faces.push([f[0] + o, f[1] + o, f[2] + o]);
///     }
/// }
/// let opts = EnvelopeOptions { resolution: 48, closing_voxels: 3.0, smoothing_iterations: 8 };
/// let env = build_envelope(&positions, &faces, &opts)?;
/// assert!(env.max_distance_from_parts < 4.0 * env.voxel_size);
/// # Ok::<(), cvp_core::CvpError>(())
/// ```
pub fn build_envelope(
    positions: &[DVec3],
    faces: &[[u32; 3]],
    opts: &EnvelopeOptions,
) -> Result<Envelope> {
    check_input(positions, faces, opts)?;
    let soup = capped_soup(positions, faces);
    let (lo, hi) = bounding_box(positions);
    let extent = hi - lo;
    let h = extent.max_element() / opts.resolution as f64;
    if h <= 0.0 {
        return Err(CvpError::argument("envelope: parts", "have no extent"));
    }
    let pad = opts.closing_voxels.ceil() as usize + 3;
    let mut n = [0usize; 3];
    for a in 0..3 {
        n[a] = (extent[a] / h).ceil() as usize + 2 * pad;
    }
    let grid = Grid {
        n,
        origin: lo - DVec3::splat(pad as f64 * h),
        h,
    };
    let alpha = opts.closing_voxels * h;
    let blocked = rasterize_near(&grid, &soup.0, &soup.1, alpha);
    let outside = flood_outside(&grid, &blocked);
    let depth2 = squared_distance_to(&grid, &outside);
    let a2 = opts.closing_voxels * opts.closing_voxels;
    let solid: Vec<bool> = depth2.iter().map(|&d| d > a2).collect();
    let solid_count = solid.iter().filter(|&&s| s).count();
    if solid_count == 0 {
        return Err(CvpError::argument(
            "envelope: parts",
            "enclose no volume at this resolution (a flat or line-like mesh?)",
        ));
    }
    let grown = grow_ball(&grid, &solid, &depth2);
    let voxels_inside = grown.iter().filter(|&&g| g).count();
    let (mut vertices, quads) = boundary_quads(&grid, &grown);
    let tris: Vec<[u32; 3]> = quads
        .iter()
        .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
        .collect();
    let topo = Topology::build(&vertices, &tris);
    let ok = topo.components.len() == 1
        && topo.components[0].closed
        && topo.components[0].manifold
        && topo.components[0].genus == Some(0);
    if !ok {
        let c = &topo.components[0];
        return Err(CvpError::mesh(
            "envelope",
            "surface",
            format!(
                "is not one closed genus-0 manifold ({} components, first: closed {}, manifold {}, \
                 genus {:?}): internal error, please report",
                topo.components.len(),
                c.closed,
                c.manifold,
                c.genus
            ),
        ));
    }
    taubin_smooth(&mut vertices, &tris, opts.smoothing_iterations);
    let parts_bvh = FaceBvh::new(positions, faces);
    let d_to: Vec<f64> = vertices
        .iter()
        .map(|&p| parts_bvh.closest_point(p).distance)
        .collect();
    let env_bvh = FaceBvh::new(&vertices, &tris);
    let max_from = positions
        .iter()
        .map(|&p| env_bvh.closest_point(p).distance)
        .fold(0.0, f64::max);
    Ok(Envelope {
        max_distance_to_parts: d_to.iter().copied().fold(0.0, f64::max),
        mean_distance_to_parts: d_to.iter().sum::<f64>() / d_to.len() as f64,
        max_distance_from_parts: max_from,
        positions: vertices,
        faces: tris,
        voxel_size: h,
        voxels_left_out: solid_count - voxels_inside,
        voxels_inside,
    })
}

fn check_input(positions: &[DVec3], faces: &[[u32; 3]], opts: &EnvelopeOptions) -> Result<()> {
    if faces.is_empty() {
        return Err(CvpError::argument("envelope: faces", "there are none"));
    }
    if let Some(v) = positions.iter().position(|p| !p.is_finite()) {
        return Err(CvpError::argument(
            format!("envelope: vertex {v}"),
            "position is not finite",
        ));
    }
    if let Some(f) = faces
        .iter()
        .position(|f| f.iter().any(|&v| v as usize >= positions.len()))
    {
        return Err(CvpError::argument(
            format!("envelope: face {f}"),
            format!("vertex index out of range ({} vertices)", positions.len()),
        ));
    }
    if !(8..=1024).contains(&opts.resolution) {
        return Err(CvpError::argument(
            "envelope: resolution",
            format!("must be 8..=1024 voxels, not {}", opts.resolution),
        ));
    }
    if !(opts.closing_voxels >= 0.5 && opts.closing_voxels <= 16.0) {
        return Err(CvpError::argument(
            "envelope: closing",
            format!("must be 0.5..=16 voxels, not {}", opts.closing_voxels),
        ));
    }
    Ok(())
}

/// The parts' faces plus a fan over every boundary loop (by the loop's centroid).
fn capped_soup(positions: &[DVec3], faces: &[[u32; 3]]) -> (Vec<DVec3>, Vec<[u32; 3]>) {
    let mut p = positions.to_vec();
    let mut f: Vec<[u32; 3]> = faces
        .iter()
        .copied()
        .filter(|t| t[0] != t[1] && t[1] != t[2] && t[0] != t[2])
        .collect();
    let topo = Topology::build(&p, &f);
    for lp in &topo.boundary_loops {
        let c = lp.iter().map(|&v| p[v as usize]).sum::<DVec3>() / lp.len() as f64;
        let ci = p.len() as u32;
        p.push(c);
        for k in 0..lp.len() {
            f.push([lp[(k + 1) % lp.len()], lp[k], ci]);
        }
    }
    (p, f)
}

/// Voxels whose centre lies within `r` of a face.
fn rasterize_near(grid: &Grid, positions: &[DVec3], faces: &[[u32; 3]], r: f64) -> Vec<bool> {
    let mut blocked = vec![false; grid.len()];
    let r2 = r * r;
    for f in faces {
        let [a, b, c] = f.map(|v| positions[v as usize]);
        let [rx, ry, rz] = grid.range(a.min(b).min(c), a.max(b).max(c), r);
        for z in rz[0]..=rz[1] {
            for y in ry[0]..=ry[1] {
                for x in rx[0]..=rx[1] {
                    let i = grid.index(x, y, z);
                    if blocked[i] {
                        continue;
                    }
                    let q = grid.center(x, y, z);
                    let (_, p) = closest_point_on_triangle(q, a, b, c);
                    if (p - q).length_squared() <= r2 {
                        blocked[i] = true;
                    }
                }
            }
        }
    }
    blocked
}

/// The unblocked voxels 6-connected to the grid's border.
fn flood_outside(grid: &Grid, blocked: &[bool]) -> Vec<bool> {
    let mut outside = vec![false; grid.len()];
    let mut queue = VecDeque::new();
    let n = grid.n;
    for i in 0..grid.len() {
        let [x, y, z] = grid.coords(i);
        let border = x == 0 || y == 0 || z == 0 || x == n[0] - 1 || y == n[1] - 1 || z == n[2] - 1;
        if border && !blocked[i] {
            outside[i] = true;
            queue.push_back(i);
        }
    }
    let strides = [1isize, n[0] as isize, (n[0] * n[1]) as isize];
    while let Some(i) = queue.pop_front() {
        let c = grid.coords(i);
        for a in 0..3 {
            for s in [-1isize, 1] {
                let ca = c[a] as isize + s;
                if ca < 0 || ca >= n[a] as isize {
                    continue;
                }
                let j = (i as isize + s * strides[a]) as usize;
                if !blocked[j] && !outside[j] {
                    outside[j] = true;
                    queue.push_back(j);
                }
            }
        }
    }
    outside
}

/// Squared Euclidean distance (in voxels) from every voxel centre to the nearest voxel of `set`:
/// the separable exact transform of Felzenszwalb & Huttenlocher, one axis after the other.
fn squared_distance_to(grid: &Grid, set: &[bool]) -> Vec<f64> {
    let big = 1e20;
    let mut d: Vec<f64> = set.iter().map(|&s| if s { 0.0 } else { big }).collect();
    let n = grid.n;
    let strides = [1usize, n[0], n[0] * n[1]];
    for a in 0..3 {
        let len = n[a];
        let mut f = vec![0.0; len];
        let mut out = vec![0.0; len];
        let (mut v, mut z) = (vec![0usize; len], vec![0.0f64; len + 1]);
        for start in 0..grid.len() {
            if grid.coords(start)[a] != 0 {
                continue;
            }
            for k in 0..len {
                f[k] = d[start + k * strides[a]];
            }
            distance_1d(&f, &mut out, &mut v, &mut z);
            for k in 0..len {
                d[start + k * strides[a]] = out[k];
            }
        }
    }
    d
}

/// The 1D squared distance transform of sampled function `f` (lower envelope of parabolas).
fn distance_1d(f: &[f64], out: &mut [f64], v: &mut [usize], z: &mut [f64]) {
    let n = f.len();
    let mut k = 0usize;
    v[0] = 0;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    for q in 1..n {
        loop {
            let p = v[k];
            let s = ((f[q] + (q * q) as f64) - (f[p] + (p * p) as f64)) / (2.0 * (q - p) as f64);
            if s <= z[k] && k > 0 {
                k -= 1;
                continue;
            }
            if s <= z[k] {
                // k == 0 and the new parabola is lower everywhere left of z[0] = −∞: replace.
                v[0] = q;
                z[1] = f64::INFINITY;
                break;
            }
            k += 1;
            v[k] = q;
            z[k] = s;
            z[k + 1] = f64::INFINITY;
            break;
        }
    }
    k = 0;
    for (q, o) in out.iter_mut().enumerate() {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let p = v[k];
        let dq = q as f64 - p as f64;
        *o = dq * dq + f[p];
    }
}

/// The solid grown from its deepest voxel, deepest first, adding a voxel only when it is simple
/// (its addition changes no topology): the result is a ball. Deterministic: ties go to the lower
/// index.
fn grow_ball(grid: &Grid, solid: &[bool], depth2: &[f64]) -> Vec<bool> {
    let mut grown = vec![false; grid.len()];
    // Depths are sums of squared integers: exact as integers.
    let key = |i: usize| depth2[i].min(u32::MAX as f64) as u32;
    let seed = (0..grid.len())
        .filter(|&i| solid[i])
        .max_by_key(|&i| (key(i), Reverse(i)))
        .expect("a solid voxel");
    let mut heap = BinaryHeap::new();
    heap.push((key(seed), Reverse(seed)));
    let mut first = true;
    while let Some((_, Reverse(i))) = heap.pop() {
        if grown[i] {
            continue;
        }
        if !first && !is_simple(grid, &grown, i) {
            continue;
        }
        first = false;
        grown[i] = true;
        for j in grid.neighbours26(i) {
            if solid[j] && !grown[j] {
                heap.push((key(j), Reverse(j)));
            }
        }
    }
    grown
}

/// Offsets of the 3×3×3 neighbourhood, index k = dx + 3 dy + 9 dz (each 0..3), centre 13.
fn cube_offset(k: usize) -> [i32; 3] {
    [
        (k % 3) as i32 - 1,
        ((k / 3) % 3) as i32 - 1,
        (k / 9) as i32 - 1,
    ]
}

/// Whether adding voxel `i` to `set` leaves its topology unchanged, for a 6-connected set and a
/// 26-connected complement (Bertrand & Malandain): exactly one 6-component of the set in the
/// 18-neighbourhood touches `i` by a face, and the complement in the 26-neighbourhood is one
/// 26-component.
fn is_simple(grid: &Grid, set: &[bool], i: usize) -> bool {
    let [x, y, z] = grid.coords(i);
    let mut inside = [false; 27];
    for (k, v) in inside.iter_mut().enumerate() {
        let o = cube_offset(k);
        let (xx, yy, zz) = (x as i32 + o[0], y as i32 + o[1], z as i32 + o[2]);
        *v = set[grid.index(xx as usize, yy as usize, zz as usize)];
    }
    inside[13] = false;
    let l1 = |o: [i32; 3]| o[0].abs() + o[1].abs() + o[2].abs();
    let is18 = |k: usize| k != 13 && l1(cube_offset(k)) <= 2;
    // Set side: 6-components within N18, counting those with a face neighbour of i.
    let mut label = [0u8; 27];
    let mut components = 0;
    for start in [4usize, 10, 12, 14, 16, 22] {
        if !inside[start] || label[start] != 0 {
            continue;
        }
        components += 1;
        if components > 1 {
            return false;
        }
        let mut stack = vec![start];
        label[start] = 1;
        while let Some(k) = stack.pop() {
            let o = cube_offset(k);
            for a in 0..3 {
                for s in [-1, 1] {
                    let mut q = o;
                    q[a] += s;
                    if q[a].abs() > 1 {
                        continue;
                    }
                    let m = ((q[0] + 1) + 3 * (q[1] + 1) + 9 * (q[2] + 1)) as usize;
                    if inside[m] && is18(m) && label[m] == 0 {
                        label[m] = 1;
                        stack.push(m);
                    }
                }
            }
        }
    }
    if components != 1 {
        return false;
    }
    // Complement side: 26-components within N26.
    let mut seen = [false; 27];
    let mut comps = 0;
    for start in 0..27 {
        if start == 13 || inside[start] || seen[start] {
            continue;
        }
        comps += 1;
        if comps > 1 {
            return false;
        }
        let mut stack = vec![start];
        seen[start] = true;
        while let Some(k) = stack.pop() {
            let o = cube_offset(k);
            for m in 0..27 {
                let q = cube_offset(m);
                let adjacent = (0..3).all(|a| (q[a] - o[a]).abs() <= 1);
                if m != 13 && !inside[m] && !seen[m] && adjacent {
                    seen[m] = true;
                    stack.push(m);
                }
            }
        }
    }
    comps == 1
}

/// The boundary of `solid` as quads (outward, counter-clockwise seen from outside) over vertices
/// at grid corners, one vertex per corner and per fan of faces around it: where the solid touches
/// itself only along an edge, each voxel's two faces at that edge are joined, so the surface
/// separates there (the solid is 6-connected) and stays manifold.
fn boundary_quads(grid: &Grid, solid: &[bool]) -> (Vec<DVec3>, Vec<[u32; 4]>) {
    let n = grid.n;
    let cn = [n[0] + 1, n[1] + 1];
    let corner = |c: [usize; 3]| (c[0] + cn[0] * (c[1] + cn[1] * c[2])) as u64;
    // Quads as (solid voxel, 4 corners CCW from outside).
    let mut quads: Vec<(usize, [[usize; 3]; 4])> = Vec::new();
    for i in 0..grid.len() {
        if !solid[i] {
            continue;
        }
        let c = grid.coords(i);
        for a in 0..3 {
            for s in [0usize, 1] {
                let mut nb = c;
                if s == 0 {
                    nb[a] -= 1;
                } else {
                    nb[a] += 1;
                }
                if solid[grid.index(nb[0], nb[1], nb[2])] {
                    continue;
                }
                let (b, d) = ((a + 1) % 3, (a + 2) % 3);
                let mut base = c;
                base[a] += s;
                let at = |db: usize, dd: usize| {
                    let mut p = base;
                    p[b] += db;
                    p[d] += dd;
                    p
                };
                // Normal +a: (b, d) is right-handed around it, so 00 → 10 → 11 → 01 is CCW.
                let q = if s == 1 {
                    [at(0, 0), at(1, 0), at(1, 1), at(0, 1)]
                } else {
                    [at(0, 0), at(0, 1), at(1, 1), at(1, 0)]
                };
                quads.push((i, q));
            }
        }
    }
    // Corner incidences: (corner, quad, slot), grouped by corner.
    let mut inc: Vec<(u64, u32, u8)> = Vec::with_capacity(quads.len() * 4);
    for (qi, (_, q)) in quads.iter().enumerate() {
        for (s, &c) in q.iter().enumerate() {
            inc.push((corner(c), qi as u32, s as u8));
        }
    }
    inc.sort_unstable();
    let mut vertex_of = vec![[u32::MAX; 4]; quads.len()];
    let mut positions = Vec::new();
    let mut start = 0;
    while start < inc.len() {
        let mut end = start;
        while end < inc.len() && inc[end].0 == inc[start].0 {
            end += 1;
        }
        let group = &inc[start..end];
        // Each incident quad's two edges at this corner, by their other corner.
        let edges: Vec<[u64; 2]> = group
            .iter()
            .map(|&(_, qi, s)| {
                let q = &quads[qi as usize].1;
                let s = s as usize;
                [corner(q[(s + 3) % 4]), corner(q[(s + 1) % 4])]
            })
            .collect();
        let mut uf = UnionFind::new(group.len());
        for e in 0..group.len() {
            for other in edges[e] {
                let sharing: Vec<usize> = (0..group.len())
                    .filter(|&g| edges[g].contains(&other))
                    .collect();
                let partner = if sharing.len() == 2 {
                    sharing.iter().copied().find(|&g| g != e)
                } else {
                    // Four faces on this edge: the solid touches itself along it. Join the two
                    // faces of the same voxel.
                    let voxel = quads[group[e].1 as usize].0;
                    sharing
                        .iter()
                        .copied()
                        .find(|&g| g != e && quads[group[g].1 as usize].0 == voxel)
                };
                if let Some(p) = partner {
                    uf.union(e as u32, p as u32);
                }
            }
        }
        let c = quads[group[0].1 as usize].1[group[0].2 as usize];
        let p = grid.origin + DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64) * grid.h;
        let mut vertex_of_root: Vec<(u32, u32)> = Vec::new();
        for (g, &(_, qi, s)) in group.iter().enumerate() {
            let root = uf.find(g as u32);
            let v = match vertex_of_root.iter().find(|(r, _)| *r == root) {
                Some(&(_, v)) => v,
                None => {
                    positions.push(p);
                    let v = positions.len() as u32 - 1;
                    vertex_of_root.push((root, v));
                    v
                }
            };
            vertex_of[qi as usize][s as usize] = v;
        }
        start = end;
    }
    (positions, vertex_of)
}

/// Taubin's λ|μ smoothing with the uniform Laplacian (λ = 0.5, μ = −0.53).
fn taubin_smooth(positions: &mut [DVec3], faces: &[[u32; 3]], iterations: usize) {
    let n = positions.len();
    let mut neighbours: Vec<Vec<u32>> = vec![Vec::new(); n];
    for f in faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            neighbours[a as usize].push(b);
            neighbours[b as usize].push(a);
        }
    }
    for nb in &mut neighbours {
        nb.sort_unstable();
        nb.dedup();
    }
    let mut next = positions.to_vec();
    for _ in 0..iterations {
        for factor in [0.5, -0.53] {
            for (v, nb) in neighbours.iter().enumerate() {
                let mean =
                    nb.iter().map(|&u| positions[u as usize]).sum::<DVec3>() / nb.len() as f64;
                next[v] = positions[v] + factor * (mean - positions[v]);
            }
            positions.copy_from_slice(&next);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn octahedron(center: DVec3, r: f64, out: &mut (Vec<DVec3>, Vec<[u32; 3]>)) {
        let (p, f) = crate::test_meshes::octahedron();
        let o = out.0.len() as u32;
        out.0.extend(p.iter().map(|&q| center + q * r));
        out.1.extend(f.iter().map(|t| t.map(|v| v + o)));
    }

    fn check_sphere(env: &Envelope) {
        let topo = Topology::build(&env.positions, &env.faces);
        assert_eq!(topo.components.len(), 1);
        let c = &topo.components[0];
        assert!(c.closed && c.manifold && c.consistently_oriented, "{c:?}");
        assert_eq!(c.genus, Some(0));
        // Outward: positive enclosed volume.
        let volume: f64 = env
            .faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|v| env.positions[v as usize]);
                a.dot(b.cross(c)) / 6.0
            })
            .sum();
        assert!(volume > 0.0, "volume {volume}");
    }

    #[test]
    fn distance_transform_is_exact_on_a_line() {
        let f = [1e20, 0.0, 1e20, 1e20, 1e20, 0.0];
        let mut out = [0.0; 6];
        let (mut v, mut z) = ([0usize; 6], [0.0; 7]);
        distance_1d(&f, &mut out, &mut v, &mut z);
        assert_eq!(out, [1.0, 0.0, 1.0, 4.0, 1.0, 0.0]);
    }

    #[test]
    fn a_ring_of_pieces_gets_a_ball_not_a_torus() {
        // Twelve octahedra in a ring, touching: their closing is a solid torus; the envelope
        // must cut it once and stay genus 0.
        let mut soup = (Vec::new(), Vec::new());
        for k in 0..12 {
            let t = k as f64 / 12.0 * std::f64::consts::TAU;
            octahedron(DVec3::new(t.cos(), t.sin(), 0.0) * 2.0, 0.8, &mut soup);
        }
        let opts = EnvelopeOptions {
            resolution: 64,
            ..Default::default()
        };
        let env = build_envelope(&soup.0, &soup.1, &opts).unwrap();
        check_sphere(&env);
        assert!(env.voxels_left_out > 0, "the handle was not cut");
        assert!(
            env.max_distance_from_parts < 3.0 * env.voxel_size,
            "{} vs voxel {}, left out {} of {}",
            env.max_distance_from_parts,
            env.voxel_size,
            env.voxels_left_out,
            env.voxels_inside
        );
    }

    #[test]
    fn pieces_with_gaps_are_wrapped_together_and_closely() {
        let mut soup = (Vec::new(), Vec::new());
        for k in 0..4 {
            octahedron(DVec3::new(k as f64 * 2.1, 0.0, 0.0), 1.0, &mut soup);
        }
        // Gaps of 0.1 between the tips: 1.2 voxels at this resolution, bridged by a closing of 2.
        let opts = EnvelopeOptions {
            closing_voxels: 2.0,
            ..Default::default()
        };
        let env = build_envelope(&soup.0, &soup.1, &opts).unwrap();
        check_sphere(&env);
        assert_eq!(env.voxels_left_out, 0);
        // With a closing of 1 the same gaps are not bridged: all but one piece is left out.
        let apart = build_envelope(&soup.0, &soup.1, &EnvelopeOptions::default()).unwrap();
        assert!(apart.voxels_left_out > 2 * apart.voxels_inside);
        // Every piece's vertex is near the one envelope (the tips are the worst: smoothing rounds
        // them).
        assert!(
            env.max_distance_from_parts < 3.0 * env.voxel_size,
            "{} vs voxel {}",
            env.max_distance_from_parts,
            env.voxel_size
        );
        assert!(env.mean_distance_to_parts < env.voxel_size);
    }

    #[test]
    fn bad_input_is_named() {
        let e =
            build_envelope(&[DVec3::ZERO], &[[0, 0, 1]], &EnvelopeOptions::default()).unwrap_err();
        assert!(e.to_string().contains("face 0"), "{e}");
        let e = build_envelope(&[], &[], &EnvelopeOptions::default()).unwrap_err();
        assert!(e.to_string().contains("faces"), "{e}");
    }
}
