//! Edge-aware Newton-polynomial demosaic, after Li, Zhao, Pan & Kong,
//! "Demosaicking DoFP images using Newton's polynomial interpolation and
//! polarization difference model", Opt. Express 27(2), 2019 — implemented
//! from the method's description, not from research code.
//!
//! Idea: interpolate a missing angle along a direction with a second-order
//! Newton polynomial whose curvature term is borrowed from the pixel's own
//! angle (the polarization-difference model: differences between angle images
//! are smoother than the images), and blend the directions by inverse
//! gradients so the interpolation runs along edges, not across them:
//!
//!   along a direction, neighbours X(−1), X(+1) of the wanted angle and the
//!   own-angle samples R(0), R(±2):
//!     E = (X(−1) + X(+1))/2 + (2R(0) − R(−2) − R(+2))/8
//!     g = |X(−1) − X(+1)| + |2R(0) − R(−2) − R(+2)|,   weight 1/(g + ε)²
//!
//! Step 1 fills the orthogonal angle (diagonal neighbours) from the two
//! diagonals. After it every angle is known on a checkerboard, so step 2
//! fills the two remaining angles from the horizontal and vertical
//! directions, using raw samples one way and step-1 estimates the other.
//! Borders use reflect-101 padding, which keeps the mosaic's parity.

use super::kernel::{arr, fmax, fmin, load, pattern, simd_dispatch, Band, Px, RowOut, LANES};
use super::planes::Validity;

/// Padding of the raw working plane (step 2 at the border needs step 1 one
/// pixel outside, which needs raw three pixels outside).
pub(crate) const PAD: usize = 3;

/// Reflect-101 index (…2 1 | 0 1 2 … n−1 | n−2 …), parity-preserving.
#[inline(always)]
fn reflect(i: isize, n: usize) -> usize {
    let n = n as isize;
    let mut i = i;
    if i < 0 {
        i = -i;
    }
    if i >= n {
        i = 2 * (n - 1) - i;
    }
    i.clamp(0, n - 1) as usize
}

/// Pass 0: raw → padded f32 plane, rows `y0..` of the padded plane.
pub(crate) fn pad_rows<P: Px>(src: &[P], w: usize, h: usize, y0: usize, dst: &mut [f32]) {
    let pw = w + 2 * PAD;
    for (r, drow) in dst.chunks_exact_mut(pw).enumerate() {
        let sy = reflect((y0 + r) as isize - PAD as isize, h);
        let Some(srow) = src.get(sy * w..(sy + 1) * w) else {
            return;
        };
        for (d, s) in drow[PAD..PAD + w].iter_mut().zip(srow) {
            *d = s.f();
        }
        for k in 0..PAD {
            drow[k] = srow[reflect(k as isize - PAD as isize, w)].f();
            drow[PAD + w + k] = srow[reflect((w + k) as isize, w)].f();
        }
    }
}

/// ε of the gradient weights, in code units of the format (1/64 of a Mono8 step).
#[inline(always)]
pub(crate) fn eps_for(max_code: f32) -> f32 {
    max_code / 255.0 / 64.0 + 1e-6
}

trait ClampCode {
    fn clamp_code(self, maxv: f32) -> f32;
}
impl ClampCode for f32 {
    #[inline(always)]
    fn clamp_code(self, maxv: f32) -> f32 {
        fmin(fmax(self, 0.0), maxv)
    }
}

#[inline(always)]
fn wgt(g: f32, eps: f32) -> f32 {
    let t = g + eps;
    1.0 / (t * t)
}

simd_dispatch! {
    /// Pass 1: the orthogonal-angle estimate O, on a plane padded by 1, rows `y0..`.
    fn orth_rows<>(pad: &[f32], w: usize, h: usize, eps: f32, y0: usize, dst: &mut [f32]) => orth_generic
}

#[inline(always)]
fn orth_generic<const ISA: u8>(pad: &[f32], w: usize, h: usize, eps: f32, y0: usize, dst: &mut [f32]) {
    let pw = w + 2 * PAD;
    let ow = w + 2;
    let _ = h;
    for (r, orow) in dst.chunks_exact_mut(ow).enumerate() {
        // O row oy is image row oy−1, i.e. padded row oy+2 (= y + PAD).
        let c = y0 + r + 2;
        let rows: [&[f32]; 5] = std::array::from_fn(|k| pad.get((c + k - 2) * pw..(c + k - 1) * pw).unwrap_or(&[]));
        if rows.iter().any(|r| r.len() != pw) {
            return;
        }
        let mut x = 0;
        while x + LANES <= ow {
            orth_chunk::<LANES, ISA>(&rows, x, eps, orow);
            x += LANES;
        }
        if x < ow && ow >= LANES {
            orth_chunk::<LANES, ISA>(&rows, ow - LANES, eps, orow);
            x = ow;
        }
        while x < ow {
            orth_chunk::<1, ISA>(&rows, x, eps, orow);
            x += 1;
        }
    }
}

/// O at padded-by-1 columns x..x+N (padded raw column x+2 is the centre).
#[inline(always)]
fn orth_chunk<const N: usize, const ISA: u8>(rows: &[&[f32]; 5], x: usize, eps: f32, out: &mut [f32]) {
    let at = |k: usize, dx: usize| -> [f32; N] { load::<N>(rows[k], x + dx) };
    let c = at(2, 2);
    let (m2m2, m1m1, p1p1, p2p2) = (at(0, 0), at(1, 1), at(3, 3), at(4, 4));
    let (m2p2, m1p1, p1m1, p2m2) = (at(0, 4), at(1, 3), at(3, 1), at(4, 0));
    let o: [f32; N] = arr!(N, |j| {
        let l1 = 2.0 * c[j] - m2m2[j] - p2p2[j];
        let l2 = 2.0 * c[j] - m2p2[j] - p2m2[j];
        let e1 = (m1m1[j] + p1p1[j]) * 0.5 + l1 * 0.125;
        let e2 = (m1p1[j] + p1m1[j]) * 0.5 + l2 * 0.125;
        let w1 = wgt((m1m1[j] - p1p1[j]).abs() + l1.abs(), eps);
        let w2 = wgt((m1p1[j] - p1m1[j]).abs() + l2.abs(), eps);
        (w1 * e1 + w2 * e2) / (w1 + w2)
    });
    out[x..x + N].copy_from_slice(&o);
}

simd_dispatch! {
    /// Pass 2: full-resolution products (and angles) for output rows `band.y0..`.
    #[allow(clippy::too_many_arguments)]
    fn newton_band<>(pad: &[f32], orth: &[f32], w: usize, cells: [usize; 4], eps: f32, maxv: f32, v: &Validity, band: &mut Band<'_>) => newton_generic
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn newton_generic<const ISA: u8>(
    pad: &[f32],
    orth: &[f32],
    w: usize,
    cells: [usize; 4],
    eps: f32,
    maxv: f32,
    v: &Validity,
    band: &mut Band<'_>,
) {
    let pw = w + 2 * PAD;
    let ow = w + 2;
    for r in 0..band.rows(w) {
        let y = band.y0 + r;
        let pc = y + PAD;
        let rr: [&[f32]; 5] = std::array::from_fn(|k| pad.get((pc + k - 2) * pw..(pc + k - 1) * pw).unwrap_or(&[]));
        let oc = y + 1;
        let or: [&[f32]; 3] = std::array::from_fn(|k| orth.get((oc + k - 1) * ow..(oc + k) * ow).unwrap_or(&[]));
        if rr.iter().any(|s| s.len() != pw) || or.iter().any(|s| s.len() != ow) {
            return;
        }
        let p = (y & 1) << 1;
        let kinds = cells.map(|c| (c ^ p) & 3);
        let mut out = band.row(r, w);
        let (pm, pe, po) = (pattern::<LANES, 0>(kinds), pattern::<1, 0>(kinds), pattern::<1, 1>(kinds));
        let mut x = 0;
        while x + LANES <= w {
            newton_chunk::<LANES, 0, ISA>(&rr, &or, x, kinds, &pm, eps, maxv, v, &mut out);
            x += LANES;
        }
        // One overlapping full chunk instead of a scalar tail; w − LANES is
        // even like every chunk start.
        if x < w && w >= LANES {
            newton_chunk::<LANES, 0, ISA>(&rr, &or, w - LANES, kinds, &pm, eps, maxv, v, &mut out);
            x = w;
        }
        while x < w {
            if x & 1 == 0 {
                newton_chunk::<1, 0, ISA>(&rr, &or, x, kinds, &pe, eps, maxv, v, &mut out);
            } else {
                newton_chunk::<1, 1, ISA>(&rr, &or, x, kinds, &po, eps, maxv, v, &mut out);
            }
            x += 1;
        }
    }
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn newton_chunk<const N: usize, const PHASE: usize, const ISA: u8>(
    rr: &[&[f32]; 5],
    or: &[&[f32]; 3],
    x: usize,
    kinds: [usize; 4],
    pat: &[[f32; N]; 4],
    eps: f32,
    maxv: f32,
    v: &Validity,
    out: &mut RowOut<'_>,
) {
    // Raw centre is padded column x+PAD; O centre is column x+1.
    let r = |k: usize, dx: usize| -> [f32; N] { load::<N>(rr[k], x + PAD - 2 + dx) };
    let o = |k: usize, dx: usize| -> [f32; N] { load::<N>(or[k], x + dx) };
    // Column offsets below are +2 (raw) and +1 (O) from the centre.
    let c = r(2, 2);
    let (rl2, rl1, rr1, rr2) = (r(2, 0), r(2, 1), r(2, 3), r(2, 4));
    let (ru2, ru1, rd1, rd2) = (r(0, 2), r(1, 2), r(3, 2), r(4, 2));
    let oc = o(1, 1);
    let (ol, orr, ou, od) = (o(1, 0), o(1, 2), o(0, 1), o(2, 1));
    let mut hh = [0.0f32; N];
    let mut vv = [0.0f32; N];
    let mut dd = [0.0f32; N];
    let mut peak = [0.0f32; N];
    for j in 0..N {
        let lh = 2.0 * c[j] - rl2[j] - rr2[j];
        let lv = 2.0 * c[j] - ru2[j] - rd2[j];
        let wh = wgt((rl1[j] - rr1[j]).abs() + lh.abs(), eps);
        let wv = wgt((ru1[j] - rd1[j]).abs() + lv.abs(), eps);
        let nh_r = (rl1[j] + rr1[j]) * 0.5 + lh * 0.125;
        let nv_r = (ru1[j] + rd1[j]) * 0.5 + lv * 0.125;
        let nh_o = (ol[j] + orr[j]) * 0.5 + lh * 0.125;
        let nv_o = (ou[j] + od[j]) * 0.5 + lv * 0.125;
        let inv = 1.0 / (wh + wv);
        hh[j] = ((wh * nh_r + wv * nv_o) * inv).clamp_code(maxv);
        vv[j] = ((wh * nh_o + wv * nv_r) * inv).clamp_code(maxv);
        dd[j] = oc[j].clamp_code(maxv);
        peak[j] = fmax(fmax(fmax(c[j], rl1[j]), fmax(rr1[j], ru1[j])), rd1[j]);
    }
    let k = [c, hh, vv, dd];
    out.put_kinds::<N, PHASE, ISA>(x, k, pat, kinds, &peak, v);
}
