//! The far-field rule of the mean value weights: Radon's 7-point quadrature over four faces at
//! once, portable and AVX2 (the same IEEE operations in the same order, hence the same bits).

#![allow(clippy::needless_range_loop)]

use glam::DVec3;

use super::cage::FACE_CHUNK;

/// Faces per group of the far-field kernel (one f64 lane each, 4 = one AVX2 register).
pub(super) const LANES: usize = 4;
pub(super) type Lanes = [f64; LANES];
/// Face groups per summation chunk.
pub(super) const CHUNK_QUADS: usize = FACE_CHUNK / LANES;

/// Radon's 7-point degree-5 rule on a triangle: nodes a (a, a, 1 − 2a) and b (b, b, 1 − 2b)
/// (three each) and the centroid, with weights summing to 1.
pub(super) const QA: f64 = (6.0 - 3.872_983_346_207_417) / 21.0;
pub(super) const QB: f64 = (6.0 + 3.872_983_346_207_417) / 21.0;
pub(super) const WA: f64 = (155.0 - 3.872_983_346_207_417) / 1200.0;
pub(super) const WB: f64 = (155.0 + 3.872_983_346_207_417) / 1200.0;
pub(super) const WC: f64 = 9.0 / 40.0;

/// Default opening ratio for the far-field quadrature (face radius / distance to its centroid).
pub const FAR_RATIO: f64 = 0.05;

/// Products of the seven r⁴ outside this range are inverted node by node instead (see
/// [`far_quad_weights`]); inside it the one division loses nothing.
const PRODUCT_RANGE: (f64, f64) = (1e-280, 1e280);

/// Four faces as the far-field quadrature sees them, lane l holding face 4q + l: a struct of
/// arrays, so that the kernel runs on all four at once.
#[derive(Debug, Clone)]
pub(super) struct FarQuad {
    /// Quadrature nodes × scale: centroid, a-nodes (vertex k weighted 1 − 2a), b-nodes.
    nodes: [[Lanes; 3]; 7],
    /// Squared distance from the centroid to the farthest vertex (× scale²); +∞ in padding
    /// lanes, which therefore always take the near path (and contribute nothing there).
    pub(super) radius2: Lanes,
    /// (p_1 − p_0) × (p_2 − p_0) × scale³: with nodes × scale, n·(c − x) / r⁴ is then exactly the
    /// unscaled value (powers of two), the same scale as the closed form.
    pub(super) normal: [Lanes; 3],
}

impl FarQuad {
    pub(super) fn padding() -> Self {
        FarQuad {
            nodes: [[[0.0; LANES]; 3]; 7],
            radius2: [f64::INFINITY; LANES],
            normal: [[0.0; LANES]; 3],
        }
    }

    pub(super) fn set_lane(&mut self, l: usize, p: [DVec3; 3], normal: DVec3, scale: f64) {
        let centroid = (p[0] + p[1] + p[2]) / 3.0;
        let radius2 = p
            .iter()
            .map(|q| (*q - centroid).length_squared())
            .fold(0.0, f64::max);
        let node = |t: f64, k: usize| {
            let (j, m) = ((k + 1) % 3, (k + 2) % 3);
            (1.0 - 2.0 * t) * p[k] + t * p[j] + t * p[m]
        };
        let mut nodes = [centroid; 7];
        for k in 0..3 {
            nodes[1 + k] = node(QA, k);
            nodes[4 + k] = node(QB, k);
        }
        for (slot, q) in self.nodes.iter_mut().zip(nodes) {
            for (c, v) in q.to_array().into_iter().enumerate() {
                slot[c][l] = v * scale;
            }
        }
        self.radius2[l] = radius2 * scale * scale;
        for (c, v) in normal.to_array().into_iter().enumerate() {
            self.normal[c][l] = v * scale * scale * scale;
        }
    }
}

/// w_i = 2h ∫_T λ_i / |p − x|⁴ dA (h = n̂·(c − x)) for the four faces of `q` at the scaled point
/// `xs`, by the 7-point rule: twice the mean value weight of each face, ∫ over its spherical image
/// of λ_i / r dΩ (dΩ = h dA / r³), on the closed form's scale. Also returns which lanes are far
/// enough for the rule; the others' weights are garbage and must be replaced by the caller.
///
/// The seven 1/r⁴ of a lane come from one division (prefix products, then back-substitution):
/// divisions are the one slow operation here, and the products of nodes at comparable distances
/// lose only a few ulps.
#[inline(always)]
pub(super) fn far_quad_weights(
    q: &FarQuad,
    xs: [f64; 3],
    ratio2: f64,
) -> ([Lanes; 3], [bool; LANES]) {
    let mut r4 = [[0.0; LANES]; 7];
    let mut ha = [0.0; LANES];
    let mut far = [false; LANES];
    for k in 0..7 {
        for l in 0..LANES {
            let dx = q.nodes[k][0][l] - xs[0];
            let dy = q.nodes[k][1][l] - xs[1];
            let dz = q.nodes[k][2][l] - xs[2];
            let r2 = dx * dx + dy * dy + dz * dz;
            if k == 0 {
                // The centroid lies in the plane: 2hA = normal·(c − x).
                ha[l] = q.normal[0][l] * dx + q.normal[1][l] * dy + q.normal[2][l] * dz;
                far[l] = q.radius2[l] <= ratio2 * r2;
            }
            r4[k][l] = r2 * r2;
        }
    }
    let mut s = [[0.0; LANES]; 7];
    let mut total = [0.0; LANES];
    for l in 0..LANES {
        let r = [0, 1, 2, 3, 4, 5, 6].map(|k| r4[k][l]);
        let inv = inverses_of_seven(r, |a, b| a * b, |a| 1.0 / a);
        for k in 0..7 {
            s[k][l] = inv.1[k];
        }
        total[l] = inv.0;
    }
    for l in (0..LANES).filter(|&l| !(total[l] >= PRODUCT_RANGE.0 && total[l] <= PRODUCT_RANGE.1)) {
        for k in 0..7 {
            s[k][l] = 1.0 / r4[k][l];
        }
    }
    let mut w = [[0.0; LANES]; 3];
    for l in 0..LANES {
        let c = WC / 3.0 * s[0][l];
        let ta = QA * (s[1][l] + s[2][l] + s[3][l]);
        let tb = QB * (s[4][l] + s[5][l] + s[6][l]);
        for i in 0..3 {
            w[i][l] = ha[l]
                * (c + WA * (ta + (1.0 - 3.0 * QA) * s[1 + i][l])
                    + WB * (tb + (1.0 - 3.0 * QB) * s[4 + i][l]));
        }
    }
    (w, far)
}

/// [`far_quad_weights`] in AVX2 intrinsics: the same IEEE operations in the same order (no FMA),
/// hence the same bits, on all four lanes at once. The compiler's own vectorization of the
/// portable version leaves much of it scalar and spills, at about a third of this speed.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
pub(super) unsafe fn far_quad_weights_avx2(
    q: &FarQuad,
    xs: [f64; 3],
    ratio2: f64,
) -> ([Lanes; 3], [bool; LANES]) {
    use std::arch::x86_64::*;
    macro_rules! ld {
        ($a:expr) => {
            _mm256_loadu_pd($a.as_ptr())
        };
    }
    let (add, sub, mul) = (_mm256_add_pd, _mm256_sub_pd, _mm256_mul_pd);
    let x = xs.map(|v| _mm256_set1_pd(v));
    let mut r4 = [_mm256_setzero_pd(); 7];
    let mut ha = _mm256_setzero_pd();
    let mut far = _mm256_setzero_pd();
    for k in 0..7 {
        let d = [0, 1, 2].map(|c| sub(ld!(q.nodes[k][c]), x[c]));
        let r2 = add(add(mul(d[0], d[0]), mul(d[1], d[1])), mul(d[2], d[2]));
        if k == 0 {
            let n = [0, 1, 2].map(|c| ld!(q.normal[c]));
            ha = add(add(mul(n[0], d[0]), mul(n[1], d[1])), mul(n[2], d[2]));
            far = _mm256_cmp_pd::<_CMP_LE_OQ>(ld!(q.radius2), mul(_mm256_set1_pd(ratio2), r2));
        }
        r4[k] = mul(r2, r2);
    }
    let (total, mut s) = inverses_of_seven(
        r4,
        |a, b| mul(a, b),
        |a| _mm256_div_pd(_mm256_set1_pd(1.0), a),
    );
    let in_range = _mm256_and_pd(
        _mm256_cmp_pd::<_CMP_GE_OQ>(total, _mm256_set1_pd(PRODUCT_RANGE.0)),
        _mm256_cmp_pd::<_CMP_LE_OQ>(total, _mm256_set1_pd(PRODUCT_RANGE.1)),
    );
    let in_range_mask = _mm256_movemask_pd(in_range);
    if in_range_mask != 0b1111 {
        let mut lanes = [[0.0; LANES]; 7];
        let mut quartic = [[0.0; LANES]; 7];
        for k in 0..7 {
            _mm256_storeu_pd(lanes[k].as_mut_ptr(), s[k]);
            _mm256_storeu_pd(quartic[k].as_mut_ptr(), r4[k]);
        }
        for l in (0..LANES).filter(|&l| in_range_mask & (1 << l) == 0) {
            for k in 0..7 {
                lanes[k][l] = 1.0 / quartic[k][l];
            }
        }
        for k in 0..7 {
            s[k] = ld!(lanes[k]);
        }
    }
    let c = mul(_mm256_set1_pd(WC / 3.0), s[0]);
    let ta = mul(_mm256_set1_pd(QA), add(add(s[1], s[2]), s[3]));
    let tb = mul(_mm256_set1_pd(QB), add(add(s[4], s[5]), s[6]));
    let (wa, wb) = (_mm256_set1_pd(WA), _mm256_set1_pd(WB));
    let (ka, kb) = (
        _mm256_set1_pd(1.0 - 3.0 * QA),
        _mm256_set1_pd(1.0 - 3.0 * QB),
    );
    let mut w = [[0.0; LANES]; 3];
    for (i, wi) in w.iter_mut().enumerate() {
        let a = add(c, mul(wa, add(ta, mul(ka, s[1 + i]))));
        let v = mul(ha, add(a, mul(wb, add(tb, mul(kb, s[4 + i])))));
        _mm256_storeu_pd(wi.as_mut_ptr(), v);
    }
    let far_mask = _mm256_movemask_pd(far);
    (w, [0, 1, 2, 3].map(|l| far_mask & (1 << l) != 0))
}

/// The far-field weights of a run of face groups (a chunk) for one point, AVX2 version.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(super) unsafe fn far_chunk_avx2(
    quads: &[FarQuad],
    xs: [f64; 3],
    ratio2: f64,
    buf: &mut FarBuffer,
) {
    for (g, q) in quads.iter().enumerate() {
        (buf.weights[g], buf.far[g]) = far_quad_weights_avx2(q, xs, ratio2);
    }
}

/// 1/r_k for seven numbers with one division: a product tree (depth 3), one inverse, and back
/// down the tree. Returns the total product (for a range check) and the inverses. Generic over
/// the number type, so the portable and the AVX2 kernel share the exact sequence of operations.
#[inline(always)]
pub(super) fn inverses_of_seven<T: Copy>(
    r: [T; 7],
    mul: impl Fn(T, T) -> T,
    inv: impl Fn(T) -> T,
) -> (T, [T; 7]) {
    let p01 = mul(r[0], r[1]);
    let p23 = mul(r[2], r[3]);
    let p45 = mul(r[4], r[5]);
    let p0123 = mul(p01, p23);
    let p456 = mul(p45, r[6]);
    let total = mul(p0123, p456);
    let i = inv(total);
    let i0123 = mul(i, p456);
    let i456 = mul(i, p0123);
    let i01 = mul(i0123, p23);
    let i23 = mul(i0123, p01);
    let i45 = mul(i456, r[6]);
    let s = [
        mul(i01, r[1]),
        mul(i01, r[0]),
        mul(i23, r[3]),
        mul(i23, r[2]),
        mul(i45, r[5]),
        mul(i45, r[4]),
        mul(i456, p45),
    ];
    (total, s)
}

/// Per-point scratch for one chunk's far-field weights (reused across points: no allocation in
/// the inner loop).
pub(super) struct FarBuffer {
    pub(super) weights: Vec<[Lanes; 3]>,
    pub(super) far: Vec<[bool; LANES]>,
}

impl FarBuffer {
    pub(super) fn new() -> Self {
        FarBuffer {
            weights: vec![[[0.0; LANES]; 3]; CHUNK_QUADS],
            far: vec![[false; LANES]; CHUNK_QUADS],
        }
    }
}
