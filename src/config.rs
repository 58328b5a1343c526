//! The daemon's TOML configuration, validated up front. An error names the
//! key, says why it is wrong and what is allowed; the CLI exits with code 2.

use std::path::{Path, PathBuf};

use serde::Deserialize;
use stairsense_drivers::mer502::Mer502Options;
use stairsense_drivers::v4l2::V4l2DepthOptions;
use stairsense_drivers::vzense::VzenseSdkOptions;

use crate::depth::{DepthOptions, StabilityOptions, StairBounds};

/// The whole configuration file.
#[derive(Debug, Clone, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct Config {
    #[serde(default)]
    pub sensors: Sensors,
    #[serde(default)]
    pub rig: RigSection,
    #[serde(default)]
    pub pipeline: PipelineConfig,
    #[serde(default)]
    pub publish: PublishConfig,
    #[serde(default)]
    pub depth: DepthConfig,
    #[serde(default)]
    pub detector: DetectorConfig,
    #[serde(default)]
    pub recon: ReconConfig,
}

/// Where frames come from: a dump to replay, or the cameras.
#[derive(Debug, Clone, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct Sensors {
    /// A dump to replay instead of cameras (what `replay` sets).
    pub replay: Option<PathBuf>,
    /// The polarization camera (MER-502 through Aravis), the left one of a stereo pair.
    pub polarization: Option<Mer502Options>,
    /// The optional second polarization camera, 50 mm to the right.
    pub polarization_right: Option<Mer502Options>,
    /// The TOF camera (DCAM550).
    pub tof: Option<TofSensor>,
}

/// Which DCAM550 backend, and its settings.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TofSensor {
    pub backend: TofBackend,
    /// `[sensors.tof.sdk]`: the Vzense SDK backend.
    pub sdk: Option<VzenseSdkOptions>,
    /// `[sensors.tof.v4l2]`: a plain V4L2 depth node.
    pub v4l2: Option<V4l2DepthOptions>,
}

#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum TofBackend {
    Sdk,
    V4l2,
}

/// The rig calibration.
#[derive(Debug, Clone, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct RigSection {
    /// Rig TOML (as `calibrate` writes it); a dump's own rig is used when absent.
    pub file: Option<PathBuf>,
}

/// Pipeline options.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PipelineConfig {
    /// Pair a polarization frame with a TOF frame captured within this time.
    #[serde(default = "default_pair_tolerance_ms")]
    pub pair_tolerance_ms: f64,
    /// How long a polarization frame may wait for its TOF partner, ms.
    #[serde(default = "default_pair_wait_ms")]
    pub pair_wait_ms: f64,
    /// Frames held at the camera edge per stream; the oldest is dropped beyond it.
    #[serde(default = "default_edge_depth")]
    pub edge_queue_depth: usize,
    /// Depth of the queues between stages.
    #[serde(default = "default_stage_depth")]
    pub stage_queue_depth: usize,
    /// Threads for the polarization stage (row bands).
    #[serde(default = "default_threads")]
    pub polar_threads: usize,
    /// Pooled frame buffers per source.
    #[serde(default = "default_buffers")]
    pub frame_buffers: usize,
}

fn default_pair_tolerance_ms() -> f64 {
    20.0
}
fn default_pair_wait_ms() -> f64 {
    8.0
}
fn default_edge_depth() -> usize {
    2
}
fn default_stage_depth() -> usize {
    2
}
fn default_threads() -> usize {
    1
}
fn default_buffers() -> usize {
    12
}

impl Default for PipelineConfig {
    fn default() -> Self {
        PipelineConfig {
            pair_tolerance_ms: default_pair_tolerance_ms(),
            pair_wait_ms: default_pair_wait_ms(),
            edge_queue_depth: default_edge_depth(),
            stage_queue_depth: default_stage_depth(),
            polar_threads: default_threads(),
            frame_buffers: default_buffers(),
        }
    }
}

/// Publishing options.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PublishConfig {
    /// Disable iceoryx2 publishing (replay reports only).
    #[serde(default = "default_true")]
    pub enabled: bool,
    /// Service-name prefix, e.g. "stairsense/".
    #[serde(default = "default_prefix")]
    pub prefix: String,
    /// Health messages per second.
    #[serde(default = "default_health_hz")]
    pub health_hz: f64,
}

fn default_true() -> bool {
    true
}
fn default_prefix() -> String {
    "stairsense/".into()
}
fn default_health_hz() -> f64 {
    2.0
}

impl Default for PublishConfig {
    fn default() -> Self {
        PublishConfig { enabled: true, prefix: default_prefix(), health_hz: default_health_hz() }
    }
}

/// `[depth]`: stairs from the TOF (issue 6). Every key has a default.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct DepthConfig {
    /// Points nearer than this (along the polarization camera's axis) are
    /// the wearer's own legs and feet, mm.
    pub near_cut_mm: f32,
    /// Points beyond this are dropped, mm.
    pub far_cut_mm: f32,
    /// The paper's eq. 3 thresholds (reported next to the verdict).
    pub eq3_t1: f32,
    pub eq3_t2: f32,
    /// A new verdict needs this many consecutive TOF frames.
    pub stable_frames: u32,
    /// A stairs verdict is held while its first edge, last seen nearer than
    /// `hold_mm`, is out of view, for at most `hold_frames` TOF frames.
    pub hold_mm: f32,
    pub hold_frames: u32,
    /// Building-code bounds a step model must fit (FIELD-NOTES §4, widened).
    pub riser_min_mm: f32,
    pub riser_max_mm: f32,
    pub tread_min_mm: f32,
    pub tread_max_mm: f32,
    /// Largest difference between risers of one flight.
    pub riser_spread_mm: f32,
    /// Segmentation grid decimation: 1 or 2.
    pub decimate: usize,
}

impl Default for DepthConfig {
    fn default() -> Self {
        let o = DepthOptions::default();
        let b = o.model.bounds;
        DepthConfig {
            near_cut_mm: o.cloud.near_cut_mm,
            far_cut_mm: o.cloud.far_cut_mm,
            eq3_t1: o.eq3.t1,
            eq3_t2: o.eq3.t2,
            stable_frames: o.stability.k,
            hold_mm: o.stability.hold_mm,
            hold_frames: o.stability.hold_frames,
            riser_min_mm: b.riser_min_mm,
            riser_max_mm: b.riser_max_mm,
            tread_min_mm: b.tread_min_mm,
            tread_max_mm: b.tread_max_mm,
            riser_spread_mm: b.riser_spread_mm,
            decimate: o.decimate,
        }
    }
}

/// The learned detector (issue 7). Without `model` the daemon runs depth-only.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DetectorConfig {
    /// YOLO11 detect model (ultralytics ONNX export).
    pub model: Option<PathBuf>,
    /// Fusion MLP (ONNX); fixed eq. 2 weights when absent.
    pub fusion_model: Option<PathBuf>,
    /// libonnxruntime.so; else `ORT_DYLIB_PATH`, else the packaged copy.
    pub runtime_library: Option<PathBuf>,
    #[serde(default = "default_score_threshold")]
    pub score_threshold: f32,
    /// IoU above which a box of the same class is suppressed.
    #[serde(default = "default_iou_threshold")]
    pub iou_threshold: f32,
    /// Run the detector on every n-th polarization frame.
    #[serde(default = "default_every_n_frames")]
    pub every_n_frames: u32,
    /// ONNX Runtime intra-op threads.
    #[serde(default = "default_detector_threads")]
    pub threads: usize,
}

fn default_score_threshold() -> f32 {
    0.25
}
fn default_iou_threshold() -> f32 {
    0.45
}
fn default_every_n_frames() -> u32 {
    3
}
fn default_detector_threads() -> usize {
    1
}

impl Default for DetectorConfig {
    fn default() -> Self {
        DetectorConfig {
            model: None,
            fusion_model: None,
            runtime_library: None,
            score_threshold: default_score_threshold(),
            iou_threshold: default_iou_threshold(),
            every_n_frames: default_every_n_frames(),
            threads: default_detector_threads(),
        }
    }
}

/// The polarization 3D reconstruction (issue 8).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ReconConfig {
    /// Off: no `recon` thread and no `recon` service samples.
    pub enabled: bool,
    /// Reconstruct every n-th polarization frame (skipped while busy anyway).
    pub every_n_frames: u32,
    /// The window of the angle image reconstructed, `[col0, row0, width,
    /// height]` pixels; unset: `roi_width`×`roi_height` centred. With
    /// `follow_detector` this is its size and where it rests without a
    /// detection.
    pub roi: Option<[u32; 4]>,
    pub roi_width: u32,
    pub roi_height: u32,
    /// The window, its size unchanged, moves onto the detector's stairs
    /// box when there is one (back to `roi` when there is none).
    pub follow_detector: bool,
    /// The depths stereo searches, mm.
    pub near_mm: f32,
    pub far_mm: f32,
    /// Threads of the reconstruction's own pool (run at a lower priority).
    pub threads: usize,
    /// Stereo and the solve cover the window grown by this on every side
    /// (inside the image); the window's border pixels then have gradients
    /// on both sides. 0 = the window alone.
    pub margin_px: u32,
}

impl Default for ReconConfig {
    fn default() -> Self {
        ReconConfig {
            enabled: true,
            every_n_frames: 3,
            roi: None,
            roi_width: 600,
            roi_height: 500,
            follow_detector: true,
            near_mm: 400.0,
            far_mm: 3000.0,
            threads: 2,
            margin_px: 16,
        }
    }
}

impl ReconConfig {
    fn validate(&self) -> Result<(), (&'static str, String)> {
        if !(1..=300).contains(&self.every_n_frames) {
            return Err(("recon.every_n_frames", format!("{} is out of range; allowed: 1..=300", self.every_n_frames)));
        }
        if let Some(r) = self.roi {
            if r[2] < 16 || r[3] < 16 {
                return Err(("recon.roi", format!("{r:?}: width and height must be at least 16 pixels")));
            }
        }
        for (key, v) in [("recon.roi_width", self.roi_width), ("recon.roi_height", self.roi_height)] {
            if !(16..=4096).contains(&v) {
                return Err((key, format!("{v} is out of range; allowed: 16..=4096")));
            }
        }
        if self.margin_px > 256 {
            return Err(("recon.margin_px", format!("{} is out of range; allowed: 0..=256", self.margin_px)));
        }
        if !(1..=16).contains(&self.threads) {
            return Err(("recon.threads", format!("{} is out of range; allowed: 1..=16", self.threads)));
        }
        if !(self.near_mm.is_finite() && self.near_mm >= 100.0 && self.near_mm <= 5000.0) {
            return Err(("recon.near_mm", format!("{} is out of range; allowed: 100 to 5000", self.near_mm)));
        }
        if !(self.far_mm.is_finite() && self.far_mm >= self.near_mm + 100.0 && self.far_mm <= 20000.0) {
            return Err((
                "recon.far_mm",
                format!("{} is out of range; allowed: near_mm + 100 ({}) to 20000", self.far_mm, self.near_mm + 100.0),
            ));
        }
        Ok(())
    }
}

impl DepthConfig {
    /// The analyser's options.
    pub fn options(&self) -> DepthOptions {
        let mut o = DepthOptions { decimate: self.decimate, ..DepthOptions::default() };
        o.cloud.near_cut_mm = self.near_cut_mm;
        o.cloud.far_cut_mm = self.far_cut_mm;
        o.eq3.t1 = self.eq3_t1;
        o.eq3.t2 = self.eq3_t2;
        o.stability = StabilityOptions { k: self.stable_frames, hold_mm: self.hold_mm, hold_frames: self.hold_frames };
        o.model.bounds = StairBounds {
            riser_min_mm: self.riser_min_mm,
            riser_max_mm: self.riser_max_mm,
            tread_min_mm: self.tread_min_mm,
            tread_max_mm: self.tread_max_mm,
            riser_spread_mm: self.riser_spread_mm,
        };
        o
    }

    fn validate(&self) -> Result<(), (&'static str, String)> {
        let range = |key: &'static str, v: f32, lo: f32, hi: f32| {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err((key, format!("{v} is out of range; allowed: {lo} to {hi}")))
            }
        };
        range("depth.near_cut_mm", self.near_cut_mm, 0.0, 3000.0)?;
        range("depth.far_cut_mm", self.far_cut_mm, self.near_cut_mm + 100.0, 20000.0)?;
        range("depth.eq3_t1", self.eq3_t1, 0.0, 1.0)?;
        range("depth.eq3_t2", self.eq3_t2, 0.0, 1.0)?;
        range("depth.hold_mm", self.hold_mm, 0.0, 5000.0)?;
        range("depth.riser_min_mm", self.riser_min_mm, 20.0, 300.0)?;
        range("depth.riser_max_mm", self.riser_max_mm, self.riser_min_mm + 10.0, 400.0)?;
        range("depth.tread_min_mm", self.tread_min_mm, 50.0, 800.0)?;
        range("depth.tread_max_mm", self.tread_max_mm, self.tread_min_mm + 10.0, 1500.0)?;
        range("depth.riser_spread_mm", self.riser_spread_mm, 0.0, 200.0)?;
        if !(1..=30).contains(&self.stable_frames) {
            return Err(("depth.stable_frames", format!("{} is out of range; allowed: 1..=30", self.stable_frames)));
        }
        if self.hold_frames > 300 {
            return Err(("depth.hold_frames", format!("{} is out of range; allowed: 0..=300", self.hold_frames)));
        }
        if !(1..=2).contains(&self.decimate) {
            return Err(("depth.decimate", format!("{} is not allowed; allowed: 1 or 2", self.decimate)));
        }
        Ok(())
    }
}

impl DetectorConfig {
    /// The stage's settings, or None when no model is configured (depth-only).
    pub fn stage_config(&self) -> Option<crate::detect::DetectStageConfig> {
        let model = self.model.clone()?;
        Some(crate::detect::DetectStageConfig {
            model,
            fusion_model: self.fusion_model.clone(),
            runtime_library: self.runtime_library.clone(),
            detector: crate::detect::DetectorOptions {
                post: crate::detect::PostOptions {
                    score_threshold: self.score_threshold,
                    iou_threshold: self.iou_threshold,
                    ..Default::default()
                },
                threads: self.threads,
                ..Default::default()
            },
            every_n_frames: self.every_n_frames,
            up_class: "upstairs".into(),
            down_class: "downstairs".into(),
        })
    }
}

/// A configuration that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: key `{key}`: {reason}")]
    Invalid { path: PathBuf, key: String, reason: String },
}

impl Config {
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let text =
            std::fs::read_to_string(path).map_err(|source| ConfigError::Io { path: path.to_path_buf(), source })?;
        Config::parse(path, &text)
    }

    /// Parses and validates; `path` only labels errors.
    pub fn parse(path: &Path, text: &str) -> Result<Config, ConfigError> {
        let de = toml::Deserializer::new(text);
        let cfg: Config = serde_path_to_error::deserialize(de).map_err(|e| {
            let key = e.path().to_string();
            // toml's message carries the line and the allowed values.
            let reason = e.into_inner().message().trim().to_string();
            ConfigError::Invalid {
                path: path.to_path_buf(),
                key: if key == "." { "(top level)".into() } else { key },
                reason,
            }
        })?;
        cfg.validate(path)?;
        Ok(cfg)
    }

    fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        let bad =
            |key: &str, reason: String| ConfigError::Invalid { path: path.to_path_buf(), key: key.into(), reason };
        let p = &self.pipeline;
        if !(p.pair_tolerance_ms > 0.0 && p.pair_tolerance_ms <= 500.0) {
            return Err(bad(
                "pipeline.pair_tolerance_ms",
                format!("{} is out of range; allowed: > 0 and ≤ 500 ms", p.pair_tolerance_ms),
            ));
        }
        if !(p.pair_wait_ms >= 0.0 && p.pair_wait_ms <= 100.0) {
            return Err(bad(
                "pipeline.pair_wait_ms",
                format!("{} is out of range; allowed: 0 to 100 ms", p.pair_wait_ms),
            ));
        }
        for (key, v, lo, hi) in [
            ("pipeline.edge_queue_depth", p.edge_queue_depth, 1, 64),
            ("pipeline.stage_queue_depth", p.stage_queue_depth, 1, 64),
            ("pipeline.polar_threads", p.polar_threads, 1, 64),
            ("pipeline.frame_buffers", p.frame_buffers, 4, 256),
        ] {
            if v < lo || v > hi {
                return Err(bad(key, format!("{v} is out of range; allowed: {lo}..={hi}")));
            }
        }
        if let Err((key, reason)) = self.depth.validate() {
            return Err(bad(key, reason));
        }
        if let Err((key, reason)) = self.recon.validate() {
            return Err(bad(key, reason));
        }
        if !(self.publish.health_hz > 0.0 && self.publish.health_hz <= 100.0) {
            return Err(bad(
                "publish.health_hz",
                format!("{} is out of range; allowed: > 0 and ≤ 100", self.publish.health_hz),
            ));
        }
        for (table, cam) in [
            ("sensors.polarization", &self.sensors.polarization),
            ("sensors.polarization_right", &self.sensors.polarization_right),
        ] {
            if let Some(Err(e)) = cam.as_ref().map(Mer502Options::validate) {
                return Err(bad(&format!("{table}.{}", e.key()), e.to_string()));
            }
        }
        if let (Some(l), Some(r)) = (&self.sensors.polarization, &self.sensors.polarization_right) {
            let sel = |o: &Mer502Options| (o.serial.clone(), o.user_id.clone(), o.device_id.clone());
            if sel(l) == sel(r) {
                return Err(bad(
                    "sensors.polarization_right.serial",
                    "the stereo pair needs two different cameras: give each table its own serial, user_id or device_id"
                        .into(),
                ));
            }
        }
        if let Some(tof) = &self.sensors.tof {
            match (tof.backend, &tof.sdk, &tof.v4l2) {
                (TofBackend::Sdk, None, _) => {
                    return Err(bad(
                        "sensors.tof.sdk",
                        "missing: backend = \"sdk\" needs a [sensors.tof.sdk] table with sdk_path".into(),
                    ))
                }
                (TofBackend::V4l2, _, None) => {
                    return Err(bad(
                        "sensors.tof.v4l2",
                        "missing: backend = \"v4l2\" needs a [sensors.tof.v4l2] table with device".into(),
                    ))
                }
                (TofBackend::Sdk, Some(sdk), _) => {
                    if let Err(e) = sdk.validate() {
                        let key = match &e {
                            stairsense_drivers::vzense::VzenseError::InvalidOption { option, .. } => *option,
                            _ => "fps",
                        };
                        return Err(bad(&format!("sensors.tof.sdk.{key}"), e.to_string()));
                    }
                }
                (TofBackend::V4l2, _, Some(_)) => {}
            }
        }
        let d = &self.detector;
        if !(d.score_threshold > 0.0 && d.score_threshold < 1.0) {
            return Err(bad(
                "detector.score_threshold",
                format!("{} is out of range; allowed: > 0 and < 1", d.score_threshold),
            ));
        }
        if !(d.iou_threshold > 0.0 && d.iou_threshold <= 1.0) {
            return Err(bad(
                "detector.iou_threshold",
                format!("{} is out of range; allowed: > 0 and ≤ 1", d.iou_threshold),
            ));
        }
        if !(1..=100).contains(&d.every_n_frames) {
            return Err(bad(
                "detector.every_n_frames",
                format!("{} is out of range; allowed: 1..=100", d.every_n_frames),
            ));
        }
        if !(1..=16).contains(&d.threads) {
            return Err(bad("detector.threads", format!("{} is out of range; allowed: 1..=16", d.threads)));
        }
        if d.model.is_none() && d.fusion_model.is_some() {
            return Err(bad(
                "detector.fusion_model",
                "set without detector.model: the fusion model feeds the detector".into(),
            ));
        }
        let prefix = &self.publish.prefix;
        if prefix.is_empty()
            || prefix.len() > 64
            || !prefix.chars().all(|c| c.is_ascii_alphanumeric() || "/_-".contains(c))
        {
            return Err(bad(
                "publish.prefix",
                format!("{prefix:?}: allowed: 1–64 characters of A–Z, a–z, 0–9, '/', '_', '-'"),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> Result<Config, ConfigError> {
        Config::parse(Path::new("test.toml"), s)
    }

    #[test]
    fn defaults_and_errors_name_the_key() {
        let c = parse("").unwrap();
        assert_eq!(c.pipeline.edge_queue_depth, 2);
        assert!(c.sensors.polarization.is_none());
        let c = parse("[sensors.polarization]\nlayout = [0, 135, 45, 90]\npixel_format = \"mono12p\"\n").unwrap();
        let pol = c.sensors.polarization.unwrap();
        assert_eq!(pol.layout, stairsense_drivers::MosaicLayout::IMX250MZR_ROT180);
        assert_eq!(pol.pixel_format, stairsense_drivers::PixelFormat::Mono12p);
        for (text, key, needle) in [
            ("[pipeline]\npair_tolerance = 3\n", "pipeline.pair_tolerance", "unknown field `pair_tolerance`"),
            ("[pipeline]\nedge_queue_depth = 0\n", "pipeline.edge_queue_depth", "allowed: 1..=64"),
            ("[sensors.polarization]\npixel_format = \"rgb8\"\n", "sensors.polarization.pixel_format", "mono12p"),
            (
                "[sensors.polarization]\nlayout = [90, 90, 0, 0]\n",
                "sensors.polarization.layout",
                "invalid mosaic layout",
            ),
            ("[publish]\nprefix = \"a b\"\n", "publish.prefix", "allowed"),
            ("[depth]\ndecimate = 3\n", "depth.decimate", "allowed: 1 or 2"),
            ("[depth]\nriser_min_mm = 200.0\nriser_max_mm = 150.0\n", "depth.riser_max_mm", "out of range"),
            ("[depth]\nstable = 3\n", "depth.stable", "unknown field `stable`"),
            ("[recon]\nevery_n_frames = 0\n", "recon.every_n_frames", "allowed: 1..=300"),
            ("[recon]\nroi = [0, 0, 8, 600]\n", "recon.roi", "at least 16 pixels"),
            ("[recon]\nnear_mm = 900.0\nfar_mm = 950.0\n", "recon.far_mm", "allowed: near_mm + 100"),
            ("[recon]\nroi_size = 3\n", "recon.roi_size", "unknown field `roi_size`"),
            ("[recon]\nmargin_px = 300\n", "recon.margin_px", "allowed: 0..=256"),
            ("[sensors.polarization]\nfps = 0\n", "sensors.polarization.fps", "0 < fps"),
            (
                "[sensors.polarization]\nroi = { offset_x = 1, offset_y = 0, width = 8, height = 8 }\n",
                "sensors.polarization.roi",
                "even",
            ),
            ("[sensors.polarization]\nexposure = 5\n", "sensors.polarization.exposure", "unknown field"),
            ("[sensors.tof]\nbackend = \"sdk\"\n", "sensors.tof.sdk", "sdk_path"),
            (
                "[sensors.polarization]\nfps = 30\n[sensors.polarization_right]\nfps = 30\n",
                "sensors.polarization_right.serial",
                "two different cameras",
            ),
            ("[sensors.tof]\nbackend = \"uvc\"\n", "sensors.tof.backend", "v4l2"),
            (
                "[sensors.tof]\nbackend = \"sdk\"\n[sensors.tof.sdk]\nsdk_path = \"/x\"\nfps = 25\n",
                "sensors.tof.sdk.fps",
                "25",
            ),
            ("[bogus]\n", "bogus", "unknown field `bogus`"),
            ("[detector]\nscore_threshold = 1.5\n", "detector.score_threshold", "allowed: > 0 and < 1"),
            ("[detector]\niou_threshold = 0\n", "detector.iou_threshold", "allowed"),
            ("[detector]\nevery_n_frames = 0\n", "detector.every_n_frames", "1..=100"),
            ("[detector]\nthreads = 99\n", "detector.threads", "1..=16"),
            ("[detector]\nfusion_model = \"/f.onnx\"\n", "detector.fusion_model", "without detector.model"),
            ("[detector]\nmodle = \"/m.onnx\"\n", "detector.modle", "unknown field"),
        ] {
            let e = parse(text).unwrap_err();
            let msg = e.to_string();
            match &e {
                ConfigError::Invalid { key: k, .. } => assert_eq!(k, key, "{msg}"),
                other => panic!("{other}"),
            }
            assert!(msg.contains(needle) && msg.contains("test.toml"), "{msg}");
        }
    }

    #[test]
    fn the_packaged_config_parses_as_shipped_and_with_every_key_uncommented() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("packaging/stairsense.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(Config::parse(&path, &text).unwrap(), Config::default());
        // Every commented key line (`#key = ...`) and table header (`#[...]`).
        let uncommented: String = text
            .lines()
            .map(|l| {
                let rest = l.strip_prefix('#').unwrap_or(l);
                let is_key = rest.split_once(" = ").is_some_and(|(k, _)| {
                    !k.is_empty() && k.chars().all(|c| c.is_ascii_lowercase() || c == '_' || c.is_ascii_digit())
                });
                if l.starts_with('#') && (is_key || rest.starts_with('[')) {
                    format!("{rest}\n")
                } else {
                    format!("{l}\n")
                }
            })
            .collect();
        let cfg = Config::parse(&path, &uncommented).unwrap_or_else(|e| panic!("{e}\n{uncommented}"));
        let pol = cfg.sensors.polarization.unwrap();
        assert_eq!(pol.serial.as_deref(), Some("FCS22080123"));
        assert!(cfg.sensors.polarization_right.is_some());
        let tof = cfg.sensors.tof.unwrap();
        assert_eq!(tof.backend, TofBackend::Sdk);
        assert!(tof.sdk.is_some() && tof.v4l2.is_some());
        let det = cfg.detector;
        assert_eq!(det.runtime_library.as_deref(), Some(Path::new(crate::detect::PACKAGED_LIBRARY)));
        assert!(det.model.is_some() && det.fusion_model.is_some());
        assert_eq!(det.every_n_frames, default_every_n_frames());
        assert_eq!(cfg.recon.roi, Some([312, 262, 600, 500]));
        assert_eq!(ReconConfig { roi: None, ..cfg.recon }, ReconConfig::default());
    }
}
