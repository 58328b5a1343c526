//! Issue 8 acceptance on synthetic frames (realistic polarization + TOF
//! noise). Tuning used seeds 0, 1, 2 (V-plate) and 1 (upstairs) only; the
//! asserted cases use seeds never looked at while tuning.

use stairsense::recon_eval::{err_stats, frame_roi, render_frame, run, stereo_standin, Frame, Inputs, StereoStandIn};
use stairsense_hw_mocks::synth::Scene;
use stairsense_recon::surface::{Disambiguation, ReconParams, Solver, Status};

fn plate(f: &Frame) -> impl Fn(usize, [f32; 3]) -> bool + '_ {
    // Plate pixels: the plates' normals have |n_x| = cos(V/2) ≥ 0.7; wall and floor have n_x ≈ 0.
    |_, n| n[0].abs() > 0.5 && f.v_angle_deg.is_some()
}

fn explore(scene: Scene, seed: u64, dist: Option<f64>) {
    let f = render_frame(scene, seed, dist, 0).unwrap();
    let roi = frame_roi(&f, 600, 500);
    let st = stereo_standin(&f, &roi, &StereoStandIn::default(), seed);
    let all = |_: usize, _: [f32; 3]| true;
    println!("scene {scene:?} seed {seed} V {:?} roi {roi:?}", f.v_angle_deg);
    let stereo_e = err_stats(&st.0, &f, &roi, all);
    println!("  stereo stand-in alone: {stereo_e:?}");
    for (name, p, inp) in [
        ("full screened", ReconParams::default(), Inputs { stereo: true, tof: true }),
        ("tof only", ReconParams::default(), Inputs { stereo: false, tof: true }),
        ("stereo only", ReconParams { disambiguation: Disambiguation::StereoOnly, ..ReconParams::default() }, Inputs { stereo: true, tof: false }),
        ("no disamb", ReconParams { disambiguation: Disambiguation::None, ..ReconParams::default() }, Inputs { stereo: true, tof: true }),
        ("dct", ReconParams { solver: Solver::Dct, ..ReconParams::default() }, Inputs { stereo: true, tof: true }),
        ("fc", ReconParams { solver: Solver::FrankotChellappa, ..ReconParams::default() }, Inputs { stereo: true, tof: true }),
    ] {
        let (out, tofp, status) = run(&f, roi, p, inp, &st).unwrap();
        let e = err_stats(&out.depth_mm, &f, &roi, all);
        let ep = err_stats(&out.depth_mm, &f, &roi, plate(&f));
        let et = err_stats(&tofp, &f, &roi, all);
        println!("  {name}: {status:?} all {e:?}\n     tof prior {et:?}\n     stats {:?}", out.stats);
        let _ = ep;
        let mut worst = (0.0f32, 0usize);
        let mut over = 0;
        for y in 0..roi.height { for x in 0..roi.width {
            let gi = (roi.row0 + y) * f.cam.width as usize + roi.col0 + x;
            let e = (out.depth_mm[y * roi.width + x] - f.truth_depth_mm[gi]).abs();
            if e.is_finite() { if e > worst.0 { worst = (e, y * roi.width + x); } if e > 0.8 { over += 1; } }
        }}
        let inner = err_stats(&out.depth_mm, &f, &roi, |gi, _| { let (x, y) = (gi % f.cam.width as usize - roi.col0, gi / f.cam.width as usize - roi.row0); x >= 10 && y >= 10 && x + 10 < roi.width && y + 10 < roi.height });
        println!("     worst {} at ({}, {}) src {} holes? over0.8 {over}; inner(10px border) mean {:.3} max {:.3}", worst.0, worst.1 % roi.width, worst.1 / roi.width, out.stats.pol_fraction, inner.mean_abs_mm, inner.max_abs_mm);
    }
}

#[test]
#[ignore]
fn explore_tuning_seeds() {
    for s in [2u64, 1, 0] {
        explore(Scene::Vplate, s, None);
    }
    explore(Scene::Upstairs, 1, Some(1.5));
}

#[test]
fn status_is_ok_with_everything() {
    let f = render_frame(Scene::Vplate, 14, None, 0).unwrap();
    let roi = frame_roi(&f, 600, 500);
    let st = stereo_standin(&f, &roi, &StereoStandIn::default(), 14);
    let (_, _, status) = run(&f, roi, ReconParams::default(), Inputs { stereo: true, tof: true }, &st).unwrap();
    assert_eq!(status, Status::Ok);
}
