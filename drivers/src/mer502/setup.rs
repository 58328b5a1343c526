//! Opening and configuring the camera: everything done once per connection,
//! before streaming. Feature names follow SFNC with the older names as a
//! fallback (ExposureTime → ExposureTimeAbs, Gain → GainRaw), since firmware
//! and the fake device differ.

use std::ffi::{CStr, CString};

use aravis::prelude::*;
use aravis::Camera;

use super::options::{Mer502Options, Roi, TriggerMode};
use super::Mer502Error;
use crate::layout::MosaicLayout;
use crate::pixel::PixelFormat;

/// Makes a fresh, unconfigured camera; called on the acquisition thread at
/// start and at every reconnect. The default finds the camera by the
/// options' selector; test harnesses build fake devices instead.
pub type CameraOpener = Box<dyn FnMut() -> Result<Camera, Mer502Error> + Send>;

/// What the device actually runs with, read back after configuration.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct AppliedSettings {
    pub vendor: String,
    pub model: String,
    pub serial: String,
    pub firmware: String,
    pub pixel_format: PixelFormat,
    pub width: u32,
    pub height: u32,
    pub offset_x: u32,
    pub offset_y: u32,
    pub reverse_x: bool,
    pub reverse_y: bool,
    /// The layout frames are delivered in (after mirroring and ROI offsets).
    pub layout: MosaicLayout,
    pub exposure_us: f32,
    /// dB where the device has `Gain`; the raw value where only `GainRaw` exists.
    pub gain_db: f32,
    /// The feature names used: shows whether the SFNC or the fallback path ran.
    pub exposure_feature: &'static str,
    pub gain_feature: &'static str,
    pub fps: f64,
    pub trigger: TriggerMode,
    /// Bytes the device says a frame takes; stream buffers hold at least this.
    pub payload_bytes: usize,
    pub is_usb3: bool,
    pub is_gige: bool,
}

fn err(device: &str, operation: impl Into<String>) -> impl FnOnce(aravis::glib::Error) -> Mer502Error + '_ {
    let operation = operation.into();
    move |e| Mer502Error::Aravis { device: device.to_string(), operation, detail: e.message().to_string() }
}

fn available(cam: &Camera, feature: &str) -> bool {
    cam.is_feature_available(feature).unwrap_or(false)
}

fn string_or_empty(cam: &Camera, feature: &str) -> String {
    if available(cam, feature) {
        cam.string(feature).map(|s| s.to_string()).unwrap_or_default()
    } else {
        String::new()
    }
}

/// The opener for real cameras: finds the device by serial, user id or
/// Aravis id through the device list, then opens it.
pub(crate) fn default_opener(opts: &Mer502Options) -> CameraOpener {
    let opts = opts.clone();
    Box::new(move || open_selected(&opts))
}

fn open_selected(opts: &Mer502Options) -> Result<Camera, Mer502Error> {
    if let Some(id) = opts.device_id.as_deref() {
        if id.starts_with("Fake") {
            enable_fake_interface(opts.fake_genicam.as_deref());
        }
        return Camera::new(Some(id)).map_err(|e| Mer502Error::NotFound {
            wanted: format!("device_id {id:?}"),
            found: format!("{} ({})", found_list(), e.message()),
        });
    }
    let devices = super::discovery::enumerate();
    let pick = |pred: &dyn Fn(&super::discovery::ListedDevice) -> bool| devices.iter().find(|d| pred(d)).cloned();
    let chosen = match (&opts.serial, &opts.user_id) {
        (Some(serial), _) => pick(&|d| &d.serial == serial),
        (None, Some(user)) => {
            // Aravis's list has no user id: open each candidate and read DeviceUserID.
            devices
                .iter()
                .find(|d| Camera::new(Some(&d.device_id)).is_ok_and(|c| string_or_empty(&c, "DeviceUserID") == *user))
                .cloned()
        }
        (None, None) => devices.first().cloned(),
    };
    let Some(dev) = chosen else {
        let wanted = match (&opts.serial, &opts.user_id) {
            (Some(s), _) => format!("serial {s:?}"),
            (None, Some(u)) => format!("user_id {u:?}"),
            (None, None) => "any camera".to_string(),
        };
        return Err(Mer502Error::NotFound { wanted, found: found_list() });
    };
    Camera::new(Some(&dev.device_id)).map_err(err(&dev.device_id, "open"))
}

fn found_list() -> String {
    let devices = super::discovery::enumerate();
    if devices.is_empty() {
        return "none (is the camera plugged in, and does the udev rule give this user access?)".to_string();
    }
    devices.iter().map(|d| format!("{} serial {:?}", d.device_id, d.serial)).collect::<Vec<_>>().join(", ")
}

/// Makes the in-process fake device available as "Fake_1", with our GenICam
/// description when given. Aravis keeps the file name globally.
pub fn enable_fake_interface(genicam: Option<&std::path::Path>) {
    if let Some(path) = genicam.and_then(|p| CString::new(p.to_string_lossy().as_bytes()).ok()) {
        // SAFETY: Aravis copies the string; called before the device is created.
        unsafe { aravis_sys::arv_set_fake_camera_genicam_filename(path.as_ptr()) };
    }
    let fake = c"Fake";
    // SAFETY: a static NUL-terminated interface name.
    unsafe { aravis_sys::arv_enable_interface(fake.as_ptr()) };
}

/// Applies `opts` to a freshly opened camera and reads back what it runs with.
pub fn configure(cam: &Camera, opts: &Mer502Options, label: &str) -> Result<AppliedSettings, Mer502Error> {
    // A camera left streaming by a crashed process refuses most writes.
    let _ = cam.stop_acquisition();

    let offered: Vec<String> = cam
        .dup_available_pixel_formats_as_strings()
        .map_err(err(label, "read PixelFormat entries"))?
        .iter()
        .map(|s| s.to_string())
        .collect();
    let wanted = opts.pixel_format.name();
    if !offered.iter().any(|o| o == wanted) {
        return Err(Mer502Error::PixelFormat {
            device: label.into(),
            wanted: wanted.into(),
            offered: offered.join(", "),
        });
    }
    cam.set_pixel_format_from_string(wanted).map_err(err(label, format!("set PixelFormat = {wanted}")))?;

    let reverse = |feature: &'static str, want: Option<bool>| -> Result<bool, Mer502Error> {
        if !available(cam, feature) {
            return match want {
                Some(true) => Err(Mer502Error::Aravis {
                    device: label.into(),
                    operation: format!("set {feature} = true"),
                    detail: "the device has no such feature".into(),
                }),
                _ => Ok(false),
            };
        }
        if let Some(v) = want {
            cam.set_boolean(feature, v).map_err(err(label, format!("set {feature} = {v}")))?;
        }
        cam.boolean(feature).map_err(err(label, format!("read {feature}")))
    };
    let reverse_x = reverse("ReverseX", opts.reverse_x)?;
    let reverse_y = reverse("ReverseY", opts.reverse_y)?;

    let (sensor_w, sensor_h) = cam.sensor_size().map_err(err(label, "read SensorWidth/SensorHeight"))?;
    let (sensor_w, sensor_h) = (sensor_w.max(0) as u32, sensor_h.max(0) as u32);
    let roi = opts.roi.unwrap_or(Roi { offset_x: 0, offset_y: 0, width: sensor_w, height: sensor_h });
    if roi.offset_x + roi.width > sensor_w || roi.offset_y + roi.height > sensor_h {
        return Err(Mer502Error::RoiOutside {
            device: label.into(),
            roi,
            sensor_width: sensor_w,
            sensor_height: sensor_h,
        });
    }
    cam.set_region(roi.offset_x as i32, roi.offset_y as i32, roi.width as i32, roi.height as i32)
        .map_err(err(label, format!("set region {roi:?}")))?;
    let (x, y, w, h) = cam.region().map_err(err(label, "read region"))?;
    let got =
        Roi { offset_x: x.max(0) as u32, offset_y: y.max(0) as u32, width: w.max(0) as u32, height: h.max(0) as u32 };
    if got != roi {
        return Err(Mer502Error::ReadBack {
            device: label.into(),
            feature: "region",
            wanted: format!("{roi:?}"),
            got: format!("{got:?}"),
        });
    }

    let exposure_feature = ["ExposureTime", "ExposureTimeAbs"].into_iter().find(|f| available(cam, f)).unwrap_or("");
    if let Some(us) = opts.exposure_us {
        if available(cam, "ExposureAuto") {
            cam.set_string("ExposureAuto", "Off").map_err(err(label, "set ExposureAuto = Off"))?;
        }
        if exposure_feature.is_empty() {
            return Err(Mer502Error::Aravis {
                device: label.into(),
                operation: format!("set exposure {us} µs"),
                detail: "neither ExposureTime nor ExposureTimeAbs exists".into(),
            });
        }
        cam.set_float(exposure_feature, us).map_err(err(label, format!("set {exposure_feature} = {us}")))?;
    }
    let exposure_us = if exposure_feature.is_empty() { 0.0 } else { cam.float(exposure_feature).unwrap_or(0.0) };

    let gain_feature = ["Gain", "GainRaw"].into_iter().find(|f| available(cam, f)).unwrap_or("");
    if let Some(db) = opts.gain_db {
        if available(cam, "GainAuto") {
            cam.set_string("GainAuto", "Off").map_err(err(label, "set GainAuto = Off"))?;
        }
        match gain_feature {
            "Gain" => cam.set_float("Gain", db).map_err(err(label, format!("set Gain = {db}")))?,
            "GainRaw" => {
                cam.set_integer("GainRaw", db.round() as i64).map_err(err(label, format!("set GainRaw = {db}")))?
            }
            _ => {
                return Err(Mer502Error::Aravis {
                    device: label.into(),
                    operation: format!("set gain {db} dB"),
                    detail: "neither Gain nor GainRaw exists".into(),
                })
            }
        }
    }
    let gain_db = match gain_feature {
        "Gain" => cam.float("Gain").unwrap_or(0.0),
        "GainRaw" => cam.integer("GainRaw").unwrap_or(0) as f64,
        _ => 0.0,
    };

    if available(cam, "AcquisitionMode") {
        cam.set_string("AcquisitionMode", "Continuous").map_err(err(label, "set AcquisitionMode = Continuous"))?;
    }
    match opts.trigger.source() {
        None => {
            if available(cam, "TriggerMode") {
                cam.set_string("TriggerMode", "Off").map_err(err(label, "set TriggerMode = Off"))?;
            }
        }
        Some(source) => {
            if available(cam, "TriggerSelector") {
                cam.set_string("TriggerSelector", "FrameStart").map_err(err(label, "set TriggerSelector"))?;
            }
            cam.set_string("TriggerMode", "On").map_err(err(label, "set TriggerMode = On"))?;
            cam.set_string("TriggerSource", source).map_err(err(label, format!("set TriggerSource = {source}")))?;
            if opts.trigger != TriggerMode::Software && available(cam, "TriggerActivation") {
                cam.set_string("TriggerActivation", "RisingEdge").map_err(err(label, "set TriggerActivation"))?;
            }
        }
    }
    // Daheng spells the enable "AcquisitionFrameRateMode = On", SFNC "AcquisitionFrameRateEnable".
    if available(cam, "AcquisitionFrameRateMode") {
        cam.set_string("AcquisitionFrameRateMode", "On").map_err(err(label, "set AcquisitionFrameRateMode = On"))?;
    } else if available(cam, "AcquisitionFrameRateEnable") {
        cam.set_boolean("AcquisitionFrameRateEnable", true).map_err(err(label, "set AcquisitionFrameRateEnable"))?;
    }
    let fps_feature = ["AcquisitionFrameRate", "AcquisitionFrameRateAbs"].into_iter().find(|f| available(cam, f));
    let fps = match fps_feature {
        Some(f) if opts.trigger == TriggerMode::FreeRun => {
            cam.set_float(f, opts.fps).map_err(err(label, format!("set {f} = {}", opts.fps)))?;
            cam.float(f).unwrap_or(opts.fps)
        }
        _ => opts.fps,
    };

    let pfnc = cam.pixel_format().map_err(err(label, "read PixelFormat"))?.raw();
    let pixel_format =
        PixelFormat::from_pfnc(pfnc).map_err(|_| Mer502Error::UnknownFormat { device: label.into(), pfnc })?;
    if pixel_format != opts.pixel_format {
        return Err(Mer502Error::ReadBack {
            device: label.into(),
            feature: "PixelFormat",
            wanted: opts.pixel_format.name().into(),
            got: pixel_format.name().into(),
        });
    }
    let payload_bytes = cam.payload().map_err(err(label, "read PayloadSize"))? as usize;

    let firmware = ["DeviceFirmwareVersion", "DeviceVersion"]
        .into_iter()
        .map(|f| string_or_empty(cam, f))
        .find(|s| !s.is_empty())
        .unwrap_or_default();
    Ok(AppliedSettings {
        vendor: cam.vendor_name().map(|s| s.to_string()).unwrap_or_default(),
        model: cam.model_name().map(|s| s.to_string()).unwrap_or_default(),
        serial: cam.device_serial_number().map(|s| s.to_string()).unwrap_or_default(),
        firmware,
        pixel_format,
        width: got.width,
        height: got.height,
        offset_x: got.offset_x,
        offset_y: got.offset_y,
        reverse_x,
        reverse_y,
        layout: opts.layout.adjusted(reverse_x, reverse_y, got.offset_x, got.offset_y),
        exposure_us: exposure_us as f32,
        gain_db: gain_db as f32,
        exposure_feature,
        gain_feature,
        fps,
        trigger: opts.trigger,
        payload_bytes,
        is_usb3: cam.is_uv_device(),
        is_gige: cam.is_gv_device(),
    })
}

/// Reads a C string Aravis owns (device list entries); empty when NULL.
pub(crate) fn c_str(p: *const std::ffi::c_char) -> String {
    if p.is_null() {
        return String::new();
    }
    // SAFETY: Aravis returns NUL-terminated strings valid until the next list update.
    unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
}
