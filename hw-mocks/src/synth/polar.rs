//! Fresnel polarization of diffuse and specular reflection (FIELD-NOTES §3).
//!
//! The zenith angle θ is the angle between the surface normal and the
//! direction from the surface point to the camera.

/// Degree of linear polarization of diffuse reflection, seed paper eq. 18:
///
/// ρ = (n − 1/n)² sin²θ / (2 + 2n² − (n + 1/n)² sin²θ + 4 cosθ √(n² − sin²θ))
///
/// n = 1.5 gives 0.0017 at 10°, 0.017 at 30°, 0.096 at 60°.
pub fn diffuse_dop(n: f64, zenith_rad: f64) -> f64 {
    let c = zenith_rad.cos();
    diffuse_dop_cos(n, c)
}

/// [`diffuse_dop`] from cos θ.
pub fn diffuse_dop_cos(n: f64, cos_zenith: f64) -> f64 {
    let c = cos_zenith.clamp(0.0, 1.0);
    let s2 = 1.0 - c * c;
    let a = n - 1.0 / n;
    let b = n + 1.0 / n;
    a * a * s2 / (2.0 + 2.0 * n * n - b * b * s2 + 4.0 * c * (n * n - s2).sqrt())
}

#[inline]
pub(crate) fn diffuse_dop_f32(n: f32, cos_zenith: f32) -> f32 {
    let c = cos_zenith.clamp(0.0, 1.0);
    let s2 = 1.0 - c * c;
    let a = n - 1.0 / n;
    let b = n + 1.0 / n;
    a * a * s2 / (2.0 + 2.0 * n * n - b * b * s2 + 4.0 * c * (n * n - s2).max(0.0).sqrt())
}

/// Fresnel power reflectances (R_s, R_p) from air onto a medium of index n
/// at incidence cos θ.
pub fn fresnel_rs_rp(n: f64, cos_i: f64) -> (f64, f64) {
    let c = cos_i.clamp(0.0, 1.0);
    let s2 = 1.0 - c * c;
    let ct = (1.0 - s2 / (n * n)).max(0.0).sqrt();
    let rs = (c - n * ct) / (c + n * ct);
    let rp = (ct - n * c) / (ct + n * c);
    (rs * rs, rp * rp)
}

/// Degree of linear polarization of specular reflection, (R_s − R_p)/(R_s + R_p);
/// its polarization is perpendicular to the plane of incidence, so its AoP is
/// the normal's azimuth + 90°.
pub fn specular_dop(n: f64, zenith_rad: f64) -> f64 {
    let (rs, rp) = fresnel_rs_rp(n, zenith_rad.cos());
    if rs + rp <= 0.0 {
        0.0
    } else {
        (rs - rp) / (rs + rp)
    }
}

/// (unpolarized reflectance (R_s+R_p)/2, specular DoP) in f32 for the renderer.
#[inline]
pub(crate) fn specular_f32(n: f32, cos_i: f32) -> (f32, f32) {
    let c = cos_i.clamp(0.0, 1.0);
    let s2 = 1.0 - c * c;
    let ct = (1.0 - s2 / (n * n)).max(0.0).sqrt();
    let rs = (c - n * ct) / (c + n * ct);
    let rp = (ct - n * c) / (ct + n * c);
    let (rs, rp) = (rs * rs, rp * rp);
    let sum = rs + rp;
    if sum <= 0.0 {
        (0.0, 0.0)
    } else {
        (0.5 * sum, (rs - rp) / sum)
    }
}

/// Inverts [`diffuse_dop`] on [0°, 90°] by bisection (it is monotonic):
/// the zenith angle in radians, or `None` when `dop` exceeds the maximum at 90°.
pub fn diffuse_zenith(n: f64, dop: f64) -> Option<f64> {
    let half_pi = std::f64::consts::FRAC_PI_2;
    if !(0.0..=diffuse_dop(n, half_pi)).contains(&dop) {
        return None;
    }
    let (mut lo, mut hi) = (0.0, half_pi);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if diffuse_dop(n, mid) < dop {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Some(0.5 * (lo + hi))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn field_notes_values() {
        let d = |deg: f64| diffuse_dop(1.5, deg.to_radians());
        assert!((d(10.0) - 0.0017).abs() < 0.0001, "{}", d(10.0));
        assert!((d(30.0) - 0.017).abs() < 0.0005, "{}", d(30.0));
        assert!((d(60.0) - 0.096).abs() < 0.001, "{}", d(60.0));
        assert!((d(90.0) - 0.385).abs() < 0.01, "{}", d(90.0));
        assert!((diffuse_dop_f32(1.5, 60f32.to_radians().cos()) as f64 - d(60.0)).abs() < 1e-5);
        let z = diffuse_zenith(1.5, d(40.0)).unwrap();
        assert!((z.to_degrees() - 40.0).abs() < 1e-6);
        // Brewster angle: specular DoP is 1.
        assert!((specular_dop(1.5, 1.5f64.atan()) - 1.0).abs() < 1e-9);
        let (r, p) = specular_f32(1.5, 1.0);
        assert!((r - 0.04).abs() < 1e-4 && p.abs() < 1e-4);
    }
}
