//! A fake Vzense DCAM550 SDK: builds `libvzense_api.so` exporting the `Ps2_`
//! C ABI that `stairsense_drivers::vzense` loads, and replays the TOF depth
//! and IR frames of a stairsense dump as one camera.
//!
//! Configuration: the dump from `STAIRSENSE_FAKE_VZENSE_DUMP` (or
//! [`stairsense_fake_vzense_set_dump`]), the serial from
//! `STAIRSENSE_FAKE_VZENSE_SERIAL` (default [`DEFAULT_SERIAL`]), pacing at the
//! configured frame rate unless `STAIRSENSE_FAKE_VZENSE_FAST=1` (or
//! [`stairsense_fake_vzense_set_fast`]). The dump loops, frame indices and
//! timestamps keep rising.
//!
//! Test controls (`stairsense_fake_vzense_*`), looked up with libloading in
//! the same loaded library: stall, unplug/replug (firing the hot-plug
//! callback), corrupt the next frames' sizes, reset.
//!
//! State is process-global behind one mutex, like the real SDK's. Every
//! exported function catches panics and returns `PsRetOthers` instead of
//! unwinding into C.

// The exported functions' safety contract is the SDK header's (valid pointers per call).
#![allow(clippy::missing_safety_doc)]

use std::ffi::{c_char, c_int, c_void, CStr};
use std::panic::AssertUnwindSafe;
use std::path::PathBuf;
use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use stairsense_drivers::dump::{DumpReader, DumpRecord, RecordCursor};
use stairsense_drivers::vzense::ffi::{self, *};
use stairsense_drivers::{CameraModel, FrameMeta, StreamId};

/// Serial number reported when `STAIRSENSE_FAKE_VZENSE_SERIAL` is unset.
pub const DEFAULT_SERIAL: &str = "FAKE550U0001";
/// Firmware version the fake reports.
pub const FIRMWARE: &str = "DCAM550_fake_fw_1.0.0";
/// TOF intrinsics when the dump has no rig (the seed paper's DCAM550).
const FALLBACK_TOF: CameraModel = CameraModel {
    width: 640,
    height: 480,
    fx: 456.4448,
    fy: 457.1441,
    cx: 336.2882,
    cy: 252.9748,
    distortion: [0.0; 5],
};

/// One decoded frame, its buffer reused from frame to frame.
#[derive(Default)]
struct Slot {
    meta: Option<FrameMeta>,
    data: Vec<u8>,
}

impl Slot {
    fn set(&mut self, meta: FrameMeta, data: &[u8]) {
        self.data.clear();
        self.data.extend_from_slice(data);
        self.meta = Some(meta);
    }
}

struct Dump {
    reader: &'static DumpReader,
    cursor: RecordCursor<'static>,
    loop_index: u64,
    frames_per_loop: u64,
    loop_shift_ns: u64,
    tof: CameraModel,
}

struct Fake {
    dump_path: Option<PathBuf>,
    dump: Option<Dump>,
    /// Readers are leaked (cursors borrow them for 'static); one per path.
    loaded: Vec<(PathBuf, &'static DumpReader)>,
    serial: String,
    fast: bool,
    initialized: bool,
    plugged: bool,
    /// Bumped on every open, so a handle from before an unplug is stale.
    generation: usize,
    open_handle: Option<usize>,
    streaming: bool,
    data_mode: i32,
    depth_range: i32,
    fps: Option<u8>,
    wait_ms: u16,
    stall_until: Option<Instant>,
    next_due: Option<Instant>,
    corrupt_next: u32,
    depth: Slot,
    ir: Slot,
    lookahead: Slot,
    ready: u32,
    callback: PtrHotPlugStatusCallback,
}

impl Fake {
    fn from_env() -> Fake {
        Fake {
            dump_path: std::env::var_os("STAIRSENSE_FAKE_VZENSE_DUMP").map(PathBuf::from),
            dump: None,
            loaded: Vec::new(),
            serial: std::env::var("STAIRSENSE_FAKE_VZENSE_SERIAL").unwrap_or_else(|_| DEFAULT_SERIAL.into()),
            fast: std::env::var("STAIRSENSE_FAKE_VZENSE_FAST").is_ok_and(|v| v == "1"),
            initialized: false,
            plugged: true,
            generation: 0,
            open_handle: None,
            streaming: false,
            data_mode: PS_DEPTH_AND_IR_30,
            depth_range: PS_NEAR_RANGE,
            fps: None,
            wait_ms: 350,
            stall_until: None,
            next_due: None,
            corrupt_next: 0,
            depth: Slot::default(),
            ir: Slot::default(),
            lookahead: Slot::default(),
            ready: 0,
            callback: None,
        }
    }

    fn uri(&self) -> String {
        format!("DCAM550U:sn={}", self.serial)
    }

    fn device_info(&self) -> PsDeviceInfo {
        let mut info = PsDeviceInfo { session_count: 1, devicetype: 550, ..PsDeviceInfo::default() };
        string_to_c_chars(&self.uri(), &mut info.uri);
        string_to_c_chars(FIRMWARE, &mut info.fw);
        string_to_c_chars(&self.serial, &mut info.alias);
        info.status = if self.open_handle.is_some() { OPENED } else { CONNECTED };
        info
    }

    /// Loads (once per path) and rewinds the dump.
    fn ensure_dump(&mut self) -> bool {
        if self.dump.is_some() {
            return true;
        }
        let Some(path) = self.dump_path.clone() else { return false };
        let reader = match self.loaded.iter().find(|(p, _)| *p == path) {
            Some((_, r)) => *r,
            None => match DumpReader::open(&path) {
                Ok(r) => {
                    let r: &'static DumpReader = Box::leak(Box::new(r));
                    self.loaded.push((path, r));
                    r
                }
                Err(_) => return false,
            },
        };
        let info = reader.info();
        let Some(depth) = info.streams.get(&StreamId::TofDepth).or_else(|| info.streams.get(&StreamId::TofIr)) else {
            return false;
        };
        let span_ns = match (depth.monitor.first_rx_ns, depth.monitor.last_rx_ns) {
            (Some(a), Some(b)) => b.saturating_sub(a),
            _ => 0,
        };
        self.dump = Some(Dump {
            reader,
            cursor: reader.cursor(),
            loop_index: 0,
            frames_per_loop: depth.frames,
            loop_shift_ns: span_ns + 33_333_333,
            tof: info.rig.as_ref().map_or(FALLBACK_TOF, |r| r.tof),
        });
        self.lookahead.meta = None;
        true
    }

    fn handle_ok(&self, h: PsDeviceHandle) -> Result<(), PsReturnStatus> {
        if !self.initialized {
            return Err(PS_RET_NO_INITIALIZED);
        }
        if !self.plugged {
            return Err(PS_RET_NO_DEVICE_CONNECTED);
        }
        if h.is_null() {
            return Err(PS_RET_DEVICE_POINTER_IS_NULL);
        }
        if self.open_handle != Some(h as usize) {
            return Err(PS_RET_CAMERA_NOT_OPENED);
        }
        Ok(())
    }

    fn period(&self) -> Duration {
        let fps = self.fps.unwrap_or(if self.data_mode == PS_DEPTH_AND_IR_15 { 15 } else { 30 });
        Duration::from_secs_f64(1.0 / fps.max(1) as f64)
    }

    /// Fills the depth/IR slots with the next group of TOF frames (equal seq).
    fn next_group(&mut self) -> bool {
        let Some(d) = self.dump.as_mut() else { return false };
        self.depth.meta = None;
        self.ir.meta = None;
        let mut group_seq = None;
        if let Some(meta) = self.lookahead.meta.take() {
            let slot = if meta.stream == StreamId::TofDepth { &mut self.depth } else { &mut self.ir };
            std::mem::swap(slot, &mut self.lookahead);
            slot.meta = Some(meta);
            group_seq = Some(meta.seq);
        }
        let mut empty_loops = 0;
        loop {
            let rec = d.cursor.next();
            let (mut meta, data) = match rec {
                Some(Ok(DumpRecord::Frame { meta, data })) => (meta, data),
                Some(Ok(_)) => continue,
                Some(Err(_)) | None => {
                    if group_seq.is_some() {
                        // End of the dump ends the group; the next one starts a new loop.
                        d.cursor = d.reader.cursor();
                        d.loop_index += 1;
                        return true;
                    }
                    empty_loops += 1;
                    if empty_loops > 1 {
                        return false;
                    }
                    d.cursor = d.reader.cursor();
                    d.loop_index += 1;
                    continue;
                }
            };
            if !matches!(meta.stream, StreamId::TofDepth | StreamId::TofIr) {
                continue;
            }
            meta.seq += d.loop_index * d.frames_per_loop;
            meta.device_ts_ns += d.loop_index * d.loop_shift_ns;
            meta.host_rx_ns += d.loop_index * d.loop_shift_ns;
            let slot = if meta.stream == StreamId::TofDepth { &mut self.depth } else { &mut self.ir };
            if group_seq.is_none() || (group_seq == Some(meta.seq) && slot.meta.is_none()) {
                slot.set(meta, data);
                group_seq = Some(meta.seq);
            } else {
                self.lookahead.set(meta, data);
                return true;
            }
        }
    }

    /// The frame-ready bits the data mode makes of the current group.
    fn ready_bits(&self) -> u32 {
        let (d, i) = (self.depth.meta.is_some(), self.ir.meta.is_some());
        match self.data_mode {
            PS_DEPTH_30 if d => PsFrameReady::DEPTH,
            PS_IR_30 if i => PsFrameReady::IR,
            PS_WDR_DEPTH if d => PsFrameReady::WDR_DEPTH,
            PS_DEPTH_AND_IR_30 | PS_DEPTH_AND_IR_15 => {
                (if d { PsFrameReady::DEPTH } else { 0 }) | (if i { PsFrameReady::IR } else { 0 })
            }
            _ => 0,
        }
    }

    /// Advances to the next group that yields a frame in this data mode.
    fn advance(&mut self) -> bool {
        for _ in 0..8 {
            if !self.next_group() {
                return false;
            }
            self.ready = self.ready_bits();
            if self.ready != 0 {
                return true;
            }
        }
        false
    }
}

static STATE: Mutex<Option<Fake>> = Mutex::new(None);
static WAKE: Condvar = Condvar::new();

fn lock() -> MutexGuard<'static, Option<Fake>> {
    STATE.lock().unwrap_or_else(|e| e.into_inner())
}

/// Runs `f` on the state, catching panics (they must not unwind into C).
fn with<R>(fallback: R, f: impl FnOnce(&mut Fake) -> R) -> R {
    std::panic::catch_unwind(AssertUnwindSafe(|| {
        let mut g = lock();
        f(g.get_or_insert_with(Fake::from_env))
    }))
    .unwrap_or(fallback)
}

fn status(f: impl FnOnce(&mut Fake) -> Result<(), PsReturnStatus>) -> PsReturnStatus {
    with(PS_RET_OTHERS, |s| match f(s) {
        Ok(()) => PS_RET_OK,
        Err(rc) => rc,
    })
}

unsafe fn c_str<'a>(p: *const c_char) -> Option<&'a str> {
    if p.is_null() {
        return None;
    }
    // SAFETY: the caller passes a NUL-terminated string.
    unsafe { CStr::from_ptr(p) }.to_str().ok()
}

// ------------------------------------------------------------------ Ps2_ API

#[no_mangle]
pub extern "C" fn Ps2_Initialize() -> PsReturnStatus {
    status(|s| {
        if s.initialized {
            return Err(PS_RET_RE_INITIALIZED);
        }
        s.initialized = true;
        s.ensure_dump();
        Ok(())
    })
}

#[no_mangle]
pub extern "C" fn Ps2_Shutdown() -> PsReturnStatus {
    let rc = status(|s| {
        s.initialized = false;
        s.open_handle = None;
        s.streaming = false;
        s.callback = None;
        Ok(())
    });
    WAKE.notify_all();
    rc
}

#[no_mangle]
pub unsafe extern "C" fn Ps2_GetDeviceCount(count: *mut u32) -> PsReturnStatus {
    status(|s| {
        if !s.initialized {
            return Err(PS_RET_NO_INITIALIZED);
        }
        if count.is_null() {
            return Err(PS_RET_INPUT_POINTER_IS_NULL);
        }
        // SAFETY: non-null out pointer from the caller.
        unsafe { count.write(u32::from(s.plugged)) };
        Ok(())
    })
}

#[no_mangle]
pub unsafe extern "C" fn Ps2_GetDeviceInfo(info: *mut PsDeviceInfo, index: u32) -> PsReturnStatus {
    status(|s| {
        if !s.initialized {
            return Err(PS_RET_NO_INITIALIZED);
        }
        if info.is_null() {
            return Err(PS_RET_INPUT_POINTER_IS_NULL);
        }
        if index != 0 || !s.plugged {
            return Err(PS_RET_INVALID_DEVICE_INDEX);
        }
        // SAFETY: non-null out pointer; unaligned write, the struct is packed.
        unsafe { info.write_unaligned(s.device_info()) };
        Ok(())
    })
}

#[no_mangle]
pub unsafe extern "C" fn Ps2_GetDeviceListInfo(list: *mut PsDeviceInfo, count: u32) -> PsReturnStatus {
    status(|s| {
        if !s.initialized {
            return Err(PS_RET_NO_INITIALIZED);
        }
        if list.is_null() {
            return Err(PS_RET_INPUT_POINTER_IS_NULL);
        }
        if count == 0 || !s.plugged {
            return Err(PS_RET_NO_DEVICE_CONNECTED);
        }
        // SAFETY: the caller's buffer holds `count` ≥ 1 entries.
        unsafe { list.write_unaligned(s.device_info()) };
        Ok(())
    })
}

fn open(s: &mut Fake, matches: bool, device: *mut PsDeviceHandle) -> Result<(), PsReturnStatus> {
    if !s.initialized {
        return Err(PS_RET_NO_INITIALIZED);
    }
    if device.is_null() {
        return Err(PS_RET_INPUT_POINTER_IS_NULL);
    }
    if !s.plugged || !matches {
        return Err(PS_RET_NO_DEVICE_CONNECTED);
    }
    if s.open_handle.is_some() {
        return Err(PS_RET_CAMERA_OPENED);
    }
    s.generation += 1;
    let h = (s.generation << 4) | 0x8;
    s.open_handle = Some(h);
    s.streaming = false;
    s.data_mode = PS_DEPTH_AND_IR_30;
    s.fps = None;
    s.wait_ms = 350;
    // SAFETY: non-null out pointer from the caller.
    unsafe { device.write(h as *mut c_void) };
    Ok(())
}

#[no_mangle]
pub unsafe extern "C" fn Ps2_OpenDevice(uri: *const c_char, device: *mut PsDeviceHandle) -> PsReturnStatus {
    // SAFETY: NUL-terminated per the header.
    let uri = unsafe { c_str(uri) }.map(str::to_string);
    status(|s| {
        let ok = uri.as_deref() == Some(s.uri().as_str());
        open(s, ok, device)
    })
}

#[no_mangle]
pub unsafe extern "C" fn Ps2_OpenDeviceByAlias(alias: *const c_char, device: *mut PsDeviceHandle) -> PsReturnStatus {
    // SAFETY: NUL-terminated per the header.
    let alias = unsafe { c_str(alias) }.map(str::to_string);
    status(|s| {
        let ok = alias.as_deref() == Some(s.serial.as_str());
        open(s, ok, device)
    })
}

#[no_mangle]
pub unsafe extern "C" fn Ps2_CloseDevice(device: *mut PsDeviceHandle) -> PsReturnStatus {
    let rc = status(|s| {
        if device.is_null() {
            return Err(PS_RET_INPUT_POINTER_IS_NULL);
        }
        // SAFETY: non-null pointer to the caller's handle.
        let h = unsafe { device.read() };
        if h.is_null() || s.open_handle != Some(h as usize) {
            return Err(PS_RET_CAMERA_NOT_OPENED);
        }
        s.open_handle = None;
        s.streaming = false;
        // SAFETY: as above.
        unsafe { device.write(std::ptr::null_mut()) };
        Ok(())
    });
    WAKE.notify_all();
    rc
}

#[no_mangle]
pub extern "C" fn Ps2_StartStream(device: PsDeviceHandle, _session: u32) -> PsReturnStatus {
    status(|s| {
        s.handle_ok(device)?;
        if !s.ensure_dump() {
            return Err(PS_RET_OTHERS);
        }
        s.streaming = true;
        s.ready = 0;
        s.next_due = Some(Instant::now() + if s.fast { Duration::ZERO } else { s.period() });
        Ok(())
    })
}

#[no_mangle]
pub extern "C" fn Ps2_StopStream(device: PsDeviceHandle, _session: u32) -> PsReturnStatus {
    let rc = status(|s| {
        s.handle_ok(device)?;
        s.streaming = false;
        Ok(())
    });
    WAKE.notify_all();
    rc
}

/// Blocks until the next frame is due, at most the wait time; honours stalls and unplugs.
#[no_mangle]
pub unsafe extern "C" fn Ps2_ReadNextFrame(
    device: PsDeviceHandle,
    _session: u32,
    ready: *mut PsFrameReady,
) -> PsReturnStatus {
    std::panic::catch_unwind(AssertUnwindSafe(|| {
        if ready.is_null() {
            return PS_RET_INPUT_POINTER_IS_NULL;
        }
        let mut g = lock();
        let started = Instant::now();
        let Some(wait_ms) = g.as_ref().map(|s| s.wait_ms) else { return PS_RET_NO_INITIALIZED };
        let give_up = started + Duration::from_millis(wait_ms as u64);
        loop {
            let Some(s) = g.as_mut() else { return PS_RET_NO_INITIALIZED };
            if let Err(rc) = s.handle_ok(device) {
                return rc;
            }
            if !s.streaming {
                return PS_RET_CAMERA_NOT_OPENED;
            }
            let now = Instant::now();
            let due = s.next_due.unwrap_or(now).max(s.stall_until.unwrap_or(now));
            if due <= now {
                s.stall_until = None;
                if !s.advance() {
                    return PS_RET_OTHERS;
                }
                s.next_due = Some(if s.fast { now } else { (due + s.period()).max(now) });
                // SAFETY: non-null out pointer from the caller.
                unsafe { ready.write(PsFrameReady(s.ready)) };
                return PS_RET_OK;
            }
            if now >= give_up {
                s.ready = 0;
                return PS_RET_READ_NEXT_FRAME_TIME_OUT;
            }
            let until = due.min(give_up);
            g = WAKE.wait_timeout(g, until - now).map(|(g, _)| g).unwrap_or_else(|e| e.into_inner().0);
        }
    }))
    .unwrap_or(PS_RET_OTHERS)
}

#[no_mangle]
pub unsafe extern "C" fn Ps2_GetFrame(
    device: PsDeviceHandle,
    _session: u32,
    frame_type: i32,
    frame: *mut PsFrame,
) -> PsReturnStatus {
    status(|s| {
        s.handle_ok(device)?;
        if frame.is_null() {
            return Err(PS_RET_FRAME_POINTER_IS_NULL);
        }
        let (bit, pixel_format) = match frame_type {
            PS_DEPTH_FRAME => (PsFrameReady::DEPTH, PS_PIXEL_FORMAT_DEPTH_MM16),
            PS_WDR_DEPTH_FRAME => (PsFrameReady::WDR_DEPTH, PS_PIXEL_FORMAT_DEPTH_MM16),
            PS_IR_FRAME => (PsFrameReady::IR, PS_PIXEL_FORMAT_GRAY16),
            _ => return Err(PS_RET_INVALID_FRAME_TYPE),
        };
        if s.ready & bit == 0 {
            return Err(PS_RET_INVALID_FRAME_TYPE);
        }
        let depth_range = s.depth_range;
        let corrupt = s.corrupt_next > 0;
        if corrupt {
            s.corrupt_next -= 1;
        }
        let slot = if frame_type == PS_IR_FRAME { &mut s.ir } else { &mut s.depth };
        let Some(meta) = slot.meta else { return Err(PS_RET_INVALID_FRAME_TYPE) };
        let len = slot.data.len().saturating_sub(if corrupt { 2 } else { 0 });
        let f = PsFrame {
            frame_index: meta.seq as u32,
            frame_type,
            pixel_format,
            imu_frame_no: 0,
            p_frame_data: slot.data.as_mut_ptr(),
            data_len: len as u32,
            exposure_time: meta.exposure_us / 1000.0,
            depth_range,
            width: meta.width as u16,
            height: meta.height as u16,
            timestamp: PsTimeStamp::default(),
            // Milliseconds: the unit stairsense assumes for the real camera.
            hardwaretimestamp: meta.device_ts_ns / 1_000_000,
        };
        // SAFETY: non-null out pointer; unaligned write, the struct is packed.
        unsafe { frame.write_unaligned(f) };
        Ok(())
    })
}

#[no_mangle]
pub extern "C" fn Ps2_SetDataMode(device: PsDeviceHandle, _session: u32, mode: i32) -> PsReturnStatus {
    status(|s| {
        s.handle_ok(device)?;
        if ![PS_DEPTH_30, PS_IR_30, PS_DEPTH_AND_IR_30, PS_DEPTH_AND_IR_15, PS_WDR_DEPTH].contains(&mode) {
            return Err(PS_RET_INVALID_PARAMS);
        }
        s.data_mode = mode;
        Ok(())
    })
}

#[no_mangle]
pub extern "C" fn Ps2_SetDepthRange(device: PsDeviceHandle, _session: u32, range: i32) -> PsReturnStatus {
    status(|s| {
        s.handle_ok(device)?;
        if !(PS_NEAR_RANGE..=PS_XXFAR_RANGE).contains(&range) {
            return Err(PS_RET_INVALID_DEPTH_RANGE);
        }
        s.depth_range = range;
        Ok(())
    })
}

#[no_mangle]
pub extern "C" fn Ps2_SetTofFrameRate(device: PsDeviceHandle, _session: u32, fps: u8) -> PsReturnStatus {
    status(|s| {
        s.handle_ok(device)?;
        if ![3, 5, 6, 10, 15, 30].contains(&fps) {
            return Err(PS_RET_INVALID_PARAMS);
        }
        s.fps = Some(fps);
        Ok(())
    })
}

#[no_mangle]
pub extern "C" fn Ps2_SetWaitTimeOfReadNextFrame(device: PsDeviceHandle, _session: u32, ms: u16) -> PsReturnStatus {
    status(|s| {
        s.handle_ok(device)?;
        if ms == 0 {
            return Err(PS_RET_INVALID_PARAMS);
        }
        s.wait_ms = ms;
        Ok(())
    })
}

#[no_mangle]
pub unsafe extern "C" fn Ps2_GetCameraParameters(
    device: PsDeviceHandle,
    _session: u32,
    sensor: i32,
    params: *mut PsCameraParameters,
) -> PsReturnStatus {
    status(|s| {
        s.handle_ok(device)?;
        if sensor != PS_DEPTH_SENSOR {
            return Err(PS_RET_INVALID_PARAMS);
        }
        if params.is_null() {
            return Err(PS_RET_INPUT_POINTER_IS_NULL);
        }
        s.ensure_dump();
        let m = s.dump.as_ref().map_or(FALLBACK_TOF, |d| d.tof);
        let [k1, k2, p1, p2, k3] = m.distortion;
        let p = PsCameraParameters {
            fx: m.fx,
            fy: m.fy,
            cx: m.cx,
            cy: m.cy,
            k1,
            k2,
            p1,
            p2,
            k3,
            k4: 0.0,
            k5: 0.0,
            k6: 0.0,
        };
        // SAFETY: non-null out pointer.
        unsafe { params.write_unaligned(p) };
        Ok(())
    })
}

unsafe fn write_string(s: &str, out: *mut c_char, length: c_int) -> Result<(), PsReturnStatus> {
    if out.is_null() || length <= 0 {
        return Err(PS_RET_INPUT_POINTER_IS_NULL);
    }
    // SAFETY: the caller's buffer holds `length` bytes (+1 for NUL per the header's 63/64 convention).
    let buf = unsafe { std::slice::from_raw_parts_mut(out, length as usize) };
    string_to_c_chars(s, buf);
    Ok(())
}

#[no_mangle]
pub unsafe extern "C" fn Ps2_GetSerialNumber(
    device: PsDeviceHandle,
    _session: u32,
    sn: *mut c_char,
    length: c_int,
) -> PsReturnStatus {
    status(|s| {
        s.handle_ok(device)?;
        // SAFETY: see write_string.
        unsafe { write_string(&s.serial, sn, length) }
    })
}

#[no_mangle]
pub unsafe extern "C" fn Ps2_GetFirmwareVersionNumber(
    device: PsDeviceHandle,
    _session: u32,
    fw: *mut c_char,
    length: c_int,
) -> PsReturnStatus {
    status(|s| {
        s.handle_ok(device)?;
        // SAFETY: see write_string.
        unsafe { write_string(FIRMWARE, fw, length) }
    })
}

#[no_mangle]
pub unsafe extern "C" fn Ps2_GetSDKVersion(version: *mut c_char, length: c_int) -> PsReturnStatus {
    // SAFETY: see write_string.
    status(|_| unsafe { write_string("fake-3.5.4", version, length) })
}

#[no_mangle]
pub extern "C" fn Ps2_SetHotPlugStatusCallback(callback: PtrHotPlugStatusCallback) -> PsReturnStatus {
    status(|s| {
        s.callback = callback;
        Ok(())
    })
}

// ------------------------------------------------------------ test controls

/// Replays `path` (a stairsense dump) from its start. 0 on success, -1 if unreadable.
#[no_mangle]
pub unsafe extern "C" fn stairsense_fake_vzense_set_dump(path: *const c_char) -> c_int {
    // SAFETY: NUL-terminated path from the caller.
    let Some(path) = (unsafe { c_str(path) }).map(PathBuf::from) else { return -1 };
    with(-1, |s| {
        s.dump_path = Some(path);
        s.dump = None;
        if s.ensure_dump() {
            0
        } else {
            -1
        }
    })
}

/// Sets the serial number (and so the URI) the fake camera reports.
#[no_mangle]
pub unsafe extern "C" fn stairsense_fake_vzense_set_serial(serial: *const c_char) -> c_int {
    // SAFETY: NUL-terminated string from the caller.
    let Some(serial) = (unsafe { c_str(serial) }).map(str::to_string) else { return -1 };
    with(-1, |s| {
        s.serial = serial;
        0
    })
}

/// Nonzero: frames as fast as they are read; zero: paced at the frame rate.
#[no_mangle]
pub extern "C" fn stairsense_fake_vzense_set_fast(fast: c_int) {
    with((), |s| s.fast = fast != 0);
}

/// No frame for the next `ms` milliseconds.
#[no_mangle]
pub extern "C" fn stairsense_fake_vzense_stall(ms: u32) {
    with((), |s| s.stall_until = Some(Instant::now() + Duration::from_millis(ms as u64)));
}

/// The next `n` frames report a data length 2 bytes short of width×height×2.
#[no_mangle]
pub extern "C" fn stairsense_fake_vzense_corrupt_next(n: u32) {
    with((), |s| s.corrupt_next = n);
}

fn hotplug(plug: bool) {
    let fire = with(None, |s| {
        if s.plugged == plug {
            return None;
        }
        s.plugged = plug;
        if !plug {
            s.open_handle = None;
            s.streaming = false;
            s.ready = 0;
        }
        s.callback.map(|cb| (cb, s.device_info()))
    });
    WAKE.notify_all();
    if let Some((cb, info)) = fire {
        let state = if plug { ffi::HOTPLUG_ADDED } else { ffi::HOTPLUG_REMOVED };
        // SAFETY: a callback registered through Ps2_SetHotPlugStatusCallback; `info` lives across the call.
        let _ = std::panic::catch_unwind(AssertUnwindSafe(|| unsafe { cb(&info, state) }));
    }
}

/// Removes the camera: the hot-plug callback gets "removed", device calls fail
/// with `PsRetNoDeviceConnected`, and open handles become stale.
#[no_mangle]
pub extern "C" fn stairsense_fake_vzense_unplug() {
    hotplug(false);
}

/// Brings the camera back (hot-plug "added"); it must be opened again.
#[no_mangle]
pub extern "C" fn stairsense_fake_vzense_replug() {
    hotplug(true);
}

/// Back to a plugged, unstalled camera replaying its dump from the start;
/// keeps the dump path, the serial, the SDK's initialisation and callback.
#[no_mangle]
pub extern "C" fn stairsense_fake_vzense_reset() {
    with((), |s| {
        s.plugged = true;
        s.stall_until = None;
        s.corrupt_next = 0;
        s.fast = false;
        s.dump = None;
        s.ensure_dump();
    });
    WAKE.notify_all();
}
