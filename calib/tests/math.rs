//! The calibration math on exactly projected corners plus Gaussian pixel
//! noise (no images): Zhang, board poses and the extrinsic methods against
//! the known truth, and the bad-input errors.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use stairsense_calib::extrinsics::ExtrinsicsConfig;
use stairsense_calib::{calibrate_camera, calibrate_extrinsics, BoardSpec, CalibError, Intrinsics, Pose, View};

const BOARD: BoardSpec = BoardSpec { inner_cols: 12, inner_rows: 9, square_mm: 10.0 };

fn pol_truth() -> Intrinsics {
    Intrinsics {
        fx: 1846.2992,
        fy: 1846.9653,
        cx: 604.0391,
        cy: 518.9741,
        distortion: [-0.09, 0.14, 0.0006, -0.0004, 0.0],
    }
}
fn tof_truth() -> Intrinsics {
    Intrinsics {
        fx: 456.4448,
        fy: 457.1441,
        cx: 336.2882,
        cy: 252.9748,
        distortion: [-0.17, 0.04, 0.0009, -0.0005, 0.0],
    }
}
fn pol_from_tof_truth() -> Pose {
    Pose::from_params(&[0.002, -0.004, 0.007, -91.0947, 16.5543, -22.8737])
}

/// Board poses in the polarization camera: 0.4–0.6 m, tilted 20–40°.
fn board_poses(seed: u64, n: usize, parallel: bool) -> Vec<Pose> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let phi: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
            let tilt = if parallel { 0.0 } else { rng.gen_range(20f64..40.0).to_radians() };
            let roll = rng.gen_range(-0.3..0.3);
            let r = nalgebra::Rotation3::from_scaled_axis(Vector3::new(phi.cos(), phi.sin(), 0.0) * tilt)
                * nalgebra::Rotation3::from_scaled_axis(Vector3::z() * roll);
            // Spread over the polarization image, as a calibration run should.
            let z: f64 = rng.gen_range(400.0..600.0);
            let centre = Vector3::new(rng.gen_range(-0.2..0.2) * z, rng.gen_range(-0.16..0.16) * z, z);
            let t = centre - r * Vector3::new(55.0, 40.0, 0.0);
            Pose { rotation: r, translation: t }
        })
        .collect()
}

/// Board poses in the TOF frame towards the TOF image's edges.
fn tof_periphery(seed: u64, n: usize) -> Vec<Pose> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|k| {
            let phi: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
            let tilt = rng.gen_range(20f64..40.0).to_radians();
            let r = nalgebra::Rotation3::from_scaled_axis(Vector3::new(phi.cos(), phi.sin(), 0.0) * tilt);
            let z: f64 = rng.gen_range(400.0..600.0);
            let a = k as f64 / n as f64 * std::f64::consts::TAU;
            let centre = Vector3::new(0.5 * z * a.cos(), 0.38 * z * a.sin(), z);
            Pose { rotation: r, translation: centre - r * Vector3::new(55.0, 40.0, 0.0) }
        })
        .collect()
}

fn views(intr: &Intrinsics, poses: &[Pose], noise_px: f64, seed: u64) -> Vec<View> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    poses
        .iter()
        .enumerate()
        .map(|(id, p)| {
            let mut obj = Vec::new();
            let mut img = Vec::new();
            for j in 0..BOARD.inner_rows {
                for i in 0..BOARD.inner_cols {
                    let o = BOARD.object_point(i, j);
                    let q = intr.project(&p.apply(&Vector3::new(o[0], o[1], o[2]))).unwrap();
                    let nu: f64 = rng.sample(StandardNormal);
                    let nv: f64 = rng.sample(StandardNormal);
                    obj.push(o);
                    img.push([q[0] + noise_px * nu, q[1] + noise_px * nv]);
                }
            }
            View { id, obj, img }
        })
        .collect()
}

fn rel(a: f64, b: f64) -> f64 {
    ((a - b) / b).abs()
}

#[test]
fn twenty_noisy_views_recover_the_rig() {
    let poses = board_poses(101, 20, false);
    let tof_from_pol = pol_from_tof_truth().inverse();
    let tof_poses: Vec<Pose> = poses.iter().map(|p| tof_from_pol.compose(p)).collect();
    let pv = views(&pol_truth(), &poses, 0.05, 1);
    let mut tv = views(&tof_truth(), &tof_poses, 0.05, 2);
    // TOF-only views over the TOF's periphery, outside the polarization view.
    let mut extra = views(&tof_truth(), &tof_periphery(202, 10), 0.05, 3);
    for (k, v) in extra.iter_mut().enumerate() {
        v.id = 100 + k;
    }
    tv.extend(extra);
    let pol = calibrate_camera("pol", &pv, 1224, 1024).unwrap();
    let tof = calibrate_camera("tof", &tv, 640, 480).unwrap();
    let cfg = ExtrinsicsConfig::default();
    let ext = calibrate_extrinsics(&BOARD, &pol, &tof, &pv, &tv, &cfg, &mut |_, _, _| {}).unwrap();
    // The polarization camera's Zhang intrinsics, and the TOF's after the joint refinement (what the rig gets).
    for (c, t) in [(pol.intrinsics, pol_truth()), (ext.tof_intrinsics, tof_truth())] {
        for (a, b) in [(c.fx, t.fx), (c.fy, t.fy), (c.cx, t.cx), (c.cy, t.cy)] {
            assert!(rel(a, b) < 1e-3, "{c:?} vs {t:?}");
        }
    }
    let truth = pol_from_tof_truth();
    for m in [&ext.icp, &ext.umeyama_lm, &ext.gwo, &ext.improved_gwo] {
        eprintln!(
            "{}: rms {:.4} mm, rot {:.4} deg, trans {:.3} mm, {:.1} ms",
            m.method,
            m.registration_rms_mm,
            m.pol_from_tof.rotation_error_deg(&truth),
            m.pol_from_tof.translation_error_mm(&truth),
            m.time_ms
        );
    }
    assert!(ext.umeyama_lm.pol_from_tof.rotation_error_deg(&truth) < 0.05);
    assert!(ext.umeyama_lm.pol_from_tof.translation_error_mm(&truth) < 0.5);
    // ICP with the right pairs is Umeyama, the global minimum of eq. 4: the
    // optimisers cannot go below it, and must come close.
    let opt = ext.icp.registration_rms_mm;
    for m in [&ext.gwo, &ext.improved_gwo] {
        assert!(m.registration_rms_mm >= opt - 1e-9 && m.registration_rms_mm <= opt * 1.05, "{}: {}", m.method, opt);
    }
}

#[test]
fn bad_inputs_name_the_views() {
    let poses = board_poses(7, 6, true);
    let pv = views(&pol_truth(), &poses, 0.05, 3);
    match calibrate_camera("pol", &pv, 1224, 1024) {
        Err(CalibError::Degenerate { views, .. }) => assert_eq!(views, vec![0, 1, 2, 3, 4, 5]),
        other => panic!("expected Degenerate, got {other:?}"),
    }
    let poses = board_poses(8, 3, false);
    let pv = views(&pol_truth(), &poses, 0.05, 4);
    let e = calibrate_camera("pol", &pv, 1224, 1024).unwrap_err();
    assert!(matches!(e, CalibError::TooFewViews { got: 3, .. }), "{e}");
    assert!(e.to_string().contains("[0, 1, 2]"), "{e}");

    let poses = board_poses(9, 6, false);
    let tof_poses: Vec<Pose> = poses.iter().map(|p| pol_from_tof_truth().inverse().compose(p)).collect();
    let pv = views(&pol_truth(), &poses, 0.05, 5);
    let tv = views(&tof_truth(), &tof_poses, 0.05, 6);
    let pol = calibrate_camera("pol", &pv, 1224, 1024).unwrap();
    let mut tv: Vec<View> = tv.into_iter().skip(4).collect();
    let more = board_poses(10, 4, false);
    let more: Vec<Pose> = more.iter().map(|p| pol_from_tof_truth().inverse().compose(p)).collect();
    for (k, mut v) in views(&tof_truth(), &more, 0.05, 7).into_iter().enumerate() {
        v.id = 50 + k;
        tv.push(v);
    }
    let tof = calibrate_camera("tof", &tv, 640, 480).unwrap();
    let e = calibrate_extrinsics(&BOARD, &pol, &tof, &pv, &tv, &ExtrinsicsConfig::default(), &mut |_, _, _| {})
        .unwrap_err();
    assert_eq!(e, CalibError::MismatchedViews { pol: 6, tof: 6, joint: vec![4, 5], need: 3 });
    assert!(e.to_string().contains("views [4, 5]"), "{e}");
}
