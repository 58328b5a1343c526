//! Criterion benchmarks of the detector (issue 7) on one thread: the fusion
//! front end alone (area resampling of 1224×1024 intensity and DoP planes,
//! eq. 2, letterbox) and the whole frame (front end, YOLO11n on ONNX Runtime
//! and post-processing) at 320×320, and at 640×640 when a 640 model is given.
//! Models: STAIRSENSE_DETECT_MODEL (default models/stairs-yolo11n-320.onnx),
//! STAIRSENSE_DETECT_MODEL_640 (e.g. an export of yolo11n.yaml at 640).
//! The runtime: ORT_DYLIB_PATH or the onnxruntime wheel in .venv; without one
//! only the front end is measured.

use std::path::PathBuf;

use criterion::{criterion_group, criterion_main, Criterion};
use stairsense::detect::{find_in_venv, Detector, DetectorOptions, FusionWeights, PlaneInput, Preprocessor, Runtime};

fn planes() -> (usize, usize, Vec<f32>, Vec<f32>) {
    let (w, h) = (1224, 1024);
    let intensity = (0..w * h).map(|i| ((i % w) ^ (i / w)) as f32 % 255.0).collect();
    let dop = (0..w * h).map(|i| (i % 97) as f32 / 400.0).collect();
    (w, h, intensity, dop)
}

fn bench(c: &mut Criterion) {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let (w, h, intensity, dop) = planes();
    let input = PlaneInput::Polar { width: w, height: h, intensity: &intensity, dop: &dop, max_code: 255.0 };
    let mut g = c.benchmark_group("detect");
    g.sample_size(20);
    for side in [320, 640] {
        let mut pre = Preprocessor::new(w, h, side, side);
        g.bench_function(format!("fusion_letterbox/{side}"), |b| {
            b.iter(|| {
                let _ = pre.load(std::hint::black_box(&input));
                pre.fuse(FusionWeights::FIXED, false);
            })
        });
    }
    let lib = std::env::var_os("ORT_DYLIB_PATH").map(PathBuf::from).or_else(|| find_in_venv(&root.join(".venv")));
    let Some(rt) = lib.and_then(|l| Runtime::load(&l).ok()) else {
        eprintln!("detect bench: no ONNX Runtime library (ORT_DYLIB_PATH or .venv): front end only");
        g.finish();
        return;
    };
    let m320 = std::env::var_os("STAIRSENSE_DETECT_MODEL")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("models/stairs-yolo11n-320.onnx"));
    let fusion = root.join("models/fusion-mlp.onnx");
    let models = [Some(m320), std::env::var_os("STAIRSENSE_DETECT_MODEL_640").map(PathBuf::from)];
    for m in models.into_iter().flatten() {
        let fusion = fusion.is_file().then_some(fusion.as_path());
        let Ok(mut det) = Detector::load(rt, &m, fusion, DetectorOptions::default()) else {
            eprintln!("detect bench: cannot load {}", m.display());
            continue;
        };
        let (iw, ih) = det.input_size();
        g.bench_function(format!("frame/{iw}x{ih}"), |b| {
            b.iter(|| {
                let _ = std::hint::black_box(det.detect(&input));
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
