//! The detector on ONNX Runtime with tiny models of known output
//! (tests/data/detect/make_test_models.py): both output layouts, class-aware
//! NMS through a real session, the stage thread, and every bad-input case
//! (missing library, missing model, wrong shape, not YOLO, bad metadata).
//!
//! Needs libonnxruntime: ORT_DYLIB_PATH, or the onnxruntime wheel in .venv
//! (scripts/setup.sh installs it). Without it each test says why and skips.

use std::path::{Path, PathBuf};

use stairsense::depth::Verdict;
use stairsense::detect::{
    find_in_venv, DetectError, DetectStage, DetectStageConfig, Detector, DetectorOptions, DetectorState, FusionModel,
    OutputLayout, PlaneInput, Runtime,
};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn data(name: &str) -> PathBuf {
    root().join("tests/data/detect").join(name)
}

/// The runtime library, or None (with the reason printed) when this machine has none.
fn runtime() -> Option<&'static Runtime> {
    let lib = std::env::var_os("ORT_DYLIB_PATH")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .or_else(|| find_in_venv(&root().join(".venv")));
    let Some(lib) = lib else {
        eprintln!("skipping: no ONNX Runtime library (set ORT_DYLIB_PATH or run scripts/setup.sh)");
        return None;
    };
    Some(Runtime::load(&lib).unwrap_or_else(|e| panic!("{}: {e}", lib.display())))
}

fn gray(w: usize, h: usize) -> Vec<f32> {
    (0..w * h).map(|i| (i % w) as f32 / w as f32).collect()
}

fn load(rt: &Runtime, name: &str) -> Result<Detector, DetectError> {
    Detector::load(rt, &data(name), None, DetectorOptions::default())
}

#[test]
fn raw_layout_threshold_and_class_aware_nms_through_a_session() {
    let Some(rt) = runtime() else { return };
    let mut det = load(rt, "raw_const.onnx").unwrap();
    assert_eq!(det.input_size(), (64, 64));
    assert_eq!(det.layout(), OutputLayout::Raw { classes: 2, anchors: 84 });
    assert_eq!(det.names(), ["upstairs", "downstairs"]);
    // A 64×64 image: no letterbox scaling, so boxes come back as the model gave them.
    let g = gray(64, 64);
    let dets = det.detect(&PlaneInput::Gray { width: 64, height: 64, gray: &g }).unwrap().to_vec();
    let got: Vec<(u32, f32)> = dets.iter().map(|d| (d.class, d.score)).collect();
    assert_eq!(got, [(0, 0.9), (1, 0.7)], "{dets:?}");
    assert_eq!(dets[0].bbox_px, [22.0, 22.0, 42.0, 42.0]);
    // A 128×64 image: letterboxed (scale 0.5, pad_y 16), boxes mapped back.
    let g = gray(128, 64);
    let dets = det.detect(&PlaneInput::Gray { width: 128, height: 64, gray: &g }).unwrap().to_vec();
    assert_eq!(dets[0].bbox_px, [44.0, 12.0, 84.0, 52.0]);
}

#[test]
fn nms_export_layout() {
    let Some(rt) = runtime() else { return };
    let mut det = load(rt, "nms_const.onnx").unwrap();
    assert_eq!(det.layout(), OutputLayout::Nms { rows: 3 });
    let g = gray(64, 64);
    let dets = det.detect(&PlaneInput::Gray { width: 64, height: 64, gray: &g }).unwrap().to_vec();
    assert_eq!(dets.len(), 1);
    assert_eq!((dets[0].class, dets[0].score, dets[0].bbox_px), (1, 0.95, [8.0, 16.0, 40.0, 48.0]));
}

#[test]
fn polar_planes_are_fused_into_the_input() {
    let Some(rt) = runtime() else { return };
    let mut det = load(rt, "raw_const.onnx").unwrap();
    let (w, h) = (64, 64);
    let intensity = vec![127.5; w * h];
    let dop = vec![0.125; w * h];
    det.detect(&PlaneInput::Polar { width: w, height: h, intensity: &intensity, dop: &dop, max_code: 255.0 }).unwrap();
    // No fusion model: the fixed weights, on P = 0.125/0.25 = 0.5 and I = 127.5/255 = 0.5.
    let wt = det.weights();
    assert_eq!(wt, stairsense::detect::FusionWeights::FIXED);
    let want = wt.dop * 0.5 + wt.intensity * 0.5;
    assert!(det.input_tensor().iter().all(|v| (v - want).abs() < 1e-6));
    assert_eq!(det.input_tensor().len(), 3 * 64 * 64);
}

#[test]
fn bad_models_are_clear_errors() {
    let Some(rt) = runtime() else { return };
    type Kind = fn(&DetectError) -> bool;
    let cases: [(&str, Kind, &str); 8] = [
        ("missing.onnx", |e| matches!(e, DetectError::ModelMissing { .. }), "not found"),
        ("truncated.onnx", |e| matches!(e, DetectError::ModelLoad { .. }), "cannot load"),
        ("wrong_input.onnx", |e| matches!(e, DetectError::NotYolo { .. }), "[1, 3, H, W]"),
        ("not_yolo.onnx", |e| matches!(e, DetectError::NotYolo { .. }), "output shape"),
        ("no_names.onnx", |e| matches!(e, DetectError::NotYolo { .. }), "no `names`"),
        ("bad_names.onnx", |e| matches!(e, DetectError::Names { .. }), "quoted string"),
        ("segment_task.onnx", |e| matches!(e, DetectError::NotYolo { .. }), "segment"),
        ("class_mismatch.onnx", |e| matches!(e, DetectError::NotYolo { .. }), "lists 3 classes"),
    ];
    for (name, kind, needle) in cases {
        let e = load(rt, name).err().unwrap_or_else(|| panic!("{name} loaded"));
        let msg = e.to_string();
        assert!(kind(&e), "{name}: {e:?}");
        assert!(msg.contains(needle) && msg.contains(name), "{name}: {msg}");
    }
    // A detector given as the fusion model, and a missing fusion model.
    let e = FusionModel::load(rt, &data("raw_const.onnx")).err().unwrap();
    assert!(matches!(e, DetectError::NotFusion { .. }), "{e:?}");
    let e = Detector::load(rt, &data("raw_const.onnx"), Some(&data("nope.onnx")), DetectorOptions::default())
        .err()
        .unwrap();
    assert!(matches!(e, DetectError::ModelMissing { .. }), "{e:?}");
}

#[test]
fn bad_planes_are_errors_not_panics() {
    let Some(rt) = runtime() else { return };
    let mut det = load(rt, "raw_const.onnx").unwrap();
    let short = vec![0.0; 10];
    assert!(det.detect(&PlaneInput::Gray { width: 64, height: 64, gray: &short }).is_err());
    let ok = vec![0.0; 64 * 64];
    let p = PlaneInput::Polar { width: 64, height: 64, intensity: &ok, dop: &short, max_code: 255.0 };
    assert!(det.detect(&p).is_err());
    // NaN planes: clamped away, no panic, no NaN in the input.
    let nan = vec![f32::NAN; 64 * 64];
    det.detect(&PlaneInput::Polar { width: 64, height: 64, intensity: &nan, dop: &nan, max_code: 255.0 }).unwrap();
    assert!(det.input_tensor().iter().all(|v| v.is_finite()));
}

#[test]
fn missing_runtime_library_is_a_typed_error() {
    // Checked before ONNX Runtime is touched, so this holds in any process.
    let e = Runtime::load(Path::new("/nonexistent/libonnxruntime.so")).unwrap_err();
    assert!(matches!(e, DetectError::RuntimeMissing { .. }), "{e:?}");
    let e = stairsense::detect::resolve_library(Some(Path::new("/nonexistent/lib.so"))).unwrap_err();
    assert!(e.to_string().contains("detector.runtime_library"), "{e}");
}

fn stage_config(model: &str, every: u32) -> DetectStageConfig {
    DetectStageConfig {
        model: data(model),
        fusion_model: None,
        runtime_library: std::env::var_os("ORT_DYLIB_PATH")
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
            .or_else(|| find_in_venv(&root().join(".venv"))),
        detector: DetectorOptions::default(),
        every_n_frames: every,
        up_class: "upstairs".into(),
        down_class: "downstairs".into(),
    }
}

#[test]
fn stage_runs_on_its_thread_at_its_rate() {
    let Some(_) = runtime() else { return };
    let stage = DetectStage::start(&stage_config("raw_const.onnx", 2), 64, 64).unwrap();
    assert_eq!(stage.latest(), None);
    let (i, d) = (vec![100.0; 64 * 64], vec![0.05; 64 * 64]);
    let planes = PlaneInput::Polar { width: 64, height: 64, intensity: &i, dop: &d, max_code: 255.0 };
    assert!(!stage.offer(1, &planes), "odd frames are off the rate");
    let t0 = std::time::Instant::now();
    while !stage.offer(2, &planes) {
        assert!(t0.elapsed().as_secs() < 10);
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let latest = loop {
        if let Some(l) = stage.latest() {
            break l;
        }
        assert!(t0.elapsed().as_secs() < 10, "no result");
        std::thread::sleep(std::time::Duration::from_millis(5));
    };
    assert_eq!(latest.frame_seq, 2);
    assert_eq!(latest.verdict, Verdict::Upstairs);
    assert_eq!(latest.roi_px, Some([22.0, 22.0, 42.0, 42.0]));
    let h = stage.health();
    assert!(h.running && h.done == 1 && h.skipped_rate == 1 && h.failed == 0, "{h:?}");
}

#[test]
fn stage_without_runtime_or_model_does_not_start() {
    let mut cfg = stage_config("raw_const.onnx", 1);
    cfg.runtime_library = Some(PathBuf::from("/nonexistent/libonnxruntime.so"));
    let e = DetectStage::start(&cfg, 64, 64).err().unwrap();
    assert!(matches!(e, DetectError::RuntimeMissing { .. }), "{e:?}");
    if runtime().is_none() {
        return;
    }
    let e = DetectStage::start(&stage_config("missing.onnx", 1), 64, 64).err().unwrap();
    assert!(matches!(e, DetectError::ModelMissing { .. }), "{e:?}");
}

#[test]
fn daemon_state_is_off_with_the_reason_and_never_fails() {
    use stairsense::config::DetectorConfig;
    let off = DetectorState::from_config(&DetectorConfig::default(), 64, 64);
    assert!(off.stage().is_none());
    assert!(off.health_line().contains("no detector.model configured"), "{}", off.health_line());
    let cfg = DetectorConfig {
        model: Some(data("raw_const.onnx")),
        runtime_library: Some(PathBuf::from("/nonexistent/libonnxruntime.so")),
        ..DetectorConfig::default()
    };
    let off = DetectorState::from_config(&cfg, 64, 64);
    assert!(off.stage().is_none());
    let line = off.health_line();
    assert!(line.contains("ONNX Runtime library not found") && line.contains("depth-only"), "{line}");
    if runtime().is_none() {
        return;
    }
    let cfg = DetectorConfig {
        model: Some(data("not_yolo.onnx")),
        runtime_library: stage_config("x", 1).runtime_library,
        ..DetectorConfig::default()
    };
    let off = DetectorState::from_config(&cfg, 64, 64);
    assert!(off.health_line().contains("not an ultralytics YOLO detect model"), "{}", off.health_line());
    let cfg = DetectorConfig {
        model: Some(data("raw_const.onnx")),
        runtime_library: stage_config("x", 1).runtime_library,
        ..DetectorConfig::default()
    };
    let on = DetectorState::from_config(&cfg, 64, 64);
    assert!(on.stage().is_some());
    assert!(on.health_line().starts_with("detector on"), "{}", on.health_line());
}
