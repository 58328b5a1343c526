//! Why detection could not start or run. Every variant names what and where,
//! so the daemon can log it and fall back to depth-only.

use std::path::PathBuf;

/// A detection failure.
#[derive(Debug, thiserror::Error)]
pub enum DetectError {
    #[error(
        "ONNX Runtime library not found (tried: {tried}); set detector.runtime_library in the config or \
         ORT_DYLIB_PATH (the PyPI onnxruntime wheel ships it as onnxruntime/capi/libonnxruntime.so.1.*)"
    )]
    RuntimeMissing { tried: String },
    #[error("{path}: not a usable ONNX Runtime library: {detail}")]
    RuntimeLoad { path: PathBuf, detail: String },
    #[error("ONNX Runtime is already loaded from {loaded} in this process; cannot also load {requested}")]
    RuntimeConflict { loaded: PathBuf, requested: PathBuf },
    #[error("{path}: model file not found")]
    ModelMissing { path: PathBuf },
    #[error("{path}: ONNX Runtime cannot load the model: {detail}")]
    ModelLoad { path: PathBuf, detail: String },
    #[error("{path}: not an ultralytics YOLO detect model: {detail}")]
    NotYolo { path: PathBuf, detail: String },
    #[error("{path}: not a fusion model (input [1, 2, {thumb}, {thumb}] → output [1, 2]): {detail}", thumb = super::fusion::THUMB_PX)]
    NotFusion { path: PathBuf, detail: String },
    #[error("{path}: metadata `names`: {detail}")]
    Names { path: PathBuf, detail: String },
    #[error("{what}: inference failed: {detail}")]
    Run { what: &'static str, detail: String },
    #[error("{what}: {detail}")]
    BadInput { what: &'static str, detail: String },
}
