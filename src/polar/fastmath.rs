//! Branch-free approximations that autovectorise (plain mul/add/select, no
//! libm calls, no `mul_add`: without FMA hardware that would become a libm
//! call, and it would make the SIMD and scalar paths round differently).
//!
//! `atan2` uses an odd minimax polynomial of degree 11 for atan on [0, 1]
//! after octant reduction. Max abs error, measured by the tests against
//! f64 `atan2` over dense sweeps: below 4e-6 rad (2e-4°); AoP (half of it)
//! below 2e-6 rad. Polarization noise is degrees (FIELD-NOTES §3), so this is
//! four orders of magnitude below what matters. `sqrt` needs no approximation:
//! f32 `sqrt` compiles to a vector instruction.

use std::f32::consts::{FRAC_PI_2, PI};

/// Documented bound on |fast_atan2 - atan2| in radians (tested).
pub const ATAN2_MAX_ERR: f32 = 4.0e-6;

/// atan2(y, x) in (-π, π]; 0 for (0, 0).
#[inline(always)]
pub fn fast_atan2(y: f32, x: f32) -> f32 {
    let ax = x.abs();
    let ay = y.abs();
    let mx = if ax > ay { ax } else { ay };
    let mn = if ax > ay { ay } else { ax };
    let a = if mx > 0.0 { mn / mx } else { 0.0 };
    atan2_from_ratio(y, x, a)
}

/// `fast_atan2` given a = min(|x|,|y|)/max(|x|,|y|) in [0, 1] computed by the
/// caller (lets the Stokes kernel share one division with DoP).
#[inline(always)]
pub fn atan2_from_ratio(y: f32, x: f32, a: f32) -> f32 {
    atan2_from_ratio_fma::<false>(y, x, a)
}

/// a·b + c, fused when `FMA` (only inside the SIMD clones, which enable the
/// fma target feature; elsewhere `mul_add` could be a libm call).
#[inline(always)]
pub(crate) fn madd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

/// `atan2_from_ratio`, with fused multiply-adds when `FMA`.
#[inline(always)]
pub(crate) fn atan2_from_ratio_fma<const FMA: bool>(y: f32, x: f32, a: f32) -> f32 {
    let (ax, ay) = (x.abs(), y.abs());
    let s = a * a;
    let p = -0.011_721_2_f32;
    let p = madd::<FMA>(p, s, 0.052_653_32);
    let p = madd::<FMA>(p, s, -0.116_432_87);
    let p = madd::<FMA>(p, s, 0.193_543_46);
    let p = madd::<FMA>(p, s, -0.332_623_47);
    let p = madd::<FMA>(p, s, 0.999_977_26);
    let r = p * a;
    let r = if ay > ax { FRAC_PI_2 - r } else { r };
    let r = if x < 0.0 { PI - r } else { r };
    if y < 0.0 {
        -r
    } else {
        r
    }
}

/// Angle of polarization ½·atan2(s2, s1) wrapped into [0, π).
#[inline(always)]
pub fn fast_aop(s2: f32, s1: f32) -> f32 {
    let ax = s1.abs().max(s2.abs());
    let a = if ax > 0.0 { s1.abs().min(s2.abs()) / ax } else { 0.0 };
    aop_from_ratio(s2, s1, a)
}

/// `fast_aop` given the octant ratio (see `atan2_from_ratio`).
#[inline(always)]
pub fn aop_from_ratio(s2: f32, s1: f32, a: f32) -> f32 {
    aop_from_ratio_fma::<false>(s2, s1, a)
}

/// `aop_from_ratio`, with fused multiply-adds when `FMA`.
#[inline(always)]
pub(crate) fn aop_from_ratio_fma<const FMA: bool>(s2: f32, s1: f32, a: f32) -> f32 {
    let h = 0.5 * atan2_from_ratio_fma::<FMA>(s2, s1, a);
    let h = if h < 0.0 { h + PI } else { h };
    // h + π can round up to π for tiny negative h; the largest f32 below π
    // is the same orientation (mod π) and keeps the range half-open.
    if h < PI_BELOW {
        h
    } else {
        PI_BELOW
    }
}

/// The largest f32 below π.
pub const PI_BELOW: f32 = f32::from_bits(PI.to_bits() - 1);

/// Exact (libm) reference of `fast_aop`, for tests and slow paths.
pub fn aop_exact(s2: f32, s1: f32) -> f32 {
    let h = 0.5 * (s2 as f64).atan2(s1 as f64);
    let h = if h < 0.0 { h + std::f64::consts::PI } else { h };
    let h = h as f32;
    if h >= PI {
        0.0
    } else {
        h
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atan2_error_bound() {
        let mut worst = 0.0f64;
        let n = 200_000;
        for i in 0..n {
            let t = (i as f64 / n as f64) * std::f64::consts::TAU - std::f64::consts::PI;
            for r in [1e-3f64, 1.0, 37.5, 1e4] {
                let (y, x) = ((t.sin() * r) as f32, (t.cos() * r) as f32);
                let e = (fast_atan2(y, x) as f64 - (y as f64).atan2(x as f64)).abs();
                let e = e.min((e - std::f64::consts::TAU).abs());
                worst = worst.max(e);
            }
        }
        assert!(worst < ATAN2_MAX_ERR as f64, "worst {worst}");
        assert_eq!(fast_atan2(0.0, 0.0), 0.0);
        assert_eq!(fast_atan2(0.0, -1.0), PI);
        assert!((fast_atan2(1.0, 0.0) - FRAC_PI_2).abs() < 1e-6);
        assert!((fast_atan2(-1.0, 0.0) + FRAC_PI_2).abs() < 1e-6);
    }

    #[test]
    fn aop_range_edges() {
        for (s2, s1) in [
            (0.0, 1.0),
            (-0.0, 1.0),
            (-1e-30, 1.0),
            (0.0, -1.0),
            (-0.0, -1.0),
            (-1e-30, -1.0),
            (0.0, 0.0),
            (1.0, 0.0),
            (-1.0, 0.0),
        ] {
            let a = fast_aop(s2, s1);
            assert!((0.0..PI).contains(&a), "{s2} {s1} -> {a}");
        }
        assert!((fast_aop(0.0, -1.0) - FRAC_PI_2).abs() < 1e-6);
    }
}
