//! Finding GenICam cameras through Aravis (USB3 Vision and GigE Vision).

use aravis::prelude::*;
use aravis::Camera;

use super::setup::c_str;

/// One entry of Aravis's device list.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct ListedDevice {
    pub device_id: String,
    pub vendor: String,
    pub model: String,
    pub serial: String,
    pub protocol: String,
    pub address: String,
}

/// Refreshes and reads Aravis's device list.
pub(crate) fn enumerate() -> Vec<ListedDevice> {
    // SAFETY: plain calls into libaravis; the returned strings are copied
    // before the next update.
    unsafe {
        aravis_sys::arv_update_device_list();
        let n = aravis_sys::arv_get_n_devices();
        (0..n)
            .map(|i| ListedDevice {
                device_id: c_str(aravis_sys::arv_get_device_id(i)),
                vendor: c_str(aravis_sys::arv_get_device_vendor(i)),
                model: c_str(aravis_sys::arv_get_device_model(i)),
                serial: c_str(aravis_sys::arv_get_device_serial_nbr(i)),
                protocol: c_str(aravis_sys::arv_get_device_protocol(i)),
                address: c_str(aravis_sys::arv_get_device_address(i)),
            })
            .collect()
    }
}

/// What `stairsense devices` shows for a GenICam camera.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CameraInfo {
    pub device_id: String,
    pub vendor: String,
    pub model: String,
    pub serial: String,
    pub user_id: String,
    pub firmware: String,
    /// "USB3Vision", "GigEVision" or "Fake".
    pub protocol: String,
    pub address: String,
    pub pixel_format: String,
    pub width: u32,
    pub height: u32,
    pub reverse_x: Option<bool>,
    pub reverse_y: Option<bool>,
    /// Set when the camera is listed but could not be opened (busy, no permission).
    pub error: Option<String>,
}

fn feature_string(cam: &Camera, f: &str) -> String {
    if cam.is_feature_available(f).unwrap_or(false) {
        cam.string(f).map(|s| s.to_string()).unwrap_or_default()
    } else {
        String::new()
    }
}

fn feature_bool(cam: &Camera, f: &str) -> Option<bool> {
    if cam.is_feature_available(f).unwrap_or(false) {
        cam.boolean(f).ok()
    } else {
        None
    }
}

/// Lists every camera Aravis sees, opening each one briefly to read its
/// firmware, user id and current format. A camera that cannot be opened is
/// still listed, with the reason.
pub fn list_cameras() -> Vec<CameraInfo> {
    enumerate()
        .into_iter()
        .map(|d| {
            let mut info = CameraInfo {
                device_id: d.device_id.clone(),
                vendor: d.vendor,
                model: d.model,
                serial: d.serial,
                user_id: String::new(),
                firmware: String::new(),
                protocol: d.protocol,
                address: d.address,
                pixel_format: String::new(),
                width: 0,
                height: 0,
                reverse_x: None,
                reverse_y: None,
                error: None,
            };
            match Camera::new(Some(&d.device_id)) {
                Ok(cam) => {
                    info.user_id = feature_string(&cam, "DeviceUserID");
                    info.firmware = ["DeviceFirmwareVersion", "DeviceVersion"]
                        .into_iter()
                        .map(|f| feature_string(&cam, f))
                        .find(|s| !s.is_empty())
                        .unwrap_or_default();
                    info.pixel_format = cam.pixel_format_as_string().map(|s| s.to_string()).unwrap_or_default();
                    if let Ok((_, _, w, h)) = cam.region() {
                        info.width = w.max(0) as u32;
                        info.height = h.max(0) as u32;
                    }
                    info.reverse_x = feature_bool(&cam, "ReverseX");
                    info.reverse_y = feature_bool(&cam, "ReverseY");
                }
                Err(e) => info.error = Some(e.message().to_string()),
            }
            info
        })
        .collect()
}
