//! Pieces shared by the demosaic kernels: the input sample trait, the
//! per-pixel Stokes products, and the band of output rows one thread fills.
//!
//! Kernels work on fixed-size chunks (`[f32; N]`, N = 16 in the hot loop,
//! N = 1 for tails) so LLVM vectorises them and the tails compute bit-for-bit
//! what the vector body would.

use std::sync::atomic::{AtomicU8, Ordering};

use super::fastmath::{aop_from_ratio_fma, madd};
use super::planes::{AnglePlanes, Products, Validity, MASK_DARK, MASK_SATURATED};

/// Lanes per chunk in the hot loops.
pub(crate) const LANES: usize = 16;
/// Upper bound on bands per frame (stack array, no allocation).
pub(crate) const MAX_BANDS: usize = 64;

/// `[f32; N]` from an expression of the lane index, as a plain loop:
/// `std::array::from_fn` is not always inlined into the AVX2 clones, and an
/// out-of-line closure loses the vector ISA (and calls libm for `floor`).
macro_rules! arr {
    ($n:expr, |$j:ident| $e:expr) => {{
        let mut a = [0.0f32; $n];
        for $j in 0..$n {
            a[$j] = $e;
        }
        a
    }};
}
pub(crate) use arr;

/// max without NaN handling (inputs are never NaN): one instruction.
#[inline(always)]
pub(crate) fn fmax(a: f32, b: f32) -> f32 {
    if a > b {
        a
    } else {
        b
    }
}

/// min without NaN handling.
#[inline(always)]
pub(crate) fn fmin(a: f32, b: f32) -> f32 {
    if a < b {
        a
    } else {
        b
    }
}

/// Defines `$name` as a runtime dispatch over clones of `$generic` compiled
/// for AVX-512 and AVX2 (the body is `#[inline(always)]`, so each clone is
/// vectorised for its ISA); other CPUs and architectures get the baseline.
///
/// AVX-512 target features and intrinsics are stable since Rust 1.89; the
/// workspace still declares rust-version 1.85 (hence the lint allowance
/// below: the toolchain in use is 1.95, and 1.89 is this module's real MSRV).
macro_rules! simd_dispatch {
    ($(#[$m:meta])* fn $name:ident <$($gp:ident : $gb:path),*> ($($a:ident : $t:ty),* $(,)?) => $generic:ident) => {
        $(#[$m])*
        pub(crate) fn $name<$($gp: $gb),*>($($a: $t),*) {
            #[cfg(target_arch = "x86_64")]
            {
                let limit = $crate::polar::kernel::isa_limit();
                if limit >= $crate::polar::kernel::ISA_AVX512
                    && std::is_x86_feature_detected!("avx512f")
                    && std::is_x86_feature_detected!("avx512bw")
                    && std::is_x86_feature_detected!("avx512vl")
                    && std::is_x86_feature_detected!("fma")
                {
                    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,fma")]
                    #[allow(clippy::too_many_arguments)]
                    unsafe fn v512<$($gp: $gb),*>($($a: $t),*) {
                        $generic::<$($gp,)* { $crate::polar::kernel::ISA_AVX512 }>($($a),*)
                    }
                    // SAFETY: the CPU has the features (checked just above).
                    unsafe { v512($($a),*) };
                    return;
                }
                if limit >= $crate::polar::kernel::ISA_AVX2
                    && std::is_x86_feature_detected!("avx2")
                    && std::is_x86_feature_detected!("fma")
                {
                    #[target_feature(enable = "avx2,fma")]
                    #[allow(clippy::too_many_arguments)]
                    unsafe fn v256<$($gp: $gb),*>($($a: $t),*) {
                        $generic::<$($gp,)* { $crate::polar::kernel::ISA_AVX2 }>($($a),*)
                    }
                    // SAFETY: the CPU has AVX2 (checked just above).
                    unsafe { v256($($a),*) };
                    return;
                }
            }
            $generic::<$($gp,)* { $crate::polar::kernel::ISA_BASE }>($($a),*)
        }
    };
}
pub(crate) use simd_dispatch;

/// The vector ISA the kernels dispatch to on this CPU.
pub fn simd_name() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        let fma = std::is_x86_feature_detected!("fma");
        let limit = isa_limit();
        if limit >= ISA_AVX512
            && std::is_x86_feature_detected!("avx512f")
            && std::is_x86_feature_detected!("avx512bw")
            && std::is_x86_feature_detected!("avx512vl")
            && fma
        {
            return "avx512+fma";
        }
        if limit >= ISA_AVX2 && std::is_x86_feature_detected!("avx2") && fma {
            return "avx2+fma";
        }
        "sse2"
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        std::env::consts::ARCH
    }
}

/// Which clone a generic kernel body is compiled into (a const parameter,
/// so the body can pick ISA-specific intrinsics at compile time).
pub(crate) const ISA_BASE: u8 = 0;
pub(crate) const ISA_AVX2: u8 = 1;
pub(crate) const ISA_AVX512: u8 = 2;

/// An instruction-set level for `limit_isa`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Isa {
    /// Portable code (still autovectorised for the target's baseline).
    Base,
    Avx2,
    Avx512,
}

static ISA_LIMIT: AtomicU8 = AtomicU8::new(ISA_AVX512);

/// Caps the instruction set the kernels may use, process-wide (tests of
/// every code path on one machine, A/B timings). Default: the best the CPU has.
pub fn limit_isa(isa: Isa) {
    let v = match isa {
        Isa::Base => ISA_BASE,
        Isa::Avx2 => ISA_AVX2,
        Isa::Avx512 => ISA_AVX512,
    };
    ISA_LIMIT.store(v, Ordering::Relaxed);
}

#[inline]
pub(crate) fn isa_limit() -> u8 {
    ISA_LIMIT.load(Ordering::Relaxed)
}

/// 1/x for x > 0. In the SIMD clones: the hardware reciprocal estimate
/// (rcp14: 2^-14, rcp: 1.5·2^-12 relative) refined by one Newton step
/// (≤ ~2^-22 relative), much cheaper than a vector divide; elsewhere an
/// exact divide.
#[inline(always)]
pub(crate) fn recip<const N: usize, const ISA: u8>(x: &[f32; N]) -> [f32; N] {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::*;
        if ISA == ISA_AVX512 && N.is_multiple_of(16) {
            let mut out = [0.0f32; N];
            let mut c = 0;
            while c + 16 <= N {
                // SAFETY: ISA_AVX512 is only instantiated inside the AVX-512
                // (+FMA) clone of `simd_dispatch`; c + 16 <= N bounds both pointers.
                unsafe {
                    let v = _mm512_loadu_ps(x.as_ptr().add(c));
                    let r = _mm512_rcp14_ps(v);
                    let r = _mm512_mul_ps(r, _mm512_fnmadd_ps(v, r, _mm512_set1_ps(2.0)));
                    _mm512_storeu_ps(out.as_mut_ptr().add(c), r);
                }
                c += 16;
            }
            return out;
        }
        if ISA == ISA_AVX2 && N.is_multiple_of(8) {
            let mut out = [0.0f32; N];
            let mut c = 0;
            while c + 8 <= N {
                // SAFETY: ISA_AVX2 is only instantiated inside the AVX2+FMA clone.
                unsafe {
                    let v = _mm256_loadu_ps(x.as_ptr().add(c));
                    let r = _mm256_rcp_ps(v);
                    let r = _mm256_mul_ps(r, _mm256_fnmadd_ps(v, r, _mm256_set1_ps(2.0)));
                    _mm256_storeu_ps(out.as_mut_ptr().add(c), r);
                }
                c += 8;
            }
            return out;
        }
    }
    arr!(N, |j| 1.0 / x[j])
}

/// √q for q > 0 (callers add MIN_POSITIVE, so the reciprocal-sqrt estimate
/// stays finite and q·rsqrt(q) is 0 at q ≈ 0 without a mask). SIMD clones:
/// the estimate plus one Newton step folded into q·rsqrt(q), ≤ ~2^-21
/// relative error.
#[inline(always)]
pub(crate) fn sqrt_arr<const N: usize, const ISA: u8>(q: &[f32; N]) -> [f32; N] {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::*;
        if ISA == ISA_AVX512 && N.is_multiple_of(16) {
            let mut out = [0.0f32; N];
            let mut c = 0;
            while c + 16 <= N {
                // SAFETY: as in `recip`.
                unsafe {
                    let v = _mm512_loadu_ps(q.as_ptr().add(c));
                    let y = _mm512_rsqrt14_ps(v);
                    let hy = _mm512_mul_ps(v, y);
                    let f = _mm512_fnmadd_ps(_mm512_set1_ps(0.5), _mm512_mul_ps(hy, y), _mm512_set1_ps(1.5));
                    _mm512_storeu_ps(out.as_mut_ptr().add(c), _mm512_mul_ps(hy, f));
                }
                c += 16;
            }
            return out;
        }
        if ISA == ISA_AVX2 && N.is_multiple_of(8) {
            let mut out = [0.0f32; N];
            let mut c = 0;
            while c + 8 <= N {
                // SAFETY: as in `recip`.
                unsafe {
                    let v = _mm256_loadu_ps(q.as_ptr().add(c));
                    let y = _mm256_rsqrt_ps(v);
                    let hy = _mm256_mul_ps(v, y);
                    let f = _mm256_fnmadd_ps(_mm256_set1_ps(0.5), _mm256_mul_ps(hy, y), _mm256_set1_ps(1.5));
                    _mm256_storeu_ps(out.as_mut_ptr().add(c), _mm256_mul_ps(hy, f));
                }
                c += 8;
            }
            return out;
        }
    }
    arr!(N, |j| q[j].max(0.0).sqrt())
}

/// N consecutive values of `s` from `at`.
#[inline(always)]
pub(crate) fn load<const N: usize>(s: &[f32], at: usize) -> [f32; N] {
    let mut a = [0.0f32; N];
    a.copy_from_slice(&s[at..at + N]);
    a
}

/// Angle images [I0, I45, I90, I135] from the neighbour kinds
/// k = [centre, horizontal, vertical, diagonal]: `kinds[a]` is angle a's kind
/// at even columns, odd columns flip the horizontal bit. Lane j sits at
/// column parity (PHASE + j) & 1.
#[inline(always)]
pub(crate) fn blend<const N: usize, const PHASE: usize>(k: &[[f32; N]; 4], kinds: [usize; 4]) -> [[f32; N]; 4] {
    // `match` rather than `k[kinds[a]]`: a run-time index would pin `k` to
    // the stack; the kinds are constant along a row, so these branches
    // predict perfectly.
    let pick = |kd: usize| -> &[f32; N] {
        match kd & 3 {
            0 => &k[0],
            1 => &k[1],
            2 => &k[2],
            _ => &k[3],
        }
    };
    let mut i = [[0.0f32; N]; 4];
    for a in 0..4 {
        let even = pick(kinds[a]);
        let odd = pick(kinds[a] ^ 1);
        for j in 0..N {
            i[a][j] = if (PHASE + j) & 1 == 0 { even[j] } else { odd[j] };
        }
    }
    i
}

/// (s1, s2) coefficients on (C−D, H−V) for a pixel whose angle `kind`s
/// (see `blend`) at its column parity are `kinds_q`: s1 = I0 − I90 is
/// ±(C−D) or ±(H−V) depending on where 0° sits, likewise s2 with 45°.
#[inline(always)]
pub(crate) fn coef(kinds_q: [usize; 4]) -> [f32; 4] {
    let pair = |k: usize| -> (f32, f32) {
        match k & 3 {
            0 => (1.0, 0.0),
            3 => (-1.0, 0.0),
            1 => (0.0, 1.0),
            _ => (0.0, -1.0),
        }
    };
    let (a1, b1) = pair(kinds_q[0]);
    let (a2, b2) = pair(kinds_q[1]);
    [a1, b1, a2, b2]
}

/// The lane pattern of `coef` for chunks whose lane j has column parity
/// (PHASE + j) & 1, given the even-column kinds of the row.
#[inline(always)]
pub(crate) fn pattern<const N: usize, const PHASE: usize>(kinds: [usize; 4]) -> [[f32; N]; 4] {
    let even = coef(kinds);
    let odd = coef(kinds.map(|k| k ^ 1));
    let mut p = [[0.0f32; N]; 4];
    for (c, row) in p.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = if (PHASE + j) & 1 == 0 { even[c] } else { odd[c] };
        }
    }
    p
}

/// An input sample: raw bytes (Mono8) or unpacked u16.
pub(crate) trait Px: Copy + Send + Sync + 'static {
    fn f(self) -> f32;
    /// The samples as bytes when they are raw Mono8 (kernels with a
    /// byte-lane fast path use it), else `None`.
    #[inline(always)]
    fn as_u8(_s: &[Self]) -> Option<&[u8]> {
        None
    }
}
impl Px for u8 {
    #[inline(always)]
    fn f(self) -> f32 {
        f32::from(self)
    }
    #[inline(always)]
    fn as_u8(s: &[Self]) -> Option<&[u8]> {
        Some(s)
    }
}
impl Px for u16 {
    #[inline(always)]
    fn f(self) -> f32 {
        f32::from(self)
    }
}

#[inline(always)]
pub(crate) fn max4<const N: usize>(a: &[f32; N], b: &[f32; N], c: &[f32; N], d: &[f32; N]) -> [f32; N] {
    arr!(N, |j| fmax(fmax(a[j], b[j]), fmax(c[j], d[j])))
}

/// Output rows of one band. Plane slices cover `rows` whole rows of width `w`.
pub(crate) struct Band<'a> {
    pub y0: usize,
    pub int: &'a mut [f32],
    pub dop: &'a mut [f32],
    pub aop: &'a mut [f32],
    pub mask: &'a mut [u8],
    pub angles: Option<[&'a mut [f32]; 4]>,
}

/// One output row of a band, as offsets into the band's slices.
pub(crate) struct RowOut<'b> {
    pub int: &'b mut [f32],
    pub dop: &'b mut [f32],
    pub aop: &'b mut [f32],
    pub mask: &'b mut [u8],
    pub angles: Option<[&'b mut [f32]; 4]>,
}

impl<'a> Band<'a> {
    pub fn rows(&self, w: usize) -> usize {
        self.int.len().checked_div(w).unwrap_or(0)
    }

    /// Row `r` (relative to the band) of every output plane.
    #[inline(always)]
    pub fn row(&mut self, r: usize, w: usize) -> RowOut<'_> {
        let s = r * w..(r + 1) * w;
        RowOut {
            int: &mut self.int[s.clone()],
            dop: &mut self.dop[s.clone()],
            aop: &mut self.aop[s.clone()],
            mask: &mut self.mask[s.clone()],
            angles: self
                .angles
                .as_mut()
                .map(|[a, b, c, d]| [&mut a[s.clone()], &mut b[s.clone()], &mut c[s.clone()], &mut d[s.clone()]]),
        }
    }
}

impl RowOut<'_> {
    /// Writes the products (and angles, if kept) of N pixels at column `x`.
    /// `i` is [I0, I45, I90, I135]; `peak` the largest raw sample each pixel used.
    #[inline(always)]
    pub fn put<const N: usize, const ISA: u8>(&mut self, x: usize, i: &[[f32; N]; 4], peak: &[f32; N], v: &Validity) {
        let (int, dop, aop, mask) = products::<N, ISA>(i, peak, v);
        self.int[x..x + N].copy_from_slice(&int);
        self.dop[x..x + N].copy_from_slice(&dop);
        self.aop[x..x + N].copy_from_slice(&aop);
        self.mask[x..x + N].copy_from_slice(&mask);
        if let Some(a) = self.angles.as_mut() {
            for k in 0..4 {
                a[k][x..x + N].copy_from_slice(&i[k]);
            }
        }
    }

    /// Like `put`, from the neighbour kinds k = [C, H, V, D] of N pixels:
    /// s0 = ΣK/2 and (s1, s2) from (C−D, H−V) through the row's lane
    /// pattern `pat`, without building the angle images unless they are kept.
    #[inline(always)]
    pub fn put_kinds<const N: usize, const PHASE: usize, const ISA: u8>(
        &mut self,
        x: usize,
        k: [[f32; N]; 4],
        pat: &[[f32; N]; 4],
        kinds: [usize; 4],
        peak: &[f32; N],
        v: &Validity,
    ) {
        let s0 = arr!(N, |j| (k[0][j] + k[1][j] + k[2][j] + k[3][j]) * 0.5);
        let d1 = arr!(N, |j| k[0][j] - k[3][j]);
        let d2 = arr!(N, |j| k[1][j] - k[2][j]);
        let fma = ISA != ISA_BASE;
        let s1 = arr!(N, |j| if fma {
            madd::<true>(pat[0][j], d1[j], pat[1][j] * d2[j])
        } else {
            pat[0][j] * d1[j] + pat[1][j] * d2[j]
        });
        let s2 = arr!(N, |j| if fma {
            madd::<true>(pat[2][j], d1[j], pat[3][j] * d2[j])
        } else {
            pat[2][j] * d1[j] + pat[3][j] * d2[j]
        });
        let (int, dop, aop, mask) = products_s::<N, ISA>(&s0, &s1, &s2, peak, v);
        self.int[x..x + N].copy_from_slice(&int);
        self.dop[x..x + N].copy_from_slice(&dop);
        self.aop[x..x + N].copy_from_slice(&aop);
        self.mask[x..x + N].copy_from_slice(&mask);
        if let Some(a) = self.angles.as_mut() {
            let i = blend::<N, PHASE>(&k, kinds);
            for c in 0..4 {
                a[c][x..x + N].copy_from_slice(&i[c]);
            }
        }
    }

    /// Copies column `from` into column `to` in every plane (border replication).
    #[inline(always)]
    pub fn copy_col(&mut self, from: usize, to: usize) {
        self.int[to] = self.int[from];
        self.dop[to] = self.dop[from];
        self.aop[to] = self.aop[from];
        self.mask[to] = self.mask[from];
        if let Some(a) = self.angles.as_mut() {
            for p in a.iter_mut() {
                p[to] = p[from];
            }
        }
    }
}

/// Stokes products of N pixels: intensity (s0/2), DoP in [0, 1], AoP in
/// [0, π), validity flags.
#[inline(always)]
pub(crate) fn products<const N: usize, const ISA: u8>(
    i: &[[f32; N]; 4],
    peak: &[f32; N],
    v: &Validity,
) -> ([f32; N], [f32; N], [f32; N], [u8; N]) {
    let s0 = arr!(N, |j| (i[0][j] + i[1][j] + i[2][j] + i[3][j]) * 0.5);
    let s1 = arr!(N, |j| i[0][j] - i[2][j]);
    let s2 = arr!(N, |j| i[1][j] - i[3][j]);
    products_s::<N, ISA>(&s0, &s1, &s2, peak, v)
}

/// `products` from the Stokes components directly.
#[inline(always)]
pub(crate) fn products_s<const N: usize, const ISA: u8>(
    s0: &[f32; N],
    s1: &[f32; N],
    s2: &[f32; N],
    peak: &[f32; N],
    v: &Validity,
) -> ([f32; N], [f32; N], [f32; N], [u8; N]) {
    // Fused multiply-adds only in the SIMD clones (they enable `fma`).
    const { assert!(ISA <= ISA_AVX512) };
    let fma = ISA != ISA_BASE;
    let hyp = if fma {
        sqrt_arr::<N, ISA>(&arr!(N, |j| madd::<true>(s1[j], s1[j], madd::<true>(s2[j], s2[j], f32::MIN_POSITIVE))))
    } else {
        sqrt_arr::<N, ISA>(&arr!(N, |j| s1[j] * s1[j] + s2[j] * s2[j] + f32::MIN_POSITIVE))
    };
    let mn = arr!(N, |j| fmin(s1[j].abs(), s2[j].abs()));
    let mx = arr!(N, |j| fmax(s1[j].abs(), s2[j].abs()));
    // One reciprocal for both DoP = hyp/s0 and the atan ratio mn/mx. The
    // MIN_POSITIVE keeps it finite where s0·mx = 0 (then hyp = mn = 0 and
    // both products are 0), so no lane masking is needed. Intensities are
    // non-negative in every chain (raw codes, their means, Newton clamps at
    // 0), so s0 ≥ 0 and DoP ≥ 0; the min keeps it ≤ 1.
    let r = if fma {
        recip::<N, ISA>(&arr!(N, |j| madd::<true>(s0[j], mx[j], f32::MIN_POSITIVE)))
    } else {
        recip::<N, ISA>(&arr!(N, |j| s0[j] * mx[j] + f32::MIN_POSITIVE))
    };
    let mut int = [0.0f32; N];
    let mut dop = [0.0f32; N];
    let mut aop = [0.0f32; N];
    let mut mask = [0u8; N];
    for j in 0..N {
        dop[j] = fmin(hyp[j] * mx[j] * r[j], 1.0);
        let ratio = mn[j] * s0[j] * r[j];
        aop[j] = if fma {
            aop_from_ratio_fma::<true>(s2[j], s1[j], ratio)
        } else {
            aop_from_ratio_fma::<false>(s2[j], s1[j], ratio)
        };
        let m = s0[j] * 0.5;
        int[j] = m;
        let sat = if peak[j] >= v.saturated { MASK_SATURATED } else { 0 };
        let dark = if m < v.dark { MASK_DARK } else { 0 };
        mask[j] = sat | dark;
    }
    (int, dop, aop, mask)
}

/// Splits output planes into at most `MAX_BANDS` bands of `rows_per_band` rows.
pub(crate) fn split_bands<'a>(
    out: &'a mut Products,
    angles: Option<&'a mut AnglePlanes>,
    rows_per_band: usize,
) -> [Option<Band<'a>>; MAX_BANDS] {
    let w = out.width;
    let n = (rows_per_band * w).max(1);
    let mut planes =
        out.intensity.chunks_mut(n).zip(out.dop.chunks_mut(n)).zip(out.aop.chunks_mut(n)).zip(out.mask.chunks_mut(n));
    let mut ang = angles.map(|a| {
        let [p0, p1, p2, p3] = &mut a.planes;
        p0.chunks_mut(n).zip(p1.chunks_mut(n)).zip(p2.chunks_mut(n)).zip(p3.chunks_mut(n))
    });
    std::array::from_fn(|b| {
        let (((int, dop), aop), mask) = planes.next()?;
        let angles = match ang.as_mut() {
            Some(it) => it.next().map(|(((a, b), c), d)| [a, b, c, d]),
            None => None,
        };
        Some(Band { y0: b * rows_per_band, int, dop, aop, mask, angles })
    })
}

/// Rows per band so that `threads` threads get a few bands each.
pub(crate) fn rows_per_band(height: usize, threads: usize) -> usize {
    let bands = (threads * 4).clamp(1, MAX_BANDS);
    height.div_ceil(bands).max(1)
}
