//! Bad depth frames never panic and give the verdict `none` with a reason:
//! all invalid, a single depth everywhere, noise, sparse returns.

use proptest::prelude::*;
use stairsense::depth::{DepthAnalyzer, DepthOptions, NoStairs, Verdict};
use stairsense_drivers::Rig;

fn analyzer() -> DepthAnalyzer {
    let rig = Rig::paper_default(false);
    DepthAnalyzer::new(&rig.tof, &rig.pol_from_tof, DepthOptions::default())
}

const N: usize = 640 * 480;

#[test]
fn all_invalid_and_saturated_frames_have_no_depth() {
    let mut a = analyzer();
    for v in [0u16, u16::MAX] {
        let r = a.analyse(&vec![v; N]).unwrap();
        assert_eq!((r.verdict, r.reason), (Verdict::None, NoStairs::NoDepth));
    }
}

#[test]
fn a_wrong_sized_frame_is_an_error_not_a_panic() {
    assert!(analyzer().analyse(&vec![1000u16; N - 1]).is_err());
}

#[test]
fn float_frames_of_nan_and_inf_have_no_depth() {
    let mut a = analyzer();
    for v in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -1.0, 0.0] {
        let r = a.analyse(&vec![v; N]).unwrap();
        assert_eq!((r.verdict, r.reason), (Verdict::None, NoStairs::NoDepth));
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]

    #[test]
    fn a_single_depth_everywhere_is_no_stairs(d in 350u16..6000) {
        let r = analyzer().analyse(&vec![d; N]).unwrap();
        prop_assert_eq!(r.verdict, Verdict::None);
        prop_assert_ne!(r.reason, NoStairs::None);
    }

    #[test]
    fn noise_and_sparse_returns_never_panic(seed in any::<u64>(), keep in 0.0f64..1.0) {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let depth: Vec<u16> = (0..N).map(|_| if rng.gen_bool(keep) { rng.gen() } else { 0 }).collect();
        let r = analyzer().analyse(&depth).unwrap();
        // Uncorrelated noise has no surfaces: never stairs.
        prop_assert_eq!(r.verdict, Verdict::None);
        prop_assert_ne!(r.reason, NoStairs::None);
    }

    #[test]
    fn nan_holes_in_a_real_frame_never_panic(seed in any::<u64>(), holes in 0.0f64..1.0) {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        // A floor-like ramp of depths, then NaN holes and a few wild values.
        let depth: Vec<f32> = (0..N)
            .map(|i| {
                let row = (i / 640) as f32;
                if rng.gen_bool(holes) {
                    f32::NAN
                } else if rng.gen_bool(0.01) {
                    rng.gen::<f32>() * 1e6 - 5e5
                } else {
                    6000.0 - row * 9.0
                }
            })
            .collect();
        let r = analyzer().analyse(&depth).unwrap();
        prop_assert_eq!(r.verdict, Verdict::None);
        prop_assert_ne!(r.reason, NoStairs::None);
    }
}
