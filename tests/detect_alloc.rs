//! Allocations per detector frame, counted by a global allocator (Rust side
//! only: ONNX Runtime's C++ allocations do not pass through it). The front
//! end (resampling, eq. 2, letterbox) and the post-processing allocate
//! nothing once set up; a whole `Detector::detect` allocates only what the
//! `ort` wrapper needs per `Session::run` (its input list and output map),
//! a fixed number that this test pins so a regression shows. One test in
//! this binary, so nothing else allocates concurrently.

use std::path::PathBuf;

use stairsense::detect::letterbox::Letterbox;
use stairsense::detect::postprocess::postprocess;
use stairsense::detect::{
    find_in_venv, Detector, DetectorOptions, FusionWeights, OutputLayout, PlaneInput, PostOptions, Preprocessor,
    Runtime,
};
use stairsense_hw_mocks::alloc_probe::{self, CountingAlloc};

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

/// `Session::run` in ort 2.0.0-rc.15: the allocations its Rust wrapper makes
/// per call (the input `TensorRef`'s value, the input list, the output values
/// and their map); measured, pinned so that a change shows.
const ORT_WRAPPER_ALLOCS_PER_RUN: u64 = 4;

#[test]
fn allocations_per_frame() {
    let (w, h) = (1224, 1024);
    let intensity: Vec<f32> = (0..w * h).map(|i| (i % 251) as f32).collect();
    let dop: Vec<f32> = (0..w * h).map(|i| (i % 97) as f32 / 400.0).collect();
    let planes = PlaneInput::Polar { width: w, height: h, intensity: &intensity, dop: &dop, max_code: 255.0 };

    // Front end and post-processing: none at all.
    let mut pre = Preprocessor::new(w, h, 320, 320);
    let raw: Vec<f32> = (0..6 * 2100).map(|i| (i % 320) as f32).collect();
    let layout = OutputLayout::Raw { classes: 2, anchors: 2100 };
    let lb = Letterbox::new(w, h, 320, 320);
    let (mut scratch, mut out) = (Vec::with_capacity(2100), Vec::with_capacity(100));
    pre.load(&planes).unwrap();
    postprocess(&raw, layout, &PostOptions::default(), &lb, &mut scratch, &mut out);
    let before = alloc_probe::counts().0;
    alloc_probe::arm();
    for _ in 0..5 {
        pre.load(&planes).unwrap();
        pre.fuse(FusionWeights::FIXED, false);
        postprocess(&raw, layout, &PostOptions::default(), &lb, &mut scratch, &mut out);
    }
    alloc_probe::disarm();
    assert_eq!(alloc_probe::counts().0 - before, 0, "{}", alloc_probe::first_offender());

    let lib = std::env::var_os("ORT_DYLIB_PATH")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .or_else(|| find_in_venv(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".venv")));
    let Some(lib) = lib else {
        eprintln!("skipping the session part: no ONNX Runtime library (ORT_DYLIB_PATH or .venv)");
        return;
    };
    let rt = Runtime::load(&lib).unwrap();
    let model = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/detect/raw_const.onnx");
    let mut det = Detector::load(rt, &model, None, DetectorOptions::default()).unwrap();
    for _ in 0..3 {
        det.detect(&planes).unwrap();
    }
    let before = alloc_probe::counts().0;
    alloc_probe::arm();
    let frames = 10u64;
    for _ in 0..frames {
        det.detect(&planes).unwrap();
    }
    alloc_probe::disarm();
    let per_frame = (alloc_probe::counts().0 - before) as f64 / frames as f64;
    eprintln!("detector: {per_frame} Rust-side allocations per frame (ort's Session::run wrapper)");
    assert_eq!(per_frame, ORT_WRAPPER_ALLOCS_PER_RUN as f64, "{}", alloc_probe::first_offender());
}
