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
    #[cfg(target_arch = "x86_64")]
    if ISA == super::kernel::ISA_AVX512 && round == Rounding::OpenCv && w >= avx512_u8::STEP + 2 {
        if let Some(src) = P::as_u8(src) {
            for r in 0..band.rows(w) {
                let yc = (band.y0 + r).clamp(1, h - 2);
                let (Some(u), Some(m), Some(d)) =
                    (src.get((yc - 1) * w..yc * w), src.get(yc * w..(yc + 1) * w), src.get((yc + 1) * w..(yc + 2) * w))
                else {
                    return;
                };
                let p = (yc & 1) << 1;
                let kinds = cells.map(|c| (c ^ p) & 3);
                let c = avx512_u8::RowConsts::new(kinds, v);
                let mut out = band.row(r, w);
                // SAFETY: ISA_AVX512 is only instantiated inside the AVX-512
                // F/BW/VL + FMA clone of `simd_dispatch`.
                unsafe { avx512_u8::row(u, m, d, w, &c, &mut out) };
            }
            return;
        }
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
/// (an integer-lane version on u32 lanes measured 2.6× slower: the u32→f32
/// conversions and widening cost more than the float rounding; Mono8 on
/// AVX-512 takes `avx512_u8` instead, u16 lanes, 32 pixels a step).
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

/// The Mono8 + OpenCV-rounding row kernel for AVX-512, 32 pixels a step.
///
/// The neighbour means are integer ops on u16 lanes (bytes widened once per
/// load): `vpavgw` is exactly OpenCV's (a+b+1)>>1, the diagonal mean is
/// (a+b+c+d+2)>>2, and s0·2 = C+H+V+D, s1, s2 (±(C−D) or ±(H−V) by the
/// row's lane pattern) and the 3×3 peak are exact small integers too. Only
/// those three values are converted to f32; the float products then follow
/// `products_s` operation for operation, so the output is bit-identical to
/// the generic AVX-512 clone (and the angle images to OpenCV).
///
/// Non-temporal stores (steps aligned to the planes, no read for ownership)
/// measured slower on one thread (5.8 vs 5.1 ms on the 2448×2048 frame) and
/// no faster on two, so the stores are plain.
#[cfg(target_arch = "x86_64")]
mod avx512_u8 {
    use std::arch::x86_64::*;

    use super::super::fastmath::PI_BELOW;
    use super::super::kernel::{coef, RowOut};
    use super::super::planes::{Validity, MASK_DARK, MASK_SATURATED};

    /// Pixels per step.
    pub(super) const STEP: usize = 32;

    /// Lane masks of a step starting at an odd column (lane j has column
    /// parity (1 + j) & 1): the (s1, s2) pattern and the lanes at odd columns.
    #[derive(Clone, Copy)]
    struct Lanes {
        sel1: u32,
        neg1: u32,
        sel2: u32,
        neg2: u32,
        odd: u32,
    }

    impl Lanes {
        fn new(kinds: [usize; 4]) -> Self {
            let mut l = Lanes { sel1: 0, neg1: 0, sel2: 0, neg2: 0, odd: 0 };
            let even = coef(kinds);
            let odd = coef(kinds.map(|k| k ^ 1));
            for j in 0..STEP {
                let parity = (1 + j) & 1;
                let c = if parity == 0 { even } else { odd };
                let bit = 1u32 << j;
                let set = |m: &mut u32, b: bool| {
                    if b {
                        *m |= bit;
                    }
                };
                set(&mut l.sel1, c[1] != 0.0);
                set(&mut l.neg1, c[0] + c[1] < 0.0);
                set(&mut l.sel2, c[3] != 0.0);
                set(&mut l.neg2, c[2] + c[3] < 0.0);
                set(&mut l.odd, parity == 1);
            }
            l
        }
    }

    /// Per-row constants.
    pub(super) struct RowConsts {
        /// `kinds` as in `band_generic`.
        kinds: [usize; 4],
        lanes: Lanes,
        /// A pixel is saturated when its peak code ≥ this (≡ peak ≥
        /// `v.saturated` for integer peaks in 0..=255).
        thr: u16,
        /// A pixel is dark when s0·2 = C+H+V+D (an integer in 0..=1020) is
        /// < this: intensity = (C+H+V+D)/4 < `v.dark` exactly (scalings by 4
        /// are exact in f32; NaN never, +inf always).
        dark: u16,
    }

    impl RowConsts {
        pub(super) fn new(kinds: [usize; 4], v: &Validity) -> Self {
            let s = v.saturated;
            let thr = if s.is_nan() || s > 255.0 {
                256
            } else if s <= 0.0 {
                0
            } else {
                s.ceil() as u16
            };
            let d4 = 4.0 * v.dark;
            let dark = if d4.is_nan() || d4 <= 0.0 {
                0
            } else if d4 > 1020.0 {
                1021
            } else {
                d4.ceil() as u16
            };
            RowConsts { kinds, lanes: Lanes::new(kinds), thr, dark }
        }
    }

    /// 32 bytes from `p`, widened to u16 lanes.
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,fma")]
    unsafe fn ld(p: *const u8) -> __m512i {
        // SAFETY: the caller guarantees 32 readable bytes at p.
        unsafe { _mm512_cvtepu8_epi16(_mm256_loadu_si256(p as *const __m256i)) }
    }

    /// Lanes 16·H.. of u16 (or i16 when `SIGNED`) lanes as f32.
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,fma")]
    fn half_f32<const H: i32, const SIGNED: bool>(v: __m512i) -> __m512 {
        let x = if H == 0 { _mm512_castsi512_si256(v) } else { _mm512_extracti64x4_epi64::<1>(v) };
        let x = if SIGNED { _mm512_cvtepi16_epi32(x) } else { _mm512_cvtepu16_epi32(x) };
        _mm512_cvtepi32_ps(x)
    }

    /// 16 floats to `p`.
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,fma")]
    unsafe fn st(p: *mut f32, v: __m512) {
        // SAFETY: the caller guarantees 16 writable floats at p.
        unsafe { _mm512_storeu_ps(p, v) }
    }

    /// Products of 16 pixels from s0·2, s1, s2 (f32), bit-identical to
    /// `products_s`. Returns (intensity, dop, aop).
    ///
    /// The AoP tail is `aop_from_ratio_fma` with its final ½ folded in: the
    /// polynomial's coefficients and the π/2, π offsets are halved (scaling
    /// by 2 is exact, so every intermediate is exactly half the original),
    /// and h = −r/2 < 0 → h + π becomes π − r/2 directly (for y < 0 the
    /// octant-reduced angle r is > 0, as then x ≠ 0 or |y| > |x|).
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,fma")]
    fn products16(sum: __m512, s1: __m512, s2: __m512) -> (__m512, __m512, __m512) {
        let half = _mm512_set1_ps(0.5);
        let tiny = _mm512_set1_ps(f32::MIN_POSITIVE);
        let s0 = _mm512_mul_ps(sum, half);
        // sqrt_arr
        let q = _mm512_fmadd_ps(s1, s1, _mm512_fmadd_ps(s2, s2, tiny));
        let y = _mm512_rsqrt14_ps(q);
        let hy = _mm512_mul_ps(q, y);
        let f = _mm512_fnmadd_ps(half, _mm512_mul_ps(hy, y), _mm512_set1_ps(1.5));
        let hyp = _mm512_mul_ps(hy, f);
        let ax = _mm512_abs_ps(s1);
        let ay = _mm512_abs_ps(s2);
        let mn = _mm512_min_ps(ax, ay);
        let mx = _mm512_max_ps(ax, ay);
        // recip
        let rv = _mm512_fmadd_ps(s0, mx, tiny);
        let rr = _mm512_rcp14_ps(rv);
        let r = _mm512_mul_ps(rr, _mm512_fnmadd_ps(rv, rr, _mm512_set1_ps(2.0)));
        let dop = _mm512_min_ps(_mm512_mul_ps(_mm512_mul_ps(hyp, mx), r), _mm512_set1_ps(1.0));
        let a = _mm512_mul_ps(_mm512_mul_ps(mn, s0), r);
        // ½·aop_from_ratio_fma::<true>(s2, s1, a), see above.
        let s = _mm512_mul_ps(a, a);
        let p = _mm512_set1_ps(0.5 * -0.011_721_2);
        let p = _mm512_fmadd_ps(p, s, _mm512_set1_ps(0.5 * 0.052_653_32));
        let p = _mm512_fmadd_ps(p, s, _mm512_set1_ps(0.5 * -0.116_432_87));
        let p = _mm512_fmadd_ps(p, s, _mm512_set1_ps(0.5 * 0.193_543_46));
        let p = _mm512_fmadd_ps(p, s, _mm512_set1_ps(0.5 * -0.332_623_47));
        let p = _mm512_fmadd_ps(p, s, _mm512_set1_ps(0.5 * 0.999_977_26));
        let r = _mm512_mul_ps(p, a);
        let zero = _mm512_setzero_ps();
        let pi = std::f32::consts::PI;
        let r = _mm512_mask_sub_ps(
            r,
            _mm512_cmp_ps_mask::<_CMP_GT_OQ>(ay, ax),
            _mm512_set1_ps(0.5 * std::f32::consts::FRAC_PI_2),
            r,
        );
        let r = _mm512_mask_sub_ps(r, _mm512_cmp_ps_mask::<_CMP_LT_OQ>(s1, zero), _mm512_set1_ps(0.5 * pi), r);
        let h = _mm512_mask_sub_ps(r, _mm512_cmp_ps_mask::<_CMP_LT_OQ>(s2, zero), _mm512_set1_ps(pi), r);
        let aop = _mm512_min_ps(h, _mm512_set1_ps(PI_BELOW));
        let int = _mm512_mul_ps(s0, half);
        (int, dop, aop)
    }

    /// Output rows as raw pointers (column 0), for the steps.
    struct Dst {
        int: *mut f32,
        dop: *mut f32,
        aop: *mut f32,
        mask: *mut u8,
        angles: Option<[*mut f32; 4]>,
    }

    /// One step: pixels x..x+32 of the row, x ≥ 1 odd.
    ///
    /// # Safety
    /// `u`, `m`, `d` have ≥ x+33 readable bytes and every plane of `o` has
    /// ≥ x+32 writable elements.
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,fma")]
    unsafe fn step(u: *const u8, m: *const u8, d: *const u8, x: usize, c: &RowConsts, o: &Dst) {
        let l = &c.lanes;
        // SAFETY: bounds as documented (checked by `row`).
        unsafe {
            let (ul, uc, ur) = (ld(u.add(x - 1)), ld(u.add(x)), ld(u.add(x + 1)));
            let (ml, mc, mr) = (ld(m.add(x - 1)), ld(m.add(x)), ld(m.add(x + 1)));
            let (dl, dc, dr) = (ld(d.add(x - 1)), ld(d.add(x)), ld(d.add(x + 1)));
            let hh = _mm512_avg_epu16(ml, mr);
            let vv = _mm512_avg_epu16(uc, dc);
            let dsum = _mm512_add_epi16(_mm512_add_epi16(ul, ur), _mm512_add_epi16(dl, dr));
            let dd = _mm512_srli_epi16::<2>(_mm512_add_epi16(dsum, _mm512_set1_epi16(2)));
            let sum = _mm512_add_epi16(_mm512_add_epi16(mc, hh), _mm512_add_epi16(vv, dd));
            let d1 = _mm512_sub_epi16(mc, dd);
            let d2 = _mm512_sub_epi16(hh, vv);
            let zi = _mm512_setzero_si512();
            let s1 = _mm512_mask_blend_epi16(l.sel1, d1, d2);
            let s1 = _mm512_mask_sub_epi16(s1, l.neg1, zi, s1);
            let s2 = _mm512_mask_blend_epi16(l.sel2, d1, d2);
            let s2 = _mm512_mask_sub_epi16(s2, l.neg2, zi, s2);
            let pu = _mm512_max_epu16(_mm512_max_epu16(ul, uc), ur);
            let pm = _mm512_max_epu16(_mm512_max_epu16(ml, mc), mr);
            let pd = _mm512_max_epu16(_mm512_max_epu16(dl, dc), dr);
            let peak = _mm512_max_epu16(_mm512_max_epu16(pu, pm), pd);
            let ksat = _mm512_cmpge_epu16_mask(peak, _mm512_set1_epi16(c.thr as i16));

            let kdark = _mm512_cmplt_epu16_mask(sum, _mm512_set1_epi16(c.dark as i16));
            let (i0, p0, a0) = products16(half_f32::<0, false>(sum), half_f32::<0, true>(s1), half_f32::<0, true>(s2));
            let (i1, p1, a1) = products16(half_f32::<1, false>(sum), half_f32::<1, true>(s1), half_f32::<1, true>(s2));
            st(o.int.add(x), i0);
            st(o.int.add(x + 16), i1);
            st(o.dop.add(x), p0);
            st(o.dop.add(x + 16), p1);
            st(o.aop.add(x), a0);
            st(o.aop.add(x + 16), a1);
            let mb = _mm256_or_si256(
                _mm256_maskz_mov_epi8(ksat, _mm256_set1_epi8(MASK_SATURATED as i8)),
                _mm256_maskz_mov_epi8(kdark, _mm256_set1_epi8(MASK_DARK as i8)),
            );
            _mm256_storeu_si256(o.mask.add(x) as *mut __m256i, mb);
            if let Some(planes) = o.angles {
                let k = [mc, hh, vv, dd];
                for (a, plane) in planes.into_iter().enumerate() {
                    let ka = c.kinds[a];
                    let ia = _mm512_mask_blend_epi16(l.odd, k[ka & 3], k[(ka ^ 1) & 3]);
                    st(plane.add(x), half_f32::<0, false>(ia));
                    st(plane.add(x + 16), half_f32::<1, false>(ia));
                }
            }
        }
    }

    /// Interior columns 1..w−1 of one output row from the rows above, at and
    /// below; then the border columns.
    ///
    /// # Safety
    /// Only call on a CPU with AVX-512 F/BW/VL and FMA.
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,fma")]
    pub(super) unsafe fn row(u: &[u8], m: &[u8], d: &[u8], w: usize, c: &RowConsts, out: &mut RowOut<'_>) {
        assert!(w >= STEP + 2 && w.is_multiple_of(2));
        assert!(u.len() >= w && m.len() >= w && d.len() >= w);
        assert!(out.int.len() >= w && out.dop.len() >= w && out.aop.len() >= w && out.mask.len() >= w);
        if let Some(a) = out.angles.as_ref() {
            assert!(a.iter().all(|p| p.len() >= w));
        }
        let o = Dst {
            int: out.int.as_mut_ptr(),
            dop: out.dop.as_mut_ptr(),
            aop: out.aop.as_mut_ptr(),
            mask: out.mask.as_mut_ptr(),
            angles: out.angles.as_mut().map(|a| a.each_mut().map(|p| p.as_mut_ptr())),
        };
        let (up, mp, dp) = (u.as_ptr(), m.as_ptr(), d.as_ptr());
        // SAFETY: every step has 1 ≤ x ≤ w−1−STEP, so it reads bytes
        // x−1..x+STEP+1 ≤ w and writes x..x+STEP ≤ w−1 (asserted lengths).
        unsafe {
            let mut x = 1;
            while x + STEP < w {
                step(up, mp, dp, x, c, &o);
                x += STEP;
            }
            // One overlapping step ending at w−2 (same results), its start
            // w−1−STEP odd like every other step's.
            if x < w - 1 {
                step(up, mp, dp, w - 1 - STEP, c, &o);
            }
        }
        out.copy_col(1, 0);
        out.copy_col(w - 2, w - 1);
    }
}
