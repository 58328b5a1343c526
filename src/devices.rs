//! `stairsense devices`: every camera the drivers can see, the first thing
//! to run on a new unit. Nothing found is a plain answer, not an error.

use std::fmt;
use std::path::PathBuf;

use serde::Serialize;
use stairsense_drivers::mer502::{list_cameras, CameraInfo};
use stairsense_drivers::v4l2::{list_v4l2_devices, V4l2DeviceInfo};
use stairsense_drivers::vzense::{list_devices, VzenseDeviceInfo};

/// What the Vzense SDK said.
#[derive(Debug, Clone, Serialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum VzenseStatus {
    /// No SDK path was given, so the SDK was not asked.
    NotChecked {
        reason: String,
    },
    /// The SDK could not be loaded or queried.
    Failed {
        sdk_path: PathBuf,
        error: String,
    },
    Listed {
        sdk_path: PathBuf,
        devices: Vec<VzenseDeviceInfo>,
    },
}

#[derive(Debug, Clone, Serialize)]
pub struct DeviceReport {
    pub genicam: Vec<CameraInfo>,
    pub vzense_sdk: VzenseStatus,
    pub v4l2: Vec<V4l2DeviceInfo>,
}

impl DeviceReport {
    pub fn camera_count(&self) -> usize {
        let vz = match &self.vzense_sdk {
            VzenseStatus::Listed { devices, .. } => devices.len(),
            _ => 0,
        };
        self.genicam.len() + vz + self.v4l2.len()
    }
}

/// Asks Aravis, the Vzense SDK (when `sdk_path` is known) and V4L2.
/// `aravis_fake` adds libaravis's in-process fake camera (demos, tests).
pub fn scan(sdk_path: Option<PathBuf>, aravis_fake: Option<Option<PathBuf>>) -> DeviceReport {
    if let Some(xml) = aravis_fake {
        stairsense_drivers::mer502::enable_fake_interface(xml.as_deref());
    }
    let vzense_sdk = match sdk_path {
        None => VzenseStatus::NotChecked {
            reason: "no Vzense SDK path: pass --vzense-sdk PATH, set STAIRSENSE_VZENSE_SDK, \
                     or set sensors.tof.sdk.sdk_path in --config"
                .into(),
        },
        Some(path) => match list_devices(&path) {
            Ok(devices) => VzenseStatus::Listed { sdk_path: path, devices },
            Err(e) => VzenseStatus::Failed { sdk_path: path, error: e.to_string() },
        },
    };
    DeviceReport { genicam: list_cameras(), vzense_sdk, v4l2: list_v4l2_devices() }
}

impl fmt::Display for DeviceReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "GenICam cameras (Aravis: USB3 Vision, GigE Vision):")?;
        if self.genicam.is_empty() {
            writeln!(f, "  none found")?;
        }
        for c in &self.genicam {
            writeln!(f, "  {} {} serial {} ({} at {})", c.vendor, c.model, c.serial, c.protocol, c.address)?;
            match &c.error {
                Some(e) => writeln!(f, "    could not open it: {e}")?,
                None => writeln!(
                    f,
                    "    firmware {}, user id {:?}, {} {}x{}, ReverseX {} ReverseY {}",
                    if c.firmware.is_empty() { "?" } else { &c.firmware },
                    c.user_id,
                    c.pixel_format,
                    c.width,
                    c.height,
                    c.reverse_x.map_or("n/a".into(), |v| v.to_string()),
                    c.reverse_y.map_or("n/a".into(), |v| v.to_string()),
                )?,
            }
        }
        writeln!(f, "Vzense TOF cameras (SDK):")?;
        match &self.vzense_sdk {
            VzenseStatus::NotChecked { reason } => writeln!(f, "  not checked: {reason}")?,
            VzenseStatus::Failed { sdk_path, error } => writeln!(f, "  SDK {} failed: {error}", sdk_path.display())?,
            VzenseStatus::Listed { devices, .. } if devices.is_empty() => writeln!(f, "  none found")?,
            VzenseStatus::Listed { devices, .. } => {
                for d in devices {
                    writeln!(
                        f,
                        "  {} serial {} firmware {} uri {} ({:?})",
                        d.model, d.serial, d.firmware, d.uri, d.status
                    )?;
                }
            }
        }
        writeln!(f, "V4L2 video nodes:")?;
        if self.v4l2.is_empty() {
            writeln!(f, "  none found")?;
        }
        for v in &self.v4l2 {
            match &v.error {
                Some(e) => writeln!(f, "  {}: {e}", v.path.display())?,
                None => writeln!(
                    f,
                    "  {}: {} ({}, {}), formats {}",
                    v.path.display(),
                    v.card,
                    v.driver,
                    v.bus,
                    v.formats.join(" ")
                )?,
            }
        }
        if self.camera_count() == 0 {
            writeln!(
                f,
                "No camera found. Check the USB cables, that the udev rules are installed \
                 (/usr/lib/udev/rules.d/70-stairsense.rules) and that you are in group stairsense."
            )?;
        }
        Ok(())
    }
}
