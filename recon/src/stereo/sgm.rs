//! Semi-global matching (Hirschmüller 2008): path costs along 4 or 8
//! directions summed into u16 volumes, then winner-take-all with sub-pixel
//! refinement, uniqueness ratio and the left–right check.
//!
//! The paths run in two scans that are independent of each other: a forward
//! scan (rows top-down, columns left to right: →, ↓, ↘, ↙) and a backward
//! scan (↑, ←, ↖, ↗). Each writes its own sum volume, so the two scans run on
//! the two cores without sharing memory.

use rayon::prelude::*;

use super::Subpixel;

/// Pad value around each path-cost vector (≥ any real path cost + P1, and
/// small enough that adding P1 cannot overflow).
const BIG: u16 = 0x3fff;

/// Most disparities per pixel (the WTA's stack scratch).
pub(crate) const MAX_D: usize = 1024;

/// Scratch of one scan: previous / current rows of the three row-to-row
/// paths (vertical and two diagonals), their minima, and the in-row path.
#[derive(Debug, Clone)]
pub(crate) struct ScanBufs {
    prev: Vec<u16>,
    cur: Vec<u16>,
    prev_min: Vec<u16>,
    cur_min: Vec<u16>,
    h_a: Vec<u16>,
    h_b: Vec<u16>,
}

impl ScanBufs {
    pub(crate) fn new(w_cap: usize, d_cap: usize) -> ScanBufs {
        let dp = d_cap + 2;
        ScanBufs {
            prev: vec![BIG; 3 * w_cap * dp],
            cur: vec![BIG; 3 * w_cap * dp],
            prev_min: vec![0; 3 * w_cap],
            cur_min: vec![0; 3 * w_cap],
            h_a: vec![BIG; dp],
            h_b: vec![BIG; dp],
        }
    }
}

/// What both scans read.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ScanInput<'a> {
    /// `h × w × d` census costs (`d` a multiple of 16: whole AVX2 vectors).
    pub cost: &'a [u8],
    /// The rectified left window quantised to 0..=255 over its range (`w × h`).
    pub img8: &'a [u8],
    pub w: usize,
    pub h: usize,
    pub d: usize,
    pub p1: u16,
    /// P2 by |ΔI| (quantised): a table, not a division per pixel and path.
    pub p2_lut: &'a [u16; 256],
    pub eight: bool,
}

impl ScanInput<'_> {
    #[inline(always)]
    fn intensity(&self, x: usize, y: usize) -> u8 {
        self.img8[y * self.w + x]
    }

    #[inline(always)]
    fn p2_at(&self, here: u8, there: u8) -> u16 {
        self.p2_lut[here.abs_diff(there) as usize]
    }
}

/// One path step: L(p, d) = C(p, d) + min(L(p−r, d), L(p−r, d±1) + P1,
/// min L(p−r) + P2) − min L(p−r), written into `out[1..=d]` and added to
/// (or, for the scan's first path, stored in) `acc`. Branch-free over
/// contiguous u16 so that it vectorises.
/// Works on 16-lane chunks copied into local arrays: the row buffers are
/// swapped references, and once inlined LLVM cannot prove `out` and `prev`
/// apart, so a plain loop over the slices stays scalar. Loading a chunk
/// whole, computing, then storing it is correct for any overlap and
/// vectorises.
#[inline(always)]
fn step<const INIT: bool>(
    cost: &[u8],
    prev: &[u16],
    prev_min: u16,
    p1: u16,
    p2: u16,
    out: &mut [u16],
    acc: &mut [u16],
) -> u16 {
    let d = cost.len();
    let floor = prev_min + p2;
    let mut mv = [u16::MAX; 16];
    for o in (0..d).step_by(16) {
        let (mut l, mut m, mut h, mut a) = ([0u16; 16], [0u16; 16], [0u16; 16], [0u16; 16]);
        let mut c = [0u8; 16];
        l.copy_from_slice(&prev[o..o + 16]);
        m.copy_from_slice(&prev[o + 1..o + 17]);
        h.copy_from_slice(&prev[o + 2..o + 18]);
        c.copy_from_slice(&cost[o..o + 16]);
        a.copy_from_slice(&acc[o..o + 16]);
        let mut v = [0u16; 16];
        for k in 0..16 {
            let best = m[k].min(l[k] + p1).min(h[k] + p1).min(floor);
            v[k] = best - prev_min + c[k] as u16;
            mv[k] = mv[k].min(v[k]);
            a[k] = if INIT { v[k] } else { a[k].wrapping_add(v[k]) };
        }
        out[o + 1..o + 17].copy_from_slice(&v);
        acc[o..o + 16].copy_from_slice(&a);
    }
    mv.iter().copied().min().unwrap_or(u16::MAX)
}

/// A path's first pixel: L = C.
#[inline(always)]
fn start<const INIT: bool>(cost: &[u8], out: &mut [u16], acc: &mut [u16]) -> u16 {
    let d = cost.len();
    let out = &mut out[1..d + 1];
    let acc = &mut acc[..d];
    let mut m = u16::MAX;
    for k in 0..d {
        let v = cost[k] as u16;
        out[k] = v;
        if INIT {
            acc[k] = v;
        } else {
            acc[k] += v;
        }
        m = m.min(v);
    }
    m
}

/// One scan (forward or backward) into `acc` (`h × w × d`).
pub(crate) fn scan(inp: &ScanInput, forward: bool, bufs: &mut ScanBufs, acc: &mut [u16]) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above).
        return unsafe { scan_avx2(inp, forward, bufs, acc) };
    }
    scan_body(inp, forward, bufs, acc);
}

/// The x86-64 baseline (SSE2) has no unsigned 16-bit min; AVX2 has it, 16 lanes wide.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt")]
unsafe fn scan_avx2(inp: &ScanInput, forward: bool, bufs: &mut ScanBufs, acc: &mut [u16]) {
    scan_body(inp, forward, bufs, acc);
}

#[inline(always)]
fn scan_body(inp: &ScanInput, forward: bool, bufs: &mut ScanBufs, acc: &mut [u16]) {
    let (w, h, d) = (inp.w, inp.h, inp.d);
    let dp = d + 2;
    let slots = if inp.eight { 3 } else { 1 };
    let n = slots * w * dp;
    let (mut prev, mut cur) = (&mut bufs.prev[..n], &mut bufs.cur[..n]);
    prev.fill(BIG);
    cur.fill(BIG);
    let (mut prev_min, mut cur_min) = (&mut bufs.prev_min[..slots * w], &mut bufs.cur_min[..slots * w]);
    let (mut h_prev, mut h_cur) = (&mut bufs.h_a[..dp], &mut bufs.h_b[..dp]);
    h_prev.fill(BIG);
    h_cur.fill(BIG);
    let (p1, sx) = (inp.p1, if forward { 1isize } else { -1 });
    for step_y in 0..h {
        let y = if forward { step_y } else { h - 1 - step_y };
        let py = if forward { y.wrapping_sub(1) } else { y + 1 };
        let mut h_min = 0u16;
        for step_x in 0..w {
            let x = if forward { step_x } else { w - 1 - step_x };
            let px = y * w + x;
            let cost = &inp.cost[px * d..px * d + d];
            let a = &mut acc[px * d..px * d + d];
            let here = inp.intensity(x, y);
            // In-row path (→ or ←): the scan's first path stores into acc.
            h_min = if step_x == 0 {
                start::<true>(cost, h_cur, a)
            } else {
                let xp = (x as isize - sx) as usize;
                let p2 = inp.p2_at(here, inp.intensity(xp, y));
                step::<true>(cost, h_prev, h_min, p1, p2, h_cur, a)
            };
            std::mem::swap(&mut h_prev, &mut h_cur);
            // Row-to-row paths: ↓/↑ from (x, py), diagonals from (x ∓ 1, py).
            for slot in 0..slots {
                let xs = match slot {
                    0 => x as isize,
                    1 => x as isize - sx,
                    _ => x as isize + sx,
                };
                let o = slot * w * dp + x * dp;
                let out = &mut cur[o..o + dp];
                let m = if step_y == 0 || xs < 0 || xs >= w as isize {
                    start::<false>(cost, out, a)
                } else {
                    let xs = xs as usize;
                    let po = slot * w * dp + xs * dp;
                    let p2 = inp.p2_at(here, inp.intensity(xs, py));
                    step::<false>(cost, &prev[po..po + dp], prev_min[slot * w + xs], p1, p2, out, a)
                };
                cur_min[slot * w + x] = m;
            }
        }
        std::mem::swap(&mut prev, &mut cur);
        std::mem::swap(&mut prev_min, &mut cur_min);
    }
}

/// What the winner-take-all reads.
#[derive(Debug, Clone, Copy)]
pub(crate) struct WtaInput<'a> {
    pub fwd: &'a [u16],
    pub bwd: &'a [u16],
    pub left_valid: &'a [u8],
    pub right_valid: &'a [u8],
    pub w: usize,
    pub wr: usize,
    pub h: usize,
    /// Real disparities, and the volume's per-pixel stride (padded to 16).
    pub d: usize,
    pub stride: usize,
    pub min_px: u32,
    pub uniqueness_percent: u32,
    pub lr_max_diff: u32,
    pub subpixel: Subpixel,
    /// Raw costs (`h × w × stride`) and the radius of the box over which
    /// they are summed for the sub-pixel fit (0: fit the aggregated costs).
    pub cost: &'a [u8],
    pub refine_radius: usize,
}

/// Raw costs at disparity indices kb − 1, kb, kb + 1 summed over the
/// refinement box (clipped at the window border), from the row's vertical
/// sums `col` (`w × stride`). Only for pixels that won.
#[inline(always)]
fn box_cost3(inp: &WtaInput, col: &[u16], i: usize, kb: usize) -> (f32, f32, f32) {
    let r = inp.refine_radius;
    let (x0, x1) = (i.saturating_sub(r), (i + r).min(inp.w - 1));
    let st = inp.stride;
    let (mut a, mut b, mut c) = (0u32, 0u32, 0u32);
    let o = x0 * st + kb - 1;
    if let Some(run) = col.get(o..o + (x1 - x0) * st + 3) {
        for q in run.chunks(st) {
            if let [qa, qb, qc, ..] = *q {
                a += qa as u32;
                b += qb as u32;
                c += qc as u32;
            }
        }
    }
    (a as f32, b as f32, c as f32)
}

/// The first k with `v[k] == x` (0 if none): whole 16-lane chunks are tested
/// with a vectorised any() before the scalar search inside the hit.
#[inline(always)]
fn first_index_of(v: &[u16], x: u16) -> usize {
    let mut chunks = v.chunks_exact(16);
    let mut base = 0;
    for c in chunks.by_ref() {
        if c.iter().fold(false, |a, &e| a | (e == x)) {
            return base + c.iter().position(|&e| e == x).unwrap_or(0);
        }
        base += 16;
    }
    chunks.remainder().iter().position(|&e| e == x).map_or(0, |p| base + p)
}

/// Row bands of the WTA (a few per core): each slides its own vertical sum
/// of the raw costs for the sub-pixel box.
pub(crate) const WTA_BANDS: usize = 8;

/// Left disparity (NaN = hole) of every window pixel, after uniqueness and
/// left–right checks. `kbest` and `right_best` are per-row scratch
/// (`h × w`, `h × wr`); `colsum` holds `WTA_BANDS × w × stride`.
pub(crate) fn wta(inp: &WtaInput, disp: &mut [f32], kbest: &mut [u16], right_best: &mut [u32], colsum: &mut [u16]) {
    let (w, wr, h) = (inp.w, inp.wr, inp.h);
    let band_rows = h.div_ceil(WTA_BANDS.min(h));
    disp[..w * h]
        .par_chunks_mut(band_rows * w)
        .zip(kbest[..w * h].par_chunks_mut(band_rows * w))
        .zip(right_best[..wr * h].par_chunks_mut(band_rows * wr))
        .zip(colsum.par_chunks_mut(w * inp.stride))
        .enumerate()
        .for_each(|(b, (((dband, kband), rband), col))| {
            wta_band(inp, b * band_rows, dband, kband, rband, &mut col[..w * inp.stride])
        });
}

fn wta_band(inp: &WtaInput, y0: usize, dband: &mut [f32], kband: &mut [u16], rband: &mut [u32], col: &mut [u16]) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above).
        return unsafe { wta_band_avx2(inp, y0, dband, kband, rband, col) };
    }
    wta_band_body(inp, y0, dband, kband, rband, col);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt")]
unsafe fn wta_band_avx2(
    inp: &WtaInput,
    y0: usize,
    dband: &mut [f32],
    kband: &mut [u16],
    rband: &mut [u32],
    col: &mut [u16],
) {
    wta_band_body(inp, y0, dband, kband, rband, col);
}

/// Rows `y0..` of the band; `col` is kept at the raw costs summed over rows
/// y − r ..= y + r (clipped) for the row y being decided.
#[inline(always)]
fn wta_band_body(inp: &WtaInput, y0: usize, dband: &mut [f32], kband: &mut [u16], rband: &mut [u32], col: &mut [u16]) {
    let (w, wr, h, r) = (inp.w, inp.wr, inp.h, inp.refine_radius);
    let n = w * inp.stride;
    let row = |y: usize| &inp.cost[y * n..(y + 1) * n];
    // Raw costs ≤ 48, at most 33 rows: u16 holds the sums.
    let slide = |col: &mut [u16], y: usize, add: bool| {
        for (c, &x) in col.iter_mut().zip(row(y)) {
            *c = if add { c.wrapping_add(x as u16) } else { c.wrapping_sub(x as u16) };
        }
    };
    if r > 0 {
        col.fill(0);
        for y in y0.saturating_sub(r)..(y0 + r + 1).min(h) {
            slide(col, y, true);
        }
    }
    for (dy, ((drow, krow), rrow)) in dband.chunks_mut(w).zip(kband.chunks_mut(w)).zip(rband.chunks_mut(wr)).enumerate()
    {
        let y = y0 + dy;
        wta_row_body(inp, y, drow, krow, rrow, col);
        if r > 0 {
            if y + r + 1 < h {
                slide(col, y + r + 1, true);
            }
            if y >= r {
                slide(col, y - r, false);
            }
        }
    }
}

#[inline(always)]
fn wta_row_body(inp: &WtaInput, y: usize, drow: &mut [f32], krow: &mut [u16], rrow: &mut [u32], col: &[u16]) {
    let (w, wr, d) = (inp.w, inp.wr, inp.d);
    // The right row is kept mirrored (`rrow[wr − 1 − j]` for right column j)
    // so that each left pixel's run of right columns is ascending in k and
    // the running minimum vectorises.
    rrow.fill(u32::MAX);
    // Aggregated costs fit in u16: each of ≤ 8 paths is ≤ 48 + P2 ≤ 2048.
    let mut sums = [0u16; MAX_D];
    for i in 0..w {
        let o = (y * w + i) * inp.stride;
        let (f, b) = (&inp.fwd[o..o + d], &inp.bwd[o..o + d]);
        let sums = &mut sums[..d];
        for k in 0..d {
            sums[k] = f[k].wrapping_add(b[k]);
        }
        let best = sums.iter().fold(u16::MAX, |a, &c| a.min(c));
        let kb = first_index_of(sums, best);
        let best = best as u32;
        // The right image's winner among the left pixels that see it
        // (right column i + d − 1 − k, mirrored: wr − d − i + k).
        let rs = &mut rrow[wr - d - i..wr - i];
        for k in 0..d {
            let packed = ((sums[k] as u32) << 16) | k as u32;
            rs[k] = rs[k].min(packed);
        }
        let base = i + d - 1;
        krow[i] = kb as u16;
        let below = sums[..kb.saturating_sub(1)].iter().fold(u16::MAX, |a, &c| a.min(c));
        let above = sums.get(kb + 2..).map_or(u16::MAX, |s| s.iter().fold(u16::MAX, |a, &c| a.min(c)));
        // u32::MAX where there is no other candidate (as before: always unique).
        let second = if kb <= 1 && kb + 2 >= d { u32::MAX } else { below.min(above) as u32 };
        let unique = second as u64 * 100 > best as u64 * (100 + inp.uniqueness_percent) as u64;
        let inside = kb > 0 && kb + 1 < d;
        let ok = inp.left_valid[y * w + i] != 0 && inp.right_valid[y * wr + base - kb] != 0;
        drow[i] = if unique && inside && ok {
            let (cm, c0, cp) = if inp.refine_radius > 0 {
                box_cost3(inp, col, i, kb)
            } else {
                ((f[kb - 1] + b[kb - 1]) as f32, best as f32, (f[kb + 1] + b[kb + 1]) as f32)
            };
            let off = match inp.subpixel {
                Subpixel::Equiangular => {
                    let den = cm.max(cp) - c0;
                    if den > 0.0 {
                        0.5 * (cm - cp) / den
                    } else {
                        0.0
                    }
                }
                Subpixel::Parabola => {
                    let den = cm + cp - 2.0 * c0;
                    if den > 0.0 {
                        0.5 * (cm - cp) / den
                    } else {
                        0.0
                    }
                }
            };
            (inp.min_px as usize + kb) as f32 + off.clamp(-0.5, 0.5)
        } else {
            f32::NAN
        };
    }
    // Left–right: the right pixel's own winner must point back here.
    for i in 0..w {
        if drow[i].is_nan() {
            continue;
        }
        let kb = krow[i] as i64;
        let kr = (rrow[wr - d - i + kb as usize] & 0xffff) as i64;
        if (kb - kr).unsigned_abs() > inp.lr_max_diff as u64 {
            drow[i] = f32::NAN;
        }
    }
}
