//! UVs carried through the surface map, with target vertices split where their faces straddle a
//! UV seam of the source.

use glam::{DVec2, DVec3};

use crate::cross::SurfacePoints;

/// UV chart of every source face: faces that share a file vertex are in one chart (render meshes
/// duplicate vertices along UV seams, so charts are the components of the raw faces). A chart's
/// id is the smallest raw vertex index in it.
pub fn uv_charts(vertex_count: usize, faces: &[[u32; 3]]) -> Vec<u32> {
    let mut parent: Vec<u32> = (0..vertex_count as u32).collect();
    fn root(parent: &mut [u32], mut v: u32) -> u32 {
        while parent[v as usize] != v {
            let up = parent[parent[v as usize] as usize];
            parent[v as usize] = up;
            v = up;
        }
        v
    }
    for t in faces {
        for k in 1..3 {
            let (a, b) = (root(&mut parent, t[0]), root(&mut parent, t[k]));
            // The smaller index becomes the root, so a root is its component's smallest vertex.
            let (lo, hi) = (a.min(b), a.max(b));
            parent[hi as usize] = lo;
        }
    }
    faces.iter().map(|t| root(&mut parent, t[0])).collect()
}

/// The result of [`split_uv_seams`].
#[derive(Debug, Clone, PartialEq)]
pub struct SeamSplit {
    /// Output faces: the target's faces with straddling corners moved to copies.
    pub faces: Vec<[u32; 3]>,
    /// Per output vertex, the target vertex it copies (identity for the first N).
    pub vertex_of_output: Vec<u32>,
    /// Per output vertex, its UV.
    pub uv: Vec<DVec2>,
    /// How many copies were made.
    pub copies: usize,
}

/// Splits target vertices where a target face's corners land in different UV charts.
///
/// `uv` holds the interpolated UV of every target vertex; `images` the target vertices' images
/// on the source's raw faces; `source_positions` / `source_faces` / `source_uv` the source's raw
/// mesh. Each straddling face takes the chart two of its corners share (else its first corner's);
/// a corner from another chart gets a copy whose UV is that chart's UV at the same surface point,
/// extrapolated linearly from the image face of a corner in the chart. Copies are one per (vertex,
/// chart), numbered in order of first appearance (face by face, corner by corner).
pub fn split_uv_seams(
    target_faces: &[[u32; 3]],
    images: &SurfacePoints,
    source_positions: &[DVec3],
    source_faces: &[[u32; 3]],
    source_uv: &[[f32; 2]],
    uv: Vec<DVec2>,
) -> SeamSplit {
    let chart = uv_charts(source_positions.len(), source_faces);
    let n = uv.len();
    let mut out = SeamSplit {
        faces: target_faces.to_vec(),
        vertex_of_output: (0..n as u32).collect(),
        uv,
        copies: 0,
    };
    let image_point = |v: u32| {
        let f = images.face[v as usize] as usize;
        let b = images.bary[v as usize];
        let t = source_faces[f];
        source_positions[t[0] as usize] * b[0]
            + source_positions[t[1] as usize] * b[1]
            + source_positions[t[2] as usize] * b[2]
    };
    let mut copy_of: std::collections::HashMap<(u32, u32), u32> = Default::default();
    for (fi, t) in target_faces.iter().enumerate() {
        let fs = t.map(|v| images.face[v as usize]);
        if fs.iter().any(|&f| f < 0) {
            continue;
        }
        let ch = fs.map(|f| chart[f as usize]);
        if ch[0] == ch[1] && ch[1] == ch[2] {
            continue;
        }
        let best = if ch[1] == ch[2] && ch[0] != ch[1] {
            ch[1]
        } else {
            ch[0]
        };
        let g = fs[(0..3).find(|&k| ch[k] == best).unwrap_or(0)] as usize;
        for k in 0..3 {
            if ch[k] == best {
                continue;
            }
            let v = t[k];
            let id = *copy_of.entry((v, best)).or_insert_with(|| {
                let id = out.vertex_of_output.len() as u32;
                out.vertex_of_output.push(v);
                out.uv.push(extrapolate_uv(
                    image_point(v),
                    source_faces[g].map(|c| source_positions[c as usize]),
                    source_faces[g].map(|c| source_uv[c as usize]),
                ));
                id
            });
            out.faces[fi][k] = id;
        }
    }
    out.copies = out.vertex_of_output.len() - n;
    out
}

/// The UV at `p` of the linear UV field of triangle `tri`: `p` projected onto the triangle's
/// plane, barycentrics extrapolated outside it. A degenerate triangle gives its third corner's UV.
fn extrapolate_uv(p: DVec3, tri: [DVec3; 3], uv: [[f32; 2]; 3]) -> DVec2 {
    let [a, b, c] = tri;
    let nrm = (b - a).cross(c - a);
    let mut area2 = nrm.x * nrm.x + nrm.y * nrm.y + nrm.z * nrm.z;
    if area2 <= 0.0 {
        area2 = f64::INFINITY;
    }
    let dot = |x: DVec3, y: DVec3| x.x * y.x + x.y * y.y + x.z * y.z;
    let q = p - nrm * (dot(p - a, nrm) / area2);
    let w1 = dot((c - b).cross(q - b), nrm) / area2;
    let w2 = dot((a - c).cross(q - c), nrm) / area2;
    let w = [w1, w2, 1.0 - w1 - w2];
    let uv = uv.map(|t| DVec2::new(t[0] as f64, t[1] as f64));
    uv[0] * w[0] + uv[1] * w[1] + uv[2] * w[2]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn charts_are_components_named_by_their_smallest_vertex() {
        let faces = [[5, 6, 7], [0, 1, 2], [2, 3, 4], [7, 8, 9]];
        assert_eq!(uv_charts(10, &faces), vec![5, 0, 0, 5]);
    }

    #[test]
    fn a_face_across_two_charts_gets_one_copy_with_the_other_charts_uv() {
        // Source: two charts over one unit square, split along x = 1 (vertices 1/4 and 2/5 are
        // the same points with different UVs).
        let sp = [
            DVec3::new(0.0, 0.0, 0.0),
            DVec3::new(1.0, 0.0, 0.0),
            DVec3::new(1.0, 1.0, 0.0),
            DVec3::new(1.0, 0.0, 0.0),
            DVec3::new(2.0, 0.0, 0.0),
            DVec3::new(1.0, 1.0, 0.0),
        ];
        let sf = [[0, 1, 2], [3, 4, 5]];
        let suv = [
            [0.0, 0.0],
            [0.5, 0.0],
            [0.5, 1.0],
            [10.0, 0.0],
            [11.0, 0.0],
            [10.0, 1.0],
        ];
        // Target: one face whose corners 0, 1 land in chart 0 and corner 2 in chart 3.
        let images = SurfacePoints {
            face: vec![0, 0, 1],
            bary: vec![[1.0, 0.0, 0.0], [0.0, 0.5, 0.5], [0.0, 1.0, 0.0]],
        };
        let uv = vec![DVec2::ZERO; 3];
        let s = split_uv_seams(&[[0, 1, 2]], &images, &sp, &sf, &suv, uv);
        assert_eq!(s.copies, 1);
        assert_eq!(s.faces, vec![[0, 1, 3]]);
        assert_eq!(s.vertex_of_output, vec![0, 1, 2, 2]);
        // Vertex 2's image is (2, 0, 0): in chart 0's linear field that is u = 1.0, v = 0.
        assert!(
            (s.uv[3] - DVec2::new(1.0, 0.0)).length() < 1e-12,
            "{:?}",
            s.uv[3]
        );
    }
}
