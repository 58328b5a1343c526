//! The Vzense SDK loaded at run time: one loaded copy per library path,
//! shared by every source and listing in the process, so that
//! `Ps2_Initialize`/`Ps2_Shutdown` are called once around all of them.

use std::ffi::{c_char, c_int, CString};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, Weak};

use libloading::Library;

use super::ffi::{self, PsDeviceHandle, PsDeviceInfo, PsReturnStatus};
use super::VzenseError;

/// The library file looked for when `sdk_path` names a directory.
pub const SDK_LIBRARY_NAME: &str = "libvzense_api.so";

/// Resolved entry points. Fields are plain `fn` pointers copied out of the
/// library; `_lib` keeps them valid and is dropped last.
pub(crate) struct Sdk {
    pub path: PathBuf,
    pub shutdown: ffi::FnVoid,
    pub get_device_count: ffi::FnGetDeviceCount,
    pub get_device_info: ffi::FnGetDeviceInfo,
    pub open_device: ffi::FnOpenDevice,
    pub close_device: ffi::FnCloseDevice,
    pub start_stream: ffi::FnSession,
    pub stop_stream: ffi::FnSession,
    pub read_next_frame: ffi::FnReadNextFrame,
    pub get_frame: ffi::FnGetFrame,
    pub set_data_mode: ffi::FnSetI32,
    pub set_depth_range: ffi::FnSetI32,
    pub get_camera_parameters: ffi::FnGetCameraParameters,
    pub set_wait_time_of_read_next_frame: ffi::FnSetU16,
    /// Optional: absent from some SDK builds.
    pub set_tof_frame_rate: Option<ffi::FnSetU8>,
    pub get_firmware_version_number: Option<ffi::FnGetString>,
    _lib: Library,
}

// Process-wide: the SDK keeps one hot-plug callback per process, without context.
static HOTPLUG_REMOVED: AtomicU64 = AtomicU64::new(0);
static HOTPLUG_ADDED: AtomicU64 = AtomicU64::new(0);
/// FNV-1a of the URI of the last removed device (0: unknown, matches any).
static HOTPLUG_REMOVED_URI: AtomicU64 = AtomicU64::new(0);

/// Hot-plug event counters, to compare against a snapshot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) struct HotplugCounts {
    pub removed: u64,
    pub added: u64,
}

pub(crate) fn hotplug_counts() -> HotplugCounts {
    HotplugCounts { removed: HOTPLUG_REMOVED.load(Ordering::Acquire), added: HOTPLUG_ADDED.load(Ordering::Acquire) }
}

/// The URI hash of the last removal (0 when the SDK gave no device info).
pub(crate) fn last_removed_uri_hash() -> u64 {
    HOTPLUG_REMOVED_URI.load(Ordering::Acquire)
}

/// FNV-1a, nonzero.
pub(crate) fn uri_hash(uri: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in uri.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h.max(1)
}

/// Called on an SDK thread: it only records the event (atomics, no lock, no
/// allocation, nothing that can unwind).
unsafe extern "C" fn hotplug_trampoline(info: *const PsDeviceInfo, state: c_int) {
    if state == ffi::HOTPLUG_REMOVED {
        let mut h = 0;
        if !info.is_null() {
            // SAFETY: the SDK passes a valid PsDeviceInfo for the duration of the call;
            // `uri` is read in place, bounded by its fixed length.
            let uri = unsafe { std::ptr::addr_of!((*info).uri).read_unaligned() };
            let len = uri.iter().position(|&c| c == 0).unwrap_or(uri.len());
            let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
            for &c in &uri[..len] {
                hash ^= c as u8 as u64;
                hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
            }
            h = if len == 0 { 0 } else { hash.max(1) };
        }
        HOTPLUG_REMOVED_URI.store(h, Ordering::Release);
        HOTPLUG_REMOVED.fetch_add(1, Ordering::AcqRel);
    } else if state == ffi::HOTPLUG_ADDED {
        HOTPLUG_ADDED.fetch_add(1, Ordering::AcqRel);
    }
}

static LOADED: Mutex<Vec<(PathBuf, Weak<Sdk>)>> = Mutex::new(Vec::new());

/// Where the library is looked for: the file itself, or `libvzense_api.so` in a directory.
pub fn resolve_library_path(sdk_path: &Path) -> PathBuf {
    if sdk_path.is_dir() {
        sdk_path.join(SDK_LIBRARY_NAME)
    } else {
        sdk_path.to_path_buf()
    }
}

impl Sdk {
    /// The loaded SDK for `sdk_path`, loading and initialising it if no one holds it.
    pub fn load(sdk_path: &Path) -> Result<Arc<Sdk>, VzenseError> {
        let path = resolve_library_path(sdk_path);
        let mut loaded = LOADED.lock().unwrap_or_else(|e| e.into_inner());
        loaded.retain(|(_, w)| w.strong_count() > 0);
        if let Some(sdk) = loaded.iter().find(|(p, _)| *p == path).and_then(|(_, w)| w.upgrade()) {
            return Ok(sdk);
        }
        let sdk = Arc::new(Sdk::open(&path)?);
        loaded.push((path, Arc::downgrade(&sdk)));
        Ok(sdk)
    }

    fn open(path: &Path) -> Result<Sdk, VzenseError> {
        if !path.exists() {
            return Err(VzenseError::LibraryNotFound { path: path.to_path_buf() });
        }
        // SAFETY: loading runs the library's initialisers; the Vzense SDK (or the
        // fake) has none that depend on the host program.
        let lib = unsafe { Library::new(path) }
            .map_err(|e| VzenseError::LibraryLoad { path: path.to_path_buf(), detail: e.to_string() })?;
        macro_rules! req {
            ($name:literal) => {
                // SAFETY: the type is the header's prototype for this symbol.
                match unsafe { lib.get($name.as_bytes()) } {
                    Ok(s) => *s,
                    Err(_) => return Err(VzenseError::MissingSymbol { path: path.to_path_buf(), symbol: $name }),
                }
            };
        }
        macro_rules! opt {
            ($name:literal) => {
                // SAFETY: as above; absent symbols are tolerated.
                unsafe { lib.get($name.as_bytes()) }.ok().map(|s| *s)
            };
        }
        let initialize: ffi::FnVoid = req!("Ps2_Initialize");
        let set_hotplug: Option<ffi::FnSetHotPlugStatusCallback> = opt!("Ps2_SetHotPlugStatusCallback");
        let sdk = Sdk {
            path: path.to_path_buf(),
            shutdown: req!("Ps2_Shutdown"),
            get_device_count: req!("Ps2_GetDeviceCount"),
            get_device_info: req!("Ps2_GetDeviceInfo"),
            open_device: req!("Ps2_OpenDevice"),
            close_device: req!("Ps2_CloseDevice"),
            start_stream: req!("Ps2_StartStream"),
            stop_stream: req!("Ps2_StopStream"),
            read_next_frame: req!("Ps2_ReadNextFrame"),
            get_frame: req!("Ps2_GetFrame"),
            set_data_mode: req!("Ps2_SetDataMode"),
            set_depth_range: req!("Ps2_SetDepthRange"),
            get_camera_parameters: req!("Ps2_GetCameraParameters"),
            set_wait_time_of_read_next_frame: req!("Ps2_SetWaitTimeOfReadNextFrame"),
            set_tof_frame_rate: opt!("Ps2_SetTofFrameRate"),
            get_firmware_version_number: opt!("Ps2_GetFirmwareVersionNumber"),
            _lib: lib,
        };
        // SAFETY: no arguments.
        let rc = unsafe { initialize() };
        if rc != ffi::PS_RET_OK && rc != ffi::PS_RET_RE_INITIALIZED {
            return Err(VzenseError::Sdk { device: "sdk".into(), operation: "Ps2_Initialize", code: rc });
        }
        match set_hotplug {
            // SAFETY: the trampoline has the header's callback signature and lives forever.
            Some(f) => {
                let rc = unsafe { f(Some(hotplug_trampoline)) };
                if rc != ffi::PS_RET_OK {
                    tracing::warn!(
                        library = %path.display(),
                        "Ps2_SetHotPlugStatusCallback failed: {} ({rc}); unplug is detected from read errors only",
                        ffi::status_name(rc)
                    );
                }
            }
            None => tracing::warn!(
                library = %path.display(),
                "the SDK has no Ps2_SetHotPlugStatusCallback; unplug is detected from read errors only"
            ),
        }
        Ok(sdk)
    }

    /// Every device the SDK sees, one `Ps2_GetDeviceInfo` each (see `ffi` for why).
    pub fn devices(&self) -> Result<Vec<PsDeviceInfo>, VzenseError> {
        let mut count = 0u32;
        // SAFETY: valid out pointer.
        let rc = unsafe { (self.get_device_count)(&mut count) };
        check(rc, "sdk", "Ps2_GetDeviceCount")?;
        let mut out = Vec::with_capacity(count as usize);
        for index in 0..count {
            let mut info = PsDeviceInfo::default();
            // SAFETY: valid out pointer to a struct at least as large as the SDK's.
            let rc = unsafe { (self.get_device_info)(&mut info, index) };
            check(rc, "sdk", "Ps2_GetDeviceInfo")?;
            out.push(info);
        }
        Ok(out)
    }

    pub fn open_device(&self, uri: &str, device: &str) -> Result<PsDeviceHandle, VzenseError> {
        let c_uri = CString::new(uri).map_err(|_| VzenseError::DeviceNotFound {
            wanted: format!("uri {uri:?} (contains NUL)"),
            found: Vec::new(),
        })?;
        let mut handle: PsDeviceHandle = std::ptr::null_mut();
        // SAFETY: NUL-terminated uri and a valid out pointer.
        let rc = unsafe { (self.open_device)(c_uri.as_ptr(), &mut handle) };
        check(rc, device, "Ps2_OpenDevice")?;
        if handle.is_null() {
            return Err(VzenseError::Sdk {
                device: device.into(),
                operation: "Ps2_OpenDevice",
                code: ffi::PS_RET_DEVICE_POINTER_IS_NULL,
            });
        }
        Ok(handle)
    }

    /// Firmware version through the device, when the SDK has the call.
    pub fn firmware(&self, handle: PsDeviceHandle) -> Option<String> {
        let f = self.get_firmware_version_number?;
        let mut buf = [0 as c_char; 64];
        // SAFETY: 64-byte buffer, length passed as 63 per the header ("maximum length is 63 bytes").
        let rc = unsafe { f(handle, 0, buf.as_mut_ptr(), 63) };
        (rc == ffi::PS_RET_OK).then(|| ffi::c_chars_to_string(&buf))
    }
}

impl Drop for Sdk {
    fn drop(&mut self) {
        // SAFETY: no arguments; every device was closed by its source.
        let rc = unsafe { (self.shutdown)() };
        if rc != ffi::PS_RET_OK {
            tracing::warn!(library = %self.path.display(), "Ps2_Shutdown failed: {} ({rc})", ffi::status_name(rc));
        }
    }
}

/// A non-OK status as a typed error naming the call and the device.
pub(crate) fn check(rc: PsReturnStatus, device: &str, operation: &'static str) -> Result<(), VzenseError> {
    if rc == ffi::PS_RET_OK {
        Ok(())
    } else {
        Err(VzenseError::Sdk { device: device.to_string(), operation, code: rc })
    }
}
