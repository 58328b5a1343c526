//! The sensor noise models, as public constants, so tests and downstream
//! estimators can check error statistics against them.

use serde::Serialize;
use stairsense_drivers::PixelFormat;

/// Polarization camera (IMX250MZR-like) response and noise.
///
/// Per mosaic pixel with analyser angle α and scene Stokes (s0, s1, s2) in
/// radiance units:
///
/// - mean signal μ_e = (exposure_scale_e / 2) · (s0 + c·(s1·cos 2α + s2·sin 2α)) electrons,
///   with the polarizer contrast c = (ER − 1)/(ER + 1) for extinction ratio ER
///   (an analyser passes T_max of the parallel and T_min = T_max/ER of the
///   crossed component, T_max + T_min normalised to 1);
/// - shot noise (Poisson, Gaussian approximation) and read noise:
///   e = μ_e + √(μ_e + read_noise_e²) · N(0, 1);
/// - digital number DN = clamp(round(e / K), 0, 2^bits − 1) with
///   K = full_well_e / (2^bits − 1) electrons per DN (so 12-bit K ≈ 2.56, 8-bit ≈ 41.2);
///   black level 0.
///
/// Hence σ_I (DN) = √(μ_e + r²)/K, plus 1/√12 DN of quantisation, and for the
/// superpixel Stokes decode σ_DoP ≈ σ_I/(√2·I_un) with I_un = s0/2 in DN (FIELD-NOTES §3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SensorModel {
    pub full_well_e: f64,
    pub read_noise_e: f64,
    /// Electrons that a unit of s0 radiance gives (I0 + I90 = s0 · this).
    pub exposure_scale_e: f64,
    /// Polarizer extinction ratio T_max/T_min.
    pub extinction_ratio: f64,
}

impl SensorModel {
    /// The model synth renders with.
    pub const IMX250MZR: SensorModel =
        SensorModel { full_well_e: 10_500.0, read_noise_e: 2.5, exposure_scale_e: 16_000.0, extinction_ratio: 300.0 };

    /// Largest DN of a format (255 or 4095).
    pub fn max_dn(&self, format: PixelFormat) -> u16 {
        if format.significant_bits() <= 8 {
            255
        } else {
            4095
        }
    }

    /// Electrons per DN at a format's bit depth.
    pub fn e_per_dn(&self, format: PixelFormat) -> f64 {
        self.full_well_e / self.max_dn(format) as f64
    }

    /// The polarizer contrast c = (ER − 1)/(ER + 1): a sensor observes DoP·c.
    pub fn contrast(&self) -> f64 {
        (self.extinction_ratio - 1.0) / (self.extinction_ratio + 1.0)
    }

    /// Noise σ of one pixel in DN, for a noise-free mean of `mean_dn`
    /// (shot + read; quantisation excluded).
    pub fn sigma_dn(&self, mean_dn: f64, format: PixelFormat) -> f64 {
        let k = self.e_per_dn(format);
        let mu_e = (mean_dn * k).max(0.0);
        (mu_e + self.read_noise_e * self.read_noise_e).sqrt() / k
    }
}

/// DCAM550-like TOF depth and IR model.
///
/// For a TOF pixel whose centre ray hits a surface of albedo a at range r
/// (mm, along the ray) with cos θ between normal and ray:
///
/// - IR amplitude A = amp_ref · a · cos θ / (r/1000 mm)², IR image = round(A + ir_noise·√A·N(0,1));
/// - return dropped (depth 0) when A < amp_min, r < range_min_mm or r > range_max_mm, or no hit;
/// - depth noise σ(A) = sigma_floor_mm + sigma_amp_mm · amp_ref / A, i.e.
///   σ = 1 mm + 1.5 mm · d_m² / (a·cos θ): it grows with the square of the distance and
///   with falling IR;
/// - multipath: a positive bias b = multipath_gain_mm · k · exp(−dist/multipath_decay_mm),
///   where dist is the 3D distance from the hit point to the nearest concave
///   corner line (riser foot, wall foot, V apex) and k = (1 + cos φ)/2 for the
///   corner's opening angle φ (k = ½ for a 90° corner);
/// - measured depth = round(z + b + σ·N(0,1)) mm, z the true depth along the
///   TOF optical axis (noise is applied to z);
/// - flying pixels: where a 4-neighbour's true depth differs by more than
///   max(flying_jump_min_mm, flying_jump_rel·z) on another surface (a jump edge),
///   the pixel is, with probability `flying_prob`, replaced by a mixture
///   (1 − w)·z + w·z_neighbour, w ~ U(0.1, 0.9), before noise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TofNoiseModel {
    pub amp_ref: f64,
    pub amp_min: f64,
    pub sigma_floor_mm: f64,
    pub sigma_amp_mm: f64,
    pub range_min_mm: f64,
    pub range_max_mm: f64,
    pub multipath_gain_mm: f64,
    pub multipath_decay_mm: f64,
    pub flying_jump_min_mm: f64,
    pub flying_jump_rel: f64,
    pub flying_prob: f64,
    pub ir_noise: f64,
}

impl TofNoiseModel {
    /// The model synth renders with.
    pub const DCAM550: TofNoiseModel = TofNoiseModel {
        amp_ref: 3000.0,
        amp_min: 25.0,
        sigma_floor_mm: 1.0,
        sigma_amp_mm: 1.5,
        range_min_mm: 150.0,
        range_max_mm: 5000.0,
        multipath_gain_mm: 20.0,
        multipath_decay_mm: 60.0,
        flying_jump_min_mm: 40.0,
        flying_jump_rel: 0.03,
        flying_prob: 0.5,
        ir_noise: 1.0,
    };

    /// IR amplitude of a return.
    pub fn amplitude(&self, albedo: f64, cos_theta: f64, range_mm: f64) -> f64 {
        let r_m = (range_mm / 1000.0).max(1e-3);
        self.amp_ref * albedo * cos_theta.max(0.0) / (r_m * r_m)
    }

    /// Depth noise σ (mm) at IR amplitude `amp`.
    pub fn sigma_mm(&self, amp: f64) -> f64 {
        self.sigma_floor_mm + self.sigma_amp_mm * self.amp_ref / amp.max(1e-6)
    }

    /// Multipath bias (mm) at `dist_mm` from a concave corner of opening angle `opening_rad`.
    pub fn multipath_mm(&self, dist_mm: f64, opening_rad: f64) -> f64 {
        let k = 0.5 * (1.0 + opening_rad.cos());
        self.multipath_gain_mm * k * (-dist_mm.max(0.0) / self.multipath_decay_mm).exp()
    }

    /// Whether a return of amplitude `amp` at range `range_mm` is kept.
    pub fn valid(&self, amp: f64, range_mm: f64) -> bool {
        amp >= self.amp_min && range_mm >= self.range_min_mm && range_mm <= self.range_max_mm
    }
}
