//! DCT-II Poisson solver with Neumann boundaries: the 5-point Laplacian on
//! a w×h grid with mirrored borders has the DCT-II basis as eigenvectors and
//! eigenvalues (2 − 2cos πk/w) + (2 − 2cos πl/h), so (−L + λ)x = b is two
//! transforms and a division. Rows run in parallel bands, two rows per
//! complex FFT (`pairdct`), each band with its own preallocated scratch (no
//! allocation per solve).

use rayon::prelude::*;
use rustfft::num_complex::Complex32;

use super::pairdct::PairDct;
use super::GradientField;
use crate::{check_len, ReconError};

/// Preallocated DCT Poisson solver for one grid size.
pub struct DctPoisson {
    width: usize,
    height: usize,
    row: PairDct,
    col: PairDct,
    /// Eigenvalues in the transposed layout (k·h + l).
    eig: Vec<f32>,
    t: Vec<f32>,
    scratch: Vec<Complex32>,
    scratch_len: usize,
}

impl std::fmt::Debug for DctPoisson {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DctPoisson").field("width", &self.width).field("height", &self.height).finish()
    }
}

impl DctPoisson {
    pub fn new(width: usize, height: usize) -> Result<Self, ReconError> {
        if width < 2 || height < 2 {
            return Err(ReconError::RoiTooSmall { width, height, min: 2 });
        }
        let (row, col) = (PairDct::new(width), PairDct::new(height));
        let mut eig = vec![0.0; width * height];
        for k in 0..width {
            let ek = 2.0 - 2.0 * (std::f64::consts::PI * k as f64 / width as f64).cos();
            for l in 0..height {
                let el = 2.0 - 2.0 * (std::f64::consts::PI * l as f64 / height as f64).cos();
                eig[k * height + l] = (ek + el) as f32;
            }
        }
        let scratch_len = row.scratch_len().max(col.scratch_len()).max(1);
        Ok(DctPoisson {
            width,
            height,
            row,
            col,
            eig,
            t: vec![0.0; width * height],
            scratch: vec![Complex32::new(0.0, 0.0); scratch_len * BANDS],
            scratch_len,
        })
    }

    pub fn width(&self) -> usize {
        self.width
    }
    pub fn height(&self) -> usize {
        self.height
    }

    /// Solves (−L_N + λ)x = b in place (`b` becomes x). With λ = 0 the
    /// constant mode is set to 0 (x has zero mean).
    pub fn solve_in_place(&mut self, b: &mut [f32], lambda: f32) -> Result<(), ReconError> {
        let (w, h) = (self.width, self.height);
        check_len("rhs", w * h, b.len())?;
        let (sl, bands) = (self.scratch_len, BANDS);
        // Even rows per band, so that only the last band may hold a row alone.
        let rows_w = h.div_ceil(bands).next_multiple_of(2).max(2);
        let rows_h = w.div_ceil(bands).next_multiple_of(2).max(2);
        let row = &self.row;
        let col = &self.col;
        b.par_chunks_mut(rows_w * w).zip(self.scratch.par_chunks_mut(sl)).for_each(|(blk, sc)| {
            row.dct2_rows(blk, sc);
        });
        // Columns: DCT-II, the eigenvalue division and DCT-III in one pass, on
        // blocks of GATHER columns gathered (transposed) into `t` just before,
        // while they are in cache: no separate transpose pass over the plane.
        // DCT-III ∘ DCT-II = N/2 per dimension (rustdct's convention, kept by pairdct).
        let norm = 4.0 / (w as f32 * h as f32);
        let src: &[f32] = b;
        self.t
            .par_chunks_mut(rows_h * h)
            .zip(self.eig.par_chunks(rows_h * h))
            .zip(self.scratch.par_chunks_mut(sl))
            .enumerate()
            .for_each(|(band, ((blk, eb), sc))| {
                for (k, (sub, se)) in blk.chunks_mut(GATHER * h).zip(eb.chunks(GATHER * h)).enumerate() {
                    gather_transposed(src, w, band * rows_h + k * GATHER, sub, h);
                    col.filter_rows(sub, se, lambda, norm, sc);
                }
            });
        // Rows again: each block of GATHER rows gathered back from `t`, then DCT-III.
        let t: &[f32] = &self.t;
        b.par_chunks_mut(rows_w * w).zip(self.scratch.par_chunks_mut(sl)).enumerate().for_each(|(band, (blk, sc))| {
            for (k, sub) in blk.chunks_mut(GATHER * w).enumerate() {
                gather_transposed(t, h, band * rows_w + k * GATHER, sub, w);
                row.dct3_rows(sub, sc);
            }
        });
        Ok(())
    }

    /// The plain Neumann Poisson integration of an edge-gradient field
    /// (weights ignored): zero-mean ℓ into `out`.
    pub fn integrate_into(&mut self, g: &GradientField, out: &mut [f32]) -> Result<(), ReconError> {
        check_len("gradients", self.width * self.height, g.gx.len())?;
        divergence_rhs(g, None, out)?;
        self.solve_in_place(out, 0.0)
    }
}

/// b = −div(w·g) over the edges (the Neumann normal equations' right side);
/// `weighted` = None uses weight 1 on every interior edge.
pub fn divergence_rhs(g: &GradientField, weighted: Option<()>, b: &mut [f32]) -> Result<(), ReconError> {
    let (w, h) = (g.width, g.height);
    check_len("rhs", w * h, b.len())?;
    let fx = |i: usize| if weighted.is_some() { g.wx[i] * g.gx[i] } else { g.gx[i] };
    let fy = |i: usize| if weighted.is_some() { g.wy[i] * g.gy[i] } else { g.gy[i] };
    // Gathered per pixel in the order the edge scatter would add them (up,
    // left, own x, own y): the same sums, rows in parallel.
    b.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, bi) in row.iter_mut().enumerate() {
            let i = y * w + x;
            let mut v = 0.0f32;
            if y > 0 {
                v += fy(i - w);
            }
            if x > 0 {
                v += fx(i - 1);
            }
            if x + 1 < w {
                v -= fx(i);
            }
            if y + 1 < h {
                v -= fy(i);
            }
            *bi = v;
        }
    });
    Ok(())
}

/// Parallel bands of each pass: fixed (not the pool's thread count), so a
/// solve's bits do not depend on the machine, and several per thread, so
/// that work stealing evens out a thread held up elsewhere (with one band
/// per thread, each pass waited for the slower half).
const BANDS: usize = 8;

/// Rows per gathered block of the column pass and the last row pass: even
/// (the rows are paired as in whole bands, so the output does not change),
/// and a block of columns (16 × 4 B) is one cache line of each source row.
const GATHER: usize = 16;

/// `dst` (row length `dst_w`) gets columns `col0..` of `src` (row length
/// `src_w`, `dst_w` rows) as its rows: a transpose of one block.
fn gather_transposed(src: &[f32], src_w: usize, col0: usize, dst: &mut [f32], dst_w: usize) {
    let cols = dst.len() / dst_w;
    for (y, srow) in src.chunks_exact(src_w).take(dst_w).enumerate() {
        for (dx, v) in srow[col0..col0 + cols].iter().enumerate() {
            dst[dx * dst_w + y] = *v;
        }
    }
}
