//! Rectification: epipolar rows, disparity = f·B/z, inverse map round trips,
//! the remap LUT against the analytic map, and bad calibrations.

mod stereo_common;

use nalgebra::{Isometry3, Rotation3, Translation3, Vector3};
use stairsense_recon::stereo::{Rectification, StereoError};
use stereo_common::*;

#[test]
fn a_point_lands_on_the_same_rectified_row_in_both_cameras() {
    let rig = skewed_rig();
    let rect = Rectification::new(&rig.0, &rig.1, &rig.2, 1).unwrap();
    let fine = rect.rectified_full();
    let mut checked = 0;
    let mut worst_row = 0.0f64;
    let mut worst_disp = 0.0f64;
    for i in 0..2000 {
        let a = i as f64;
        let z = 400.0 + (a * 0.618).fract() * 2600.0;
        let p = Vector3::new(((a * 0.377).fract() - 0.5) * 0.55 * z, ((a * 0.781).fract() - 0.5) * 0.5 * z, z);
        let pr = rig.2 * nalgebra::Point3::from(p);
        let (Some(ul), Some(ur)) = (rig.0.project_px(&p), rig.1.project_px(&pr.coords)) else { continue };
        if ul[0] < 0.0 || ul[0] > 1223.0 || ul[1] < 0.0 || ul[1] > 1023.0 || ur[0] < 0.0 || ur[0] > 1223.0 {
            continue;
        }
        let l = rect.rect_from_left_px(ul[0], ul[1]);
        let r = rect.rect_from_right_px(ur[0], ur[1]);
        worst_row = worst_row.max((l[1] - r[1]).abs());
        let z_rect = (rect.rect_from_left() * p).z;
        let d_true = fine.f_px * rect.baseline_mm() / z_rect;
        worst_disp = worst_disp.max(((l[0] - r[0]) - d_true).abs());
        checked += 1;
    }
    assert!(checked > 1000, "only {checked} points visible");
    assert!(worst_row < 0.05, "rows differ by up to {worst_row} px");
    assert!(worst_disp < 0.05, "disparity off f·B/z by up to {worst_disp} px");
    assert!((rect.baseline_mm() - (50.0f64.powi(2) + 0.81 + 2.25).sqrt()).abs() < 1e-9);
}

#[test]
fn inverse_map_round_trips() {
    let rig = skewed_rig();
    let rect = Rectification::new(&rig.0, &rig.1, &rig.2, 2).unwrap();
    let mut worst = 0.0f64;
    for v in (0..1024).step_by(37) {
        for u in (0..1224).step_by(41) {
            let [x, y] = rect.rect_from_left_px(u as f64, v as f64);
            let back = rect.left_from_rect_px(x, y).unwrap();
            worst = worst.max((back[0] - u as f64).hypot(back[1] - v as f64));
        }
    }
    assert!(worst < 1e-3, "round trip error {worst} px");
}

#[test]
fn remap_lut_matches_the_analytic_map() {
    // A linear ramp is reproduced exactly by bilinear sampling, so the
    // remapped value is the source coordinate the LUT points at.
    let rig = skewed_rig();
    let rect = Rectification::new(&rig.0, &rig.1, &rig.2, 1).unwrap();
    let (w, h) = (W as usize, H as usize);
    let ramp_u: Vec<f32> = (0..w * h).map(|i| (i % w) as f32).collect();
    let ramp_v: Vec<f32> = (0..w * h).map(|i| (i / w) as f32).collect();
    let (mut ou, mut ov, mut valid) = (vec![0.0; w * h], vec![0.0; w * h], vec![0u8; w * h]);
    rect.remap_full_right(&ramp_u, &mut ou, &mut valid).unwrap();
    rect.remap_full_right(&ramp_v, &mut ov, &mut valid).unwrap();
    let mut worst = 0.0f64;
    let mut n_valid = 0;
    for y in (0..h).step_by(13) {
        for x in (0..w).step_by(17) {
            if valid[y * w + x] == 0 {
                continue;
            }
            n_valid += 1;
            let p = rect.right_from_rect_px(x as f64, y as f64).unwrap();
            worst = worst.max((ou[y * w + x] as f64 - p[0]).abs().max((ov[y * w + x] as f64 - p[1]).abs()));
        }
    }
    assert!(n_valid > 3000);
    assert!(worst < 2e-3, "LUT differs from the analytic map by {worst} px");
}

#[test]
fn a_parallel_rig_rectifies_to_the_identity() {
    // Square pixels: the common focal length is then the cameras' own.
    let mut rig = parallel_rig();
    rig.0.fy = rig.0.fx;
    rig.1.fy = rig.1.fx;
    let rect = Rectification::new(&rig.0, &rig.1, &rig.2, 1).unwrap();
    let r = rect.rect_from_left();
    assert!((r.matrix() - nalgebra::Matrix3::identity()).abs().max() < 1e-12);
    let img: Vec<f32> = (0..(W * H) as usize).map(|i| ((i * 7919) % 1000) as f32).collect();
    let mut out = vec![0.0; img.len()];
    let mut valid = vec![0u8; img.len()];
    rect.remap_full_left(&img, &mut out, &mut valid).unwrap();
    let max_diff =
        img.iter().zip(&out).zip(&valid).filter(|(_, &v)| v != 0).map(|((a, b), _)| (a - b).abs()).fold(0.0, f32::max);
    assert!(max_diff < 0.05, "{max_diff}");
    assert!(valid.iter().filter(|&&v| v != 0).count() as f64 > 0.99 * img.len() as f64);
}

#[test]
fn disparity_range_follows_depth() {
    let rig = parallel_rig();
    let rect = Rectification::new(&rig.0, &rig.1, &rig.2, 2).unwrap();
    let fb = rect.rectified().f_px * rect.baseline_mm();
    let r = rect.disparity_range(500.0, 2000.0).unwrap();
    assert!(r.max_px as f64 >= fb / 500.0 && (r.max_px as f64) < fb / 500.0 + 2.5);
    assert!(r.min_px as f64 <= fb / 2000.0 && (r.min_px as f64) > fb / 2000.0 - 2.5);
    assert!(matches!(rect.disparity_range(2000.0, 500.0), Err(StereoError::EmptyDisparityRange { .. })));
    assert!(matches!(rect.disparity_range(0.0, 500.0), Err(StereoError::EmptyDisparityRange { .. })));
    assert!(matches!(rect.disparity_range(f64::NAN, 500.0), Err(StereoError::EmptyDisparityRange { .. })));
    // Closer than the image is wide in disparity.
    assert!(matches!(rect.disparity_range(10.0, 500.0), Err(StereoError::EmptyDisparityRange { .. })));
}

#[test]
fn bad_calibrations_are_typed_errors() {
    let cam = paper_cam();
    let none = Isometry3::identity();
    assert!(matches!(Rectification::new(&cam, &cam, &none, 2), Err(StereoError::BadBaseline { .. })));
    let forward = Isometry3::from_parts(Translation3::new(0.0, 0.0, -50.0), Rotation3::identity().into());
    assert!(matches!(Rectification::new(&cam, &cam, &forward, 2), Err(StereoError::BadBaseline { .. })));
    let rig = parallel_rig();
    assert!(matches!(Rectification::new(&cam, &cam, &rig.2, 0), Err(StereoError::BadDownscale(0))));
    assert!(matches!(Rectification::new(&cam, &cam, &rig.2, 5), Err(StereoError::BadDownscale(5))));
    let mut bad = cam;
    bad.fx = f64::NAN;
    assert!(matches!(Rectification::new(&bad, &cam, &rig.2, 2), Err(StereoError::BadCamera("left"))));
    let mut bad = cam;
    bad.width = 0;
    assert!(matches!(Rectification::new(&cam, &bad, &rig.2, 2), Err(StereoError::BadCamera("right"))));
    let rect = Rectification::new(&cam, &cam, &rig.2, 2).unwrap();
    let c = rect.rectified();
    let n = (c.width * c.height) as usize;
    let (mut o, mut v) = (vec![0.0; n], vec![0u8; n]);
    assert!(matches!(
        rect.remap_full_left(&[0.0; 10], &mut o, &mut v),
        Err(StereoError::PlaneSize { name: "left", .. })
    ));
}
