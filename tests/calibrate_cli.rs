//! `stairsense calibrate` end to end: a synthetic checkerboard run (seed 3;
//! the detector and optimisers were tuned on seed 1, the corner junction fit
//! checked on seeds 1 and 3; seed 5 is the held-out acceptance run)
//! → rig.toml the daemon loads, accuracy against the synth truth, the same
//! seed giving the same rig, and the bad inputs.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use stairsense_drivers::Rig;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_stairsense"))
}

/// This test's scratch directory (one per test thread: `cargo test` runs
/// tests side by side in one process).
fn scratch() -> PathBuf {
    let thread = format!("{:?}", std::thread::current().id()).replace(['(', ')'], "");
    std::env::temp_dir().join(format!("stairsense-calib-{}-{thread}", std::process::id()))
}

fn tmp(name: &str) -> PathBuf {
    let d = scratch();
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

/// Removes the test's scratch directory (dumps of hundreds of MB) when the
/// test ends, failed or not.
struct Scratch;

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(scratch());
    }
}

fn synth(scene: &str, frames: u32, seed: u64, out: &Path) {
    let o = bin()
        .args(["synth", "--scene", scene, "--frames", &frames.to_string(), "--seed", &seed.to_string(), "-o"])
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn calibrate(dump: &Path, rig: &Path, report: &Path, seed: u64) -> Output {
    bin()
        .arg("calibrate")
        .arg(dump)
        .arg("-o")
        .arg(rig)
        .arg("--report")
        .arg(report)
        .args(["--seed", &seed.to_string(), "--quiet"])
        .output()
        .unwrap()
}

/// 24 poses (144 frames): 20 the polarization camera can see (some of them
/// partly), 4 towards the TOF image's edges.
fn synth_run(name: &str, seed: u64) -> PathBuf {
    let dump = tmp(name);
    synth("checkerboard", 144, seed, &dump);
    dump
}

#[test]
fn twenty_views_give_the_rig_within_the_acceptance_bounds() {
    let _scratch = Scratch;
    let dump = synth_run("cb3.mcap", 3);
    let (rig_a, rep_a) = (tmp("rig_a.toml"), tmp("calib_a.json"));
    let out = calibrate(&dump, &rig_a, &rep_a, 7);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    eprintln!("{}", String::from_utf8_lossy(&out.stdout));

    // The daemon's loader reads it.
    let cfg_path = tmp("daemon.toml");
    let cfg_text = format!("[rig]\nfile = {:?}\n", rig_a.display().to_string());
    std::fs::write(&cfg_path, &cfg_text).unwrap();
    let cfg = stairsense::config::Config::parse(&cfg_path, &cfg_text).unwrap();
    let rig = stairsense::sources::recording_rig(&cfg, None).unwrap();
    let truth = stairsense_drivers::dump::DumpReader::open(&dump).unwrap().info().rig.clone().unwrap();

    // The acceptance bounds (seed 3 was used to develop the corner junction
    // fit; the held-out check is `acceptance_on_a_held_out_seed`).
    assert_eq!((rig.pol_left.width, rig.pol_left.height), (truth.pol_left.width, truth.pol_left.height));
    assert_eq!((rig.tof.width, rig.tof.height), (truth.tof.width, truth.tof.height));
    check_intrinsics("pol", &rig.pol_left, &truth.pol_left);
    check_intrinsics("tof", &rig.tof, &truth.tof);
    let (e, t) = poses(&rig, &truth);
    assert!(e.rotation_error_deg(&t) <= 0.05, "rotation off by {:.4} deg", e.rotation_error_deg(&t));
    assert!(e.translation_error_mm(&t) <= 0.5, "translation off by {:.3} mm", e.translation_error_mm(&t));

    let rep: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&rep_a).unwrap()).unwrap();
    let reg = rep["registration_rms_mm"].as_f64().unwrap();
    assert!(reg <= 0.2, "3D registration error {reg} mm");
    assert_eq!(rep["methods"].as_array().unwrap().len(), 4);
    assert!(rep["views"].as_array().unwrap().len() >= 20);
    assert!(rep["joint_views"].as_array().unwrap().len() >= 15, "{}", rep["joint_views"]);
    assert!(rep["views"][0]["pol"]["rms_px"].is_number());

    // Same seed, same rig file; the PNG exists.
    let (rig_b, rep_b) = (tmp("rig_b.toml"), tmp("calib_b.json"));
    let out = calibrate(&dump, &rig_b, &rep_b, 7);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(std::fs::read_to_string(&rig_a).unwrap(), std::fs::read_to_string(&rig_b).unwrap());
    assert!(Rig::from_toml(&std::fs::read_to_string(&rig_b).unwrap()).is_ok());
    assert!(rig_a.with_extension("residuals.png").exists());
}

fn check_intrinsics(name: &str, est: &stairsense_drivers::CameraModel, t: &stairsense_drivers::CameraModel) {
    let pct = |a: f64, b: f64| 100.0 * ((a - b) / b).abs();
    for (what, a, b) in [("fx", est.fx, t.fx), ("fy", est.fy, t.fy), ("cx", est.cx, t.cx), ("cy", est.cy, t.cy)] {
        assert!(pct(a, b) <= 0.1, "{name} {what}: {a} against {b} ({:.3} %)", pct(a, b));
    }
}

fn poses(rig: &Rig, truth: &Rig) -> (stairsense_calib::Pose, stairsense_calib::Pose) {
    let e = stairsense_calib::Pose::from_rows(rig.pol_from_tof.rotation, rig.pol_from_tof.translation_mm);
    let t = stairsense_calib::Pose::from_rows(truth.pol_from_tof.rotation, truth.pol_from_tof.translation_mm);
    (e, t)
}

/// The acceptance bounds on seed 5, a seed nothing was tuned or checked on
/// before this test was written (the junction fit was developed on seeds 1
/// and 3): both cameras' intrinsics within 0.1 %, pol_from_tof within 0.05° and
/// 0.5 mm, 3D registration within 0.2 mm. Measured: TOF intrinsics 0.031 %,
/// polarization 0.034 %, rotation 0.009°, translation 0.150 mm, registration
/// 0.048 mm (docs/PERFORMANCE.md, Calibration).
#[test]
fn acceptance_on_a_held_out_seed() {
    let _scratch = Scratch;
    let dump = synth_run("cb5_acc.mcap", 5);
    let (rig_path, rep) = (tmp("rig_acc.toml"), tmp("calib_acc.json"));
    let out = calibrate(&dump, &rig_path, &rep, 7);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let rig = Rig::from_toml(&std::fs::read_to_string(&rig_path).unwrap()).unwrap();
    let truth = stairsense_drivers::dump::DumpReader::open(&dump).unwrap().info().rig.clone().unwrap();
    check_intrinsics("pol", &rig.pol_left, &truth.pol_left);
    check_intrinsics("tof", &rig.tof, &truth.tof);
    let (e, t) = poses(&rig, &truth);
    assert!(e.rotation_error_deg(&t) <= 0.05, "rotation off by {:.4} deg", e.rotation_error_deg(&t));
    assert!(e.translation_error_mm(&t) <= 0.5, "translation off by {:.3} mm", e.translation_error_mm(&t));
    let rep: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&rep).unwrap()).unwrap();
    let reg = rep["registration_rms_mm"].as_f64().unwrap();
    assert!(reg <= 0.2, "3D registration error {reg} mm");
}

#[test]
fn no_board_is_a_clear_error() {
    let _scratch = Scratch;
    let dump = tmp("wall.mcap");
    synth("wall", 6, 2, &dump);
    let out = calibrate(&dump, &tmp("rig_wall.toml"), &tmp("wall.json"), 0);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no board found in any view") && err.contains("view 0"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn too_few_views_names_them() {
    let _scratch = Scratch;
    let dump = tmp("cb_short.mcap");
    synth("checkerboard", 18, 4, &dump);
    let out = calibrate(&dump, &tmp("rig_short.toml"), &tmp("short.json"), 0);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    // Poses 0–2; pose 2 is one of the TOF-edge poses, outside the polarization view.
    assert!(err.contains("polarization camera: 2 usable views (views [0, 1]), at least 4 needed"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn a_bad_board_argument_is_rejected() {
    let _scratch = Scratch;
    let out = bin().args(["calibrate", "nothing.mcap", "-o", "x.toml", "--board", "12by9"]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--board 12by9"), "{err}");
}
