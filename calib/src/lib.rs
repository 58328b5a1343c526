//! Joint calibration of the polarization camera and the TOF from checkerboard
//! views (seed paper §III-A, eqs. 4–16). Pure algorithms, no I/O: the CLI
//! (`stairsense calibrate`) reads the dump and writes the rig file.
//!
//! Conventions: pixel centres at integer coordinates (OpenCV); camera frames
//! x right, y down, z forward, mm; `a_from_b` maps points of frame b into a.
//! The board frame has inner corner (i, j) at (i·square, j·square, 0), i along
//! the board's long side (OpenCV order), z into the board.

pub mod camera;
pub mod corners;
pub mod extrinsics;
pub mod gwo;
pub mod image;
mod lm;
pub mod pose;
pub mod register;
pub mod zhang;

pub use camera::{Intrinsics, Pose};
pub use corners::{detect_board, BoardSpec, CornerConfig, Detection};
pub use extrinsics::{calibrate_extrinsics, ExtrinsicsConfig, ExtrinsicsResult, MethodResult};
pub use image::ImageView;
pub use zhang::{calibrate_camera, CameraCalibration, View};

/// Why a calibration step failed. Every variant names the views involved.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CalibError {
    #[error("{camera} view {view}: board not found ({detail})")]
    BoardNotFound { camera: String, view: usize, detail: String },
    #[error("{camera}: {got} usable views (views {views:?}), at least {need} needed")]
    TooFewViews { camera: String, got: usize, need: usize, views: Vec<usize> },
    #[error("mismatched views: {pol} polarization views and {tof} TOF views share {} (views {joint:?}), at least {need} needed", joint.len())]
    MismatchedViews { pol: usize, tof: usize, joint: Vec<usize>, need: usize },
    #[error("{camera}: degenerate geometry, views {views:?} are all parallel (board normals within {spread_deg:.2} deg); tilt the board between views")]
    Degenerate { camera: String, views: Vec<usize>, spread_deg: f64 },
    #[error("{camera} view {view}: {detail}")]
    BadView { camera: String, view: usize, detail: String },
    #[error("{what}: {detail}")]
    Numeric { what: String, detail: String },
    #[error("bad parameter {name}: {detail}")]
    BadParameter { name: &'static str, detail: String },
}
