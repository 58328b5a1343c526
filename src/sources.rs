//! Turns the `[sensors]` configuration into frame sources: the cameras, or a
//! dump to replay. The pipeline sees only `FrameSource`s either way.

use std::path::Path;

use stairsense_drivers::mer502::Mer502Source;
use stairsense_drivers::v4l2::V4l2DepthSource;
use stairsense_drivers::vzense::VzenseSdkSource;
use stairsense_drivers::{CameraModel, FrameSource, Rig, StreamId};
use stairsense_hw_mocks::replay::{ReplayOptions, ReplaySource, ReplayTiming};

use crate::config::{Config, ConfigError, TofBackend};

/// A source that could not be opened, naming which.
#[derive(Debug, thiserror::Error)]
pub enum SourcesError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("sensors.{sensor}: {detail}")]
    Open { sensor: &'static str, detail: String },
}

/// The configured sources, and what the drivers read about the rig (TOF
/// intrinsics from the SDK).
pub struct Sources {
    pub sources: Vec<Box<dyn FrameSource>>,
    pub tof_camera: Option<CameraModel>,
}

impl std::fmt::Debug for Sources {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let names: Vec<&str> = self.sources.iter().map(|s| s.name()).collect();
        f.debug_struct("Sources").field("sources", &names).field("tof_camera", &self.tof_camera).finish()
    }
}

/// Opens the cameras the config names (not the replay; see [`open_replay`]).
/// None configured is a config error, so systemd does not restart in a loop.
pub fn open_cameras(cfg: &Config, config_path: &Path) -> Result<Sources, SourcesError> {
    let s = &cfg.sensors;
    let mut sources: Vec<Box<dyn FrameSource>> = Vec::new();
    let mut tof_camera = None;
    let open = |sensor: &'static str, e: &dyn std::fmt::Display| SourcesError::Open { sensor, detail: e.to_string() };
    if let Some(opts) = &s.polarization {
        let src = Mer502Source::new(opts.clone(), StreamId::PolLeft).map_err(|e| open("polarization", &e))?;
        sources.push(Box::new(src));
    }
    if let Some(opts) = &s.polarization_right {
        let src = Mer502Source::new(opts.clone(), StreamId::PolRight).map_err(|e| open("polarization_right", &e))?;
        sources.push(Box::new(src));
    }
    if let Some(tof) = &s.tof {
        match (tof.backend, &tof.sdk, &tof.v4l2) {
            (TofBackend::Sdk, Some(sdk), _) => {
                let src = VzenseSdkSource::open(sdk.clone()).map_err(|e| open("tof.sdk", &e))?;
                tof_camera = src.depth_camera();
                sources.push(Box::new(src));
            }
            (TofBackend::V4l2, _, Some(v)) => {
                let src = V4l2DepthSource::open(v.clone()).map_err(|e| open("tof.v4l2", &e))?;
                sources.push(Box::new(src));
            }
            // Config::validate rejects a backend without its table.
            _ => {}
        }
    }
    if sources.is_empty() {
        return Err(ConfigError::Invalid {
            path: config_path.to_path_buf(),
            key: "sensors".into(),
            reason: "no frame source; allowed: `replay = \"DUMP.mcap\"`, or camera tables \
                     [sensors.polarization], [sensors.polarization_right], [sensors.tof]"
                .into(),
        }
        .into());
    }
    Ok(Sources { sources, tof_camera })
}

/// The replay source for `sensors.replay`.
pub fn open_replay(path: &Path, cfg: &Config) -> Result<ReplaySource, SourcesError> {
    let opts = ReplayOptions {
        timing: ReplayTiming::Recorded,
        buffers: cfg.pipeline.frame_buffers,
        ..ReplayOptions::default()
    };
    ReplaySource::open(path, opts).map_err(|e| SourcesError::Open { sensor: "replay", detail: e.to_string() })
}

/// The rig a recording carries: the calibration file when configured, else
/// the seed paper's rig with the TOF intrinsics the SDK reported.
pub fn recording_rig(cfg: &Config, tof_camera: Option<CameraModel>) -> Result<Rig, SourcesError> {
    if let Some(path) = &cfg.rig.file {
        let text = std::fs::read_to_string(path)
            .map_err(|e| SourcesError::Open { sensor: "rig", detail: format!("{}: {e}", path.display()) })?;
        return Rig::from_toml(&text)
            .map_err(|e| SourcesError::Open { sensor: "rig", detail: format!("{}: {e}", path.display()) });
    }
    let mut rig = Rig::paper_default(cfg.sensors.polarization_right.is_some());
    if let Some(tof) = tof_camera {
        rig.tof = tof;
    }
    tracing::warn!("no rig.file configured: recording the seed paper's rig (calibrate, then set rig.file)");
    Ok(rig)
}
