//! Bad input: typed errors or an all-hole result, never a panic.

mod stereo_common;

use stairsense_recon::stereo::{
    DisparityRange, Rectification, Roi, StereoDepth, StereoError, StereoMatcher, StereoParams,
};
use stereo_common::*;

fn matcher(max_w: u32, max_h: u32) -> StereoMatcher {
    let rig = skewed_rig();
    let rect = Rectification::new(&rig.0, &rig.1, &rig.2, 2).unwrap();
    StereoMatcher::new(rect, StereoParams::default(), max_w, max_h, 128).unwrap()
}

const N: usize = (W * H) as usize;

#[test]
fn wrong_plane_sizes() {
    let mut m = matcher(300, 200);
    let range = m.disparity_range(500.0, 2000.0).unwrap();
    let mut out = StereoDepth::new(300, 200);
    let roi = Roi { x: 100, y: 100, width: 300, height: 200 };
    let ok = vec![0.0f32; N];
    let short = vec![0.0f32; N - 1];
    assert!(matches!(
        m.compute_into(&short, &ok, roi, range, &mut out),
        Err(StereoError::PlaneSize { name: "left", .. })
    ));
    assert!(matches!(
        m.compute_into(&ok, &short, roi, range, &mut out),
        Err(StereoError::PlaneSize { name: "right", .. })
    ));
}

#[test]
fn roi_out_of_bounds_or_too_large() {
    let mut m = matcher(300, 200);
    let range = m.disparity_range(500.0, 2000.0).unwrap();
    let mut out = StereoDepth::new(300, 200);
    let img = vec![0.0f32; N];
    for roi in [
        Roi { x: 1000, y: 100, width: 300, height: 200 },
        Roi { x: 100, y: 900, width: 300, height: 200 },
        Roi { x: 100, y: 100, width: 0, height: 200 },
        Roi { x: u32::MAX, y: 0, width: 2, height: 2 },
    ] {
        assert!(
            matches!(m.compute_into(&img, &img, roi, range, &mut out), Err(StereoError::RoiOutOfBounds { .. })),
            "{roi:?}"
        );
    }
    let big = Roi { x: 0, y: 0, width: 301, height: 200 };
    assert!(matches!(m.compute_into(&img, &img, big, range, &mut out), Err(StereoError::RoiTooLarge { .. })));
    // The output's capacity counts too.
    let mut small_out = StereoDepth::new(100, 100);
    let roi = Roi { x: 0, y: 0, width: 300, height: 200 };
    assert!(matches!(m.compute_into(&img, &img, roi, range, &mut small_out), Err(StereoError::RoiTooLarge { .. })));
}

#[test]
fn bad_disparity_ranges() {
    let mut m = matcher(300, 200);
    let mut out = StereoDepth::new(300, 200);
    let img = vec![0.0f32; N];
    let roi = Roi { x: 100, y: 100, width: 300, height: 200 };
    assert!(matches!(m.disparity_range(3000.0, 1000.0), Err(StereoError::EmptyDisparityRange { .. })));
    let one = DisparityRange { min_px: 40, max_px: 41 };
    assert!(matches!(m.compute_into(&img, &img, roi, one, &mut out), Err(StereoError::BadDisparityRange { .. })));
    let inverted = DisparityRange { min_px: 50, max_px: 10 };
    assert!(matches!(m.compute_into(&img, &img, roi, inverted, &mut out), Err(StereoError::BadDisparityRange { .. })));
    let wide = DisparityRange { min_px: 0, max_px: 200 };
    assert!(matches!(m.compute_into(&img, &img, roi, wide, &mut out), Err(StereoError::DisparityRangeTooLarge { .. })));
}

#[test]
fn bad_parameters() {
    let rig = skewed_rig();
    let rect = Rectification::new(&rig.0, &rig.1, &rig.2, 2).unwrap();
    for p in [
        StereoParams { census_radius: 4, ..StereoParams::default() },
        StereoParams { p1: 10, p2: 10, ..StereoParams::default() },
        StereoParams { p2_gradient_frac: 0.0, ..StereoParams::default() },
        StereoParams { speckle_max_diff_px: f32::NAN, ..StereoParams::default() },
    ] {
        assert!(matches!(StereoMatcher::new(rect.clone(), p, 100, 100, 64), Err(StereoError::BadParameter(_))));
    }
    assert!(matches!(
        StereoMatcher::new(rect.clone(), StereoParams::default(), 0, 100, 64),
        Err(StereoError::BadParameter(_))
    ));
    assert!(matches!(
        StereoMatcher::new(rect, StereoParams::default(), 100, 100, 2),
        Err(StereoError::BadParameter(_))
    ));
}

#[test]
fn constant_and_empty_images_give_all_holes() {
    let mut m = matcher(400, 300);
    let range = m.disparity_range(500.0, 2000.0).unwrap();
    let mut out = StereoDepth::new(400, 300);
    let roi = Roi { x: 400, y: 300, width: 400, height: 300 };
    for v in [0.0f32, 500.0] {
        let img = vec![v; N];
        let stats = m.compute_into(&img, &img, roi, range, &mut out).unwrap();
        assert_eq!(stats.coverage, 0.0, "constant {v}");
        assert!(out.valid().iter().all(|&x| x == 0));
        assert!(out.depth_mm().iter().all(|&z| z == 0.0));
        assert!(out.normals().iter().all(|n| *n == [0.0; 3]));
    }
    // NaN/inf pixels do not panic either.
    let mut img = vec![1.0f32; N];
    img.iter_mut().step_by(3).for_each(|p| *p = f32::NAN);
    img.iter_mut().step_by(7).for_each(|p| *p = f32::INFINITY);
    let stats = m.compute_into(&img, &img, roi, range, &mut out).unwrap();
    assert!(stats.coverage <= 1.0);
}

#[test]
fn roi_at_the_image_corner_works() {
    let rig = skewed_rig();
    let scene = Scene::fronto(900.0);
    let (l, r) = render_pair(&scene, &rig, 0.01);
    let rect = Rectification::new(&rig.0, &rig.1, &rig.2, 2).unwrap();
    let range = rect.disparity_range(500.0, 2000.0).unwrap();
    let mut m = StereoMatcher::new(rect, StereoParams::default(), 300, 200, range.count() as u32).unwrap();
    let mut out = StereoDepth::new(300, 200);
    // Top-left: the right camera does not see the leftmost ~ d px; bottom-right: all seen.
    for roi in [Roi { x: 0, y: 0, width: 300, height: 200 }, Roi { x: 924, y: 824, width: 300, height: 200 }] {
        let stats = m.compute_into(&l, &r, roi, range, &mut out).unwrap();
        assert!(stats.coverage > 0.3, "{roi:?}: {}", stats.coverage);
        for (k, (&z, &v)) in out.depth_mm().iter().zip(out.valid()).enumerate() {
            if v != 0 {
                let (u, vv) = ((roi.x as usize + k % 300) as f64, (roi.y as usize + k / 300) as f64);
                let t = scene.depth_left(&rig.0, u, vv).unwrap();
                assert!((z as f64 / t - 1.0).abs() < 0.05, "{roi:?} ({u}, {vv}): {z} vs {t}");
            }
        }
    }
}

#[test]
fn tof_disparity_range_widens_and_validates() {
    let m = matcher(300, 200);
    let plain = m.disparity_range(1000.0, 2000.0).unwrap();
    let tof = m.tof_disparity_range(1000.0, 2000.0, 0.15).unwrap();
    assert!(tof.min_px <= plain.min_px && tof.max_px >= plain.max_px, "{tof:?} vs {plain:?}");
    assert_eq!(m.tof_disparity_range(1000.0, 2000.0, 0.0).unwrap(), plain);
    // A single TOF depth still gives at least 3 disparities.
    assert!(m.tof_disparity_range(5000.0, 5000.0, 0.0).unwrap().count() >= 3);
    for bad in [-0.1, 0.95, f64::NAN] {
        assert!(matches!(m.tof_disparity_range(1000.0, 2000.0, bad), Err(StereoError::BadParameter(_))));
    }
    assert!(matches!(m.tof_disparity_range(2000.0, 1000.0, 0.1), Err(StereoError::EmptyDisparityRange { .. })));
}
