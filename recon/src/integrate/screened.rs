//! Screened Poisson with a depth prior and per-edge weights:
//!   min Σ_e w_e (ℓ_j − ℓ_i − g_e)² + Σ_i λ_i (ℓ_i − ℓp_i)²
//! solved by conjugate gradients preconditioned with the DCT solve of the
//! unweighted system (−L_N + λ̄). Cut edges (w = 0, at depth jumps seen in
//! the prior) split the grid into pieces whose relative offset only the
//! prior fixes; CG moves such constants slowly, so each piece's offset is
//! corrected exactly (a coarse-space step) before and after the iterations.

use super::dct::{divergence_rhs, DctPoisson};
use rayon::prelude::*;

use super::GradientField;
use crate::{check_len, ReconError};

/// Iteration limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScreenedParams {
    pub max_iters: usize,
    /// Stop when ‖r‖ ≤ rel_tol·‖b‖.
    pub rel_tol: f32,
}

impl Default for ScreenedParams {
    fn default() -> Self {
        ScreenedParams { max_iters: 6, rel_tol: 1e-4 }
    }
}

/// What a solve did.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SolveStats {
    pub iterations: usize,
    pub rel_residual: f32,
    pub pieces: usize,
}

/// Preallocated screened solver for one grid size.
#[derive(Debug)]
pub struct ScreenedPoisson {
    dct: DctPoisson,
    params: ScreenedParams,
    b: Vec<f32>,
    r: Vec<f32>,
    z: Vec<f32>,
    p: Vec<f32>,
    ap: Vec<f32>,
    label: Vec<u32>,
    /// Union–find parents of `label_pieces`.
    parent: Vec<u32>,
    num: Vec<f64>,
    den: Vec<f64>,
}

impl ScreenedPoisson {
    pub fn new(width: usize, height: usize, params: ScreenedParams) -> Result<Self, ReconError> {
        let n = width * height;
        Ok(ScreenedPoisson {
            dct: DctPoisson::new(width, height)?,
            params,
            b: vec![0.0; n],
            r: vec![0.0; n],
            z: vec![0.0; n],
            p: vec![0.0; n],
            ap: vec![0.0; n],
            label: vec![0; n],
            parent: Vec::with_capacity(n),
            num: vec![0.0; n],
            den: vec![0.0; n],
        })
    }

    pub fn dct(&mut self) -> &mut DctPoisson {
        &mut self.dct
    }

    /// Solves for ℓ into `x` (its content is ignored: the initial guess is the
    /// preconditioner applied to the right side). `prior` is ℓp, `lambda` ≥ 0
    /// its per-pixel weight (0 = no prior there).
    pub fn solve_into(
        &mut self,
        g: &GradientField,
        prior: &[f32],
        lambda: &[f32],
        x: &mut [f32],
    ) -> Result<SolveStats, ReconError> {
        let (w, h) = (self.dct.width(), self.dct.height());
        let n = w * h;
        check_len("gradients", n, g.gx.len())?;
        check_len("prior", n, prior.len())?;
        check_len("lambda", n, lambda.len())?;
        check_len("x", n, x.len())?;
        divergence_rhs(g, Some(()), &mut self.b)?;
        // The initial guess integrates the same divergence (before the prior term).
        x.copy_from_slice(&self.b);
        let lsum = add_prior(&mut self.b, lambda, prior);
        // λ̄: keeps the preconditioner definite; the constant mode comes out as the prior's mean.
        let lbar = ((lsum / n as f64) as f32).max(1e-12);
        // Initial guess: the plain (unweighted) Neumann integration, each piece
        // shifted onto the prior; exact when gradients and prior agree.
        self.dct.solve_in_place(x, 0.0)?;
        let pieces = self.label_pieces(g);
        self.correct_offsets(x, prior, lambda, pieces);
        let bnorm = dot(&self.b, &self.b).sqrt().max(1e-30);
        apply(g, lambda, x, &mut self.ap);
        self.r.par_iter_mut().zip(self.b.par_iter().zip(&self.ap)).for_each(|(r, (b, a))| *r = b - a);
        self.z.copy_from_slice(&self.r);
        self.dct.solve_in_place(&mut self.z, lbar)?;
        self.p.copy_from_slice(&self.z);
        let mut rz = dot(&self.r, &self.z);
        let mut stats =
            SolveStats { iterations: 0, rel_residual: (dot(&self.r, &self.r).sqrt() / bnorm) as f32, pieces };
        for it in 0..self.params.max_iters {
            if stats.rel_residual <= self.params.rel_tol {
                break;
            }
            apply(g, lambda, &self.p, &mut self.ap);
            let pap = dot(&self.p, &self.ap);
            if pap <= 0.0 || !pap.is_finite() {
                break;
            }
            let alpha = (rz / pap) as f32;
            x.par_iter_mut().zip(&self.p).for_each(|(xi, pi)| *xi += alpha * pi);
            self.r.par_iter_mut().zip(&self.ap).for_each(|(ri, api)| *ri -= alpha * api);
            self.z.copy_from_slice(&self.r);
            self.dct.solve_in_place(&mut self.z, lbar)?;
            let rz_new = dot(&self.r, &self.z);
            let beta = (rz_new / rz) as f32;
            rz = rz_new;
            self.p.par_iter_mut().zip(&self.z).for_each(|(pi, zi)| *pi = zi + beta * *pi);
            stats.iterations = it + 1;
            stats.rel_residual = (dot(&self.r, &self.r).sqrt() / bnorm) as f32;
        }
        self.correct_offsets(x, prior, lambda, pieces);
        Ok(stats)
    }

    /// Connected pieces over edges of weight > 0; returns their number.
    /// Union–find in one raster pass (each set's root is its first pixel in
    /// raster order), then labels numbered by that first pixel: the order a
    /// flood fill seeded in raster order would give.
    fn label_pieces(&mut self, g: &GradientField) -> usize {
        let (w, h) = (g.width, g.height);
        let n = w * h;
        let parent = &mut self.parent;
        parent.clear();
        parent.extend(0..n as u32);
        fn find(p: &mut [u32], mut i: u32) -> u32 {
            while p[i as usize] != i {
                let up = p[p[i as usize] as usize];
                p[i as usize] = up;
                i = up;
            }
            i
        }
        fn union(p: &mut [u32], a: u32, b: u32) {
            let (ra, rb) = (find(p, a), find(p, b));
            if ra != rb {
                let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
                p[hi as usize] = lo;
            }
        }
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                if x > 0 && g.wx[i - 1] > 0.0 {
                    union(parent, i as u32, (i - 1) as u32);
                }
                if y > 0 && g.wy[i - w] > 0.0 {
                    union(parent, i as u32, (i - w) as u32);
                }
            }
        }
        let mut next = 0u32;
        for i in 0..n {
            let r = find(parent, i as u32) as usize;
            if r == i {
                self.label[i] = next;
                next += 1;
            } else {
                // The root comes earlier in raster order: already labelled.
                self.label[i] = self.label[r];
            }
        }
        next as usize
    }

    /// Shifts each piece by the λ-weighted mean of (ℓp − x): the exact
    /// minimiser over per-piece constants.
    fn correct_offsets(&mut self, x: &mut [f32], prior: &[f32], lambda: &[f32], pieces: usize) {
        self.num[..pieces].fill(0.0);
        self.den[..pieces].fill(0.0);
        for i in 0..x.len() {
            let l = lambda[i];
            if l > 0.0 && prior[i].is_finite() {
                let k = self.label[i] as usize;
                self.num[k] += f64::from(l) * f64::from(prior[i] - x[i]);
                self.den[k] += f64::from(l);
            }
        }
        let (num, den) = (&self.num, &self.den);
        x.par_iter_mut().zip(&self.label).for_each(|(xi, k)| {
            let k = *k as usize;
            if den[k] > 0.0 {
                *xi += (num[k] / den[k]) as f32;
            }
        });
    }
}

/// y = (L_w + diag λ)·x, gathered per pixel in the order an edge scatter
/// would add the terms (up, left, own x, own y); rows in parallel.
fn apply(g: &GradientField, lambda: &[f32], x: &[f32], y: &mut [f32]) {
    let (w, h) = (g.width, g.height);
    y[..w * h].par_chunks_mut(w).enumerate().for_each(|(yy, row)| {
        for (xx, yi) in row.iter_mut().enumerate() {
            let i = yy * w + xx;
            let mut v = lambda[i].max(0.0) * x[i];
            if yy > 0 {
                v -= g.wy[i - w] * (x[i - w] - x[i]);
            }
            if xx > 0 {
                v -= g.wx[i - 1] * (x[i - 1] - x[i]);
            }
            if xx + 1 < w {
                v += g.wx[i] * (x[i] - x[i + 1]);
            }
            if yy + 1 < h {
                v += g.wy[i] * (x[i] - x[i + w]);
            }
            *yi = v;
        }
    });
}

/// b += λ·prior where both are usable; returns Σλ (f64, in the fixed tree of `dot`).
fn add_prior(b: &mut [f32], lambda: &[f32], prior: &[f32]) -> f64 {
    let n = b.len().min(lambda.len()).min(prior.len());
    if n <= RED_CHUNK {
        let mut s = 0.0f64;
        for ((bi, l), p) in b[..n].iter_mut().zip(&lambda[..n]).zip(&prior[..n]) {
            let l = if l.is_finite() && p.is_finite() { l.max(0.0) } else { 0.0 };
            if l > 0.0 {
                *bi += l * p;
                s += f64::from(l);
            }
        }
        return s;
    }
    let m = n / 2;
    let (bl, br) = b[..n].split_at_mut(m);
    let (l, r) =
        rayon::join(|| add_prior(bl, &lambda[..m], &prior[..m]), || add_prior(br, &lambda[m..n], &prior[m..n]));
    l + r
}

/// Chunk of the parallel reductions (fixed, so the sums do not depend on the thread count).
const RED_CHUNK: usize = 16384;

/// Σ a·b in f64, halved recursively by index (a fixed tree: the result does
/// not depend on how rayon schedules the halves).
fn dot(a: &[f32], b: &[f32]) -> f64 {
    let n = a.len().min(b.len());
    if n <= RED_CHUNK {
        return a[..n].iter().zip(&b[..n]).map(|(x, y)| f64::from(*x) * f64::from(*y)).sum();
    }
    let m = n / 2;
    let (l, r) = rayon::join(|| dot(&a[..m], &b[..m]), || dot(&a[m..n], &b[m..n]));
    l + r
}
