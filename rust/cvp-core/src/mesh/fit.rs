//! Fits of one point set onto another (the armature's frame, the registration's pre-alignment,
//! the path network's guides, the mirror check of feature pairs).

use faer::Mat;
use glam::{DMat3, DMat4, DVec3};

/// The similarity (proper rotation, uniform scale, translation) mapping `src` onto `dst` in the
/// least-squares sense (Umeyama 1991), as a 4×4 matrix. A reflection is never returned: when the
/// best orthogonal fit is a mirror, its last axis is flipped. `src` and `dst` have equal length
/// (at least one point); points all at one place give scale 1.
pub fn similarity_fit(src: &[DVec3], dst: &[DVec3]) -> DMat4 {
    similarity_fit_weighted(src, dst, &vec![1.0; src.len()])
}

/// [`similarity_fit`] with a weight per pair (non-negative, not all zero; all zero gives the
/// translation between the plain means).
pub fn similarity_fit_weighted(src: &[DVec3], dst: &[DVec3], weight: &[f64]) -> DMat4 {
    let total: f64 = weight.iter().sum();
    let n = if total > 0.0 { total } else { src.len() as f64 };
    let w = |i: usize| if total > 0.0 { weight[i] } else { 1.0 };
    let ms = src
        .iter()
        .enumerate()
        .map(|(i, p)| *p * w(i))
        .sum::<DVec3>()
        / n;
    let md = dst
        .iter()
        .enumerate()
        .map(|(i, p)| *p * w(i))
        .sum::<DVec3>()
        / n;
    // Cross-covariance Σ w (dst − md)(src − ms)ᵀ / Σ w.
    let cov = Mat::<f64>::from_fn(3, 3, |r, c| {
        src.iter()
            .zip(dst)
            .enumerate()
            .map(|(i, (a, b))| w(i) * (*b - md)[r] * (*a - ms)[c])
            .sum::<f64>()
            / n
    });
    let var = src
        .iter()
        .enumerate()
        .map(|(i, a)| w(i) * (*a - ms).length_squared())
        .sum::<f64>()
        / n;
    let Ok(svd) = cov.svd() else {
        return DMat4::from_translation(md - ms);
    };
    let (u, s, v) = (svd.U(), svd.S().column_vector(), svd.V());
    let to_glam = |m: faer::MatRef<'_, f64>| {
        DMat3::from_cols_array_2d(&[0, 1, 2].map(|c| [0, 1, 2].map(|r| m[(r, c)])))
    };
    let (ug, vg) = (to_glam(u), to_glam(v));
    let sign = (ug * vg.transpose()).determinant().signum();
    let d = DVec3::new(1.0, 1.0, if sign == 0.0 { 1.0 } else { sign });
    let rot = ug * DMat3::from_diagonal(d) * vg.transpose();
    let scale = if var > 0.0 {
        (s[0] * d.x + s[1] * d.y + s[2] * d.z) / var
    } else {
        1.0
    };
    let linear = rot * scale;
    DMat4::from_mat3_translation(linear, md - linear * ms)
}

/// The proper rotation `R` minimizing Σ w·|R·from − to|² (Kabsch, about the origin: the caller
/// centres the offsets), or `None` when the weighted cross-covariance has rank < 2 (all offsets
/// on one line, or no weight), where a rotation is not determined.
pub fn rotation_fit_weighted(from: &[DVec3], to: &[DVec3], weight: &[f64]) -> Option<DMat3> {
    rotation_fit_weighted_spread(from, to, weight, 1e-6)
}

/// [`rotation_fit_weighted`], `None` already when the cross-covariance's second singular value is
/// below `min_spread` times its first (offsets close to one line).
pub fn rotation_fit_weighted_spread(
    from: &[DVec3],
    to: &[DVec3],
    weight: &[f64],
    min_spread: f64,
) -> Option<DMat3> {
    // Cross-covariance Σ w · to · fromᵀ.
    let cov = Mat::<f64>::from_fn(3, 3, |r, c| {
        from.iter()
            .zip(to)
            .zip(weight)
            .map(|((a, b), &w)| w * b[r] * a[c])
            .sum::<f64>()
    });
    let svd = cov.svd().ok()?;
    let s = svd.S().column_vector();
    if !(s[0] > 0.0 && s[0].is_finite()) || s[1] <= min_spread * s[0] {
        return None;
    }
    let to_glam = |m: faer::MatRef<'_, f64>| {
        DMat3::from_cols_array_2d(&[0, 1, 2].map(|c| [0, 1, 2].map(|r| m[(r, c)])))
    };
    let (u, v) = (to_glam(svd.U()), to_glam(svd.V()));
    let sign = (u * v.transpose()).determinant().signum();
    let d = DVec3::new(1.0, 1.0, if sign == 0.0 { 1.0 } else { sign });
    Some(u * DMat3::from_diagonal(d) * v.transpose())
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

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DQuat;

    #[test]
    fn recovers_a_similarity_exactly_and_never_mirrors() {
        let pts: Vec<DVec3> = (0..7)
            .map(|i| {
                DVec3::new(
                    (i as f64 * 1.3).sin(),
                    (i as f64 * 0.7).cos(),
                    i as f64 * 0.1,
                )
            })
            .collect();
        let q = DQuat::from_axis_angle(DVec3::new(1.0, 2.0, 3.0).normalize(), 0.8);
        let m = DMat4::from_scale_rotation_translation(
            DVec3::splat(2.5),
            q,
            DVec3::new(1.0, -2.0, 0.5),
        );
        let moved: Vec<DVec3> = pts.iter().map(|&p| m.transform_point3(p)).collect();
        let fit = similarity_fit(&pts, &moved);
        for (a, b) in fit.to_cols_array().iter().zip(m.to_cols_array()) {
            assert!((a - b).abs() < 1e-12, "{fit} vs {m}");
        }
        let mirrored: Vec<DVec3> = moved.iter().map(|p| DVec3::new(-p.x, p.y, p.z)).collect();
        let fit = similarity_fit(&pts, &mirrored);
        assert!(DMat3::from_mat4(fit).determinant() > 0.0);
    }
}
