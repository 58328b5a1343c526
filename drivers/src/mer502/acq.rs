//! The acquisition thread: owns the Aravis camera and stream, hands frames
//! out through a bounded channel (newest wins), and reconnects with backoff.
//!
//! Buffers: the stream writes straight into [`BufferPool`] memory. Each pool
//! buffer gets one `ArvBuffer` that borrows it, made once; a buffer goes back
//! into the stream only after it has returned to the pool, i.e. after the
//! last consumer of its frame dropped it. Nothing is rebuilt from the
//! received size, and nothing is allocated per frame.

use std::ffi::c_void;
use std::sync::atomic::{AtomicBool, AtomicI32, AtomicU64, AtomicU8, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use aravis::glib::translate::{from_glib_full, ToGlibPtr};
use aravis::prelude::*;
use aravis::{Buffer, BufferStatus, Camera, Stream};
use crossbeam_channel::{Receiver, Sender, TrySendError};

use super::options::{Mer502Options, TriggerMode};
use super::setup::{configure, AppliedSettings, CameraOpener};
use super::Mer502Error;
use crate::clock::{monotonic_ns, ClockMapper, SeqExtender};
use crate::frame::{Frame, FrameMeta, StreamId};
use crate::pool::{BufferPool, PooledBuf};
use crate::source::{SourceError, SourceState};

pub(crate) type Item = Result<Frame, SourceError>;

/// Serialises camera opens within the process (see `AcqThread::open`).
static OPEN_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Buffers kept queued in the stream (see the eviction in `AcqThread::stream`).
const MIN_QUEUED: usize = 1;

/// How long one wait on the stream lasts; bounds stop and requeue latency.
const POLL_US: u64 = 5_000;

/// State shared between the handle and the thread (atomics only).
#[derive(Default)]
pub(crate) struct Shared {
    pub state: AtomicU8,
    pub dropped: AtomicU64,
    pub incomplete: AtomicU64,
    pub reconnects: AtomicU64,
    pub stop: AtomicBool,
    pub control_lost: AtomicBool,
    /// Stream-thread priority outcome: 0 not set, 1 real-time, 2 raised nice, -1 refused.
    pub priority: AtomicI32,
    /// Requested SCHED_FIFO priority, read by the stream-thread callback.
    pub rt_priority: AtomicI32,
}

pub(crate) fn state_to_u8(s: SourceState) -> u8 {
    match s {
        SourceState::Idle => 0,
        SourceState::Streaming => 1,
        SourceState::Stalled => 2,
        SourceState::Disconnected => 3,
        SourceState::Reconnecting => 4,
        SourceState::Ended => 5,
    }
}

pub(crate) fn state_from_u8(v: u8) -> SourceState {
    match v {
        1 => SourceState::Streaming,
        2 => SourceState::Stalled,
        3 => SourceState::Disconnected,
        4 => SourceState::Reconnecting,
        5 => SourceState::Ended,
        _ => SourceState::Idle,
    }
}

impl Shared {
    fn set_state(&self, s: SourceState) {
        self.state.store(state_to_u8(s), Ordering::Relaxed);
    }
}

/// Runs on the Aravis stream thread when it starts: raise its priority there,
/// since only the thread itself can. SCHED_FIFO directly (not
/// `arv_make_thread_realtime`, which on EPERM lowers RLIMIT_RTTIME for the
/// whole process and asks rtkit); a lower nice value where real-time is refused.
unsafe extern "C" fn stream_callback(
    user: *mut c_void,
    kind: aravis_sys::ArvStreamCallbackType,
    _: *mut aravis_sys::ArvBuffer,
) {
    if kind != aravis_sys::ARV_STREAM_CALLBACK_TYPE_INIT || user.is_null() {
        return;
    }
    // SAFETY: `user` is the `Shared` the acquisition thread keeps alive until the stream is dropped.
    let shared = unsafe { &*(user as *const Shared) };
    let rt = shared.rt_priority.load(Ordering::Relaxed);
    if rt <= 0 {
        return;
    }
    let param = libc::sched_param { sched_priority: rt };
    // SAFETY: pid 0 is the calling thread; `param` is a valid sched_param.
    let outcome = if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
        1
    } else {
        // SAFETY: plain syscalls on the calling thread.
        let tid = unsafe { libc::syscall(libc::SYS_gettid) } as libc::id_t;
        if unsafe { libc::setpriority(libc::PRIO_PROCESS, tid, -10) } == 0 {
            2
        } else {
            -1
        }
    };
    shared.priority.store(outcome, Ordering::Relaxed);
}

struct Slot {
    ptr: usize,
    arv: Buffer,
    held: Option<PooledBuf>,
}

/// One connection: camera, stream, and the buffers queued in it. Field
/// order matters: the stream (and its thread) must go before the buffers it writes.
struct Session {
    stream: Stream,
    cam: Camera,
    slots: Vec<Slot>,
    _lost_handler: Option<aravis::glib::SignalHandlerId>,
}

pub(crate) struct AcqThread {
    pub opts: Mer502Options,
    pub stream_id: StreamId,
    pub label: String,
    pub opener: CameraOpener,
    pub shared: Arc<Shared>,
    pub tx: Sender<Item>,
    /// The thread's own end of the frame channel, to drop the oldest frame.
    pub rx: Receiver<Item>,
    pub ready: Sender<Result<AppliedSettings, Mer502Error>>,
}

enum End {
    Stopped,
    Lost(String),
}

/// Warns the first time a repeating condition is seen on this connection.
#[derive(Default)]
struct WarnOnce {
    zero_size: bool,
    mismatch: bool,
    unknown_buffer: bool,
    stalled: bool,
}

impl AcqThread {
    pub fn run(mut self) {
        let mut pool: Option<BufferPool> = None;
        let mut first = true;
        let mut backoff_ms = self.opts.reconnect_ms.max(10);
        let mut warned_outage = false;
        self.shared.rt_priority.store(self.opts.stream_priority, Ordering::Relaxed);
        while !self.shared.stop.load(Ordering::Relaxed) {
            match self.open(&mut pool) {
                Ok((session, applied)) => {
                    if first {
                        let _ = self.ready.send(Ok(applied.clone()));
                        first = false;
                    } else {
                        self.shared.reconnects.fetch_add(1, Ordering::Relaxed);
                        tracing::info!(camera = %self.label, "reconnected");
                    }
                    backoff_ms = self.opts.reconnect_ms.max(10);
                    warned_outage = false;
                    let Some(pool) = pool.as_ref() else { break };
                    match self.stream(session, &applied, pool) {
                        End::Stopped => break,
                        End::Lost(reason) => {
                            self.shared.set_state(SourceState::Disconnected);
                            tracing::warn!(camera = %self.label, %reason, "camera lost; reconnecting");
                            self.push(Err(SourceError::Disconnected { source_name: self.label.clone(), reason }));
                        }
                    }
                }
                Err(e) => {
                    if first {
                        let _ = self.ready.send(Err(e));
                        return;
                    }
                    self.shared.set_state(SourceState::Reconnecting);
                    if !warned_outage {
                        warned_outage = true;
                        tracing::warn!(camera = %self.label, error = %e, "reconnect failed; retrying with backoff (warned once per outage)");
                    } else {
                        tracing::debug!(camera = %self.label, error = %e, backoff_ms, "reconnect attempt failed");
                    }
                    let until = Instant::now() + Duration::from_millis(backoff_ms);
                    while Instant::now() < until && !self.shared.stop.load(Ordering::Relaxed) {
                        std::thread::sleep(Duration::from_millis(10));
                    }
                    backoff_ms = (backoff_ms * 2).min(self.opts.reconnect_max_ms.max(backoff_ms));
                }
            }
        }
        self.shared.set_state(SourceState::Idle);
    }

    fn open(&mut self, pool: &mut Option<BufferPool>) -> Result<(Session, AppliedSettings), Mer502Error> {
        // Opening parses GenICam XML; concurrent first opens in one process
        // (a stereo pair) race inside libaravis/libxml2, so opens take turns.
        let (cam, applied) = {
            let _turn = OPEN_LOCK.lock().unwrap_or_else(|p| p.into_inner());
            let cam = (self.opener)()?;
            let applied = configure(&cam, &self.opts, &self.label)?;
            (cam, applied)
        };
        let frame_bytes = applied.pixel_format.payload_len(applied.width, applied.height).unwrap_or(0);
        let need = applied.payload_bytes.max(frame_bytes);
        let pool = match pool {
            Some(p) if p.capacity_bytes() >= need => p.clone(),
            Some(p) => {
                return Err(Mer502Error::ReadBack {
                    device: self.label.clone(),
                    feature: "PayloadSize",
                    wanted: format!("<= {} bytes (as at start)", p.capacity_bytes()),
                    got: need.to_string(),
                })
            }
            None => {
                let p = BufferPool::new(self.opts.buffers, need);
                *pool = Some(p.clone());
                p
            }
        };
        if applied.is_usb3 {
            check_usbfs(need);
        }
        if applied.is_gige {
            // As root, the packet socket path receives nothing on loopback; the
            // socket path works everywhere.
            cam.gv_set_stream_options(aravis::GvStreamOption::PACKET_SOCKET_DISABLED);
        }
        self.shared.control_lost.store(false, Ordering::Relaxed);
        let lost_flag = self.shared.clone();
        let handler = cam
            .device()
            .map(|d| d.connect_control_lost(move |_| lost_flag.control_lost.store(true, Ordering::Relaxed)));
        let mut error = std::ptr::null_mut();
        // SAFETY: the callback only reads `Shared`, which outlives the stream
        // (this thread holds an Arc and drops the session first).
        let raw = unsafe {
            aravis_sys::arv_camera_create_stream(
                cam.to_glib_none().0,
                Some(stream_callback),
                Arc::as_ptr(&self.shared) as *mut c_void,
                &mut error,
            )
        };
        if !error.is_null() || raw.is_null() {
            let detail = if error.is_null() {
                "no stream".to_string()
            } else {
                // SAFETY: a GError we own.
                let e: aravis::glib::Error = unsafe { from_glib_full(error) };
                e.message().to_string()
            };
            return Err(Mer502Error::Aravis { device: self.label.clone(), operation: "create stream".into(), detail });
        }
        // SAFETY: a new, owned ArvStream.
        let stream: Stream = unsafe { from_glib_full(raw) };
        let slots = Vec::with_capacity(pool.count());
        // Streaming before `start` returns (or a reconnect counts): buffers
        // queued, AcquisitionStart sent. A failure drops the session, stream first.
        let mut session = Session { stream, cam, slots, _lost_handler: handler };
        requeue(&pool, &mut session);
        session.cam.start_acquisition().map_err(|e| Mer502Error::Aravis {
            device: self.label.clone(),
            operation: "AcquisitionStart".into(),
            detail: e.message().to_string(),
        })?;
        self.shared.set_state(SourceState::Streaming);
        Ok((session, applied))
    }

    /// Sends a frame or error; when the consumer is behind, the oldest item
    /// goes (the newest frame wins at the camera edge).
    fn push(&self, item: Item) {
        match self.tx.try_send(item) {
            Ok(()) => {}
            Err(TrySendError::Full(item)) => {
                if let Ok(Ok(_old)) = self.rx.try_recv() {
                    self.shared.dropped.fetch_add(1, Ordering::Relaxed);
                }
                if self.tx.try_send(item).is_err() {
                    self.shared.dropped.fetch_add(1, Ordering::Relaxed);
                }
            }
            Err(TrySendError::Disconnected(_)) => {}
        }
    }

    fn stream(&mut self, mut s: Session, applied: &AppliedSettings, pool: &BufferPool) -> End {
        let mut warn = WarnOnce::default();
        let mut clock = ClockMapper::new();
        // GigE Vision block ids are 16 bits and skip 0; U3V's are 64 bits.
        let mut seqx = if applied.is_gige { SeqExtender::new(16, true) } else { SeqExtender::new(64, false) };
        let expected_len = applied.pixel_format.payload_len(applied.width, applied.height).unwrap_or(0);
        let mut last_frame = Instant::now();
        let mut last_probe = Instant::now();
        let period = Duration::from_secs_f64(1.0 / applied.fps.max(0.1));
        let mut next_trigger = Instant::now();
        // Drops: on U3V and GigE a frame without a buffer leaves a gap in the
        // block ids (their underrun counters count leaders or even packets);
        // the in-process fake only advances its frame id when it fills, so
        // there the stream's underruns are the drops.
        let count_underruns = !applied.is_usb3 && !applied.is_gige;
        let mut underruns_seen = s.stream.statistics().2;
        let mut failed_since_good = 0u64;
        let end = loop {
            if self.shared.stop.load(Ordering::Relaxed) {
                break End::Stopped;
            }
            if self.shared.control_lost.load(Ordering::Relaxed) {
                break End::Lost("control lost (unplugged or heartbeat timeout)".into());
            }
            requeue(pool, &mut s);
            // Newest wins: when consumers and the queue hold every buffer, so the
            // camera has none to fill, the oldest queued frame goes (only then:
            // evicting earlier would take frames before the consumer wakes).
            while s.slots.iter().filter(|slot| slot.held.is_some()).count() < MIN_QUEUED && !self.rx.is_empty() {
                if let Ok(Ok(old)) = self.rx.try_recv() {
                    self.shared.dropped.fetch_add(1, Ordering::Relaxed);
                    drop(old);
                }
                requeue(pool, &mut s);
            }
            if applied.trigger == TriggerMode::Software && Instant::now() >= next_trigger {
                if let Err(e) = s.cam.software_trigger() {
                    break End::Lost(format!("TriggerSoftware: {}", e.message()));
                }
                next_trigger += period;
                if next_trigger < Instant::now() {
                    next_trigger = Instant::now() + period;
                }
            }
            let Some(buf) = s.stream.timeout_pop_buffer(POLL_US) else {
                let quiet = last_frame.elapsed();
                if quiet > Duration::from_millis(self.opts.stall_ms) {
                    if !warn.stalled {
                        warn.stalled = true;
                        self.shared.set_state(SourceState::Stalled);
                        tracing::warn!(camera = %self.label, quiet_ms = quiet.as_millis() as u64, "no frames");
                    }
                    if last_probe.elapsed() > Duration::from_millis(self.opts.stall_ms) {
                        last_probe = Instant::now();
                        if let Some(dev) = s.cam.device() {
                            if let Err(e) = dev.read_register(0) {
                                break End::Lost(format!("device does not answer: {}", e.message()));
                            }
                        }
                    }
                }
                continue;
            };
            if count_underruns {
                let (_, _, underruns) = s.stream.statistics();
                if underruns > underruns_seen {
                    self.shared.dropped.fetch_add(underruns - underruns_seen, Ordering::Relaxed);
                    underruns_seen = underruns;
                }
            }
            let ids =
                Ids { clock: &mut clock, seqx: &mut seqx, failed_since_good: &mut failed_since_good, count_underruns };
            if let Some(frame) = self.take_frame(&mut s, buf, applied, expected_len, ids, &mut warn) {
                last_frame = Instant::now();
                if warn.stalled {
                    warn.stalled = false;
                    tracing::info!(camera = %self.label, "frames again");
                }
                self.shared.set_state(SourceState::Streaming);
                self.push(Ok(frame));
            }
        };
        // Drop order: the stream first (joins its thread, so nothing spins on
        // an unplugged device and nothing writes into the slots' buffers), then
        // AcquisitionStop, then the buffers.
        let Session { stream, cam, slots, _lost_handler } = s;
        drop(stream);
        let _ = cam.stop_acquisition();
        drop(cam);
        drop(slots);
        end
    }

    fn take_frame(
        &self,
        s: &mut Session,
        buf: Buffer,
        applied: &AppliedSettings,
        expected_len: usize,
        ids: Ids<'_>,
        warn: &mut WarnOnce,
    ) -> Option<Frame> {
        let Ids { clock, seqx, failed_since_good, count_underruns } = ids;
        let host_rx_ns = monotonic_ns();
        let (ptr, received) = buf.data();
        let Some(idx) = s.slots.iter().position(|slot| slot.ptr == ptr as usize) else {
            if !warn.unknown_buffer {
                warn.unknown_buffer = true;
                tracing::warn!(camera = %self.label, "stream returned a buffer stairsense did not queue; ignored");
            }
            return None;
        };
        let status = buf.status();
        let (frame_id, device_ts_ns) = (buf.frame_id(), buf.timestamp());
        let requeue_now = |s: &mut Session, idx: usize| s.stream.push_buffer(s.slots[idx].arv.clone());
        if status != BufferStatus::Success {
            drop(buf);
            self.shared.incomplete.fetch_add(1, Ordering::Relaxed);
            // Its frame id may be stale (a lost leader leaves the previous one):
            // not used; the next good frame's gap is reduced by the failures.
            *failed_since_good += 1;
            tracing::debug!(camera = %self.label, ?status, "incomplete frame skipped");
            requeue_now(s, idx);
            return None;
        }
        // Geometry is only defined for a complete image buffer.
        let width = buf.image_width().max(0) as u32;
        let height = buf.image_height().max(0) as u32;
        let pfnc = buf.image_pixel_format().raw();
        drop(buf);
        // The in-process fake reports 0 received bytes with a custom fill
        // (FIELD-NOTES §2): then the declared geometry is the only size there
        // is. More than the image (chunk data after it) is cut to the image.
        let size = if received == 0 {
            if !warn.zero_size {
                warn.zero_size = true;
                tracing::warn!(camera = %self.label, "transport reports 0 received bytes; using width x height x format");
            }
            expected_len
        } else if received > expected_len {
            expected_len
        } else {
            received
        };
        let geometry_ok = width == applied.width && height == applied.height && pfnc == applied.pixel_format.pfnc();
        if !geometry_ok || size != expected_len {
            self.shared.incomplete.fetch_add(1, Ordering::Relaxed);
            *failed_since_good += 1;
            if !warn.mismatch {
                warn.mismatch = true;
                tracing::warn!(
                    camera = %self.label, width, height, pfnc, size, expected_len,
                    "frame does not match the configured geometry; skipped (warned once)"
                );
            }
            requeue_now(s, idx);
            return None;
        }
        let mut payload = s.slots[idx].held.take()?;
        payload.set_len(size);
        let (seq, gap) = seqx.push(frame_id);
        // Ids skipped by frames that arrived incomplete are not drops.
        let missing = gap.saturating_sub(std::mem::take(failed_since_good));
        if missing > 0 && !count_underruns {
            self.shared.dropped.fetch_add(missing, Ordering::Relaxed);
        }
        let meta = FrameMeta {
            stream: self.stream_id,
            seq,
            device_ts_ns,
            host_rx_ns: clock.map(device_ts_ns, host_rx_ns),
            width,
            height,
            pixel_format: applied.pixel_format,
            layout: Some(applied.layout),
            exposure_us: applied.exposure_us,
            gain_db: applied.gain_db,
        };
        Some(Frame { meta, payload })
    }
}

/// The per-connection id and clock state `take_frame` updates.
struct Ids<'a> {
    clock: &'a mut ClockMapper,
    seqx: &'a mut SeqExtender,
    failed_since_good: &'a mut u64,
    count_underruns: bool,
}

/// Queues every buffer that has come back to the pool.
fn requeue(pool: &BufferPool, s: &mut Session) {
    while pool.available() > 0 {
        let Some(mut buf) = pool.try_take() else { return };
        let ptr = buf.as_mut_ptr() as usize;
        let idx = match s.slots.iter().position(|slot| slot.ptr == ptr) {
            Some(i) => i,
            None => {
                let len = buf.capacity();
                // SAFETY: the memory belongs to `buf`, which stays in this slot
                // (and so out of the pool) whenever the ArvBuffer is queued; the
                // stream is dropped before the slots.
                let arv = unsafe { Buffer::new_preallocated_borrowed(ptr as *mut u8, len) };
                s.slots.push(Slot { ptr, arv, held: None });
                s.slots.len() - 1
            }
        };
        let slot = &mut s.slots[idx];
        slot.held = Some(buf);
        s.stream.push_buffer(slot.arv.clone());
    }
}

/// Reads the kernel's usbfs limit and warns when this stream will not fit.
/// (The limit is shared by every USB device; a stereo pair needs twice.)
fn check_usbfs(payload_bytes: usize) {
    let path = "/sys/module/usbcore/parameters/usbfs_memory_mb";
    match std::fs::read_to_string(path).ok().and_then(|s| s.trim().parse::<u64>().ok()) {
        Some(mb) => {
            if let Some(msg) = super::options::usbfs_warning(mb, 1, payload_bytes) {
                tracing::warn!(usbfs_memory_mb = mb, "{msg}");
            }
        }
        None => tracing::debug!(path, "usbfs limit not readable; not checked"),
    }
}
