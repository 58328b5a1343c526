//! Full-resolution bilinear demosaic, bit-exact with polanalyser 3.0's
//! `demosaicing(raw, COLOR_PolarMono)` (two OpenCV Bayer bilinear passes).
//!
//! OpenCV's rule, read from its output and verified on random u8/u16 frames
//! and the real IMX250MZR frames (scripts/polar_compare.py): at an interior
//! pixel the missing angles are the mean of the 2 horizontal, 2 vertical or 4
//! diagonal neighbours, rounded half up in integers ((a+b+1)>>1,
//! (a+b+c+d+2)>>2); the first/last row and column copy the adjacent computed
//! row/column. `Rounding::Exact` keeps the unrounded mean instead.

use serde::{Deserialize, Serialize};

use super::kernel::{arr, fmax, pattern, simd_dispatch, Band, Px, RowOut, LANES};
use super::planes::Validity;

/// How neighbour means are rounded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Rounding {
    /// Integer round-half-up, like OpenCV (and so polanalyser).
    #[default]
    OpenCv,
    /// Exact float means (slightly more accurate, not bit-exact with OpenCV).
    Exact,
}

simd_dispatch! {
    /// Fills full-resolution output rows `band.y0..` from the mosaic `src` (w×h).
    /// `cells[a]` is the superpixel cell holding angle index a.
    fn bilinear_band<P: Px>(src: &[P], w: usize, h: usize, cells: [usize; 4], round: Rounding, v: &Validity, band: &mut Band<'_>) => band_generic
}

#[inline(always)]
fn band_generic<P: Px, const ISA: u8>(
    src: &[P],
    w: usize,
    h: usize,
    cells: [usize; 4],
    round: Rounding,
    v: &Validity,
    band: &mut Band<'_>,
) {
    if w < 4 || h < 4 {
        return;
    }
    for r in 0..band.rows(w) {
        let y = band.y0 + r;
        // Border rows replicate the adjacent interior row (OpenCV).
        let yc = y.clamp(1, h - 2);
        let (Some(u), Some(m), Some(d)) =
            (src.get((yc - 1) * w..yc * w), src.get(yc * w..(yc + 1) * w), src.get((yc + 1) * w..(yc + 2) * w))
        else {
            return;
        };
        // Kind index (0 C, 1 H, 2 V, 3 D) of each angle at even columns;
        // odd columns flip the horizontal bit.
        let p = (yc & 1) << 1;
        let kinds = cells.map(|c| (c ^ p) & 3);
        let mut out = band.row(r, w);
        let pat = Pat { main: pattern::<LANES, 1>(kinds), odd: pattern::<1, 1>(kinds), even: pattern::<1, 0>(kinds) };
        match round {
            Rounding::OpenCv => row::<P, true, ISA>(u, m, d, w, kinds, &pat, v, &mut out),
            Rounding::Exact => row::<P, false, ISA>(u, m, d, w, kinds, &pat, v, &mut out),
        }
    }
}

/// A row's (s1, s2) lane patterns for the main chunks and for tail pixels.
struct Pat {
    main: [[f32; LANES]; 4],
    odd: [[f32; 1]; 4],
    even: [[f32; 1]; 4],
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn row<P: Px, const CV: bool, const ISA: u8>(
    u: &[P],
    m: &[P],
    d: &[P],
    w: usize,
    kinds: [usize; 4],
    pat: &Pat,
    v: &Validity,
    out: &mut RowOut<'_>,
) {
    // Interior columns 1..w-1; chunks start at odd x, so lane j has column
    // parity (1 + j) & 1.
    let mut x = 1;
    while x + LANES < w {
        chunk::<P, LANES, 1, CV, ISA>(u, m, d, x, kinds, &pat.main, v, out);
        x += LANES;
    }
    // The rest: one more full chunk ending at w-2, overlapping the last one
    // (same lanes, same results), rather than a slow scalar tail. Its start
    // w-1-LANES is odd like every chunk start (w is even).
    if x < w - 1 && w > LANES + 1 {
        chunk::<P, LANES, 1, CV, ISA>(u, m, d, w - 1 - LANES, kinds, &pat.main, v, out);
        x = w - 1;
    }
    while x < w - 1 {
        if x & 1 == 1 {
            chunk::<P, 1, 1, CV, ISA>(u, m, d, x, kinds, &pat.odd, v, out);
        } else {
            chunk::<P, 1, 0, CV, ISA>(u, m, d, x, kinds, &pat.even, v, out);
        }
        x += 1;
    }
    out.copy_col(1, 0);
    out.copy_col(w - 2, w - 1);
}

/// Neighbour kinds [C, H, V, D] and the 3×3 peak of N pixels with OpenCV
/// rounding: floor of the rounded-up mean, exact in f32 for integer codes
/// (an integer-lane version measured 2.6× slower: the u32→f32 conversions
/// and widening cost more than the float rounding).
/// `u`, `m`, `d` are the rows above, at and below, from column x−1.
#[inline(always)]
fn kinds_opencv<P: Px, const N: usize>(u: &[P], m: &[P], d: &[P]) -> ([[f32; N]; 4], [f32; N]) {
    let ul: [f32; N] = arr!(N, |j| u[j].f());
    let uc: [f32; N] = arr!(N, |j| u[j + 1].f());
    let ur: [f32; N] = arr!(N, |j| u[j + 2].f());
    let ml: [f32; N] = arr!(N, |j| m[j].f());
    let mc: [f32; N] = arr!(N, |j| m[j + 1].f());
    let mr: [f32; N] = arr!(N, |j| m[j + 2].f());
    let dl: [f32; N] = arr!(N, |j| d[j].f());
    let dc: [f32; N] = arr!(N, |j| d[j + 1].f());
    let dr: [f32; N] = arr!(N, |j| d[j + 2].f());
    let h = arr!(N, |j| ((ml[j] + mr[j] + 1.0) * 0.5).floor());
    let v = arr!(N, |j| ((uc[j] + dc[j] + 1.0) * 0.5).floor());
    let dd = arr!(N, |j| ((ul[j] + ur[j] + dl[j] + dr[j] + 2.0) * 0.25).floor());
    let peak: [f32; N] = arr!(N, |j| {
        let a = fmax(fmax(ul[j], uc[j]), ur[j]);
        let b = fmax(fmax(ml[j], mc[j]), mr[j]);
        let c = fmax(fmax(dl[j], dc[j]), dr[j]);
        fmax(fmax(a, b), c)
    });
    ([mc, h, v, dd], peak)
}

/// Like `kinds_opencv`, with exact float means.
#[inline(always)]
fn kinds_exact<P: Px, const N: usize>(u: &[P], m: &[P], d: &[P]) -> ([[f32; N]; 4], [f32; N]) {
    let ul: [f32; N] = arr!(N, |j| u[j].f());
    let uc: [f32; N] = arr!(N, |j| u[j + 1].f());
    let ur: [f32; N] = arr!(N, |j| u[j + 2].f());
    let ml: [f32; N] = arr!(N, |j| m[j].f());
    let mc: [f32; N] = arr!(N, |j| m[j + 1].f());
    let mr: [f32; N] = arr!(N, |j| m[j + 2].f());
    let dl: [f32; N] = arr!(N, |j| d[j].f());
    let dc: [f32; N] = arr!(N, |j| d[j + 1].f());
    let dr: [f32; N] = arr!(N, |j| d[j + 2].f());
    let h = arr!(N, |j| (ml[j] + mr[j]) * 0.5);
    let v = arr!(N, |j| (uc[j] + dc[j]) * 0.5);
    let dd = arr!(N, |j| (ul[j] + ur[j] + dl[j] + dr[j]) * 0.25);
    let peak: [f32; N] = arr!(N, |j| {
        let a = fmax(fmax(ul[j], uc[j]), ur[j]);
        let b = fmax(fmax(ml[j], mc[j]), mr[j]);
        let c = fmax(fmax(dl[j], dc[j]), dr[j]);
        fmax(fmax(a, b), c)
    });
    ([mc, h, v, dd], peak)
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn chunk<P: Px, const N: usize, const PHASE: usize, const CV: bool, const ISA: u8>(
    u: &[P],
    m: &[P],
    d: &[P],
    x: usize,
    kinds: [usize; 4],
    pat: &[[f32; N]; 4],
    v: &Validity,
    out: &mut RowOut<'_>,
) {
    let u = &u[x - 1..x + N + 1];
    let m = &m[x - 1..x + N + 1];
    let d = &d[x - 1..x + N + 1];
    let (k, peak) = if CV { kinds_opencv::<P, N>(u, m, d) } else { kinds_exact::<P, N>(u, m, d) };
    out.put_kinds::<N, PHASE, ISA>(x, k, pat, kinds, &peak, v);
}
