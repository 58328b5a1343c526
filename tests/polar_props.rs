//! Property tests of the Stokes, AoP, DoP and zenith maths.

use proptest::prelude::*;
use stairsense::polar::fastmath::{aop_exact, fast_aop, fast_atan2, ATAN2_MAX_ERR};
use stairsense::polar::stokes::{intensities, pixel_products, stokes};
use stairsense::polar::zenith::{diffuse_dop, diffuse_dop_max, zenith_closed_form, ZenithModel, ZENITH_LUT_MAX_ERR};
use stairsense::polar::Validity;
use std::f32::consts::PI;

fn circ(a: f32, b: f32) -> f32 {
    let d = (a - b).abs() % PI;
    d.min(PI - d)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    /// Stokes → four analyser intensities → Stokes is exact to f32 rounding.
    #[test]
    fn stokes_round_trip(s0 in 0.0f32..70000.0, dop in 0.0f32..=1.0, aop in 0.0f32..PI) {
        let s1 = s0 * dop * (2.0 * aop).cos();
        let s2 = s0 * dop * (2.0 * aop).sin();
        let back = stokes(intensities([s0, s1, s2]));
        let tol = 4.0 * f32::EPSILON * s0.max(1.0);
        prop_assert!((back[0] - s0).abs() <= tol, "{back:?} vs {s0} {s1} {s2}");
        prop_assert!((back[1] - s1).abs() <= tol);
        prop_assert!((back[2] - s2).abs() <= tol);
        // And the per-pixel kernel recovers DoP and AoP.
        let (int, d, a, _) = pixel_products(intensities([s0, s1, s2]), 0.0, &Validity::for_bits(16));
        prop_assert!((int - s0 / 2.0).abs() <= tol);
        if s0 > 1.0 {
            prop_assert!((d - dop).abs() < 1e-5, "dop {d} vs {dop}");
            if dop > 1e-3 {
                prop_assert!(circ(a, aop) < 1e-5 / dop.min(1.0) + 4e-6, "aop {a} vs {aop}");
            }
        }
    }

    /// AoP is always in [0, π) and within the documented error of the exact value.
    #[test]
    fn aop_wraps_into_range(s1 in -1e6f32..1e6, s2 in -1e6f32..1e6, tiny in prop::bool::ANY) {
        let (s1, s2) = if tiny { (s1 * 1e-30, s2 * 1e-30) } else { (s1, s2) };
        let a = fast_aop(s2, s1);
        prop_assert!((0.0..PI).contains(&a), "{a}");
        prop_assert!(circ(a, aop_exact(s2, s1)) <= ATAN2_MAX_ERR, "{a} vs {}", aop_exact(s2, s1));
        let t = fast_atan2(s2, s1);
        prop_assert!((-PI..=PI).contains(&t));
    }

    /// DoP stays within [0, 1] for any four non-negative intensities (even
    /// physically impossible ones, as noise and demosaicing produce).
    #[test]
    fn dop_in_unit_range(i in prop::array::uniform4(0.0f32..65535.0), zeros in 0usize..4) {
        let mut i = i;
        for v in i.iter_mut().take(zeros) {
            *v = 0.0;
        }
        let (_, d, a, _) = pixel_products(i, 0.0, &Validity::for_bits(16));
        prop_assert!((0.0..=1.0).contains(&d), "{d}");
        prop_assert!((0.0..PI).contains(&a));
        let (_, d0, _, _) = pixel_products([0.0; 4], 0.0, &Validity::for_bits(8));
        prop_assert_eq!(d0, 0.0);
    }

    /// The closed-form zenith inverse undoes the diffuse model over 0–89°.
    #[test]
    fn zenith_inverse(theta_deg in 0.0f64..89.0, n in 1.3f64..1.8) {
        let theta = theta_deg.to_radians();
        let rho = diffuse_dop(theta, n);
        prop_assert!(rho >= 0.0 && rho <= diffuse_dop_max(n) + 1e-12);
        let back = zenith_closed_form(rho, n);
        prop_assert!((back - theta).abs() < 1e-6, "{theta_deg}° n {n}: {}°", back.to_degrees());
        let m = ZenithModel::new(n as f32).unwrap();
        let lut = m.zenith(rho as f32);
        prop_assert!((f64::from(lut) - theta).abs() < f64::from(ZENITH_LUT_MAX_ERR) + 1e-5, "lut {}° vs {theta_deg}°", f64::from(lut).to_degrees());
    }
}
