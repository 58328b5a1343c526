//! Surface zenith from DoP under the diffuse-reflection model (seed paper
//! eq. 18, with the physical DoP: FIELD-NOTES §3), and the two azimuth
//! candidates of the normal.
//!
//!   ρ(θ) = (n − 1/n)² sin²θ / (2 + 2n² − (n + 1/n)² sin²θ + 4 cosθ √(n² − sin²θ))
//!
//! ρ rises monotonically from 0 at θ = 0 to ρ_max = (n² − 1)/(n² + 1) at 90°
//! (0.385 for n = 1.5), so it has a closed-form inverse (squaring eq. 18
//! gives a quadratic in sin²θ, see `zenith_closed_form`). DoP above
//! ρ_max cannot be diffuse: those pixels are flagged specular.

use super::error::PolarError;
use super::planes::MASK_SPECULAR;

use stairsense_recon::normals::ZenithLut;
/// The diffuse model ρ(θ) for refractive index n, its maximum (θ = 90°) and
/// its closed-form inverse live in the reconstruction crate (which cannot
/// depend on this one); the polarization core uses the same functions.
pub use stairsense_recon::normals::{diffuse_dop, diffuse_dop_max, diffuse_zenith as zenith_closed_form};

/// Entries of the zenith LUT (linear interpolation between them).
const LUT_LEN: usize = 1024;

/// The diffuse model for one refractive index, with a LUT for speed.
///
/// The LUT is indexed by u = √(ρ/ρ_max), not ρ: near θ = 0, ρ ∝ θ², so θ is
/// smooth (nearly linear) in u while it has an infinite slope in ρ. Max error
/// against the closed form is tested (< 0.01°).
#[derive(Debug, Clone)]
pub struct ZenithModel {
    n: f32,
    lut: ZenithLut,
}

/// Documented max |LUT − closed form| in radians (tested).
pub const ZENITH_LUT_MAX_ERR: f32 = 1.75e-4;

impl ZenithModel {
    /// n in (1, 3]: concrete, stone and wood sit near 1.5–1.57.
    pub fn new(n: f32) -> Result<Self, PolarError> {
        if !(n > 1.0 && n <= 3.0) {
            return Err(PolarError::BadRefractiveIndex(n));
        }
        Ok(ZenithModel { n, lut: ZenithLut::new(f64::from(n), LUT_LEN) })
    }

    pub fn refractive_index(&self) -> f32 {
        self.n
    }
    pub fn dop_max(&self) -> f32 {
        self.lut.dop_max()
    }

    /// θ from DoP via the LUT; DoP ≥ ρ_max gives π/2.
    #[inline]
    pub fn zenith(&self, dop: f32) -> f32 {
        self.lut.zenith(dop)
    }

    /// θ for every pixel; sets `MASK_SPECULAR` where DoP exceeds ρ_max (the
    /// zenith there is clamped to π/2 and should not be trusted).
    pub fn zenith_plane(&self, dop: &[f32], zenith: &mut [f32], mask: &mut [u8]) -> Result<(), PolarError> {
        if zenith.len() != dop.len() || mask.len() != dop.len() {
            return Err(PolarError::OutputSize { expected: dop.len(), got: zenith.len().min(mask.len()) });
        }
        let dop_max = self.lut.dop_max();
        for ((d, z), m) in dop.iter().zip(zenith.iter_mut()).zip(mask.iter_mut()) {
            *z = self.zenith(*d);
            if *d > dop_max {
                *m |= MASK_SPECULAR;
            } else {
                *m &= !MASK_SPECULAR;
            }
        }
        Ok(())
    }
}

/// Both unit-normal candidates for zenith θ and AoP φ, in the camera frame
/// (x right, y down, z forward; normals face the camera, so z < 0): azimuth
/// φ and φ + π. φ is measured from the image +x axis towards +y (image
/// down), the project's convention for the analyser labels (the synthetic
/// renderer in `stairsense_hw_mocks::synth` uses it too). Whether the real
/// sensor's 45° runs that way must be verified once with a polarizer sheet
/// (FIELD-NOTES §1); if not, it is the mirrored layout (45 ↔ 135).
/// For specular pixels the azimuth is φ ± 90° instead: check `MASK_SPECULAR`.
pub fn normal_candidates(zenith: f32, aop: f32) -> [[f32; 3]; 2] {
    let (st, ct) = zenith.sin_cos();
    let (sp, cp) = aop.sin_cos();
    [[st * cp, st * sp, -ct], [-st * cp, -st * sp, -ct]]
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f32::consts::FRAC_PI_2;

    #[test]
    fn field_note_values() {
        let d = |deg: f64| diffuse_dop(deg.to_radians(), 1.5);
        assert!((d(10.0) - 0.0017).abs() < 2e-4, "{}", d(10.0));
        assert!((d(30.0) - 0.017).abs() < 1.5e-3, "{}", d(30.0));
        assert!((d(60.0) - 0.096).abs() < 2e-3, "{}", d(60.0));
        assert!((diffuse_dop_max(1.5) - 0.3846).abs() < 1e-3);
        assert!((d(90.0) - diffuse_dop_max(1.5)).abs() < 1e-9);
    }

    #[test]
    fn lut_matches_closed_form() {
        for n in [1.3f32, 1.5, 1.8] {
            let m = ZenithModel::new(n).unwrap();
            let mut worst = 0.0f32;
            for i in 0..=20000 {
                let dop = m.dop_max() * i as f32 / 20000.0;
                let e = (m.zenith(dop) - zenith_closed_form(f64::from(dop), f64::from(n)) as f32).abs();
                worst = worst.max(e);
            }
            assert!(worst < ZENITH_LUT_MAX_ERR, "n {n}: {worst}");
        }
        assert!(ZenithModel::new(1.0).is_err());
        assert!(ZenithModel::new(f32::NAN).is_err());
    }

    #[test]
    fn specular_flag_and_normals() {
        let m = ZenithModel::new(1.5).unwrap();
        let dop = [0.0, 0.1, 0.5];
        let mut z = [0.0; 3];
        let mut mask = [0u8; 3];
        m.zenith_plane(&dop, &mut z, &mut mask).unwrap();
        assert_eq!(mask, [0, 0, MASK_SPECULAR]);
        assert_eq!(z[2], FRAC_PI_2);
        let [a, b] = normal_candidates(0.5, 0.3);
        assert!((a[0] * a[0] + a[1] * a[1] + a[2] * a[2] - 1.0).abs() < 1e-6);
        assert_eq!([a[0], a[1]], [-b[0], -b[1]]);
        assert!(a[2] < 0.0);
    }
}
