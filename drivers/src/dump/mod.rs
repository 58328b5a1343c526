//! The stairsense dump: one MCAP file per recording, zstd chunks, indexed.
//!
//! Per stream `S` (pol_left, pol_right, tof_depth, tof_ir):
//! - `/S/image_raw`: `sensor_msgs/msg/Image` (CDR), the raw bytes exactly as
//!   the driver received them; `header.stamp` is the host receive time.
//! - `/S/frame_meta`: `stairsense/msg/FrameMeta` (CDR), written just before
//!   its image, with what Image cannot hold: device timestamp, sequence, PFNC
//!   code, mosaic layout, exposure, gain.
//! - `/S/camera_info`: `sensor_msgs/msg/CameraInfo`, once at the start.
//!
//! Synthetic dumps add `/truth/frame` (JSON), and `/truth/depth` and
//! `/truth/normals` (`sensor_msgs/msg/Image`, 32FC1 mm / 32FC3) for selected
//! frames. MCAP metadata records carry the format version (`stairsense`),
//! the rig (`rig`, as rig TOML) and the scene truth (`scene`, JSON).

mod cdr;
pub use cdr::CdrError;
pub mod reader;
pub mod recorder;
pub mod schema;
pub mod truth;
pub mod writer;

use std::path::PathBuf;

pub use reader::{DumpInfo, DumpReader, DumpRecord, RecordCursor, StreamSummary};
pub use recorder::{RecordStats, Recorder, RecordingSource};
pub use truth::{DenseTruth, FrameTruth, SceneLabel, SceneTruth, StairTruth, StepTruth, TofPose};
pub use writer::DumpWriter;

/// The format version this build writes. A reader accepts any minor version
/// of its own major version.
pub const FORMAT_VERSION: (u32, u32) = (1, 0);

/// Name of the MCAP metadata record that holds the format version.
pub const META_FORMAT: &str = "stairsense";
/// Name of the MCAP metadata record that holds the rig TOML.
pub const META_RIG: &str = "rig";
/// Name of the MCAP metadata record that holds the scene truth JSON.
pub const META_SCENE: &str = "scene";

pub const TOPIC_TRUTH_FRAME: &str = "/truth/frame";
pub const TOPIC_TRUTH_DEPTH: &str = "/truth/depth";
pub const TOPIC_TRUTH_NORMALS: &str = "/truth/normals";

/// A dump that cannot be read or written. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum DumpError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: not a stairsense dump: {reason}")]
    NotADump { path: PathBuf, reason: String },
    #[error("{path}: format version {found} is not supported (this build reads {supported_major}.x)")]
    UnsupportedVersion { path: PathBuf, found: String, supported_major: u32 },
    #[error("{path}: corrupt at record {record}, byte offset {offset}: {detail}")]
    Corrupt { path: PathBuf, record: u64, offset: u64, detail: String },
    #[error("{path}: truncated at byte {offset} (after record {record}): the file ends inside a record or before its summary")]
    Truncated { path: PathBuf, record: u64, offset: u64 },
    #[error("{path}: writing failed: {detail}")]
    Write { path: PathBuf, detail: String },
}
