//! Triangle geometry shared by every stage: closest points in space and barycentric coordinates
//! in the plane.

use glam::{DVec2, DVec3};

/// Closest point of triangle (a, b, c) to x (Ericson, *Real-Time Collision Detection* §5.1.5):
/// its barycentric coordinates (summing to 1, all ≥ 0) and the point itself.
pub fn closest_point_on_triangle(x: DVec3, a: DVec3, b: DVec3, c: DVec3) -> ([f64; 3], DVec3) {
    let ab = b - a;
    let ac = c - a;
    let ap = x - a;
    let d1 = ab.dot(ap);
    let d2 = ac.dot(ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return ([1.0, 0.0, 0.0], a);
    }
    let bp = x - b;
    let d3 = ab.dot(bp);
    let d4 = ac.dot(bp);
    if d3 >= 0.0 && d4 <= d3 {
        return ([0.0, 1.0, 0.0], b);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return ([1.0 - v, v, 0.0], a + v * ab);
    }
    let cp = x - c;
    let d5 = ab.dot(cp);
    let d6 = ac.dot(cp);
    if d6 >= 0.0 && d5 <= d6 {
        return ([0.0, 0.0, 1.0], c);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return ([1.0 - w, 0.0, w], a + w * ac);
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return ([0.0, 1.0 - w, w], b + w * (c - b));
    }
    let denom = 1.0 / (va + vb + vc);
    let v = vb * denom;
    let w = vc * denom;
    ([1.0 - v - w, v, w], a + ab * v + ac * w)
}

/// Barycentric coordinates of `p` in triangle (a, b, c); −∞ for a degenerate triangle.
pub fn barycentric(p: DVec2, a: DVec2, b: DVec2, c: DVec2) -> DVec3 {
    let area = (b - a).perp_dot(c - a);
    if area.abs() < 1e-300 {
        return DVec3::splat(f64::NEG_INFINITY);
    }
    let l0 = (b - p).perp_dot(c - p) / area;
    let l1 = (c - p).perp_dot(a - p) / area;
    DVec3::new(l0, l1, 1.0 - l0 - l1)
}
