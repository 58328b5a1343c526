//! The DCAM550 C ABI of the Vzense SDK (`libvzense_api.so`, prefix `Ps2_`).
//!
//! Layouts follow the DCAM550 headers of Vzense's public Linux SDK
//! (`Vzense_SDK_Linux`, `Include/DCAM550/Vzense_api_550.h`,
//! `Vzense_types_550.h`, `Vzense_enums_550.h`, SDK 3.4.x–3.5.x). The types
//! header wraps every struct in `#pragma pack(push, 1)`, hence `packed`.
//!
//! Where versions disagree: older 550 headers (SDK ≤ 3.4.0) end `PsFrame`
//! after `timestamp` (no `hardwaretimestamp`) and `PsDeviceInfo` after
//! `status` (no `ip`). The SDK only ever writes into these structs, and ours
//! are the larger (newer) layout, so an older library leaves the tail zeroed;
//! that is why devices are listed one by one with `Ps2_GetDeviceInfo` and not
//! as an array (whose stride would differ).
//!
//! C enums are `int` on the supported targets (gcc, x86_64 and aarch64).

use std::ffi::{c_char, c_int, c_void};

/// `PsReturnStatus`.
pub type PsReturnStatus = i32;
/// `PsDeviceHandle` (`void*`; older headers: `Device*`).
pub type PsDeviceHandle = *mut c_void;

pub const PS_RET_OK: PsReturnStatus = 0;
pub const PS_RET_NO_DEVICE_CONNECTED: PsReturnStatus = -1;
pub const PS_RET_INVALID_DEVICE_INDEX: PsReturnStatus = -2;
pub const PS_RET_DEVICE_POINTER_IS_NULL: PsReturnStatus = -3;
pub const PS_RET_INVALID_FRAME_TYPE: PsReturnStatus = -4;
pub const PS_RET_FRAME_POINTER_IS_NULL: PsReturnStatus = -5;
pub const PS_RET_INVALID_DEPTH_RANGE: PsReturnStatus = -10;
pub const PS_RET_READ_NEXT_FRAME_TIME_OUT: PsReturnStatus = -11;
pub const PS_RET_INPUT_POINTER_IS_NULL: PsReturnStatus = -12;
pub const PS_RET_CAMERA_NOT_OPENED: PsReturnStatus = -13;
pub const PS_RET_INVALID_PARAMS: PsReturnStatus = -15;
pub const PS_RET_CURRENT_VERSION_NOT_SUPPORT: PsReturnStatus = -16;
pub const PS_RET_NO_ADAPTER_CONNECTED: PsReturnStatus = -100;
pub const PS_RET_RE_INITIALIZED: PsReturnStatus = -101;
pub const PS_RET_NO_INITIALIZED: PsReturnStatus = -102;
pub const PS_RET_CAMERA_OPENED: PsReturnStatus = -103;
pub const PS_RET_OTHERS: PsReturnStatus = -255;

/// The `PsReturnStatus` enumerator name of `code`, as the header spells it.
pub fn status_name(code: PsReturnStatus) -> &'static str {
    match code {
        0 => "PsRetOK",
        -1 => "PsRetNoDeviceConnected",
        -2 => "PsRetInvalidDeviceIndex",
        -3 => "PsRetDevicePointerIsNull",
        -4 => "PsRetInvalidFrameType",
        -5 => "PsRetFramePointerIsNull",
        -6 => "PsRetNoPropertyValueGet",
        -7 => "PsRetNoPropertyValueSet",
        -8 => "PsRetPropertyPointerIsNull",
        -9 => "PsRetPropertySizeNotEnough",
        -10 => "PsRetInvalidDepthRange",
        -11 => "PsRetReadNextFrameTimeOut",
        -12 => "PsRetInputPointerIsNull",
        -13 => "PsRetCameraNotOpened",
        -14 => "PsRetInvalidCameraType",
        -15 => "PsRetInvalidParams",
        -16 => "PsRetCurrentVersionNotSupport",
        -17 => "PsRetUpgradeImgError",
        -18 => "PsRetUpgradeImgPathTooLong",
        -19 => "PsRetUpgradeCallbackNotSet",
        -100 => "PsRetNoAdapterConnected",
        -101 => "PsRetReInitialized",
        -102 => "PsRetNoInitialized",
        -103 => "PsRetCameraOpened",
        -104 => "PsRetCmdError",
        -105 => "PsRetCmdSyncTimeOut",
        -106 => "PsRetIPNotMatch",
        -255 => "PsRetOthers",
        _ => "unknown status",
    }
}

/// `PsDepthRange` values.
pub const PS_NEAR_RANGE: i32 = 0;
pub const PS_MID_RANGE: i32 = 1;
pub const PS_FAR_RANGE: i32 = 2;
pub const PS_XNEAR_RANGE: i32 = 3;
pub const PS_XMID_RANGE: i32 = 4;
pub const PS_XFAR_RANGE: i32 = 5;
pub const PS_XXNEAR_RANGE: i32 = 6;
pub const PS_XXMID_RANGE: i32 = 7;
pub const PS_XXFAR_RANGE: i32 = 8;

/// `PsDataMode` values (4 is reserved by Vzense, 12 and 13 unimplemented).
pub const PS_DEPTH_30: i32 = 0;
pub const PS_IR_30: i32 = 1;
pub const PS_DEPTH_AND_IR_30: i32 = 2;
pub const PS_DEPTH_AND_IR_15: i32 = 10;
pub const PS_WDR_DEPTH: i32 = 11;

/// `PsFrameType` values.
pub const PS_DEPTH_FRAME: i32 = 0;
pub const PS_IR_FRAME: i32 = 1;
pub const PS_WDR_DEPTH_FRAME: i32 = 9;

/// `PsSensorType::PsDepthSensor`.
pub const PS_DEPTH_SENSOR: i32 = 0x01;

/// `PsPixelFormat` values.
pub const PS_PIXEL_FORMAT_DEPTH_MM16: i32 = 0;
pub const PS_PIXEL_FORMAT_GRAY16: i32 = 1;
pub const PS_PIXEL_FORMAT_GRAY8: i32 = 2;

/// `PsConnectStatus` values.
pub const CONNECT_UNKNOWN: i32 = 0;
pub const UNCONNECTED: i32 = 1;
pub const CONNECTED: i32 = 2;
pub const OPENED: i32 = 3;

/// Hot-plug callback `state` values (header: "0:device added, 1:device removed").
pub const HOTPLUG_ADDED: c_int = 0;
pub const HOTPLUG_REMOVED: c_int = 1;

/// `PsCameraParameters`: OpenCV rational model order k1 k2 p1 p2 k3 k4 k5 k6.
#[repr(C, packed)]
#[derive(Debug, Clone, Copy, Default)]
pub struct PsCameraParameters {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub k1: f64,
    pub k2: f64,
    pub p1: f64,
    pub p2: f64,
    pub k3: f64,
    pub k4: f64,
    pub k5: f64,
    pub k6: f64,
}

/// `PsTimeStamp`: the SDK's decode time of day, not used for timing here.
#[repr(C, packed)]
#[derive(Debug, Clone, Copy, Default)]
pub struct PsTimeStamp {
    pub tm_sec: u16,
    pub tm_min: u16,
    pub tm_hour: u16,
    pub tm_msec: u16,
}

/// `PsFrame` (SDK ≥ 3.4.x layout with `hardwaretimestamp`).
#[repr(C, packed)]
#[derive(Debug, Clone, Copy)]
pub struct PsFrame {
    pub frame_index: u32,
    pub frame_type: i32,
    pub pixel_format: i32,
    pub imu_frame_no: u8,
    pub p_frame_data: *mut u8,
    pub data_len: u32,
    /// Milliseconds.
    pub exposure_time: f32,
    pub depth_range: i32,
    pub width: u16,
    pub height: u16,
    pub timestamp: PsTimeStamp,
    /// The camera's timestamp; the header gives no unit (see `VzenseSdkOptions`).
    pub hardwaretimestamp: u64,
}

impl Default for PsFrame {
    fn default() -> Self {
        PsFrame {
            frame_index: 0,
            frame_type: 0,
            pixel_format: 0,
            imu_frame_no: 0,
            p_frame_data: std::ptr::null_mut(),
            data_len: 0,
            exposure_time: 0.0,
            depth_range: 0,
            width: 0,
            height: 0,
            timestamp: PsTimeStamp::default(),
            hardwaretimestamp: 0,
        }
    }
}

/// `PsFrameReady`: a `uint32_t` bitfield, LSB first (gcc): depth, ir, rgb,
/// mappedRGB, mappedDepth, mappedIR, confidence, wdrDepth.
#[repr(transparent)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PsFrameReady(pub u32);

impl PsFrameReady {
    pub const DEPTH: u32 = 1 << 0;
    pub const IR: u32 = 1 << 1;
    pub const WDR_DEPTH: u32 = 1 << 7;

    pub fn has(self, bit: u32) -> bool {
        self.0 & bit != 0
    }
}

/// `PsDeviceInfo` (SDK ≥ 3.4.x layout with `ip`).
#[repr(C, packed)]
#[derive(Clone, Copy)]
pub struct PsDeviceInfo {
    pub session_count: c_int,
    /// `PsDeviceType`: 550 DCAM550U, 551 DCAM550P, 552 DCAM550E, …
    pub devicetype: i32,
    /// "DeviceType:sn=…" per the older header's comment.
    pub uri: [c_char; 256],
    pub fw: [c_char; 50],
    /// The serial number on DCAM550 (Vzense's samples open by alias = SN).
    pub alias: [c_char; 64],
    pub status: i32,
    pub ip: [c_char; 16],
}

impl Default for PsDeviceInfo {
    fn default() -> Self {
        PsDeviceInfo {
            session_count: 0,
            devicetype: 0,
            uri: [0; 256],
            fw: [0; 50],
            alias: [0; 64],
            status: 0,
            ip: [0; 16],
        }
    }
}

impl std::fmt::Debug for PsDeviceInfo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (devicetype, status) = (self.devicetype, self.status);
        f.debug_struct("PsDeviceInfo")
            .field("devicetype", &devicetype)
            .field("uri", &c_chars_to_string(&self.uri))
            .field("alias", &c_chars_to_string(&self.alias))
            .field("status", &status)
            .finish()
    }
}

const _: () = assert!(std::mem::size_of::<PsFrame>() == 53);
const _: () = assert!(std::mem::size_of::<PsDeviceInfo>() == 398);
const _: () = assert!(std::mem::size_of::<PsCameraParameters>() == 96);
const _: () = assert!(std::mem::size_of::<PsFrameReady>() == 4);

/// A fixed C char array up to its first NUL (or its end), lossily as UTF-8.
pub fn c_chars_to_string(chars: &[c_char]) -> String {
    let bytes: Vec<u8> = chars.iter().take_while(|&&c| c != 0).map(|&c| c as u8).collect();
    String::from_utf8_lossy(&bytes).into_owned()
}

/// Copies `s` into a fixed C char array, truncated, always NUL-terminated.
pub fn string_to_c_chars(s: &str, out: &mut [c_char]) {
    out.fill(0);
    let n = s.len().min(out.len().saturating_sub(1));
    for (o, b) in out.iter_mut().zip(s.as_bytes()[..n].iter()) {
        *o = *b as c_char;
    }
}

/// `PtrHotPlugStatusCallback`.
pub type PtrHotPlugStatusCallback = Option<unsafe extern "C" fn(info: *const PsDeviceInfo, state: c_int)>;

pub type FnVoid = unsafe extern "C" fn() -> PsReturnStatus;
pub type FnGetDeviceCount = unsafe extern "C" fn(count: *mut u32) -> PsReturnStatus;
pub type FnGetDeviceListInfo = unsafe extern "C" fn(list: *mut PsDeviceInfo, count: u32) -> PsReturnStatus;
pub type FnGetDeviceInfo = unsafe extern "C" fn(info: *mut PsDeviceInfo, index: u32) -> PsReturnStatus;
pub type FnOpenDevice = unsafe extern "C" fn(uri: *const c_char, device: *mut PsDeviceHandle) -> PsReturnStatus;
pub type FnCloseDevice = unsafe extern "C" fn(device: *mut PsDeviceHandle) -> PsReturnStatus;
pub type FnSession = unsafe extern "C" fn(device: PsDeviceHandle, session: u32) -> PsReturnStatus;
pub type FnReadNextFrame =
    unsafe extern "C" fn(device: PsDeviceHandle, session: u32, ready: *mut PsFrameReady) -> PsReturnStatus;
pub type FnGetFrame =
    unsafe extern "C" fn(device: PsDeviceHandle, session: u32, frame_type: i32, frame: *mut PsFrame) -> PsReturnStatus;
pub type FnSetI32 = unsafe extern "C" fn(device: PsDeviceHandle, session: u32, value: i32) -> PsReturnStatus;
pub type FnSetU8 = unsafe extern "C" fn(device: PsDeviceHandle, session: u32, value: u8) -> PsReturnStatus;
pub type FnSetU16 = unsafe extern "C" fn(device: PsDeviceHandle, session: u32, value: u16) -> PsReturnStatus;
pub type FnGetCameraParameters = unsafe extern "C" fn(
    device: PsDeviceHandle,
    session: u32,
    sensor: i32,
    params: *mut PsCameraParameters,
) -> PsReturnStatus;
pub type FnGetString =
    unsafe extern "C" fn(device: PsDeviceHandle, session: u32, out: *mut c_char, length: c_int) -> PsReturnStatus;
pub type FnSetHotPlugStatusCallback = unsafe extern "C" fn(callback: PtrHotPlugStatusCallback) -> PsReturnStatus;
