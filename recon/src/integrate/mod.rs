//! Normal integration to metric depth.
//!
//! Perspective-correct gradients: for a pinhole camera a surface point is
//! P = z·(x, y, 1) with x = (u − cx)/fx, y = (v − cy)/fy. The tangent plane
//! n·P = c gives z = c/(n·(x, y, 1)), so ℓ = ln z has
//!   ∂ℓ/∂u = −n_x / (fx·d),  ∂ℓ/∂v = −n_y / (fy·d),  d = n·(x, y, 1),
//! exact for any normal, independent of the unknown c: integrating ℓ gives
//! the surface up to one scale factor e^c, which the depth prior fixes.
//!
//! Discretisation: the gradients live on the edges between pixel centres
//! (mean of the two pixels' values), so the normal equations are the
//! 5-point graph Laplacian with Neumann boundaries that the DCT-II
//! diagonalises (`dct`); weighted/cut edges and a depth prior make the
//! screened system of `screened`; `fc` is the Frankot–Chellappa baseline.

pub mod dct;
pub mod fc;
pub mod pairdct;
pub mod screened;

use rayon::prelude::*;

use crate::geom::{Pinhole, Roi};
use crate::{check_len, ReconError};

/// Edge gradients of ℓ = ln z and their weights on a w×h grid: index i of
/// `gx` is the edge (i, i+1) (last column unused, weight 0), of `gy` the
/// edge (i, i+w) (last row unused).
#[derive(Debug, Clone)]
pub struct GradientField {
    pub width: usize,
    pub height: usize,
    pub gx: Vec<f32>,
    pub gy: Vec<f32>,
    pub wx: Vec<f32>,
    pub wy: Vec<f32>,
    /// Per-pixel gradients (for the FC baseline).
    pub p: Vec<f32>,
    pub q: Vec<f32>,
}

impl GradientField {
    pub fn new(width: usize, height: usize) -> Self {
        let n = width * height;
        GradientField {
            width,
            height,
            gx: vec![0.0; n],
            gy: vec![0.0; n],
            wx: vec![0.0; n],
            wy: vec![0.0; n],
            p: vec![0.0; n],
            q: vec![0.0; n],
        }
    }

    /// Fills the edge gradients from per-pixel (p, q) and pixel weights;
    /// edges touching a `cut` pixel get weight 0.
    pub fn edges_from_pixels(&mut self, pixel_weight: &[f32], cut: Option<&[u8]>) -> Result<(), ReconError> {
        let (w, h) = (self.width, self.height);
        check_len("pixel_weight", w * h, pixel_weight.len())?;
        if let Some(c) = cut {
            check_len("cut", w * h, c.len())?;
        }
        if w == 0 {
            return Ok(());
        }
        let (p, q) = (&self.p, &self.q);
        // Edge weight: the smaller pixel weight, 0 where either end is cut.
        fn weights(out: &mut [f32], wa: &[f32], wb: &[f32], cut: Option<(&[u8], &[u8])>) {
            match cut {
                Some((ca, cb)) => {
                    for ((((o, a), b), ka), kb) in out.iter_mut().zip(wa).zip(wb).zip(ca).zip(cb) {
                        *o = if *ka != 0 || *kb != 0 { 0.0 } else { a.min(*b) };
                    }
                }
                None => {
                    for ((o, a), b) in out.iter_mut().zip(wa).zip(wb) {
                        *o = a.min(*b);
                    }
                }
            }
        }
        self.gx
            .par_chunks_mut(w)
            .zip(self.wx.par_chunks_mut(w))
            .zip(self.gy.par_chunks_mut(w))
            .zip(self.wy.par_chunks_mut(w))
            .enumerate()
            .for_each(|(y, (((gx, wx), gy), wy))| {
                // Rows without per-pixel border tests (the loops vectorise).
                let b = y * w;
                let (pr, pw) = (&p[b..b + w], &pixel_weight[b..b + w]);
                let cr = cut.map(|c| &c[b..b + w]);
                for ((g, a), c) in gx.iter_mut().zip(pr).zip(&pr[1..]) {
                    *g = 0.5 * (a + c);
                }
                weights(&mut wx[..w - 1], pw, &pw[1..], cr.map(|c| (c, &c[1..])));
                gx[w - 1] = 0.0;
                wx[w - 1] = 0.0;
                if y + 1 < h {
                    let (qr, qd) = (&q[b..b + w], &q[b + w..b + 2 * w]);
                    for ((g, a), c) in gy.iter_mut().zip(qr).zip(qd) {
                        *g = 0.5 * (a + c);
                    }
                    let cd = cut.map(|c| (&c[b..b + w], &c[b + w..b + 2 * w]));
                    weights(wy, pw, &pixel_weight[b + w..b + 2 * w], cd);
                } else {
                    gy.fill(0.0);
                    wy.fill(0.0);
                }
            });
        Ok(())
    }
}

/// Largest |∂ℓ/∂u| accepted (a grazing normal): ln-depth change per pixel.
pub const MAX_LOG_GRADIENT: f32 = 0.05;

/// Per-pixel log-depth gradients from unit normals (camera frame, facing
/// the camera). Returns the number of pixels whose normal was grazing or
/// back-facing (gradient set to 0, weight to 0 in `weight`).
pub fn log_gradients_from_normals(
    cam: &Pinhole,
    roi: &Roi,
    normals: &[[f32; 3]],
    weight: &mut [f32],
    g: &mut GradientField,
) -> Result<usize, ReconError> {
    let (w, h) = (roi.width, roi.height);
    check_len("normals", w * h, normals.len())?;
    check_len("weight", w * h, weight.len())?;
    check_len("gradients", w * h, g.p.len())?;
    let (fx, fy) = (cam.fx as f32, cam.fy as f32);
    let bad =
        g.p.par_chunks_mut(w)
            .zip(g.q.par_chunks_mut(w))
            .zip(weight.par_chunks_mut(w))
            .zip(normals.par_chunks(w))
            .enumerate()
            .map(|(y, (((prow, qrow), wrow), nrow))| {
                let yy = ((roi.row0 + y) as f64 - cam.cy) / cam.fy;
                log_gradients_row(cam, roi.col0, yy, (fx, fy), nrow, prow, qrow, wrow)
            })
            .sum();
    Ok(bad)
}

/// One row of `log_gradients_from_normals` (ray ordinate `yy`); returns its
/// rejected pixels. Compiled also for AVX2 and chosen at run time (the
/// shipped build targets baseline x86-64): the same operations, so the same bits.
#[multiversion::multiversion(targets("x86_64+avx+avx2+fma"))]
#[allow(clippy::too_many_arguments)]
fn log_gradients_row(
    cam: &Pinhole,
    col0: usize,
    yy: f64,
    (fx, fy): (f32, f32),
    nrow: &[[f32; 3]],
    prow: &mut [f32],
    qrow: &mut [f32],
    wrow: &mut [f32],
) -> usize {
    let mut bad = 0usize;
    // Without branches (the loop vectorises): a NaN or infinite
    // gradient fails the bound test like a steep one.
    for (x, (((po, qo), wo), n)) in prow.iter_mut().zip(qrow.iter_mut()).zip(wrow.iter_mut()).zip(nrow).enumerate() {
        let xx = ((col0 + x) as f64 - cam.cx) / cam.fx;
        let d = n[0] * xx as f32 + n[1] * yy as f32 + n[2];
        let (p, q) = (-n[0] / (fx * d), -n[1] / (fy * d));
        let ok = d < -1e-3 && p.abs() <= MAX_LOG_GRADIENT && q.abs() <= MAX_LOG_GRADIENT;
        *po = if ok { p } else { 0.0 };
        *qo = if ok { q } else { 0.0 };
        *wo = if ok { *wo } else { 0.0 };
        bad += usize::from(!ok);
    }
    bad
}

#[cfg(test)]
mod tests {
    use super::GradientField;

    /// Edge gradients and weights against the per-edge definition, with and
    /// without cuts, on grids down to one column or one row.
    #[test]
    fn edges_from_pixels_match_the_per_edge_definition() {
        for (w, h) in [(17usize, 13usize), (1, 5), (6, 1), (2, 2)] {
            let n = w * h;
            let f = |i: usize, k: usize| ((i * 2654435761 + k * 40503) % 1000) as f32 / 1000.0;
            let mut g = GradientField::new(w, h);
            for i in 0..n {
                g.p[i] = f(i, 1) - 0.5;
                g.q[i] = f(i, 2) - 0.5;
            }
            let pw: Vec<f32> = (0..n).map(|i| f(i, 3)).collect();
            let cut: Vec<u8> = (0..n).map(|i| u8::from(i % 7 == 3)).collect();
            for c in [None, Some(&cut[..])] {
                g.edges_from_pixels(&pw, c).unwrap();
                let is_cut = |i: usize| c.is_some_and(|c| c[i] != 0);
                for i in 0..n {
                    let (x, y) = (i % w, i / w);
                    let (gx, wx) = if x + 1 < w {
                        let cw = if is_cut(i) || is_cut(i + 1) { 0.0 } else { pw[i].min(pw[i + 1]) };
                        (0.5 * (g.p[i] + g.p[i + 1]), cw)
                    } else {
                        (0.0, 0.0)
                    };
                    let (gy, wy) = if y + 1 < h {
                        let cw = if is_cut(i) || is_cut(i + w) { 0.0 } else { pw[i].min(pw[i + w]) };
                        (0.5 * (g.q[i] + g.q[i + w]), cw)
                    } else {
                        (0.0, 0.0)
                    };
                    assert_eq!(
                        (g.gx[i], g.wx[i], g.gy[i], g.wy[i]),
                        (gx, wx, gy, wy),
                        "{w}x{h} at {i}, cut {}",
                        c.is_some()
                    );
                }
            }
        }
    }
}
