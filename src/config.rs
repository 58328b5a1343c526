//! The daemon's TOML configuration, validated up front. An error names the
//! key, says why it is wrong and what is allowed; the CLI exits with code 2.

use std::path::{Path, PathBuf};

use serde::Deserialize;
use stairsense_drivers::{MosaicLayout, PixelFormat};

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
}

/// Where frames come from.
#[derive(Debug, Clone, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct Sensors {
    /// A dump to replay instead of cameras (what `replay` sets).
    pub replay: Option<PathBuf>,
    #[serde(default)]
    pub polarization: PolarizationSensor,
}

/// The polarization camera as configured.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PolarizationSensor {
    /// Expected pixel format; frames in another format are counted as bad.
    pub pixel_format: Option<PixelFormatName>,
    /// Mosaic layout before ReverseX/Y and ROI adjustments, row-major degrees.
    #[serde(default = "default_layout")]
    pub layout: MosaicLayout,
}

impl Default for PolarizationSensor {
    fn default() -> Self {
        PolarizationSensor { pixel_format: None, layout: default_layout() }
    }
}

fn default_layout() -> MosaicLayout {
    MosaicLayout::IMX250MZR
}

/// Pixel formats a polarization camera may be configured for.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum PixelFormatName {
    Mono8,
    Mono10,
    Mono12,
    Mono12packed,
    Mono12p,
}

impl From<PixelFormatName> for PixelFormat {
    fn from(p: PixelFormatName) -> Self {
        match p {
            PixelFormatName::Mono8 => PixelFormat::Mono8,
            PixelFormatName::Mono10 => PixelFormat::Mono10,
            PixelFormatName::Mono12 => PixelFormat::Mono12,
            PixelFormatName::Mono12packed => PixelFormat::Mono12Packed,
            PixelFormatName::Mono12p => PixelFormat::Mono12p,
        }
    }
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
        if !(self.publish.health_hz > 0.0 && self.publish.health_hz <= 100.0) {
            return Err(bad(
                "publish.health_hz",
                format!("{} is out of range; allowed: > 0 and ≤ 100", self.publish.health_hz),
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
        assert_eq!(c.sensors.polarization.layout, MosaicLayout::IMX250MZR);
        let c = parse("[sensors.polarization]\nlayout = [0, 135, 45, 90]\npixel_format = \"mono12p\"\n").unwrap();
        assert_eq!(c.sensors.polarization.layout, MosaicLayout::IMX250MZR_ROT180);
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
            ("[bogus]\n", "bogus", "unknown field `bogus`"),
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
}
