//! `stairsense detect` / `eval-detect` as a user meets them: boxes on a dump
//! frame and on a PNG, the annotated picture and raw tensors, and clear
//! errors (never a panic) for a missing model, a non-YOLO model, a missing
//! or broken runtime library, and a bad [detector] config (exit 2).
//! Uses the tiny models of tests/data/detect; the runtime from ORT_DYLIB_PATH
//! or the onnxruntime wheel in .venv (skips with the reason without one).

use std::path::PathBuf;
use std::process::{Command, Output};

use stairsense::detect::find_in_venv;

fn repo(p: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// This test's scratch directory (one per test thread: `cargo test` runs
/// tests side by side in one process).
fn scratch() -> PathBuf {
    let thread = format!("{:?}", std::thread::current().id()).replace(['(', ')'], "");
    std::env::temp_dir().join(format!("stairsense-detect-cli-{}-{thread}", std::process::id()))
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

fn ort() -> Option<PathBuf> {
    let lib = std::env::var_os("ORT_DYLIB_PATH")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .or_else(|| find_in_venv(&repo(".venv")));
    if lib.is_none() {
        eprintln!("skipping: no ONNX Runtime library (set ORT_DYLIB_PATH or run scripts/setup.sh)");
    }
    lib
}

/// `stairsense detect` with the runtime given explicitly (no ORT_DYLIB_PATH from outside).
fn detect(runtime: &std::path::Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_stairsense"))
        .env_remove("ORT_DYLIB_PATH")
        .arg("detect")
        .arg("--runtime")
        .arg(runtime)
        .args(args)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn model(name: &str) -> String {
    repo("tests/data/detect").join(name).display().to_string()
}

#[test]
fn boxes_json_picture_and_raw_tensors_from_a_dump() {
    let _scratch = Scratch;
    let Some(lib) = ort() else { return };
    let dump = repo("hw-mocks/dumps/upstairs.mcap").display().to_string();
    let png = tmp("annotated.png");
    let raw = tmp("raw");
    let out = detect(
        &lib,
        &[
            "--model",
            &model("raw_const.onnx"),
            &dump,
            "--json",
            "--frame",
            "1",
            "--out",
            &png.display().to_string(),
            "--raw-out",
            &raw.display().to_string(),
        ],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(j["input_size"], serde_json::json!([64, 64]));
    assert_eq!(j["fusion"], "fixed");
    let dets = j["detections"].as_array().unwrap();
    let names: Vec<&str> = dets.iter().map(|d| d["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["upstairs", "downstairs"]);
    // The model's box (22..42 of 64, letterbox scale 64/1224) in the products' pixels.
    let b: Vec<f64> = dets[0]["bbox_px"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let k = 1224.0 / 64.0;
    assert!((b[0] - 22.0 * k).abs() < 0.5 && (b[2] - 42.0 * k).abs() < 0.5, "{b:?}");
    assert_eq!(j["truth"]["label"], "upstairs");
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    let input = std::fs::read(raw.join("input.npy")).unwrap();
    let output = std::fs::read(raw.join("output.npy")).unwrap();
    assert_eq!(&input[..6], b"\x93NUMPY");
    let header = |b: &[u8]| 10 + u16::from_le_bytes([b[8], b[9]]) as usize;
    assert_eq!(input.len() - header(&input), 3 * 64 * 64 * 4);
    assert_eq!(output.len() - header(&output), 6 * 84 * 4);

    // The annotated PNG back in as a grey image: same size as the input, boxes found.
    let out = detect(&lib, &["--model", &model("raw_const.onnx"), &png.display().to_string()]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("upstairs") && text.contains("0.900"), "{text}");
}

#[test]
fn bad_inputs_are_clear_errors_never_panics() {
    let _scratch = Scratch;
    let Some(lib) = ort() else { return };
    let dump = repo("hw-mocks/dumps/flat.mcap").display().to_string();
    let fake = tmp("libfake-onnxruntime.so");
    std::fs::write(&fake, "not a shared library\n").unwrap();
    let not_png = tmp("not.png");
    std::fs::write(&not_png, "hello").unwrap();
    let cases: Vec<(PathBuf, Vec<String>, &str)> = vec![
        (lib.clone(), vec!["--model".into(), model("missing.onnx"), dump.clone()], "model file not found"),
        (lib.clone(), vec!["--model".into(), model("not_yolo.onnx"), dump.clone()], "not an ultralytics YOLO"),
        (lib.clone(), vec!["--model".into(), model("wrong_input.onnx"), dump.clone()], "[1, 3, H, W]"),
        (
            lib.clone(),
            vec!["--model".into(), model("raw_const.onnx"), dump.clone(), "--frame".into(), "9".into()],
            "frame 9 not found",
        ),
        (lib.clone(), vec!["--model".into(), model("raw_const.onnx"), not_png.display().to_string()], "not a PNG"),
        (
            fake.clone(),
            vec!["--model".into(), model("raw_const.onnx"), dump.clone()],
            "not a usable ONNX Runtime library",
        ),
        (
            repo("nope/libonnxruntime.so"),
            vec!["--model".into(), model("raw_const.onnx"), dump.clone()],
            "ONNX Runtime library not found",
        ),
    ];
    for (runtime, args, needle) in cases {
        let args: Vec<&str> = args.iter().map(|s| s.as_str()).collect();
        let out = detect(&runtime, &args);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

#[test]
fn a_bad_detector_config_exits_2_naming_the_key() {
    let _scratch = Scratch;
    let cfg = tmp("bad-detector.toml");
    std::fs::write(&cfg, "[detector]\nscore_threshold = 3\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_stairsense"))
        .args(["detect", "--config"])
        .arg(&cfg)
        .arg(repo("hw-mocks/dumps/flat.mcap"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("detector.score_threshold"), "{}", stderr(&out));
}

#[test]
fn eval_detect_scores_algorithm_1_on_dumps() {
    let _scratch = Scratch;
    let Some(lib) = ort() else { return };
    // raw_const.onnx says "upstairs" on every frame: right on upstairs.mcap
    // (3 pol frames → 2 scored), wrong on flat.mcap (2 → 1).
    let out = Command::new(env!("CARGO_BIN_EXE_stairsense"))
        .env_remove("ORT_DYLIB_PATH")
        .args(["eval-detect", "--json", "--runtime"])
        .arg(&lib)
        .args(["--model", &model("raw_const.onnx")])
        .arg(repo("hw-mocks/dumps/upstairs.mcap"))
        .arg(repo("hw-mocks/dumps/flat.mcap"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(j["summary"]["frames"], 3);
    assert_eq!(j["summary"]["detector_correct"], 2);
    let frames = j["frames"].as_array().unwrap();
    assert!(frames.iter().all(|f| f["detector"] == "upstairs"));
    // Algorithm 1: front and back agree on stairs → the detector's verdict, whatever the depth says.
    assert!(frames.iter().all(|f| f["combined"] == "upstairs"));
}

/// The daemon's pipeline with the default model: the detector runs beside
/// the depth stage (replay verdicts as usual); without its runtime the
/// replay still runs, depth-only, and says so.
#[test]
fn the_pipeline_runs_with_the_detector_and_depth_only_without_its_runtime() {
    let _scratch = Scratch;
    let cfg = tmp("detector.toml");
    let model = repo("models/stairs-yolo11n-320.onnx");
    let fusion = repo("models/fusion-mlp.onnx");
    let replay = |runtime: Option<&std::path::Path>| {
        let mut text = format!(
            "[detector]\nmodel = \"{}\"\nfusion_model = \"{}\"\nevery_n_frames = 1\n",
            model.display(),
            fusion.display()
        );
        if let Some(r) = runtime {
            text.push_str(&format!("runtime_library = \"{}\"\n", r.display()));
        } else {
            text.push_str("runtime_library = \"/nonexistent/libonnxruntime.so\"\n");
        }
        std::fs::write(&cfg, text).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_stairsense"))
            .env_remove("ORT_DYLIB_PATH")
            .args(["replay", "--fast", "--no-publish", "--loop", "--max-frames", "35", "--config"])
            .arg(&cfg)
            .arg(repo("hw-mocks/dumps/upstairs.mcap"))
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        (String::from_utf8_lossy(&out.stdout).into_owned(), String::from_utf8_lossy(&out.stderr).into_owned())
    };
    let (text, log) = replay(None);
    assert!(text.contains("detector off") && text.contains("depth-only"), "{text}");
    assert!(log.contains("detector off"), "{log}");
    assert!(text.contains("against the truth (upstairs)"), "{text}");
    let Some(lib) = ort() else { return };
    let (text, log) = replay(Some(&lib));
    assert!(log.contains("detector on"), "{log}");
    assert!(!text.contains("detector off"), "{text}");
    assert!(text.contains("stairs verdict (stable, per frame)"), "{text}");
}

/// The detector's ROI feeds the reconstruction: on a stereo dump with the
/// default model the reconstruction window moves onto the detected stairs
/// (the box it followed is in the report), and stays at its configured
/// place with `follow_detector = false`. Lossless replay stays
/// deterministic with the detector on.
#[test]
fn the_reconstruction_window_follows_the_detected_stairs() {
    let _scratch = Scratch;
    let Some(lib) = ort() else { return };
    let dump = tmp("follow.mcap");
    let st = Command::new(env!("CARGO_BIN_EXE_stairsense"))
        .args(["synth", "--scene", "upstairs", "--frames", "12", "--seed", "31", "--right", "-o"])
        .arg(&dump)
        .status()
        .unwrap();
    assert!(st.success());
    let home = [312u32, 262, 600, 500];
    let run = |follow: bool, recon: bool| -> Vec<serde_json::Value> {
        let cfg = tmp(&format!("follow-{follow}-{recon}.toml"));
        std::fs::write(
            &cfg,
            format!(
                "[detector]\nmodel = \"{}\"\nfusion_model = \"{}\"\nruntime_library = \"{}\"\nevery_n_frames = 1\n\
                 [recon]\nenabled = {recon}\nevery_n_frames = 1\nfollow_detector = {follow}\n",
                repo("models/stairs-yolo11n-320.onnx").display(),
                repo("models/fusion-mlp.onnx").display(),
                lib.display()
            ),
        )
        .unwrap();
        let report = tmp(&format!("follow-{follow}-{recon}.json"));
        let out = Command::new(env!("CARGO_BIN_EXE_stairsense"))
            .env_remove("ORT_DYLIB_PATH")
            .args(["replay", "--fast", "--no-publish", "--config"])
            .arg(&cfg)
            .arg("--report")
            .arg(&report)
            .arg(&dump)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
        v["frames"].as_array().unwrap().clone()
    };
    let recon = |frames: &[serde_json::Value]| -> Vec<serde_json::Value> {
        frames.iter().filter_map(|f| f.get("recon").cloned()).collect()
    };
    let roi = |e: &serde_json::Value| -> [u32; 4] { serde_json::from_value(e["roi"].clone()).unwrap() };
    let frames = run(true, true);
    let entries = recon(&frames);
    assert!(!entries.is_empty());
    // The window moves only when a frame is reconstructed: from where the last one left it.
    let (mut followed, mut at) = (0, home);
    for e in &entries {
        let want = match e["target_px"].as_array() {
            Some(_) => {
                let b: [f32; 4] = serde_json::from_value(e["target_px"].clone()).unwrap();
                followed += 1;
                stairsense::recon::follow(b, at, [1224, 1024])
            }
            None => home,
        };
        assert_eq!(roi(e), want, "{e}");
        at = want;
    }
    // The stairs are in view throughout: once the detector has a box, the window is on it.
    assert!(followed >= entries.len() / 2, "{followed} of {} reconstructions followed a box", entries.len());
    assert!(entries.iter().any(|e| roi(e) != home), "the window never moved: {entries:?}");
    let fixed = recon(&run(false, true));
    assert!(fixed.iter().all(|e| roi(e) == home && e["target_px"].is_null()), "{fixed:?}");
    // Lossless replay with the detector: the same dump, the same output
    // (verdicts, steps, windows, surfaces' errors), timings aside; also
    // without the reconstruction pacing the replay, where a detector that
    // skipped frames while busy would crop the depth differently per run.
    let untimed = |frames: &[serde_json::Value]| -> Vec<serde_json::Value> {
        frames
            .iter()
            .map(|f| {
                let mut f = f.clone();
                let o = f.as_object_mut().unwrap();
                o.remove("times");
                o.remove("latency_us");
                if let Some(r) = o.get_mut("recon").and_then(|r| r.as_object_mut()) {
                    r.remove("stereo_us");
                    r.remove("recon_us");
                }
                f
            })
            .collect()
    };
    assert_eq!(untimed(&frames), untimed(&run(true, true)), "two replays of one dump differ");
    let fast = untimed(&run(true, false));
    assert_eq!(fast, untimed(&run(true, false)), "two replays of one dump differ (no reconstruction)");
}
