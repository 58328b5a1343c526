//! [`VzenseSdkSource`]: the DCAM550 through the SDK as a [`FrameSource`].
//!
//! No thread of its own: `next_frame` calls `Ps2_ReadNextFrame` (which blocks
//! up to `read_timeout_ms`) on the caller's acquisition thread, copies depth
//! and IR out of the SDK's buffers into pooled ones, and hands them out one
//! at a time (the second waits in a one-frame slot). A disconnect is handled
//! inside `next_frame` too: it returns `Disconnected` and retries to open the
//! camera with a doubling, capped backoff.

use std::sync::Arc;
use std::time::{Duration, Instant};

use super::ffi::{self, PsCameraParameters, PsDeviceHandle, PsFrame, PsFrameReady};
use super::sdk::{self, HotplugCounts, Sdk};
use super::{VzenseDeviceInfo, VzenseError, VzenseSdkOptions, DCAM550_HEIGHT, DCAM550_WIDTH};
use crate::clock::monotonic_ns;
use crate::source::SourceStats;
use crate::{BufferPool, CameraModel, Frame, FrameMeta, FrameSource, PixelFormat, SourceError, SourceState, StreamId};

/// The DCAM550 has one session (`sessionIndex` of every call).
const SESSION: u32 = 0;
/// Bytes of one 640×480 16-bit frame: the pooled buffer size.
const FRAME_BYTES: usize = (DCAM550_WIDTH * DCAM550_HEIGHT * 2) as usize;

/// An open device handle. The SDK's handles are used from whichever thread
/// drives the source; the SDK serialises calls per device.
struct Handle(PsDeviceHandle);
// SAFETY: the handle is an opaque token the SDK accepts from any thread.
unsafe impl Send for Handle {}

/// Whether the camera is there.
enum Link {
    Up,
    Down { reason: String, next_try: Instant, backoff_ms: u64, tries: u64 },
}

/// Repeating conditions are logged once per source.
#[derive(Default)]
struct Warned {
    incomplete: bool,
    pool: bool,
    format: bool,
}

/// The DCAM550 through `libvzense_api.so`.
pub struct VzenseSdkSource {
    name: String,
    opts: VzenseSdkOptions,
    sdk: Arc<Sdk>,
    device: Option<Handle>,
    info: VzenseDeviceInfo,
    uri_hash: u64,
    camera: Option<CameraModel>,
    pool: BufferPool,
    /// IR (or depth) of the last SDK frame, waiting for the next call.
    pending: Option<Frame>,
    started: bool,
    streaming_on_device: bool,
    link: Link,
    hotplug_seen: HotplugCounts,
    /// Added to the device's frameIndex after a reconnect, so seq keeps rising.
    seq_base: u64,
    last_seq: u64,
    state: SourceState,
    stats: SourceStats,
    warned: Warned,
}

impl VzenseSdkSource {
    /// Loads the SDK, opens the camera (by serial, by URI, or the first one),
    /// applies the settings and reads its intrinsics. Does not stream yet.
    pub fn open(opts: VzenseSdkOptions) -> Result<Self, VzenseError> {
        opts.validate()?;
        let sdk = Sdk::load(&opts.sdk_path)?;
        let hotplug_seen = sdk::hotplug_counts();
        let info = find_device(&sdk, &opts)?;
        let name = format!("dcam550:{}", if info.serial.is_empty() { &info.uri } else { &info.serial });
        let handle = sdk.open_device(&info.uri, &name)?;
        let mut src = VzenseSdkSource {
            name,
            uri_hash: sdk::uri_hash(&info.uri),
            pool: BufferPool::new(opts.buffers, FRAME_BYTES),
            opts,
            device: Some(Handle(handle)),
            info,
            camera: None,
            pending: None,
            started: false,
            streaming_on_device: false,
            link: Link::Up,
            hotplug_seen,
            seq_base: 0,
            last_seq: 0,
            state: SourceState::Idle,
            stats: SourceStats::default(),
            warned: Warned::default(),
            sdk,
        };
        // On error, Drop closes the device.
        src.configure(handle)?;
        src.camera = Some(src.read_intrinsics(handle)?);
        if let Some(fw) = src.sdk.firmware(handle) {
            src.info.firmware = fw;
        }
        tracing::info!(source = %src.name, uri = %src.info.uri, firmware = %src.info.firmware, "DCAM550 opened");
        Ok(src)
    }

    /// The depth camera's intrinsics as the SDK reports them (640×480, k1 k2 p1 p2 k3).
    pub fn depth_camera(&self) -> Option<CameraModel> {
        self.camera
    }

    /// The camera as the SDK listed it when it was opened.
    pub fn device_info(&self) -> &VzenseDeviceInfo {
        &self.info
    }

    /// The pool frames are handed out in (tests of buffer return).
    pub fn pool(&self) -> &BufferPool {
        &self.pool
    }

    fn call(&self, rc: i32, operation: &'static str) -> Result<(), VzenseError> {
        sdk::check(rc, &self.name, operation)
    }

    /// Data mode, depth range, frame rate and read timeout, in that order
    /// (the frame rate is per data mode on this camera).
    fn configure(&self, h: PsDeviceHandle) -> Result<(), VzenseError> {
        let o = &self.opts;
        // SAFETY (all calls below): a handle from Ps2_OpenDevice, plain value arguments.
        self.call(unsafe { (self.sdk.set_data_mode)(h, SESSION, o.data_mode.sdk_value()) }, "Ps2_SetDataMode")?;
        self.call(unsafe { (self.sdk.set_depth_range)(h, SESSION, o.depth_range.sdk_value()) }, "Ps2_SetDepthRange")?;
        if let Some(fps) = o.fps {
            let f = self
                .sdk
                .set_tof_frame_rate
                .ok_or(VzenseError::Unsupported { device: self.name.clone(), operation: "Ps2_SetTofFrameRate" })?;
            self.call(unsafe { f(h, SESSION, fps) }, "Ps2_SetTofFrameRate")?;
        }
        let wait_ms = o.read_timeout_ms.min(u16::MAX as u32) as u16;
        self.call(
            unsafe { (self.sdk.set_wait_time_of_read_next_frame)(h, SESSION, wait_ms) },
            "Ps2_SetWaitTimeOfReadNextFrame",
        )
    }

    fn read_intrinsics(&mut self, h: PsDeviceHandle) -> Result<CameraModel, VzenseError> {
        let mut p = PsCameraParameters::default();
        // SAFETY: valid handle and out pointer.
        let rc = unsafe { (self.sdk.get_camera_parameters)(h, SESSION, ffi::PS_DEPTH_SENSOR, &mut p) };
        self.call(rc, "Ps2_GetCameraParameters")?;
        let p = p; // packed: read fields by value
        let (k4, k5, k6) = (p.k4, p.k5, p.k6);
        if k4 != 0.0 || k5 != 0.0 || k6 != 0.0 {
            tracing::warn!(source = %self.name, k4, k5, k6, "rational distortion terms k4..k6 are dropped (model has k1 k2 p1 p2 k3)");
        }
        Ok(CameraModel {
            width: DCAM550_WIDTH,
            height: DCAM550_HEIGHT,
            fx: p.fx,
            fy: p.fy,
            cx: p.cx,
            cy: p.cy,
            distortion: [p.k1, p.k2, p.p1, p.p2, p.k3],
        })
    }

    fn start_stream(&mut self) -> Result<(), VzenseError> {
        if self.streaming_on_device {
            return Ok(());
        }
        let Some(h) = self.device.as_ref().map(|h| h.0) else {
            return Err(VzenseError::Sdk {
                device: self.name.clone(),
                operation: "Ps2_StartStream",
                code: ffi::PS_RET_CAMERA_NOT_OPENED,
            });
        };
        // SAFETY: valid handle.
        self.call(unsafe { (self.sdk.start_stream)(h, SESSION) }, "Ps2_StartStream")?;
        self.streaming_on_device = true;
        Ok(())
    }

    fn close_device(&mut self) {
        if let Some(mut h) = self.device.take() {
            if self.streaming_on_device {
                // SAFETY: valid handle; failure is expected when the camera is gone.
                let _ = unsafe { (self.sdk.stop_stream)(h.0, SESSION) };
            }
            // SAFETY: pointer to the handle, as Ps2_CloseDevice takes it.
            let rc = unsafe { (self.sdk.close_device)(&mut h.0) };
            if rc != ffi::PS_RET_OK && matches!(self.link, Link::Up) {
                tracing::warn!(source = %self.name, "Ps2_CloseDevice failed: {} ({rc})", ffi::status_name(rc));
            }
        }
        self.streaming_on_device = false;
    }

    /// Marks the camera gone and closes its handle; the next calls reconnect.
    fn go_down(&mut self, reason: String) -> SourceError {
        self.close_device();
        self.pending = None;
        tracing::warn!(source = %self.name, %reason, "DCAM550 disconnected; reconnecting");
        self.link = Link::Down {
            reason: reason.clone(),
            next_try: Instant::now() + Duration::from_millis(self.opts.reconnect_backoff_ms),
            backoff_ms: self.opts.reconnect_backoff_ms,
            tries: 0,
        };
        self.state = SourceState::Disconnected;
        SourceError::Disconnected { source_name: self.name.clone(), reason }
    }

    /// Re-finds the camera by the serial (or URI) it had, reopens, reconfigures, restarts.
    fn reopen(&mut self) -> Result<(), VzenseError> {
        let mut want = self.opts.clone();
        if want.uri.is_none() && !self.info.serial.is_empty() {
            want.serial = Some(self.info.serial.clone());
        }
        let info = find_device(&self.sdk, &want)?;
        let handle = self.sdk.open_device(&info.uri, &self.name)?;
        self.device = Some(Handle(handle));
        self.uri_hash = sdk::uri_hash(&info.uri);
        self.info.uri = info.uri;
        let started = self.configure(handle).and_then(|()| self.start_stream());
        if let Err(e) = started {
            self.close_device();
            return Err(e);
        }
        Ok(())
    }

    /// While down: wait for the next try (at most `timeout`), try once.
    fn reconnect(&mut self, timeout: Duration) -> Result<(), SourceError> {
        let hp = sdk::hotplug_counts();
        let added = hp.added != self.hotplug_seen.added;
        self.hotplug_seen = hp;
        let Link::Down { reason, next_try, backoff_ms, tries } = &mut self.link else {
            return Ok(());
        };
        if added {
            // The SDK saw a camera arrive: try now.
            *next_try = Instant::now();
        }
        self.state = SourceState::Reconnecting;
        let now = Instant::now();
        if *next_try > now {
            let wait = *next_try - now;
            std::thread::sleep(wait.min(timeout));
            if wait > timeout {
                return Err(SourceError::Disconnected { source_name: self.name.clone(), reason: reason.clone() });
            }
        }
        *tries += 1;
        let (tries, backoff) = (*tries, *backoff_ms);
        match self.reopen() {
            Ok(()) => {
                self.link = Link::Up;
                self.stats.reconnects += 1;
                self.state = SourceState::Streaming;
                self.seq_base = self.last_seq + 1;
                self.hotplug_seen = sdk::hotplug_counts();
                tracing::info!(source = %self.name, tries, "DCAM550 reconnected");
                Ok(())
            }
            Err(e) => {
                let next = (backoff.saturating_mul(2)).min(self.opts.reconnect_backoff_max_ms);
                tracing::debug!(source = %self.name, tries, next_ms = next, error = %e, "reconnect failed");
                let reason = format!("reconnect try {tries} failed: {e}");
                self.link = Link::Down {
                    reason: reason.clone(),
                    next_try: Instant::now() + Duration::from_millis(next),
                    backoff_ms: next,
                    tries,
                };
                Err(SourceError::Disconnected { source_name: self.name.clone(), reason })
            }
        }
    }

    /// A hot-plug removal of this camera (or of an unnamed one) since the last look.
    fn removed_by_hotplug(&mut self) -> bool {
        let hp = sdk::hotplug_counts();
        let removed = hp.removed != self.hotplug_seen.removed;
        self.hotplug_seen.removed = hp.removed;
        if !removed {
            return false;
        }
        let h = sdk::last_removed_uri_hash();
        h == 0 || h == self.uri_hash
    }

    /// Copies one SDK frame into a pooled buffer. `Ok(None)`: skipped (counted).
    fn fetch(
        &mut self,
        h: PsDeviceHandle,
        frame_type: i32,
        stream: StreamId,
        host_rx_ns: u64,
    ) -> Result<Option<Frame>, SourceError> {
        let mut f = PsFrame::default();
        // SAFETY: valid handle and out pointer; the SDK writes at most sizeof(PsFrame).
        let rc = unsafe { (self.sdk.get_frame)(h, SESSION, frame_type, &mut f) };
        if rc != ffi::PS_RET_OK {
            if is_gone(rc) {
                return Err(self.go_down(format!("Ps2_GetFrame: {} ({rc})", ffi::status_name(rc))));
            }
            return Err(VzenseError::Sdk { device: self.name.clone(), operation: "Ps2_GetFrame", code: rc }
                .into_source_error(&self.name));
        }
        let (ptr, len, width, height) = (f.p_frame_data, f.data_len as usize, f.width as u32, f.height as u32);
        let (index, pixel_format, hw_ts, exposure_ms) =
            (f.frame_index, f.pixel_format, f.hardwaretimestamp, f.exposure_time);
        let expected_bytes = width as usize * height as usize * 2;
        if ptr.is_null() || width == 0 || height == 0 || len != expected_bytes || len > self.pool.capacity_bytes() {
            self.stats.incomplete += 1;
            if !std::mem::replace(&mut self.warned.incomplete, true) {
                tracing::warn!(source = %self.name, %stream, seq = index, width, height, len, expected_bytes,
                    "SDK frame size does not match width×height×2; skipped (further ones are counted only)");
            }
            return Ok(None);
        }
        let expected_format =
            if stream == StreamId::TofDepth { ffi::PS_PIXEL_FORMAT_DEPTH_MM16 } else { ffi::PS_PIXEL_FORMAT_GRAY16 };
        if pixel_format != expected_format && !std::mem::replace(&mut self.warned.format, true) {
            tracing::warn!(source = %self.name, %stream, pixel_format, expected_format, "unexpected PsPixelFormat; taken as 16 bit");
        }
        let Some(mut buf) = self.pool.try_take() else {
            self.stats.dropped += 1;
            if !std::mem::replace(&mut self.warned.pool, true) {
                tracing::warn!(source = %self.name, "every frame buffer is held by consumers; frames dropped");
            }
            return Err(SourceError::PoolExhausted { source_name: self.name.clone() });
        };
        // SAFETY: the SDK's buffer holds `len` bytes until the next Ps2_ReadNextFrame.
        let data = unsafe { std::slice::from_raw_parts(ptr, len) };
        buf.fill_from(data);
        let seq = self.seq_base + index as u64;
        self.last_seq = self.last_seq.max(seq);
        let meta = FrameMeta {
            stream,
            seq,
            device_ts_ns: hw_ts.saturating_mul(self.opts.hardware_timestamp_tick_ns),
            host_rx_ns,
            width,
            height,
            pixel_format: if stream == StreamId::TofDepth { PixelFormat::Coord3dC16 } else { PixelFormat::Mono16 },
            layout: None,
            exposure_us: exposure_ms * 1000.0,
            gain_db: 0.0,
        };
        Ok(Some(Frame { meta, payload: buf }))
    }

    fn read(&mut self, timeout: Duration) -> Result<Frame, SourceError> {
        let deadline = Instant::now() + timeout;
        loop {
            let Some(h) = self.device.as_ref().map(|h| h.0) else {
                return Err(self.go_down("device handle closed".into()));
            };
            let mut ready = PsFrameReady::default();
            // SAFETY: valid handle and out pointer.
            let rc = unsafe { (self.sdk.read_next_frame)(h, SESSION, &mut ready) };
            let host_rx_ns = monotonic_ns();
            match rc {
                ffi::PS_RET_OK => {}
                ffi::PS_RET_READ_NEXT_FRAME_TIME_OUT => {
                    if Instant::now() >= deadline {
                        return Err(self.timed_out(timeout));
                    }
                    continue;
                }
                rc if is_gone(rc) => {
                    return Err(self.go_down(format!("Ps2_ReadNextFrame: {} ({rc})", ffi::status_name(rc))))
                }
                rc => {
                    return Err(VzenseError::Sdk {
                        device: self.name.clone(),
                        operation: "Ps2_ReadNextFrame",
                        code: rc,
                    }
                    .into_source_error(&self.name))
                }
            }
            let mut first: Option<Frame> = None;
            let mut exhausted = false;
            for (bit, frame_type, stream) in [
                (PsFrameReady::DEPTH, ffi::PS_DEPTH_FRAME, StreamId::TofDepth),
                (PsFrameReady::WDR_DEPTH, ffi::PS_WDR_DEPTH_FRAME, StreamId::TofDepth),
                (PsFrameReady::IR, ffi::PS_IR_FRAME, StreamId::TofIr),
            ] {
                if !ready.has(bit) {
                    continue;
                }
                match self.fetch(h, frame_type, stream, host_rx_ns) {
                    Ok(Some(f)) if first.is_none() => first = Some(f),
                    Ok(Some(f)) => self.pending = Some(f),
                    Ok(None) => {}
                    Err(SourceError::PoolExhausted { .. }) => exhausted = true,
                    Err(e) => return Err(e),
                }
            }
            if let Some(f) = first {
                return Ok(self.deliver(f));
            }
            if exhausted {
                return Err(SourceError::PoolExhausted { source_name: self.name.clone() });
            }
            if Instant::now() >= deadline {
                return Err(self.timed_out(timeout));
            }
        }
    }

    fn timed_out(&mut self, timeout: Duration) -> SourceError {
        self.stats.timeouts += 1;
        self.state = SourceState::Stalled;
        SourceError::Timeout { source_name: self.name.clone(), waited_ms: timeout.as_millis() as u64 }
    }

    fn deliver(&mut self, f: Frame) -> Frame {
        self.stats.delivered += 1;
        self.state = SourceState::Streaming;
        f
    }
}

/// Codes that mean the camera is gone (or its handle went with it).
fn is_gone(rc: i32) -> bool {
    matches!(
        rc,
        ffi::PS_RET_NO_DEVICE_CONNECTED
            | ffi::PS_RET_INVALID_DEVICE_INDEX
            | ffi::PS_RET_DEVICE_POINTER_IS_NULL
            | ffi::PS_RET_CAMERA_NOT_OPENED
    )
}

/// The device `opts` selects among those the SDK lists.
fn find_device(sdk: &Sdk, opts: &VzenseSdkOptions) -> Result<VzenseDeviceInfo, VzenseError> {
    let devices: Vec<VzenseDeviceInfo> = sdk.devices()?.iter().map(VzenseDeviceInfo::from_ffi).collect();
    let found = || devices.iter().map(|d| format!("{} {} ({})", d.model, d.serial, d.uri)).collect();
    let pick = match (&opts.serial, &opts.uri) {
        (Some(sn), _) => devices.iter().find(|d| d.serial == *sn || d.alias == *sn),
        (None, Some(uri)) => devices.iter().find(|d| d.uri == *uri),
        (None, None) => devices.first(),
    };
    match pick {
        Some(d) => Ok(d.clone()),
        None => Err(VzenseError::DeviceNotFound {
            wanted: match (&opts.serial, &opts.uri) {
                (Some(sn), _) => format!("with serial {sn}"),
                (None, Some(uri)) => format!("with uri {uri}"),
                (None, None) => "at all".into(),
            },
            found: found(),
        }),
    }
}

impl FrameSource for VzenseSdkSource {
    fn name(&self) -> &str {
        &self.name
    }

    fn start(&mut self) -> Result<(), SourceError> {
        if self.started {
            return Ok(());
        }
        if matches!(self.link, Link::Up) {
            if self.device.is_none() {
                let name = self.name.clone();
                self.reopen().map_err(|e| e.into_source_error(&name))?;
            }
            let name = self.name.clone();
            self.start_stream().map_err(|e| e.into_source_error(&name))?;
            self.state = SourceState::Streaming;
        }
        self.started = true;
        Ok(())
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<Frame, SourceError> {
        if !self.started {
            return Err(SourceError::NotStarted { source_name: self.name.clone() });
        }
        if matches!(self.link, Link::Up) && self.removed_by_hotplug() {
            return Err(self.go_down("hot-plug: device removed".into()));
        }
        if let Some(f) = self.pending.take() {
            return Ok(self.deliver(f));
        }
        let t0 = Instant::now();
        if !matches!(self.link, Link::Up) {
            self.reconnect(timeout)?;
        }
        self.read(timeout.saturating_sub(t0.elapsed()))
    }

    fn stop(&mut self) -> Result<(), SourceError> {
        if self.streaming_on_device {
            if let Some(h) = self.device.as_ref().map(|h| h.0) {
                // SAFETY: valid handle.
                let rc = unsafe { (self.sdk.stop_stream)(h, SESSION) };
                if rc != ffi::PS_RET_OK && !is_gone(rc) {
                    tracing::warn!(source = %self.name, "Ps2_StopStream failed: {} ({rc})", ffi::status_name(rc));
                }
            }
            self.streaming_on_device = false;
        }
        self.pending = None;
        self.started = false;
        self.state = SourceState::Idle;
        Ok(())
    }

    fn state(&self) -> SourceState {
        self.state
    }

    fn stats(&self) -> SourceStats {
        self.stats
    }
}

impl Drop for VzenseSdkSource {
    fn drop(&mut self) {
        self.close_device();
    }
}
