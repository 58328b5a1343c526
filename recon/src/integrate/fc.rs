//! Frankot–Chellappa (FFT, periodic boundary): the classical baseline,
//! kept only to measure how badly a periodic model does on a stair's net
//! rise (FIELD-NOTES §3). Not used in the pipeline.

use std::sync::Arc;

use rustfft::num_complex::Complex32;
use rustfft::{Fft, FftPlanner};

use super::GradientField;
use crate::{check_len, ReconError};

/// Preallocated FC integrator.
pub struct FrankotChellappa {
    width: usize,
    height: usize,
    fw: Arc<dyn Fft<f32>>,
    fh: Arc<dyn Fft<f32>>,
    iw: Arc<dyn Fft<f32>>,
    ih: Arc<dyn Fft<f32>>,
    a: Vec<Complex32>,
    b: Vec<Complex32>,
    t: Vec<Complex32>,
    scratch: Vec<Complex32>,
}

impl std::fmt::Debug for FrankotChellappa {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrankotChellappa").field("width", &self.width).field("height", &self.height).finish()
    }
}

impl FrankotChellappa {
    pub fn new(width: usize, height: usize) -> Result<Self, ReconError> {
        if width < 2 || height < 2 {
            return Err(ReconError::RoiTooSmall { width, height, min: 2 });
        }
        let mut pl = FftPlanner::new();
        let (fw, fh) = (pl.plan_fft_forward(width), pl.plan_fft_forward(height));
        let (iw, ih) = (pl.plan_fft_inverse(width), pl.plan_fft_inverse(height));
        let s = [&fw, &fh, &iw, &ih].iter().map(|f| f.get_inplace_scratch_len()).max().unwrap_or(0).max(1);
        let n = width * height;
        let z = Complex32::new(0.0, 0.0);
        Ok(FrankotChellappa {
            width,
            height,
            fw,
            fh,
            iw,
            ih,
            a: vec![z; n],
            b: vec![z; n],
            t: vec![z; n],
            scratch: vec![z; s],
        })
    }

    fn fft2(&mut self, which: bool, forward: bool) {
        let (w, h) = (self.width, self.height);
        let (rw, rh) = if forward { (&self.fw, &self.fh) } else { (&self.iw, &self.ih) };
        let buf = if which { &mut self.a } else { &mut self.b };
        for r in buf.chunks_mut(w) {
            rw.process_with_scratch(r, &mut self.scratch);
        }
        for y in 0..h {
            for x in 0..w {
                self.t[x * h + y] = buf[y * w + x];
            }
        }
        for r in self.t.chunks_mut(h) {
            rh.process_with_scratch(r, &mut self.scratch);
        }
        for y in 0..h {
            for x in 0..w {
                buf[y * w + x] = self.t[x * h + y];
            }
        }
    }

    /// Zero-mean ℓ from the per-pixel gradients `g.p`, `g.q`.
    pub fn integrate_into(&mut self, g: &GradientField, out: &mut [f32]) -> Result<(), ReconError> {
        let (w, h) = (self.width, self.height);
        check_len("gradients", w * h, g.p.len())?;
        check_len("out", w * h, out.len())?;
        for i in 0..w * h {
            self.a[i] = Complex32::new(g.p[i], 0.0);
            self.b[i] = Complex32::new(g.q[i], 0.0);
        }
        self.fft2(true, true);
        self.fft2(false, true);
        let tau = std::f32::consts::TAU;
        for y in 0..h {
            let ky = if y <= h / 2 { y as f32 } else { y as f32 - h as f32 };
            let v = tau * ky / h as f32;
            for x in 0..w {
                let kx = if x <= w / 2 { x as f32 } else { x as f32 - w as f32 };
                let u = tau * kx / w as f32;
                let i = y * w + x;
                let d = u * u + v * v;
                // Z = (−j·u·P − j·v·Q) / (u² + v²)
                self.a[i] = if d > 0.0 {
                    let j = Complex32::new(0.0, -1.0);
                    (j * u * self.a[i] + j * v * self.b[i]) / d
                } else {
                    Complex32::new(0.0, 0.0)
                };
            }
        }
        self.fft2(true, false);
        let s = 1.0 / (w * h) as f32;
        for (o, a) in out.iter_mut().zip(&self.a) {
            *o = a.re * s;
        }
        Ok(())
    }
}
