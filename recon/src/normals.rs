//! Polarization normal candidates per ROI pixel: zenith from DoP (diffuse
//! model, seed paper eq. 18 with the physical DoP, FIELD-NOTES §3) and the
//! two azimuth candidates φ, φ + π, in the camera frame.
//!
//! Perspective: the zenith is the angle between the normal and the viewing
//! ray (not the optical axis), and the AoP is the direction of the normal's
//! component perpendicular to the ray, projected on the sensor. So a
//! candidate is n = cosθ·v ± sinθ·t̂ with v the unit vector to the camera and
//! t̂ ⊥ v the unit vector whose image projection lies along (cos φ, sin φ).
//!
//! Noise: DoP is biased upwards by noise and the AoP noise grows as 1/DoP, so
//! the normalised Stokes vector DoP·(cos 2φ, sin 2φ) is box-pooled (unbiased
//! as a vector) before inversion, and pixels with little DoP get a low weight.

use rayon::prelude::*;

use crate::geom::{Pinhole, Roi};
use crate::{check_len, ReconError};

/// The pixel was invalid in the input mask (dark, saturated, ...).
pub const FLAG_INVALID: u8 = 1;
/// DoP above the diffuse maximum: specular (azimuth φ ± 90°, zenith two-valued):
/// no polarization normal, the reference is used there.
pub const FLAG_SPECULAR: u8 = 2;
/// DoP below `dop_low`: the azimuth is noise.
pub const FLAG_LOW_DOP: u8 = 4;

/// Diffuse ρ(θ) for refractive index n (eq. 18).
pub fn diffuse_dop(theta: f64, n: f64) -> f64 {
    let s2 = theta.sin().powi(2);
    let a = (n - 1.0 / n).powi(2) * s2;
    let b = 2.0 + 2.0 * n * n - (n + 1.0 / n).powi(2) * s2 + 4.0 * theta.cos() * (n * n - s2).max(0.0).sqrt();
    a / b
}

/// ρ at θ = 90°.
pub fn diffuse_dop_max(n: f64) -> f64 {
    (n * n - 1.0) / (n * n + 1.0)
}

/// Closed-form inverse of `diffuse_dop`: θ in [0, π/2] for ρ in [0, ρ_max];
/// ρ above ρ_max gives π/2, below 0 gives 0.
///
/// With A = (n − 1/n)², B = (n + 1/n)², K = 2 + 2n² and x = sin²θ, eq. 18
/// reads 4ρ·cosθ·√(n² − x) = x(A + ρB) − ρK; squaring gives
///   [(A + ρB)² − 16ρ²] x² − 2ρK(A + ρB − 4ρ) x + 4ρ²(n² − 1)² = 0.
/// The larger root is the physical one (the smaller solves the sign-flipped
/// equation); both terms of its numerator are positive, so it has no
/// cancellation even at tiny ρ.
pub fn diffuse_zenith(dop: f64, n: f64) -> f64 {
    let rho = dop.clamp(0.0, diffuse_dop_max(n));
    let a = (n - 1.0 / n).powi(2);
    let b = (n + 1.0 / n).powi(2);
    let k = 2.0 + 2.0 * n * n;
    let ab = a + rho * b;
    let a2 = ab * ab - 16.0 * rho * rho;
    let a1 = -2.0 * rho * k * (ab - 4.0 * rho);
    let a0 = 4.0 * rho * rho * (n * n - 1.0).powi(2);
    let disc = (a1 * a1 - 4.0 * a2 * a0).max(0.0);
    let x = if a2 > 0.0 { (-a1 + disc.sqrt()) / (2.0 * a2) } else { 0.0 };
    x.clamp(0.0, 1.0).sqrt().asin()
}

const LUT_LEN: usize = 2048;

/// sin and cos over a 1024-entry table turned by the remaining step δ
/// (≤ 2π/1024: sin δ ≈ δ − δ³/6, cos δ ≈ 1 − δ²/2 + δ⁴/24; within 1e-6,
/// the argument's own f32 rounding near 2π):
/// the AoP's 2φ per pixel without a libm sin_cos.
#[derive(Debug, Clone)]
pub struct SinCosTable {
    sc: Vec<[f32; 2]>,
}

const SC_LEN: usize = 1024;

impl SinCosTable {
    pub fn new() -> Self {
        let sc = (0..SC_LEN)
            .map(|k| {
                let a = std::f64::consts::TAU * k as f64 / SC_LEN as f64;
                [a.sin() as f32, a.cos() as f32]
            })
            .collect();
        SinCosTable { sc }
    }

    /// (sin x, cos x) for finite x.
    #[inline(always)]
    pub fn sin_cos(&self, x: f32) -> (f32, f32) {
        let t = x * (SC_LEN as f32 / std::f32::consts::TAU);
        let k = t.floor();
        let d = (t - k) * (std::f32::consts::TAU / SC_LEN as f32);
        let idx = (k as i64).rem_euclid(SC_LEN as i64) as usize;
        let [s0, c0] = self.sc.get(idx).copied().unwrap_or([0.0, 1.0]);
        let d2 = d * d;
        let (sd, cd) = (d * (1.0 - d2 * (1.0 / 6.0)), 1.0 - 0.5 * d2 * (1.0 - d2 * (1.0 / 12.0)));
        (s0 * cd + c0 * sd, c0 * cd - s0 * sd)
    }
}

impl Default for SinCosTable {
    fn default() -> Self {
        Self::new()
    }
}

/// θ from DoP under the diffuse model for one refractive index, through a
/// LUT of `len` entries indexed by u = √(ρ/ρ_max): near θ = 0, ρ ∝ θ², so θ
/// is smooth (nearly linear) in u while it has an infinite slope in ρ.
#[derive(Debug, Clone)]
pub struct ZenithLut {
    dop_max: f32,
    lut: Vec<f32>,
    /// sin θ, cos θ of the entries (for `zenith_sin_cos`).
    sc: Vec<[f32; 2]>,
}

impl ZenithLut {
    /// For n > 1 (the callers check its range) and `len` ≥ 1 entries.
    pub fn new(n: f64, len: usize) -> ZenithLut {
        let len = len.max(1);
        let dmax = diffuse_dop_max(n);
        let lut = (0..=len)
            .map(|i| {
                let u = i as f64 / len as f64;
                diffuse_zenith(u * u * dmax, n) as f32
            })
            .collect::<Vec<f32>>();
        let sc = lut.iter().map(|t| [t.sin(), t.cos()]).collect();
        ZenithLut { dop_max: dmax as f32, lut, sc }
    }

    /// ρ_max: DoP above it cannot be diffuse.
    pub fn dop_max(&self) -> f32 {
        self.dop_max
    }

    /// The entry below `dop` and the fraction t to the next (indexed by √(ρ/ρ_max)).
    #[inline(always)]
    fn locate(&self, dop: f32) -> (usize, f32) {
        let len = self.lut.len() - 1;
        let u = (dop.max(0.0) / self.dop_max).min(1.0).sqrt() * len as f32;
        let i = (u as usize).min(len - 1);
        (i, u - i as f32)
    }

    /// θ for `dop` (linear between entries); DoP ≥ ρ_max gives π/2.
    #[inline]
    pub fn zenith(&self, dop: f32) -> f32 {
        let (i, t) = self.locate(dop);
        match (self.lut.get(i), self.lut.get(i + 1)) {
            (Some(a), Some(b)) => a + (b - a) * t,
            _ => std::f32::consts::FRAC_PI_2,
        }
    }

    /// (θ, sin θ, cos θ) for `dop`: the entry's sine and cosine turned by the
    /// small step δ to θ (sin δ ≈ δ − δ³/6, cos δ ≈ 1 − δ²/2, exact in f32
    /// for the LUT's steps), without a sin_cos per pixel.
    #[inline(always)]
    pub fn zenith_sin_cos(&self, dop: f32) -> (f32, f32, f32) {
        let (i, t) = self.locate(dop);
        match (self.lut.get(i), self.lut.get(i + 1), self.sc.get(i)) {
            (Some(a), Some(b), Some([sa, ca])) => {
                let d = (b - a) * t;
                let d2 = d * d;
                let (sd, cd) = (d * (1.0 - d2 * (1.0 / 6.0)), 1.0 - 0.5 * d2);
                (a + d, sa * cd + ca * sd, ca * cd - sa * sd)
            }
            _ => (std::f32::consts::FRAC_PI_2, 1.0, 0.0),
        }
    }
}

/// Settings of the normal estimator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalParams {
    /// Refractive index of the diffuse model (concrete, stone, wood: 1.5–1.57).
    pub refractive_index: f32,
    /// Multiplies the measured DoP before inversion: 1/c for an analyser
    /// contrast c = (ER − 1)/(ER + 1).
    pub dop_gain: f32,
    /// Box radius (px) of the Stokes pooling; 0 = none.
    pub pool_radius: usize,
    /// Below this (pooled) DoP the candidates get weight 0 (`FLAG_LOW_DOP`).
    pub dop_low: f32,
    /// From this DoP up the weight is 1 (smooth ramp in between).
    pub dop_full: f32,
}

impl Default for NormalParams {
    fn default() -> Self {
        NormalParams { refractive_index: 1.5, dop_gain: 1.0, pool_radius: 2, dop_low: 0.004, dop_full: 0.015 }
    }
}

/// Both candidates per ROI pixel, their weight and flags.
#[derive(Debug, Clone)]
pub struct NormalCandidates {
    pub width: usize,
    pub height: usize,
    /// [azimuth φ, azimuth φ + π], unit, camera frame.
    pub cand: Vec<[[f32; 3]; 2]>,
    pub zenith_rad: Vec<f32>,
    /// sin of `zenith_rad` (the disambiguation's margin scales with it).
    pub zenith_sin: Vec<f32>,
    /// 0..1: how far the azimuth can be trusted (DoP ramp; 0 when flagged).
    pub weight: Vec<f32>,
    pub flags: Vec<u8>,
}

impl NormalCandidates {
    pub fn new(width: usize, height: usize) -> Self {
        let n = width * height;
        NormalCandidates {
            width,
            height,
            cand: vec![[[0.0; 3]; 2]; n],
            zenith_rad: vec![0.0; n],
            zenith_sin: vec![0.0; n],
            weight: vec![0.0; n],
            flags: vec![0; n],
        }
    }
}

/// Per-ROI estimator with its LUT, rays and pooling scratch (no allocation per frame).
#[derive(Debug, Clone)]
pub struct NormalEstimator {
    cam: Pinhole,
    roi: Roi,
    params: NormalParams,
    lut: ZenithLut,
    trig: SinCosTable,
    /// Unit vector from the surface point towards the camera, per ROI pixel.
    view: Vec<[f32; 3]>,
    sc: Vec<[f32; 3]>,
    acc: Vec<[f32; 3]>,
}

impl NormalEstimator {
    pub fn new(cam: Pinhole, roi: Roi, params: NormalParams) -> Result<Self, ReconError> {
        cam.validate()?;
        roi.check_in(&cam)?;
        let n = params.refractive_index;
        if !(n > 1.0 && n <= 3.0) {
            return Err(ReconError::Parameter { name: "refractive_index", value: f64::from(n) });
        }
        if !(params.dop_gain.is_finite() && params.dop_gain > 0.0) {
            return Err(ReconError::Parameter { name: "dop_gain", value: f64::from(params.dop_gain) });
        }
        if !(params.dop_low >= 0.0 && params.dop_full > params.dop_low) {
            return Err(ReconError::Parameter { name: "dop_full", value: f64::from(params.dop_full) });
        }
        let mut e = NormalEstimator {
            cam,
            roi,
            params,
            lut: ZenithLut::new(f64::from(n), LUT_LEN),
            trig: SinCosTable::new(),
            view: vec![[0.0; 3]; roi.len()],
            sc: vec![[0.0; 3]; roi.len()],
            acc: vec![[0.0; 3]; roi.len()],
        };
        e.fill_view();
        Ok(e)
    }

    /// The viewing rays of the window's pixels (they depend on where it is).
    fn fill_view(&mut self) {
        let (cam, roi) = (self.cam, self.roi);
        for (i, v) in self.view.iter_mut().enumerate() {
            let (r, c) = (i / roi.width, i % roi.width);
            let d = cam.ray((roi.col0 + c) as f64, (roi.row0 + r) as f64);
            let l = (d[0] * d[0] + d[1] * d[1] + 1.0).sqrt();
            *v = [(-d[0] / l) as f32, (-d[1] / l) as f32, (-1.0 / l) as f32];
        }
    }

    /// Moves the window to `roi` (the same size; checked by the caller).
    pub(crate) fn move_to(&mut self, roi: Roi) {
        if roi != self.roi {
            self.roi = roi;
            self.fill_view();
        }
    }

    pub fn roi(&self) -> Roi {
        self.roi
    }

    /// θ from DoP through the LUT (indexed by √(ρ/ρ_max): θ is nearly linear in it).
    #[inline]
    pub fn zenith(&self, dop: f32) -> f32 {
        self.lut.zenith(dop)
    }

    /// One pixel's candidates from the pooled Stokes sums: the reference
    /// `candidates_band` is tested against.
    #[cfg(test)]
    fn candidate(
        &self,
        i: usize,
        cand: &mut [[f32; 3]; 2],
        (zen, zsin): (&mut f32, &mut f32),
        weight: &mut f32,
        flags_out: &mut u8,
    ) {
        let p = self.params;
        let own_valid = self.sc[i][2] > 0.0;
        let [s1, s2, cnt] = self.acc[i];
        let v = self.view[i];
        if !own_valid || cnt <= 0.0 {
            *flags_out = FLAG_INVALID;
            *weight = 0.0;
            *zen = 0.0;
            *zsin = 0.0;
            *cand = [[v[0], v[1], v[2]]; 2];
            return;
        }
        let (s1, s2) = (s1 / cnt, s2 / cnt);
        let rho = (s1 * s1 + s2 * s2).sqrt();
        let (theta, st, ct) = self.lut.zenith_sin_cos(rho);
        let mut flags = 0u8;
        let mut wt = ((rho - p.dop_low) / (p.dop_full - p.dop_low)).clamp(0.0, 1.0);
        wt = wt * wt * (3.0 - 2.0 * wt);
        if rho > self.lut.dop_max() {
            flags |= FLAG_SPECULAR;
            wt = 0.0;
        } else if rho < p.dop_low {
            flags |= FLAG_LOW_DOP;
        }
        // t ⊥ v with image projection along (cos φ, sin φ).
        // cos φ, sin φ of φ = ½·atan2(s2, s1) by the half-angle formulas (φ in [0, π)).
        let c2 = if rho > 0.0 { s1 / rho } else { 1.0 };
        let cp = (0.5 * (1.0 + c2)).max(0.0).sqrt();
        let sp = (0.5 * (1.0 - c2)).max(0.0).sqrt() * if s2 < 0.0 { -1.0 } else { 1.0 };
        let tz = -(cp * v[0] + sp * v[1]) / v[2];
        let tl = (cp * cp + sp * sp + tz * tz).sqrt();
        let t = [cp / tl, sp / tl, tz / tl];
        let a = [ct * v[0] + st * t[0], ct * v[1] + st * t[1], ct * v[2] + st * t[2]];
        let b = [ct * v[0] - st * t[0], ct * v[1] - st * t[1], ct * v[2] - st * t[2]];
        *cand = [a, b];
        *zen = theta;
        *zsin = st;
        *weight = wt;
        *flags_out = flags;
    }

    /// The candidates of every ROI pixel from full-image DoP, AoP and mask
    /// planes (`cam.width × cam.height`; mask ≠ 0 = invalid).
    pub fn estimate_into(
        &mut self,
        dop: &[f32],
        aop: &[f32],
        mask: &[u8],
        out: &mut NormalCandidates,
    ) -> Result<(), ReconError> {
        let img = self.cam.width * self.cam.height;
        check_len("dop", img, dop.len())?;
        check_len("aop", img, aop.len())?;
        check_len("mask", img, mask.len())?;
        let (w, h) = (self.roi.width, self.roi.height);
        check_len("candidates", w * h, out.cand.len())?;
        check_len("candidates.zenith", w * h, out.zenith_rad.len())?;
        check_len("candidates.zenith_sin", w * h, out.zenith_sin.len())?;
        check_len("candidates.weight", w * h, out.weight.len())?;
        check_len("candidates.flags", w * h, out.flags.len())?;
        out.width = w;
        out.height = h;
        let gain = self.params.dop_gain;
        // Normalised Stokes (DoP cos 2φ, DoP sin 2φ, valid) per ROI pixel.
        let (cam_w, col0, row0) = (self.cam.width, self.roi.col0, self.roi.row0);
        let trig = &self.trig;
        self.sc.par_chunks_mut(w).enumerate().for_each(|(r, row)| {
            let base = (row0 + r) * cam_w + col0;
            let end = base + row.len();
            if let (Some(d), Some(a), Some(m)) = (dop.get(base..end), aop.get(base..end), mask.get(base..end)) {
                stokes_row(trig, gain, d, a, m, row);
            }
        });
        box_filter3(&self.sc, &mut self.acc, w, h, self.params.pool_radius);
        let this = &*self;
        let chunk = w * ROW_BAND;
        out.cand
            .par_chunks_mut(chunk)
            .zip(out.zenith_rad.par_chunks_mut(chunk))
            .zip(out.zenith_sin.par_chunks_mut(chunk))
            .zip(out.weight.par_chunks_mut(chunk))
            .zip(out.flags.par_chunks_mut(chunk))
            .enumerate()
            .for_each(|(band, ((((cand, zen), zs), wts), flg))| {
                candidates_band(this, band * chunk, cand, zen, zs, wts, flg);
            });
        Ok(())
    }
}

/// One ROI row of normalised Stokes (DoP cos 2φ, DoP sin 2φ, valid).
/// Compiled also for AVX2 and chosen at run time (the shipped build targets
/// baseline x86-64): the same operations in the same order, so the same bits.
#[multiversion::multiversion(targets("x86_64+avx+avx2+fma"))]
fn stokes_row(trig: &SinCosTable, gain: f32, dop: &[f32], aop: &[f32], mask: &[u8], row: &mut [[f32; 3]]) {
    for (((sc, d), a), m) in row.iter_mut().zip(dop).zip(aop).zip(mask) {
        let (d, a) = (*d, *a);
        *sc = if *m == 0 && d.is_finite() && a.is_finite() {
            let (s, co) = trig.sin_cos(2.0 * a);
            [d * gain * co, d * gain * s, 1.0]
        } else {
            [0.0; 3]
        };
    }
}

/// The candidates of one band of pixels from `i0` on: `candidate`'s
/// operations in the same order, so the same bits, in blocks of `CAND_BLOCK`
/// pixels and three loops each: the per-pixel arithmetic without branches
/// (both outcomes computed, one kept), which vectorises; the zenith LUT's
/// lookups, which do not; the candidates from both. Compiled also for AVX2
/// and chosen at run time (dispatched as `stokes_row`).
#[multiversion::multiversion(targets("x86_64+avx+avx2+fma"))]
fn candidates_band(
    this: &NormalEstimator,
    i0: usize,
    cand: &mut [[[f32; 3]; 2]],
    zen: &mut [f32],
    zs: &mut [f32],
    wts: &mut [f32],
    flg: &mut [u8],
) {
    let n = cand.len();
    let (Some(acc), Some(sc), Some(view)) =
        (this.acc.get(i0..i0 + n), this.sc.get(i0..i0 + n), this.view.get(i0..i0 + n))
    else {
        return;
    };
    let (zen, zs, wts, flg) = (&mut zen[..n], &mut zs[..n], &mut wts[..n], &mut flg[..n]);
    let p = this.params;
    let lut = &this.lut;
    let dmax = lut.dop_max;
    let mut u = [0.0f32; CAND_BLOCK];
    let mut tv = [[0.0f32; 3]; CAND_BLOCK];
    let mut wt = [0.0f32; CAND_BLOCK];
    let mut fl = [0u8; CAND_BLOCK];
    let mut tsc = [[0.0f32; 3]; CAND_BLOCK];
    for b0 in (0..n).step_by(CAND_BLOCK) {
        let m = CAND_BLOCK.min(n - b0);
        let (acc, sc, view) = (&acc[b0..b0 + m], &sc[b0..b0 + m], &view[b0..b0 + m]);
        // 1: DoP, its LUT coordinate (`ZenithLut::locate`), weight, flags, tangent.
        for k in 0..m {
            let [s1, s2, cnt] = acc[k];
            let v = view[k];
            // As in `candidate` (a NaN count does not make a pixel invalid).
            let own_valid = sc[k][2] > 0.0;
            let invalid = !own_valid || cnt <= 0.0;
            let (s1, s2) = (s1 / cnt, s2 / cnt);
            let rho = (s1 * s1 + s2 * s2).sqrt();
            u[k] = rho;
            let mut w = ((rho - p.dop_low) / (p.dop_full - p.dop_low)).clamp(0.0, 1.0);
            w = w * w * (3.0 - 2.0 * w);
            let specular = rho > dmax;
            let flags = if specular {
                FLAG_SPECULAR
            } else if rho < p.dop_low {
                FLAG_LOW_DOP
            } else {
                0
            };
            wt[k] = if invalid || specular { 0.0 } else { w };
            fl[k] = if invalid { FLAG_INVALID } else { flags };
            let c2 = if rho > 0.0 { s1 / rho } else { 1.0 };
            let cp = (0.5 * (1.0 + c2)).max(0.0).sqrt();
            let sp = (0.5 * (1.0 - c2)).max(0.0).sqrt() * if s2 < 0.0 { -1.0 } else { 1.0 };
            let tz = -(cp * v[0] + sp * v[1]) / v[2];
            let tl = (cp * cp + sp * sp + tz * tz).sqrt();
            tv[k] = [cp / tl, sp / tl, tz / tl];
        }
        // 2: θ, sin θ, cos θ from the LUT.
        for k in 0..m {
            let (theta, st, ct) = lut.zenith_sin_cos(u[k]);
            tsc[k] = [theta, st, ct];
        }
        // 3: the two candidates (the view ray itself where invalid).
        let (cand, zen, zs, wts, flg) = (
            &mut cand[b0..b0 + m],
            &mut zen[b0..b0 + m],
            &mut zs[b0..b0 + m],
            &mut wts[b0..b0 + m],
            &mut flg[b0..b0 + m],
        );
        for k in 0..m {
            let v = view[k];
            let [theta, st, ct] = tsc[k];
            let t = tv[k];
            let invalid = fl[k] == FLAG_INVALID;
            let a = [ct * v[0] + st * t[0], ct * v[1] + st * t[1], ct * v[2] + st * t[2]];
            let b = [ct * v[0] - st * t[0], ct * v[1] - st * t[1], ct * v[2] - st * t[2]];
            cand[k] = if invalid { [v, v] } else { [a, b] };
            zen[k] = if invalid { 0.0 } else { theta };
            zs[k] = if invalid { 0.0 } else { st };
            wts[k] = wt[k];
            flg[k] = fl[k];
        }
    }
}

/// Pixels per block of `candidates_band`'s three loops (on the stack).
const CAND_BLOCK: usize = 64;

/// Rows per parallel band of the per-pixel loops.
pub(crate) const ROW_BAND: usize = 16;

/// Rows per band of the box filter's column pass: each band starts with a
/// full window sum (2r + 1 rows), so short bands would repeat most of it.
const BOX_BAND: usize = 64;

/// Box sum of radius r (clamped at the borders), separable, O(1) per pixel:
/// columns first (running sums down bands of rows, in parallel), then rows
/// in place (each row in parallel, a small ring keeps the values leaving the window).
pub(crate) fn box_filter3(src: &[[f32; 3]], dst: &mut [[f32; 3]], w: usize, h: usize, r: usize) {
    box_filter3_rows(src, dst, w, h, r, None);
}

/// `box_filter3`, with `need`: only rows holding a pixel ≠ 0 in it get the
/// row pass (the others hold column sums only: not to be read).
pub(crate) fn box_filter3_rows(
    src: &[[f32; 3]],
    dst: &mut [[f32; 3]],
    w: usize,
    h: usize,
    r: usize,
    need: Option<&[u8]>,
) {
    if r == 0 {
        dst.copy_from_slice(src);
        return;
    }
    let n = w * h;
    // Each band's first row: the full window sum.
    dst[..n].par_chunks_mut(w * BOX_BAND).enumerate().for_each(|(band, blk)| {
        box_first_row(src, &mut blk[..w], band * BOX_BAND, h, r);
    });
    // The rows after each band's first: from the previous row (sequential inside a band).
    dst[..n].par_chunks_mut(w * BOX_BAND).enumerate().for_each(|(band, blk)| {
        box_band_rows(src, blk, w, band * BOX_BAND, h, r);
    });
    // Rows in place, four at a time where all four are needed (four
    // independent running sums: the adder's latency is hidden).
    let rr = r.min(31);
    let needed =
        |y: usize| !need.is_some_and(|m| m.get(y * w..(y + 1) * w).is_some_and(|mr| mr.iter().all(|v| *v == 0)));
    dst[..n].par_chunks_mut(ROW_GROUP * w).enumerate().for_each(|(g, grp)| {
        let y0 = g * ROW_GROUP;
        if grp.len() == ROW_GROUP * w && (0..ROW_GROUP).all(|k| needed(y0 + k)) {
            box_rows4(grp, w, rr);
            return;
        }
        for (k, row) in grp.chunks_mut(w).enumerate() {
            if needed(y0 + k) {
                box_row(row, rr);
            }
        }
    });
}

/// Rows per task of the box filter's row pass (`box_rows4`).
const ROW_GROUP: usize = 4;

/// `box_row` on four consecutive rows of `grp` (row length `w`) side by
/// side: each row's sums in the same order as `box_row`'s, so the same bits.
#[multiversion::multiversion(targets("x86_64+avx+avx2+fma"))]
fn box_rows4(grp: &mut [[f32; 3]], w: usize, rr: usize) {
    let len = rr + 1;
    let mut ring = [[[0.0f32; 3]; 32]; ROW_GROUP];
    let mut at = 0usize;
    let mut acc = [[0.0f32; 3]; ROW_GROUP];
    let Some(grp) = grp.get_mut(..ROW_GROUP * w) else { return };
    for (k, a) in acc.iter_mut().enumerate() {
        for x in grp[k * w..(k + 1) * w].iter().take(rr.min(w)) {
            add3(a, x);
        }
    }
    for c in 0..w {
        for k in 0..ROW_GROUP {
            let row = &mut grp[k * w..(k + 1) * w];
            if c + rr < w {
                let v = row[c + rr];
                add3(&mut acc[k], &v);
            }
            if c > rr {
                let old = ring[k][at];
                sub3(&mut acc[k], &old);
            }
            ring[k][at] = row[c];
            row[c] = acc[k];
        }
        at += 1;
        if at == len {
            at = 0;
        }
    }
}

/// A band's first row of the column pass: the sum of the rows y − r ..= y + r
/// (clamped). This and the other two passes are compiled also for AVX2 and
/// chosen at run time: the same operations in the same order, wider vectors.
#[multiversion::multiversion(targets("x86_64+avx+avx2+fma"))]
fn box_first_row(src: &[[f32; 3]], drow: &mut [[f32; 3]], y: usize, h: usize, r: usize) {
    let w = drow.len();
    drow.fill([0.0; 3]);
    for yy in y.saturating_sub(r)..(y + r + 1).min(h) {
        for (d, s) in drow.iter_mut().zip(&src[yy * w..(yy + 1) * w]) {
            add3(d, s);
        }
    }
}

/// The column pass over one band's rows after its first (from `y0` on): each
/// from the previous row, plus the row entering, minus the one leaving.
#[multiversion::multiversion(targets("x86_64+avx+avx2+fma"))]
fn box_band_rows(src: &[[f32; 3]], blk: &mut [[f32; 3]], w: usize, y0: usize, h: usize, r: usize) {
    let rows = blk.len() / w;
    for k in 1..rows {
        let y = y0 + k;
        let (head, tail) = blk.split_at_mut(k * w);
        let prev = &head[(k - 1) * w..];
        let cur = &mut tail[..w];
        // cur = prev + entering row − leaving row, in one pass.
        match (y + r < h, y > r) {
            (true, true) => {
                let (inc, out) = (&src[(y + r) * w..(y + r + 1) * w], &src[(y - r - 1) * w..(y - r) * w]);
                for (((d, p), a), s) in cur.iter_mut().zip(prev).zip(inc).zip(out) {
                    *d = [p[0] + a[0] - s[0], p[1] + a[1] - s[1], p[2] + a[2] - s[2]];
                }
            }
            (true, false) => {
                for ((d, p), a) in cur.iter_mut().zip(prev).zip(&src[(y + r) * w..(y + r + 1) * w]) {
                    *d = [p[0] + a[0], p[1] + a[1], p[2] + a[2]];
                }
            }
            (false, true) => {
                for ((d, p), s) in cur.iter_mut().zip(prev).zip(&src[(y - r - 1) * w..(y - r) * w]) {
                    *d = [p[0] - s[0], p[1] - s[1], p[2] - s[2]];
                }
            }
            (false, false) => cur.copy_from_slice(prev),
        }
    }
}

/// The row pass in place, radius `rr` ≤ 31: a small ring keeps the values
/// leaving the window (indexed by a wrapping cursor: no division per pixel).
#[multiversion::multiversion(targets("x86_64+avx+avx2+fma"))]
fn box_row(row: &mut [[f32; 3]], rr: usize) {
    let w = row.len();
    let len = rr + 1;
    let mut ring = [[0.0f32; 3]; 32];
    let mut at = 0usize;
    let mut acc = [0.0f32; 3];
    for x in row.iter().take(rr.min(w)) {
        add3(&mut acc, x);
    }
    for c in 0..w {
        if c + rr < w {
            let v = row[c + rr];
            add3(&mut acc, &v);
        }
        if c > rr {
            // ring[at] holds row[c − rr − 1] (stored len pixels ago).
            let old = ring[at];
            sub3(&mut acc, &old);
        }
        ring[at] = row[c];
        at += 1;
        if at == len {
            at = 0;
        }
        row[c] = acc;
    }
}

#[inline(always)]
fn add3(a: &mut [f32; 3], b: &[f32; 3]) {
    a[0] += b[0];
    a[1] += b[1];
    a[2] += b[2];
}
#[inline(always)]
fn sub3(a: &mut [f32; 3], b: &[f32; 3]) {
    a[0] -= b[0];
    a[1] -= b[1];
    a[2] -= b[2];
}

#[cfg(test)]
mod tests {
    use super::{
        box_filter3, NormalCandidates, NormalEstimator, NormalParams, SinCosTable, ZenithLut, FLAG_INVALID,
        FLAG_LOW_DOP, FLAG_SPECULAR, LUT_LEN,
    };
    use crate::geom::{Pinhole, Roi};

    /// The table's sine and cosine against libm over the AoP's 2φ range and
    /// beyond (1e-6: two f32 ulps of an argument near 2π).
    #[test]
    fn sin_cos_table_matches_libm() {
        let t = SinCosTable::new();
        for k in -2000..=22_000 {
            let x = k as f32 * (std::f32::consts::TAU / 20_000.0);
            let (s, c) = t.sin_cos(x);
            let (se, ce) = x.sin_cos();
            assert!((s - se).abs() < 1e-6 && (c - ce).abs() < 1e-6, "x {x}: {s}, {c} vs {se}, {ce}");
        }
    }

    /// The turned sine and cosine against sin_cos of the interpolated θ, over
    /// the whole DoP range (and beyond it).
    #[test]
    fn zenith_sine_and_cosine_match_sin_cos() {
        let lut = ZenithLut::new(1.5, LUT_LEN);
        for k in 0..=20_000 {
            let dop = lut.dop_max() * 1.05 * k as f32 / 20_000.0;
            let (t, s, c) = lut.zenith_sin_cos(dop);
            assert_eq!(t, lut.zenith(dop), "θ at DoP {dop}");
            let (se, ce) = t.sin_cos();
            assert!((s - se).abs() < 1e-6 && (c - ce).abs() < 1e-6, "DoP {dop}: {s}, {c} vs {se}, {ce}");
        }
    }

    /// The running-sum filter against the direct window sum (clipped at the
    /// borders), for radii up to the ring's length and three bands of rows.
    /// The blocked, branch-free band gives `candidate`'s bits on every kind
    /// of pixel: invalid (masked, no count), zero, low, ramp, full and
    /// specular DoP, both signs of s2, over a band longer than one block.
    #[test]
    fn candidate_band_matches_the_per_pixel_reference() {
        let cam = Pinhole { width: 64, height: 48, fx: 50.0, fy: 52.0, cx: 31.5, cy: 23.5 };
        let roi = Roi { col0: 3, row0: 2, width: 57, height: 9 };
        let mut e = NormalEstimator::new(cam, roi, NormalParams::default()).unwrap();
        let n = roi.width * roi.height;
        let dmax = e.lut.dop_max();
        for i in 0..n {
            let f = i as f32;
            let cnt = [0.0, 1.0, 9.0, 25.0, -1.0][i % 5];
            let rho = [0.0, 0.002, 0.01, 0.1, 0.4, dmax * 1.01, dmax * 0.999][i % 7] * cnt;
            let a = f * 0.61;
            e.acc[i] = [rho * a.cos(), rho * a.sin(), cnt];
            e.sc[i] = [0.0, 0.0, if i % 11 == 4 { 0.0 } else { 1.0 }];
        }
        let mut want = NormalCandidates::new(roi.width, roi.height);
        for i in 0..n {
            let (cd, zr, zs, wo, fo) = (
                &mut want.cand[i],
                &mut want.zenith_rad[i],
                &mut want.zenith_sin[i],
                &mut want.weight[i],
                &mut want.flags[i],
            );
            e.candidate(i, cd, (zr, zs), wo, fo);
        }
        let mut got = NormalCandidates::new(roi.width, roi.height);
        super::candidates_band(
            &e,
            0,
            &mut got.cand,
            &mut got.zenith_rad,
            &mut got.zenith_sin,
            &mut got.weight,
            &mut got.flags,
        );
        let bits = |c: &NormalCandidates| -> Vec<u32> {
            c.cand
                .iter()
                .flat_map(|p| p.iter().flatten().map(|v| v.to_bits()))
                .chain(c.zenith_rad.iter().chain(&c.zenith_sin).chain(&c.weight).map(|v| v.to_bits()))
                .collect()
        };
        assert_eq!(got.flags, want.flags);
        assert_eq!(bits(&got), bits(&want));
        for fl in [FLAG_INVALID, FLAG_SPECULAR, FLAG_LOW_DOP, 0] {
            assert!(want.flags.contains(&fl), "flag {fl} not exercised");
        }
    }

    /// Four rows side by side give each row's bits of the one-row pass, for
    /// radii below, at and above the row length.
    #[test]
    fn four_rows_match_one_row_bit_for_bit() {
        let w = 23;
        let src: Vec<[f32; 3]> = (0..4 * w)
            .map(|i| {
                let f = i as f32;
                [(f * 0.737).sin() * 3.1, (f * 1.913).cos() * 0.37 + 1e-3 * f, 1.0 / (1.0 + f)]
            })
            .collect();
        for rr in [0usize, 1, 3, 8, 22, 31] {
            let mut four = src.clone();
            super::box_rows4(&mut four, w, rr);
            let mut one = src.clone();
            for row in one.chunks_mut(w) {
                super::box_row(row, rr);
            }
            assert_eq!(four, one, "radius {rr}");
        }
    }

    #[test]
    fn box_filter_matches_the_direct_sum() {
        let (w, h) = (37, 150);
        let src: Vec<[f32; 3]> =
            (0..w * h).map(|i| [(i % 7) as f32, ((i * 13) % 11) as f32 - 5.0, ((i * 7) % 3) as f32]).collect();
        for r in [1usize, 2, 5, 17, 31] {
            let mut dst = vec![[0.0f32; 3]; w * h];
            box_filter3(&src, &mut dst, w, h, r);
            // With a row mask: the needed rows are the same.
            let need: Vec<u8> = (0..w * h).map(|i| u8::from((i / w) % 4 == 1 && i % w == 3)).collect();
            let mut part = vec![[0.0f32; 3]; w * h];
            super::box_filter3_rows(&src, &mut part, w, h, r, Some(&need));
            for i in (0..w * h).filter(|i| (i / w) % 4 == 1) {
                assert_eq!(part[i], dst[i], "r {r}: row mask at {i}");
            }
            for y in 0..h {
                for x in 0..w {
                    let mut e = [0.0f32; 3];
                    for yy in y.saturating_sub(r)..(y + r + 1).min(h) {
                        for xx in x.saturating_sub(r)..(x + r + 1).min(w) {
                            for k in 0..3 {
                                e[k] += src[yy * w + xx][k];
                            }
                        }
                    }
                    for k in 0..3 {
                        assert!(
                            (dst[y * w + x][k] - e[k]).abs() < 1e-3,
                            "r {r} at {x},{y}: {:?} vs {e:?}",
                            dst[y * w + x]
                        );
                    }
                }
            }
        }
    }
}
