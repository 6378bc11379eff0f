//! The thin-plate-spline warp of the landmark pairs: the registration's first, gross alignment.
//!
//! In 3D the biharmonic kernel is φ(r) = r; the warp is f(x) = A x + b + Σᵢ wᵢ |x − sᵢ| with the
//! side conditions Σ wᵢ = 0, Σ wᵢ sᵢᵀ = 0, so it reproduces any affine map exactly (the kernel
//! weights are then zero) and interpolates the landmarks otherwise: it *is* the affine
//! pre-alignment plus the least-bending correction of it.
//!
//! Few landmarks on a character (hands, elbows, knees, head top, belly) lie close to one
//! plane, and the affine fit then guesses the depth axis badly, even mirrored (Knight → SMPL
//! from 8 pairs gave a reflection). [`ThinPlateSpline::fit_with_linear`] therefore also offers
//! the spline with its linear part fixed to a given map (a proper similarity,
//! [`similarity_fit`]), which [`super::register`] uses when the affine part is implausible.

use glam::{DMat3, DVec3};

use crate::error::{CvpError, Result};

/// A fitted 3D thin-plate spline.
#[derive(Debug, Clone)]
pub struct ThinPlateSpline {
    centres: Vec<DVec3>,
    /// Kernel weights, one per centre.
    weights: Vec<DVec3>,
    /// Affine part: `linear[k]` is the image of the k-th unit vector minus `offset`'s.
    linear: [DVec3; 3],
    offset: DVec3,
}

/// Smallest singular value of the centred landmarks relative to the largest below which they
/// are taken as coplanar (the affine part would be undetermined along the normal).
pub const COPLANAR_RATIO: f64 = 1e-6;

impl ThinPlateSpline {
    /// Fits the spline mapping `src[i]` onto `dst[i]` exactly. Contract: equal lengths, finite
    /// points. Errors (`CvpError::Argument` on `item`) when fewer than 4 centres are given or
    /// they are coplanar (no unique affine part) or the system is singular (repeated centres).
    pub fn fit(src: &[DVec3], dst: &[DVec3], item: &str) -> Result<Self> {
        let l = src.len();
        if l < 4 {
            return Err(CvpError::argument(
                item,
                format!("{l} landmark pairs; a 3D warp needs at least 4"),
            ));
        }
        check_not_coplanar(src, item)?;
        // [K P; Pᵀ 0] [w; a] = [dst; 0], K_ij = |s_i − s_j|, P_i = [1 s_i].
        let m = l + 4;
        let mut a = vec![0.0; m * m];
        for i in 0..l {
            for j in 0..l {
                a[i * m + j] = (src[i] - src[j]).length();
            }
            let p = [1.0, src[i].x, src[i].y, src[i].z];
            for k in 0..4 {
                a[i * m + l + k] = p[k];
                a[(l + k) * m + i] = p[k];
            }
        }
        let mut b = vec![[0.0; 3]; m];
        for (row, d) in b.iter_mut().zip(dst) {
            *row = d.to_array();
        }
        let x = solve_dense(m, a, b).ok_or_else(|| {
            CvpError::argument(
                item,
                "the landmarks' warp is singular (two source landmarks at one place?)",
            )
        })?;
        let v = |r: usize| DVec3::from_array(x[r]);
        Ok(ThinPlateSpline {
            centres: src.to_vec(),
            weights: (0..l).map(v).collect(),
            linear: [v(l + 1), v(l + 2), v(l + 3)],
            offset: v(l),
        })
    }

    /// The spline whose linear part is fixed to `linear` (`f(x) = linear·x + b + Σ wᵢ |x − sᵢ|`,
    /// Σ wᵢ = 0): the kernel interpolates what `linear` leaves of the pairs. Contract as in
    /// [`Self::fit`], at least 2 distinct centres.
    pub fn fit_with_linear(
        src: &[DVec3],
        dst: &[DVec3],
        linear: DMat3,
        item: &str,
    ) -> Result<Self> {
        let l = src.len();
        let m = l + 1;
        let mut a = vec![0.0; m * m];
        for i in 0..l {
            for j in 0..l {
                a[i * m + j] = (src[i] - src[j]).length();
            }
            a[i * m + l] = 1.0;
            a[l * m + i] = 1.0;
        }
        let mut b = vec![[0.0; 3]; m];
        for ((row, d), s) in b.iter_mut().zip(dst).zip(src) {
            *row = (*d - linear * *s).to_array();
        }
        let x = solve_dense(m, a, b).ok_or_else(|| {
            CvpError::argument(
                item,
                "the landmarks' warp is singular (two source landmarks at one place?)",
            )
        })?;
        let v = |r: usize| DVec3::from_array(x[r]);
        Ok(ThinPlateSpline {
            centres: src.to_vec(),
            weights: (0..l).map(v).collect(),
            linear: [linear.x_axis, linear.y_axis, linear.z_axis],
            offset: v(l),
        })
    }

    /// The linear part of the spline's affine part.
    pub fn linear(&self) -> DMat3 {
        DMat3::from_cols(self.linear[0], self.linear[1], self.linear[2])
    }

    /// The warped image of `p`.
    pub fn apply(&self, p: DVec3) -> DVec3 {
        let mut out =
            self.offset + self.linear[0] * p.x + self.linear[1] * p.y + self.linear[2] * p.z;
        for (c, w) in self.centres.iter().zip(&self.weights) {
            out += *w * (p - *c).length();
        }
        out
    }
}

/// The rotation times uniform scale that best maps the centred `src` onto the centred `dst`:
/// the linear part of [`crate::mesh::fit::similarity_fit`] (never a reflection).
pub fn similarity_fit(src: &[DVec3], dst: &[DVec3]) -> DMat3 {
    DMat3::from_mat4(crate::mesh::fit::similarity_fit(src, dst))
}

/// Condition number (largest over smallest singular value) of a 3 × 3 map, infinite when
/// singular.
pub fn condition_number(m: DMat3) -> f64 {
    let a = faer::Mat::<f64>::from_fn(3, 3, |r, c| m.col(c)[r]);
    match a.singular_values() {
        Ok(sv) if sv[2] > 0.0 => sv[0] / sv[2],
        _ => f64::INFINITY,
    }
}

/// Errors when the points span less than 3 dimensions (relative to their extent).
fn check_not_coplanar(pts: &[DVec3], item: &str) -> Result<()> {
    let n = pts.len() as f64;
    let mean = pts.iter().copied().sum::<DVec3>() / n;
    let cov = faer::Mat::<f64>::from_fn(3, 3, |r, c| {
        pts.iter()
            .map(|p| (*p - mean)[r] * (*p - mean)[c])
            .sum::<f64>()
            / n
    });
    let sv = cov
        .singular_values()
        .map_err(|e| CvpError::argument(item, format!("landmark spread: {e:?}")))?;
    let (hi, lo) = (sv[0], sv[2]);
    // Singular values of the covariance are squared extents.
    if hi.is_nan() || hi <= 0.0 || lo.sqrt() < COPLANAR_RATIO * hi.sqrt() {
        return Err(CvpError::argument(
            item,
            "the source landmarks are coplanar (or collinear); a 3D warp needs them to span a volume",
        ));
    }
    Ok(())
}

/// Solves the dense `m × m` system `a x = b` (row-major `a`, three right-hand sides) by Gaussian
/// elimination with partial pivoting; `None` when a pivot vanishes. Written out rather than
/// taken from faer so that the few-landmark system is solved in one fixed order whatever the
/// thread count.
#[allow(clippy::needless_range_loop)] // index arithmetic over a row-major matrix
fn solve_dense(m: usize, mut a: Vec<f64>, mut b: Vec<[f64; 3]>) -> Option<Vec<[f64; 3]>> {
    let scale = a.iter().fold(0.0f64, |s, v| s.max(v.abs()));
    for k in 0..m {
        let p = (k..m).max_by(|&i, &j| a[i * m + k].abs().total_cmp(&a[j * m + k].abs()))?;
        let pivot = a[p * m + k].abs();
        if pivot.is_nan() || pivot <= 1e-13 * scale {
            return None;
        }
        if p != k {
            for c in 0..m {
                a.swap(k * m + c, p * m + c);
            }
            b.swap(k, p);
        }
        let piv = a[k * m + k];
        for i in k + 1..m {
            let f = a[i * m + k] / piv;
            if f == 0.0 {
                continue;
            }
            for c in k..m {
                a[i * m + c] -= f * a[k * m + c];
            }
            for d in 0..3 {
                b[i][d] -= f * b[k][d];
            }
        }
    }
    for k in (0..m).rev() {
        for d in 0..3 {
            let mut s = b[k][d];
            for c in k + 1..m {
                s -= a[k * m + c] * b[c][d];
            }
            b[k][d] = s / a[k * m + k];
        }
    }
    b.iter().flatten().all(|v| v.is_finite()).then_some(b)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn landmarks() -> Vec<DVec3> {
        (0..8)
            .map(|i| {
                let t = i as f64;
                DVec3::new((t * 1.3).sin(), (t * 0.7).cos(), (t * 2.1).sin() * 0.5)
            })
            .collect()
    }

    #[test]
    fn reproduces_an_affine_map_and_interpolates_the_landmarks() {
        let s = landmarks();
        let aff = |p: DVec3| {
            DVec3::new(
                2.0 * p.x + 0.3 * p.y + 1.0,
                -p.y + 0.5 * p.z,
                0.7 * p.z - 2.0,
            )
        };
        let d: Vec<DVec3> = s.iter().map(|&p| aff(p)).collect();
        let tps = ThinPlateSpline::fit(&s, &d, "pairs").unwrap();
        for k in 0..50 {
            let p = DVec3::new(
                (k as f64 * 0.37).sin(),
                (k as f64 * 0.11).cos(),
                k as f64 * 0.02,
            );
            assert!((tps.apply(p) - aff(p)).length() < 1e-12);
        }
        let bent: Vec<DVec3> = d
            .iter()
            .map(|p| *p + DVec3::new(0.0, 0.0, p.x * p.x * 0.2))
            .collect();
        let tps = ThinPlateSpline::fit(&s, &bent, "pairs").unwrap();
        for (a, b) in s.iter().zip(&bent) {
            assert!((tps.apply(*a) - *b).length() < 1e-12);
        }
    }

    #[test]
    fn too_few_or_coplanar_landmarks_are_named_errors() {
        let s = landmarks();
        let e = ThinPlateSpline::fit(&s[..3], &s[..3], "pairs").unwrap_err();
        assert!(e.to_string().contains("at least 4"), "{e}");
        let flat: Vec<DVec3> = s.iter().map(|p| DVec3::new(p.x, p.y, 0.0)).collect();
        let e = ThinPlateSpline::fit(&flat, &flat, "pairs").unwrap_err();
        assert!(e.to_string().contains("coplanar"), "{e}");
        let mut dup = s.clone();
        dup[1] = dup[0];
        let e = ThinPlateSpline::fit(&dup, &s, "pairs").unwrap_err();
        assert!(e.to_string().contains("singular"), "{e}");
    }
}
