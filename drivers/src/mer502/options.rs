//! How the MER-502 is configured. Pure data and checks, available without
//! libaravis so that a configuration can be validated anywhere.

use std::path::PathBuf;

use serde::Deserialize;

use crate::layout::MosaicLayout;
use crate::pixel::PixelFormat;

/// How exposures are started.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TriggerMode {
    /// The camera runs at `fps` on its own clock.
    #[default]
    FreeRun,
    /// The driver sends TriggerSoftware at `fps`.
    Software,
    /// An external edge on a line (sync with the TOF or the second camera).
    Line0,
    Line2,
    Line3,
}

impl TriggerMode {
    /// The SFNC TriggerSource value, when triggered.
    pub fn source(self) -> Option<&'static str> {
        match self {
            TriggerMode::FreeRun => None,
            TriggerMode::Software => Some("Software"),
            TriggerMode::Line0 => Some("Line0"),
            TriggerMode::Line2 => Some("Line2"),
            TriggerMode::Line3 => Some("Line3"),
        }
    }
}

/// A region of interest on the full sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Roi {
    pub offset_x: u32,
    pub offset_y: u32,
    pub width: u32,
    pub height: u32,
}

/// Everything the MER-502 driver sets up.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mer502Options {
    /// Which camera: at most one of these; none set opens the first camera found.
    /// DeviceSerialNumber, e.g. "FCS22080123".
    pub serial: Option<String>,
    /// DeviceUserID, as set with the vendor tool (stable across replacements).
    pub user_id: Option<String>,
    /// An Aravis device id or address ("Daheng Imaging-…", "192.168.1.20").
    pub device_id: Option<String>,
    /// Raw mosaic format; must be in the device's PixelFormat enumeration.
    #[serde(default = "default_format")]
    pub pixel_format: PixelFormat,
    /// Fixed exposure, µs (auto exposure is switched off).
    pub exposure_us: Option<f64>,
    /// Fixed analogue gain, dB (auto gain is switched off).
    pub gain_db: Option<f64>,
    /// Frame rate: the camera's limit in free run, the trigger rate in software mode.
    #[serde(default = "default_fps")]
    pub fps: f64,
    #[serde(default)]
    pub trigger: TriggerMode,
    /// Full sensor when absent.
    pub roi: Option<Roi>,
    /// Set ReverseX/ReverseY; left as the device has them when absent. Either
    /// way the value read back goes into the mosaic layout.
    pub reverse_x: Option<bool>,
    pub reverse_y: Option<bool>,
    /// The mosaic layout of the sensor as mounted, before mirroring and ROI.
    #[serde(default = "default_layout")]
    pub layout: MosaicLayout,
    /// Stream buffers, allocated once.
    #[serde(default = "default_buffers")]
    pub buffers: usize,
    /// Real-time (SCHED_FIFO) priority of the Aravis stream thread; a raised
    /// nice level is used where real-time is not permitted. 0: leave it.
    #[serde(default = "default_stream_priority")]
    pub stream_priority: i32,
    /// No frame for this long while streaming: the camera counts as stalled.
    #[serde(default = "default_stall_ms")]
    pub stall_ms: u64,
    /// First reconnect delay; it doubles up to `reconnect_max_ms`.
    #[serde(default = "default_reconnect_ms")]
    pub reconnect_ms: u64,
    #[serde(default = "default_reconnect_max_ms")]
    pub reconnect_max_ms: u64,
    /// GenICam XML for the in-process fake device (tests, demos). Only used
    /// when `device_id` is "Fake_*".
    pub fake_genicam: Option<PathBuf>,
}

fn default_format() -> PixelFormat {
    PixelFormat::Mono8
}
fn default_fps() -> f64 {
    30.0
}
fn default_layout() -> MosaicLayout {
    MosaicLayout::IMX250MZR
}
fn default_buffers() -> usize {
    8
}
fn default_stream_priority() -> i32 {
    20
}
fn default_stall_ms() -> u64 {
    1000
}
fn default_reconnect_ms() -> u64 {
    200
}
fn default_reconnect_max_ms() -> u64 {
    5000
}

impl Default for Mer502Options {
    fn default() -> Self {
        Mer502Options {
            serial: None,
            user_id: None,
            device_id: None,
            pixel_format: default_format(),
            exposure_us: None,
            gain_db: None,
            fps: default_fps(),
            trigger: TriggerMode::FreeRun,
            roi: None,
            reverse_x: None,
            reverse_y: None,
            layout: default_layout(),
            buffers: default_buffers(),
            stream_priority: default_stream_priority(),
            stall_ms: default_stall_ms(),
            reconnect_ms: default_reconnect_ms(),
            reconnect_max_ms: default_reconnect_max_ms(),
            fake_genicam: None,
        }
    }
}

/// An option value the driver cannot use, with what is allowed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OptionsError {
    #[error(
        "pixel_format {0} is not a polarization mosaic format (use Mono8, Mono10, Mono12, Mono12Packed or Mono12p)"
    )]
    PixelFormat(PixelFormat),
    #[error("fps {0} is out of range (0 < fps <= 200)")]
    Fps(f64),
    #[error("exposure_us {0} is out of range (1..=10000000)")]
    Exposure(f64),
    #[error("gain_db {0} is out of range (0..=48)")]
    Gain(f64),
    #[error(
        "roi {roi:?}: offsets and sizes must be even (a 2x2 polarizer superpixel must not be split) and sizes non-zero"
    )]
    Roi { roi: Roi },
    #[error("buffers {0} is out of range (3..=64: two stay queued in the camera, one for the consumer)")]
    Buffers(usize),
    #[error("give at most one of serial, user_id and device_id")]
    Selector,
    #[error("stream_priority {0} is out of range (0 = leave it, 1..=99 SCHED_FIFO)")]
    Priority(i32),
}

impl OptionsError {
    /// The option the error is about, as named in the config file.
    pub fn key(&self) -> &'static str {
        match self {
            OptionsError::PixelFormat(_) => "pixel_format",
            OptionsError::Fps(_) => "fps",
            OptionsError::Exposure(_) => "exposure_us",
            OptionsError::Gain(_) => "gain_db",
            OptionsError::Roi { .. } => "roi",
            OptionsError::Buffers(_) => "buffers",
            OptionsError::Selector => "serial",
            OptionsError::Priority(_) => "stream_priority",
        }
    }
}

impl Mer502Options {
    /// Checks what can be checked without a device.
    pub fn validate(&self) -> Result<(), OptionsError> {
        match self.pixel_format {
            PixelFormat::Mono8
            | PixelFormat::Mono10
            | PixelFormat::Mono12
            | PixelFormat::Mono12Packed
            | PixelFormat::Mono12p => {}
            other => return Err(OptionsError::PixelFormat(other)),
        }
        if !(self.fps.is_finite() && self.fps > 0.0 && self.fps <= 200.0) {
            return Err(OptionsError::Fps(self.fps));
        }
        if let Some(e) = self.exposure_us {
            if !(e.is_finite() && (1.0..=10_000_000.0).contains(&e)) {
                return Err(OptionsError::Exposure(e));
            }
        }
        if let Some(g) = self.gain_db {
            if !(g.is_finite() && (0.0..=48.0).contains(&g)) {
                return Err(OptionsError::Gain(g));
            }
        }
        if let Some(roi) = self.roi {
            let even = |v: u32| v.is_multiple_of(2);
            if !(even(roi.offset_x) && even(roi.offset_y) && even(roi.width) && even(roi.height))
                || roi.width == 0
                || roi.height == 0
            {
                return Err(OptionsError::Roi { roi });
            }
        }
        if !(3..=64).contains(&self.buffers) {
            return Err(OptionsError::Buffers(self.buffers));
        }
        if !(0..=99).contains(&self.stream_priority) {
            return Err(OptionsError::Priority(self.stream_priority));
        }
        let selectors = [&self.serial, &self.user_id, &self.device_id];
        if selectors.iter().filter(|s| s.is_some()).count() > 1 {
            return Err(OptionsError::Selector);
        }
        Ok(())
    }
}

/// The usbfs memory one camera's stream needs, MB. Aravis 0.8's default
/// (synchronous) USB3 Vision stream has one bulk transfer of at most 1 MiB in
/// flight, its asynchronous mode at most 8 MiB; twice the larger of that and
/// a frame (capped at 8 MiB) leaves room for the control channel.
pub fn usbfs_needed_mb(payload_bytes: usize) -> u64 {
    let in_flight = (payload_bytes as u64).min(8 << 20);
    (2 * in_flight).div_ceil(1 << 20).max(1)
}

/// A clear warning when the kernel's usbfs limit (MB, 0 = unlimited) is below
/// what `cameras` USB3 streams of `payload_bytes` frames need; `None` when enough.
pub fn usbfs_warning(current_mb: u64, cameras: usize, payload_bytes: usize) -> Option<String> {
    let needed = usbfs_needed_mb(payload_bytes) * cameras.max(1) as u64;
    if current_mb == 0 || current_mb >= needed {
        return None;
    }
    Some(format!(
        "usbfs_memory_mb is {current_mb} MB but {cameras} USB3 camera stream(s) of {payload_bytes}-byte frames need \
         {needed} MB: transfers will fail and frames will be lost. Raise it: \
         echo 1000 > /sys/module/usbcore/parameters/usbfs_memory_mb (or boot with usbcore.usbfs_memory_mb=1000; \
         the stairsense udev rule does this when a Daheng camera appears)"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate() {
        Mer502Options::default().validate().unwrap();
    }

    #[test]
    fn odd_roi_is_rejected() {
        let o = Mer502Options {
            roi: Some(Roi { offset_x: 1, offset_y: 0, width: 640, height: 480 }),
            ..Default::default()
        };
        assert!(matches!(o.validate(), Err(OptionsError::Roi { .. })));
    }

    #[test]
    fn toml_keys_are_checked() {
        let o: Mer502Options =
            toml::from_str("serial = \"X1\"\npixel_format = \"mono12p\"\ntrigger = \"line2\"").unwrap();
        assert_eq!(o.serial.as_deref(), Some("X1"));
        assert_eq!(o.pixel_format, PixelFormat::Mono12p);
        assert_eq!(o.trigger, TriggerMode::Line2);
        assert!(toml::from_str::<Mer502Options>("exposure = 5").is_err());
    }

    #[test]
    fn usbfs_advice() {
        let mono12 = 2448 * 2048 * 2;
        assert_eq!(usbfs_needed_mb(mono12), 16);
        assert_eq!(usbfs_needed_mb(2448 * 2048), 10);
        assert!(usbfs_warning(16, 2, mono12).is_some(), "the default 16 MB is too small for a Mono12 stereo pair");
        assert!(usbfs_warning(16, 1, mono12).is_none());
        assert!(usbfs_warning(8, 1, 2448 * 2048).is_some());
        assert!(usbfs_warning(1000, 2, mono12).is_none());
        assert!(usbfs_warning(0, 2, mono12).is_none(), "0 means unlimited");
    }

    #[test]
    fn priority_range_is_checked() {
        let o = Mer502Options { stream_priority: 120, ..Default::default() };
        assert_eq!(o.validate(), Err(OptionsError::Priority(120)));
    }
}
