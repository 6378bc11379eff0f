//! The combinatorial network shared by both meshes: paths between features, their cyclic
//! order around every feature (a rotation system), and the regions it cuts the sphere into.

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
    pub(super) fn pred(&self, v: u32, p: u32) -> u32 {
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
