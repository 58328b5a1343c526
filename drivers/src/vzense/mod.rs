//! Vzense DCAM550 time-of-flight camera through the vendor SDK
//! (`libvzense_api.so`, `Ps2_` API), loaded at run time from a configured
//! path so that stairsense builds and runs without it.
//!
//! The SDK streams over V4L2 and decodes the camera's raw data with its own
//! calibration; it is the backend that yields millimetre depth. See
//! [`crate::v4l2`] (feature `v4l2`) for nodes that already deliver plain depth.

pub mod ffi;
mod sdk;
mod source;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub use sdk::{resolve_library_path, SDK_LIBRARY_NAME};
pub use source::VzenseSdkSource;

/// Frame rates the DCAM550 accepts (`Ps2_SetTofFrameRate`).
pub const SUPPORTED_FPS: [u8; 6] = [3, 5, 6, 10, 15, 30];
/// DCAM550 depth and IR resolution (fixed by the sensor).
pub const DCAM550_WIDTH: u32 = 640;
pub const DCAM550_HEIGHT: u32 = 480;

/// What the camera streams (`PsDataMode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum VzenseDataMode {
    #[default]
    #[serde(rename = "depth_and_ir_30")]
    DepthAndIr30,
    #[serde(rename = "depth_and_ir_15")]
    DepthAndIr15,
    #[serde(rename = "depth_30")]
    Depth30,
    #[serde(rename = "ir_30")]
    Ir30,
    /// Wide dynamic range depth (`PsWDR_Depth`): alternating ranges, depth only.
    #[serde(rename = "wdr")]
    Wdr,
}

impl VzenseDataMode {
    /// The SDK's `PsDataMode` value.
    pub const fn sdk_value(self) -> i32 {
        match self {
            VzenseDataMode::DepthAndIr30 => ffi::PS_DEPTH_AND_IR_30,
            VzenseDataMode::DepthAndIr15 => ffi::PS_DEPTH_AND_IR_15,
            VzenseDataMode::Depth30 => ffi::PS_DEPTH_30,
            VzenseDataMode::Ir30 => ffi::PS_IR_30,
            VzenseDataMode::Wdr => ffi::PS_WDR_DEPTH,
        }
    }

    pub fn from_sdk_value(v: i32) -> Option<Self> {
        [Self::DepthAndIr30, Self::DepthAndIr15, Self::Depth30, Self::Ir30, Self::Wdr]
            .into_iter()
            .find(|m| m.sdk_value() == v)
    }
}

/// Depth range (`PsDepthRange`): near ranges are more precise, far ranges reach further.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum VzenseDepthRange {
    #[default]
    Near,
    Mid,
    Far,
    XNear,
    XMid,
    XFar,
    XXNear,
    XXMid,
    XXFar,
}

impl VzenseDepthRange {
    pub const ALL: [VzenseDepthRange; 9] =
        [Self::Near, Self::Mid, Self::Far, Self::XNear, Self::XMid, Self::XFar, Self::XXNear, Self::XXMid, Self::XXFar];

    /// The SDK's `PsDepthRange` value (0..=8 in declaration order).
    pub const fn sdk_value(self) -> i32 {
        self as i32
    }

    pub fn from_sdk_value(v: i32) -> Option<Self> {
        Self::ALL.into_iter().find(|r| r.sdk_value() == v)
    }
}

fn default_read_timeout_ms() -> u32 {
    200
}
fn default_buffers() -> usize {
    8
}
fn default_reconnect_backoff_ms() -> u64 {
    250
}
fn default_reconnect_backoff_max_ms() -> u64 {
    4000
}
fn default_hardware_timestamp_tick_ns() -> u64 {
    1_000_000
}

/// Settings of the SDK backend (the `[tof.vzense_sdk]` table of the config).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VzenseSdkOptions {
    /// `libvzense_api.so`, or the directory that holds it.
    pub sdk_path: PathBuf,
    /// Open the camera with this serial number. Neither `serial` nor `uri`: the first camera.
    #[serde(default)]
    pub serial: Option<String>,
    /// Open the camera with this SDK URI (as `stairsense devices` lists it).
    #[serde(default)]
    pub uri: Option<String>,
    #[serde(default)]
    pub data_mode: VzenseDataMode,
    #[serde(default)]
    pub depth_range: VzenseDepthRange,
    /// One of [`SUPPORTED_FPS`]; unset: the data mode's own rate.
    #[serde(default)]
    pub fps: Option<u8>,
    /// `Ps2_SetWaitTimeOfReadNextFrame`, 1..=65535 (the SDK's default is 350).
    #[serde(default = "default_read_timeout_ms")]
    pub read_timeout_ms: u32,
    /// Pooled frame buffers (each 640×480×2 bytes); at least 2.
    #[serde(default = "default_buffers")]
    pub buffers: usize,
    /// First reconnect delay after a disconnect; doubles per failed try.
    #[serde(default = "default_reconnect_backoff_ms")]
    pub reconnect_backoff_ms: u64,
    /// Cap of the doubling reconnect delay.
    #[serde(default = "default_reconnect_backoff_max_ms")]
    pub reconnect_backoff_max_ms: u64,
    /// Nanoseconds per tick of `PsFrame.hardwaretimestamp`. The header gives no
    /// unit; 1 ms is assumed until measured on a unit (compare tick deltas with
    /// the frame period).
    #[serde(default = "default_hardware_timestamp_tick_ns")]
    pub hardware_timestamp_tick_ns: u64,
}

impl VzenseSdkOptions {
    /// Defaults for everything but the library path.
    pub fn new(sdk_path: impl Into<PathBuf>) -> Self {
        VzenseSdkOptions {
            sdk_path: sdk_path.into(),
            serial: None,
            uri: None,
            data_mode: VzenseDataMode::default(),
            depth_range: VzenseDepthRange::default(),
            fps: None,
            read_timeout_ms: default_read_timeout_ms(),
            buffers: default_buffers(),
            reconnect_backoff_ms: default_reconnect_backoff_ms(),
            reconnect_backoff_max_ms: default_reconnect_backoff_max_ms(),
            hardware_timestamp_tick_ns: default_hardware_timestamp_tick_ns(),
        }
    }

    /// Checks values serde cannot.
    pub fn validate(&self) -> Result<(), VzenseError> {
        if let Some(fps) = self.fps {
            if !SUPPORTED_FPS.contains(&fps) {
                return Err(VzenseError::InvalidFps { fps });
            }
        }
        if self.serial.is_some() && self.uri.is_some() {
            return Err(VzenseError::InvalidOption {
                option: "serial/uri",
                detail: "set one of them, not both".into(),
            });
        }
        if !(1..=u16::MAX as u32).contains(&self.read_timeout_ms) {
            return Err(VzenseError::InvalidOption {
                option: "read_timeout_ms",
                detail: format!("{} is outside 1..=65535", self.read_timeout_ms),
            });
        }
        if self.buffers < 2 {
            return Err(VzenseError::InvalidOption {
                option: "buffers",
                detail: format!("{} buffers; depth and IR need at least 2", self.buffers),
            });
        }
        if self.reconnect_backoff_ms == 0 || self.reconnect_backoff_max_ms < self.reconnect_backoff_ms {
            return Err(VzenseError::InvalidOption {
                option: "reconnect_backoff_ms",
                detail: format!(
                    "initial {} ms must be > 0 and ≤ reconnect_backoff_max_ms {} ms",
                    self.reconnect_backoff_ms, self.reconnect_backoff_max_ms
                ),
            });
        }
        if self.hardware_timestamp_tick_ns == 0 {
            return Err(VzenseError::InvalidOption {
                option: "hardware_timestamp_tick_ns",
                detail: "must be > 0".into(),
            });
        }
        Ok(())
    }
}

/// Why the SDK backend failed. Every SDK failure names the call and the device.
#[derive(Debug, thiserror::Error)]
pub enum VzenseError {
    #[error("Vzense SDK not found: no file at {path}")]
    LibraryNotFound { path: PathBuf },
    #[error("Vzense SDK {path} could not be loaded: {detail}")]
    LibraryLoad { path: PathBuf, detail: String },
    #[error("Vzense SDK {path} has no symbol {symbol} (not a DCAM550 SDK?)")]
    MissingSymbol { path: PathBuf, symbol: &'static str },
    #[error("{device}: {operation} failed: {} ({code})", ffi::status_name(*code))]
    Sdk { device: String, operation: &'static str, code: i32 },
    #[error("fps {fps} is not supported by the DCAM550 (supported: 3, 5, 6, 10, 15, 30)")]
    InvalidFps { fps: u8 },
    #[error("option {option}: {detail}")]
    InvalidOption { option: &'static str, detail: String },
    #[error("no Vzense camera {wanted}; the SDK sees: {}", if found.is_empty() { "none".to_string() } else { found.join(", ") })]
    DeviceNotFound { wanted: String, found: Vec<String> },
    #[error("{device}: {operation} is not in this SDK build")]
    Unsupported { device: String, operation: &'static str },
}

impl VzenseError {
    /// The operation that failed, for [`crate::SourceError::Device`].
    pub fn operation(&self) -> &'static str {
        match self {
            VzenseError::LibraryNotFound { .. } | VzenseError::LibraryLoad { .. } => "load Vzense SDK",
            VzenseError::MissingSymbol { .. } => "resolve Vzense SDK symbols",
            VzenseError::Sdk { operation, .. } | VzenseError::Unsupported { operation, .. } => operation,
            VzenseError::InvalidFps { .. } | VzenseError::InvalidOption { .. } => "validate options",
            VzenseError::DeviceNotFound { .. } => "find device",
        }
    }

    /// The SDK status code, for SDK call failures.
    pub fn sdk_code(&self) -> Option<i32> {
        match self {
            VzenseError::Sdk { code, .. } => Some(*code),
            _ => None,
        }
    }

    /// As a [`crate::SourceError::Device`]; SDK failures read "<code name> (<code>)".
    pub fn into_source_error(self, source_name: &str) -> crate::SourceError {
        let detail = match &self {
            VzenseError::Sdk { code, .. } => format!("{} ({code})", ffi::status_name(*code)),
            other => other.to_string(),
        };
        crate::SourceError::Device { source_name: source_name.to_string(), operation: self.operation(), detail }
    }
}

/// `PsConnectStatus`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum VzenseConnectStatus {
    Unknown,
    Unconnected,
    Connected,
    Opened,
}

impl VzenseConnectStatus {
    pub fn from_sdk_value(v: i32) -> Self {
        match v {
            ffi::UNCONNECTED => Self::Unconnected,
            ffi::CONNECTED => Self::Connected,
            ffi::OPENED => Self::Opened,
            _ => Self::Unknown,
        }
    }
}

/// One camera as the SDK lists it (for `stairsense devices`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct VzenseDeviceInfo {
    /// "DCAM550U", "DCAM550P", … from `PsDeviceType`.
    pub model: String,
    pub device_type: i32,
    /// From the URI's `sn=` part, else the alias (the DCAM550's alias is its serial).
    pub serial: String,
    pub uri: String,
    pub alias: String,
    pub firmware: String,
    /// Ethernet variants only (SDK ≥ 3.4.x).
    pub ip: Option<String>,
    pub status: VzenseConnectStatus,
}

/// The model name of a `PsDeviceType` value.
pub fn model_name(device_type: i32) -> String {
    match device_type {
        305 => "DCAM305".into(),
        500 => "DCAM500".into(),
        501 => "CSI100".into(),
        510 => "DCAM510".into(),
        550 => "DCAM550U".into(),
        551 => "DCAM550P".into(),
        552 => "DCAM550E".into(),
        560 => "DCAM560".into(),
        561 => "DCAM560CPRO".into(),
        562 => "DCAM560CLITE".into(),
        710 => "DCAM710".into(),
        800 => "DCAM800".into(),
        801 => "DCAM_MIPI".into(),
        802 => "DCAM800LITE".into(),
        803 => "DCAM800LITEUSB".into(),
        804 => "DCAM101".into(),
        other => format!("unknown ({other})"),
    }
}

/// The serial number in a URI of the form `TYPE:sn=SERIAL[...]`.
pub fn serial_from_uri(uri: &str) -> Option<&str> {
    let rest = &uri[uri.find("sn=")? + 3..];
    let end = rest.find(|c: char| c == ':' || c == ';' || c == '&' || c.is_whitespace()).unwrap_or(rest.len());
    (end > 0).then(|| &rest[..end])
}

impl VzenseDeviceInfo {
    pub(crate) fn from_ffi(info: &ffi::PsDeviceInfo) -> Self {
        let uri = ffi::c_chars_to_string(&info.uri);
        let alias = ffi::c_chars_to_string(&info.alias);
        let ip = ffi::c_chars_to_string(&info.ip);
        let (device_type, status) = (info.devicetype, info.status);
        VzenseDeviceInfo {
            model: model_name(device_type),
            device_type,
            serial: serial_from_uri(&uri).map(str::to_string).unwrap_or_else(|| alias.clone()),
            uri,
            alias,
            firmware: ffi::c_chars_to_string(&info.fw),
            ip: (!ip.is_empty()).then_some(ip),
            status: VzenseConnectStatus::from_sdk_value(status),
        }
    }
}

/// Every camera the SDK at `sdk_path` sees. No camera: an empty list.
pub fn list_devices(sdk_path: &Path) -> Result<Vec<VzenseDeviceInfo>, VzenseError> {
    let sdk = sdk::Sdk::load(sdk_path)?;
    Ok(sdk.devices()?.iter().map(VzenseDeviceInfo::from_ffi).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn options_parse_with_defaults_and_reject_unknown_fields() {
        let o: VzenseSdkOptions = toml::from_str(r#"sdk_path = "/opt/vzense/lib""#).unwrap();
        assert_eq!(o, VzenseSdkOptions::new("/opt/vzense/lib"));
        let o: VzenseSdkOptions = toml::from_str(
            r#"sdk_path = "x"
serial = "ABC"
data_mode = "depth_and_ir_15"
depth_range = "xxfar"
fps = 15"#,
        )
        .unwrap();
        assert_eq!(o.data_mode, VzenseDataMode::DepthAndIr15);
        assert_eq!(o.depth_range.sdk_value(), ffi::PS_XXFAR_RANGE);
        assert!(toml::from_str::<VzenseSdkOptions>("sdk_path = \"x\"\nframe_rate = 3").is_err());
    }

    #[test]
    fn validation_rejects_bad_fps_and_conflicts() {
        let mut o = VzenseSdkOptions::new("x");
        o.fps = Some(25);
        assert!(matches!(o.validate(), Err(VzenseError::InvalidFps { fps: 25 })));
        for fps in SUPPORTED_FPS {
            o.fps = Some(fps);
            assert!(o.validate().is_ok());
        }
        o.serial = Some("a".into());
        o.uri = Some("b".into());
        assert!(matches!(o.validate(), Err(VzenseError::InvalidOption { .. })));
    }

    #[test]
    fn sdk_values_follow_the_header() {
        assert_eq!(VzenseDataMode::Depth30.sdk_value(), 0);
        assert_eq!(VzenseDataMode::Ir30.sdk_value(), 1);
        assert_eq!(VzenseDataMode::DepthAndIr30.sdk_value(), 2);
        assert_eq!(VzenseDataMode::DepthAndIr15.sdk_value(), 10);
        assert_eq!(VzenseDataMode::Wdr.sdk_value(), 11);
        assert_eq!(VzenseDepthRange::XXFar.sdk_value(), 8);
        assert_eq!(VzenseDepthRange::from_sdk_value(3), Some(VzenseDepthRange::XNear));
        assert_eq!(ffi::status_name(-11), "PsRetReadNextFrameTimeOut");
    }

    #[test]
    fn serial_is_parsed_from_uri() {
        assert_eq!(serial_from_uri("DCAM550U:sn=GN1234"), Some("GN1234"));
        assert_eq!(serial_from_uri("usb:1-2"), None);
    }

    #[test]
    fn sdk_errors_name_code_and_operation() {
        let e = VzenseError::Sdk { device: "dcam550:X".into(), operation: "Ps2_OpenDevice", code: -1 };
        assert_eq!(e.to_string(), "dcam550:X: Ps2_OpenDevice failed: PsRetNoDeviceConnected (-1)");
        match e.into_source_error("dcam550:X") {
            crate::SourceError::Device { operation, detail, .. } => {
                assert_eq!(operation, "Ps2_OpenDevice");
                assert_eq!(detail, "PsRetNoDeviceConnected (-1)");
            }
            other => panic!("{other}"),
        }
    }

    #[test]
    fn missing_library_names_the_path() {
        let e = list_devices(Path::new("/nonexistent/libvzense_api.so")).unwrap_err();
        assert!(
            matches!(&e, VzenseError::LibraryNotFound { path } if path == Path::new("/nonexistent/libvzense_api.so"))
        );
        assert!(e.to_string().contains("/nonexistent/libvzense_api.so"));
    }
}
