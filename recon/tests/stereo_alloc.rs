//! `compute_into` allocates nothing once the matcher is built.

mod stereo_common;

use stairsense_hw_mocks::alloc_probe::{self, CountingAlloc};
use stairsense_recon::stereo::{Rectification, Roi, StereoDepth, StereoMatcher, StereoParams};
use stereo_common::*;

#[global_allocator]
static A: CountingAlloc = CountingAlloc;

#[test]
fn compute_into_allocates_nothing() {
    let rig = skewed_rig();
    let (l, r) = render_pair(&Scene::vplate(), &rig, 0.01);
    let rect = Rectification::new(&rig.0, &rig.1, &rig.2, 2).unwrap();
    let range = rect.disparity_range(400.0, 2000.0).unwrap();
    let mut m = StereoMatcher::new(rect, StereoParams::default(), 600, 500, range.count() as u32).unwrap();
    let mut out = StereoDepth::new(600, 500);
    let rois = [Roi { x: 300, y: 250, width: 600, height: 500 }, Roi { x: 100, y: 80, width: 320, height: 240 }];
    // As the daemon runs it: inside its pool. Called from outside a pool,
    // every parallel section is injected through rayon's global queue, which
    // allocates a block per 63 jobs (rayon's cost, not the matcher's).
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
    let cov = pool.install(|| {
        // Warm-up: the workers' deques grow to their working size.
        for roi in rois {
            m.compute_into(&l, &r, roi, range, &mut out).unwrap();
        }
        alloc_probe::arm();
        let mut cov = 0.0;
        for roi in rois.iter().chain(rois.iter()) {
            cov += m.compute_into(&l, &r, *roi, range, &mut out).unwrap().coverage;
        }
        alloc_probe::disarm();
        cov
    });
    let (counted, _) = alloc_probe::counts();
    assert_eq!(counted, 0, "compute_into allocated; first:\n{}", alloc_probe::first_offender());
    assert!(cov > 3.5, "the frames were matched ({cov})");
}
