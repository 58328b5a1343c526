//! Learned detection (issue 7): the seed paper's DoP/intensity fusion (Fig. 2,
//! eq. 2) in front of a YOLO11 detector on ONNX Runtime, giving the stairs'
//! ROI and an up/down class for Algorithm 1.
//!
//! Modules, one job each:
//! - `runtime`: loading libonnxruntime at run time (config, `ORT_DYLIB_PATH`, packaged copy)
//! - `fusion`: eq. 2 with the MLP's or the fixed weights, into the letterboxed input
//! - `letterbox`: ultralytics' letterbox geometry and area resampling
//! - `metadata`: the `names` Python dict literal
//! - `postprocess`: threshold, class-aware NMS, un-letterbox (raw and `nms=True` exports)
//! - `detector`: model checks and the per-frame run
//! - `stage`: the detector on its own thread, latest result lock-free
//! - `roi`: the ROI in TOF pixels for the depth stage
//! - `input`: dump frames and PNGs for the CLI; `eval`: verdict accuracy with Algorithm 1

pub mod detector;
pub mod error;
pub mod eval;
pub mod fusion;
pub mod input;
pub mod letterbox;
pub mod metadata;
pub mod postprocess;
pub mod roi;
pub mod runtime;
pub mod stage;

pub use detector::{DetectTimes, Detector, DetectorOptions};
pub use error::DetectError;
pub use fusion::{FusionModel, FusionWeights, PlaneInput, Preprocessor, DOP_FULL_SCALE, THUMB_PX};
pub use letterbox::Letterbox;
pub use postprocess::{Detection, OutputLayout, PostOptions};
pub use runtime::{find_in_venv, resolve_library, Runtime, PACKAGED_LIBRARY};
pub use stage::{DetectHealth, DetectStage, DetectStageConfig, DetectorState, LatestDetection};
