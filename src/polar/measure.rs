//! Demosaic quality against noise-free truth: PSNR per angle image, and the
//! errors that matter downstream, DoP and AoP.

use serde::{Deserialize, Serialize};
use stairsense_drivers::{MosaicLayout, PixelFormat};

use super::error::PolarError;
use super::fastmath::aop_exact;
use super::pipeline::{Method, PolarConfig, PolarPipeline};
use super::planes::AnglePlanes;
use super::raw::{RawImage, RawView};

/// Quality of one demosaic against truth, over pixels at least `border` from the edge.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemosaicQuality {
    /// PSNR of I0, I45, I90, I135 in dB (peak = `peak`).
    pub psnr_db: [f64; 4],
    pub psnr_mean_db: f64,
    /// RMSE and mean abs error of DoP.
    pub dop_rmse: f64,
    pub dop_mae: f64,
    /// Mean abs AoP error in degrees where the truth DoP ≥ `aop_min_dop`.
    pub aop_mae_deg: f64,
    pub aop_pixels: usize,
    /// Mean estimated DoP where the truth is unpolarized (DoP < 0.005):
    /// the false polarization demosaicing creates at edges.
    pub false_dop_mean: f64,
    pub pixels: usize,
}

/// Truth DoP below which AoP is not scored.
pub const AOP_MIN_DOP: f64 = 0.05;

fn stokes(i: [f64; 4]) -> (f64, f64, f64) {
    ((i[0] + i[1] + i[2] + i[3]) * 0.5, i[0] - i[2], i[1] - i[3])
}

fn dop_of(i: [f64; 4]) -> f64 {
    let (s0, s1, s2) = stokes(i);
    if s0 > 0.0 {
        ((s1 * s1 + s2 * s2).sqrt() / s0).min(1.0)
    } else {
        0.0
    }
}

/// PSNR in dB of `est` against `truth` (equal lengths), for `peak`.
pub fn psnr(truth: &[f32], est: &[f32], peak: f64) -> f64 {
    let (mut se, mut n) = (0.0f64, 0usize);
    for (t, e) in truth.iter().zip(est) {
        let d = f64::from(*t) - f64::from(*e);
        se += d * d;
        n += 1;
    }
    if n == 0 || se == 0.0 {
        return f64::INFINITY;
    }
    10.0 * (peak * peak / (se / n as f64)).log10()
}

/// Compares estimated angle planes with truth planes (both `width`×`height`).
pub fn measure_planes(
    truth: &[&[f32]; 4],
    est: &AnglePlanes,
    peak: f64,
    border: usize,
) -> Result<DemosaicQuality, PolarError> {
    let (w, h) = (est.width, est.height);
    let n = w * h;
    for t in truth.iter() {
        if t.len() != n {
            return Err(PolarError::OutputSize { expected: n, got: t.len() });
        }
    }
    let e = est.as_slices();
    let mut se = [0.0f64; 4];
    let (mut dop_se, mut dop_ae, mut aop_ae, mut aop_n, mut false_sum, mut false_n, mut cnt) =
        (0.0, 0.0, 0.0, 0usize, 0.0, 0usize, 0usize);
    for y in border..h.saturating_sub(border) {
        for x in border..w.saturating_sub(border) {
            let k = y * w + x;
            let ti: [f64; 4] = std::array::from_fn(|a| f64::from(truth[a][k]));
            let ei: [f64; 4] = std::array::from_fn(|a| f64::from(e[a][k]));
            for a in 0..4 {
                se[a] += (ti[a] - ei[a]).powi(2);
            }
            let (td, ed) = (dop_of(ti), dop_of(ei));
            dop_se += (td - ed).powi(2);
            dop_ae += (td - ed).abs();
            if td >= AOP_MIN_DOP {
                let (_, t1, t2) = stokes(ti);
                let (_, e1, e2) = stokes(ei);
                let ta = f64::from(aop_exact(t2 as f32, t1 as f32));
                let ea = f64::from(aop_exact(e2 as f32, e1 as f32));
                let d = (ta - ea).abs() % std::f64::consts::PI;
                aop_ae += d.min(std::f64::consts::PI - d);
                aop_n += 1;
            }
            if td < 0.005 {
                false_sum += ed;
                false_n += 1;
            }
            cnt += 1;
        }
    }
    let c = cnt.max(1) as f64;
    let psnr_db = se.map(|s| if s == 0.0 { f64::INFINITY } else { 10.0 * (peak * peak / (s / c)).log10() });
    Ok(DemosaicQuality {
        psnr_db,
        psnr_mean_db: psnr_db.iter().sum::<f64>() / 4.0,
        dop_rmse: (dop_se / c).sqrt(),
        dop_mae: dop_ae / c,
        aop_mae_deg: if aop_n > 0 { (aop_ae / aop_n as f64).to_degrees() } else { 0.0 },
        aop_pixels: aop_n,
        false_dop_mean: if false_n > 0 { false_sum / false_n as f64 } else { 0.0 },
        pixels: cnt,
    })
}

/// Demosaics `raw` with `method` and scores it against full-resolution
/// truth `truth_i` = [I0, I45, I90, I135] (each `width*height`, same units
/// as the raw codes). Superpixel output is upsampled by pixel replication for
/// scoring. Sets up its own pipeline (allocates: a measurement, not the
/// frame path). `border` pixels at each edge are excluded.
pub fn measure_demosaic(
    truth_i: &[&[f32]; 4],
    raw: &RawView<'_>,
    method: Method,
    border: usize,
) -> Result<DemosaicQuality, PolarError> {
    let (w, h) = (raw.width(), raw.height());
    let mut cfg = PolarConfig::all(w, h, 1);
    cfg.superpixel = method == Method::Superpixel;
    cfg.bilinear = method == Method::Bilinear;
    cfg.newton = method == Method::Newton;
    let mut p = PolarPipeline::new(cfg)?;
    let peak = f64::from(raw.max_value());
    let est = p.demosaic(raw, method)?;
    if method == Method::Superpixel {
        let mut up = AnglePlanes::new(w, h);
        for (u, s) in up.planes.iter_mut().zip(est.planes.iter()) {
            for y in 0..h {
                for x in 0..w {
                    u[y * w + x] = s[(y / 2) * est.width + x / 2];
                }
            }
        }
        measure_planes(truth_i, &up, peak, border)
    } else {
        measure_planes(truth_i, est, peak, border)
    }
}

/// Samples truth angle images through a mosaic (what the sensor would record),
/// rounding to `format`'s codes. For tests and the synthetic renderer.
pub fn mosaic_from_truth(
    truth_i: &[&[f32]; 4],
    width: usize,
    height: usize,
    layout: MosaicLayout,
    format: PixelFormat,
) -> Result<RawImage, PolarError> {
    let n = width * height;
    if truth_i.iter().any(|t| t.len() != n) {
        return Err(PolarError::OutputSize { expected: n, got: truth_i[0].len() });
    }
    let max = f32::from(super::raw::max_code(format));
    let code = |y: usize, x: usize| -> u16 {
        let a = layout.angle_at(y, x).index();
        truth_i[a][y * width + x].round().clamp(0.0, max) as u16
    };
    let mut data = Vec::new();
    for y in 0..height {
        for x in 0..width {
            match format {
                PixelFormat::Mono8 => data.push(code(y, x) as u8),
                _ => data.extend_from_slice(&code(y, x).to_le_bytes()),
            }
        }
    }
    let format = match format {
        PixelFormat::Mono8 => PixelFormat::Mono8,
        PixelFormat::Mono10 => PixelFormat::Mono10,
        PixelFormat::Mono12 | PixelFormat::Mono12Packed | PixelFormat::Mono12p => PixelFormat::Mono12,
        _ => PixelFormat::Mono16,
    };
    Ok(RawImage { data, width: width as u32, height: height as u32, format, layout })
}
