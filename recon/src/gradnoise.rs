//! How far a polarization normal's log-depth gradient can be trusted at its
//! zenith. DoP noise σ_ρ moves the zenith by σ_ρ/ρ'(θ) and the azimuth by
//! σ_ρ/(2ρ); the gradient (tan θ along the azimuth) moves by sec²θ·σ_θ and
//! tan θ·σ_φ. Both grow as 1/θ towards frontal (ρ ≈ kθ²): a riser seen
//! head-on at 2 m has about 1.7× the gradient σ of a 45° face, so one σ for
//! all of them either lets the risers' noise through or throws the good
//! faces' detail at the prior.
//!
//! Only the frontal side is weighted. The model's grazing side (sec²θ) is
//! real too, but down-weighting it hands grazing faces to a prior that is
//! worse there: on the 30° V-plate tuning seeds the mean error went
//! 0.13 → 1.1 mm (docs/PERFORMANCE.md).

use crate::normals::diffuse_dop;

/// Gradient σ per unit DoP σ at zenith θ (rad) for refractive index n.
pub fn sensitivity(theta: f64, n: f64) -> f64 {
    let t = theta.clamp(1e-3, std::f64::consts::FRAC_PI_2 - 1e-3);
    let h = 1e-5;
    let d = (diffuse_dop(t + h, n) - diffuse_dop(t - h, n)) / (2.0 * h);
    let rho = diffuse_dop(t, n);
    let c2 = t.cos() * t.cos();
    let zen = if d > 0.0 { 1.0 / (c2 * d) } else { f64::INFINITY };
    let az = if rho > 0.0 { t.tan() / (2.0 * rho) } else { f64::INFINITY };
    zen.hypot(az)
}

/// The gain per zenith of a gradient's weight against the prior, as a table:
/// (s(θ_ref)/s(θ))² below θ_ref (the variance ratio), 1 from θ_ref up. The
/// chain applies it as a 1/gain heavier prior (`surface`).
#[derive(Debug, Clone)]
pub struct ZenithGain {
    lut: Vec<f32>,
    per_rad: f32,
}

impl ZenithGain {
    const LEN: usize = 512;

    /// For n > 1 and θ_ref in (0, π/2) (the callers check both).
    pub fn new(n: f64, ref_rad: f64) -> ZenithGain {
        let s_ref = sensitivity(ref_rad, n);
        let half_pi = std::f64::consts::FRAC_PI_2;
        let lut = (0..=Self::LEN)
            .map(|i| {
                let t = i as f64 / Self::LEN as f64 * half_pi;
                if t >= ref_rad {
                    return 1.0;
                }
                let g = (s_ref / sensitivity(t, n)).powi(2);
                (if g.is_finite() { g.min(1.0) } else { 0.0 }) as f32
            })
            .collect();
        ZenithGain { lut, per_rad: (Self::LEN as f64 / half_pi) as f32 }
    }

    /// The gain at zenith `theta` (rad; nearest entry, clamped to the table).
    #[inline(always)]
    pub fn gain(&self, theta: f32) -> f32 {
        let k = (theta * self.per_rad + 0.5).max(0.0) as usize;
        self.lut[k.min(Self::LEN)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sensitivity has one minimum between the frontal and grazing
    /// poles; the gain falls monotonically towards frontal below the
    /// reference and is 1 from it up.
    #[test]
    fn gain_falls_towards_frontal_only() {
        let n = 1.5;
        let s: Vec<f64> = (1..90).map(|d| sensitivity(f64::from(d).to_radians(), n)).collect();
        let k = s.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1)).map(|(k, _)| k + 1).unwrap();
        assert!((45..70).contains(&k), "minimum at {k}°");
        assert!(s[4] > 5.0 * s[k - 1] && s[86] > 5.0 * s[k - 1]);
        let g = ZenithGain::new(n, 45f64.to_radians());
        let deg = |d: f32| g.gain(d.to_radians());
        let below: Vec<f32> = (0..45).map(|d| deg(d as f32)).collect();
        assert!(below.windows(2).all(|w| w[0] <= w[1]), "{below:?}");
        // The variance ratio: s(45°) ≈ 18.2, s(20°) ≈ 36.9 per unit DoP σ.
        assert!((deg(20.0) - 0.243).abs() < 0.01, "{}", deg(20.0));
        assert!(deg(10.0) < 0.07);
        assert!(g.gain(-1.0) < 1e-4);
        for d in [45.5, 60.0, 75.0, 89.0, 120.0] {
            assert_eq!(deg(d), 1.0, "{d}°");
        }
    }
}
