//! The player: a dump replayed as a device, through the same trait and the
//! same pooled buffers as the real drivers.
//!
//! A named reader thread plays the role of a camera's acquisition thread: it
//! decodes records and fills pooled buffers; `next_frame` paces delivery.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{bounded, Receiver, RecvTimeoutError, Sender};
use stairsense_drivers::dump::{DumpReader, DumpRecord};
use stairsense_drivers::source::SourceStats;
use stairsense_drivers::{BufferPool, Frame, FrameSource, SourceError, SourceState, StreamId};

/// How frames are paced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReplayTiming {
    /// Deliver each frame at its recorded host time, relative to the first.
    #[default]
    Recorded,
    /// As fast as the consumer takes them.
    Fast,
    /// One frame per [`StepHandle::step`].
    Step,
}

/// Replay settings.
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    pub timing: ReplayTiming,
    /// Start again at the end; timestamps and sequence numbers keep rising.
    pub looping: bool,
    /// Replay only these streams (all when empty).
    pub streams: Vec<StreamId>,
    /// Pooled buffers; the reader waits when all are held by consumers.
    pub buffers: usize,
    /// Playback speed for recorded timing (1.0 = as recorded, 0.5 = half speed).
    pub speed: f64,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        ReplayOptions { timing: ReplayTiming::Recorded, looping: false, streams: Vec::new(), buffers: 8, speed: 1.0 }
    }
}

/// Releases frames one at a time in [`ReplayTiming::Step`] mode.
#[derive(Clone)]
pub struct StepHandle {
    tx: Sender<()>,
}

impl StepHandle {
    /// Allows one more frame out. Returns false when the source is gone.
    pub fn step(&self) -> bool {
        self.tx.send(()).is_ok()
    }
}

type Item = Result<Frame, SourceError>;

struct Running {
    rx: Receiver<Item>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

/// A dump played back as a [`FrameSource`].
pub struct ReplaySource {
    name: String,
    reader: Arc<DumpReader>,
    opts: ReplayOptions,
    pool: BufferPool,
    running: Option<Running>,
    pending: Option<Frame>,
    /// Wall-clock origin and the capture time it corresponds to.
    clock: Option<(Instant, u64)>,
    step_rx: Receiver<()>,
    step_tx: Sender<()>,
    state: SourceState,
    stats: SourceStats,
}

/// Headroom over the largest frame, so oversize faults fit in a pooled buffer.
pub const BUFFER_HEADROOM_BYTES: usize = 4096;

impl ReplaySource {
    /// Opens and validates `path`.
    pub fn open(path: &Path, opts: ReplayOptions) -> Result<Self, SourceError> {
        let reader = DumpReader::open(path)?;
        Ok(Self::from_reader(Arc::new(reader), opts))
    }

    /// Plays an already opened dump.
    pub fn from_reader(reader: Arc<DumpReader>, opts: ReplayOptions) -> Self {
        let max_frame = reader
            .info()
            .streams
            .values()
            .filter_map(|s| s.pixel_format.payload_len(s.width, s.height))
            .max()
            .unwrap_or(0);
        let pool = BufferPool::new(opts.buffers.max(2), max_frame + BUFFER_HEADROOM_BYTES);
        let file = reader.path().file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
        let (step_tx, step_rx) = bounded(1024);
        ReplaySource {
            name: format!("replay:{file}"),
            reader,
            opts,
            pool,
            running: None,
            pending: None,
            clock: None,
            step_rx,
            step_tx,
            state: SourceState::Idle,
            stats: SourceStats::default(),
        }
    }

    pub fn reader(&self) -> &DumpReader {
        &self.reader
    }

    /// The pool frames are handed out in (for tests of buffer return).
    pub fn pool(&self) -> &BufferPool {
        &self.pool
    }

    pub fn step_handle(&self) -> StepHandle {
        StepHandle { tx: self.step_tx.clone() }
    }

    fn spawn(&mut self) -> Result<Running, SourceError> {
        let (tx, rx) = bounded::<Item>(2);
        let stop = Arc::new(AtomicBool::new(false));
        let reader = self.reader.clone();
        let pool = self.pool.clone();
        let opts = self.opts.clone();
        let stop2 = stop.clone();
        let name = self.name.clone();
        let thread = std::thread::Builder::new()
            .name("replay-reader".into())
            .spawn(move || read_loop(&reader, &pool, &opts, &tx, &stop2, &name))
            .map_err(|e| SourceError::Device {
                source_name: self.name.clone(),
                operation: "spawn reader thread",
                detail: e.to_string(),
            })?;
        Ok(Running { rx, stop, thread: Some(thread) })
    }

    /// Waits until `frame` is due under the configured timing, at most `timeout`.
    /// Returns false if it is not yet due.
    fn wait_due(&mut self, capture_ns: u64, timeout: Duration) -> bool {
        match self.opts.timing {
            ReplayTiming::Fast => true,
            ReplayTiming::Step => self.step_rx.recv_timeout(timeout).is_ok(),
            ReplayTiming::Recorded => {
                let (t0, c0) = *self.clock.get_or_insert((Instant::now(), capture_ns));
                let speed = if self.opts.speed > 0.0 { self.opts.speed } else { 1.0 };
                let due = t0 + Duration::from_secs_f64(capture_ns.saturating_sub(c0) as f64 / 1e9 / speed);
                let now = Instant::now();
                if due <= now {
                    return true;
                }
                if due - now > timeout {
                    std::thread::sleep(timeout);
                    return false;
                }
                std::thread::sleep(due - now);
                true
            }
        }
    }
}

/// The reader thread: decode, copy into pooled buffers, send.
fn read_loop(
    reader: &DumpReader,
    pool: &BufferPool,
    opts: &ReplayOptions,
    tx: &Sender<Item>,
    stop: &AtomicBool,
    name: &str,
) {
    let span_ns = reader
        .info()
        .streams
        .values()
        .filter_map(|s| Some(s.monitor.last_rx_ns? - s.monitor.first_rx_ns?))
        .max()
        .unwrap_or(0);
    let mut loop_index: u64 = 0;
    loop {
        // Each loop shifts time by the span plus one nominal period, and seq by the frame count.
        let time_shift = loop_index * (span_ns + 33_333_333);
        let mut cur = reader.cursor();
        while let Some(rec) = cur.next() {
            if stop.load(Ordering::Relaxed) {
                return;
            }
            let (mut meta, data) = match rec {
                Ok(DumpRecord::Frame { meta, data }) => (meta, data),
                Ok(_) => continue,
                Err(e) => {
                    let _ = tx.send(Err(e.into()));
                    return;
                }
            };
            if !opts.streams.is_empty() && !opts.streams.contains(&meta.stream) {
                continue;
            }
            let frames = reader.info().streams.get(&meta.stream).map_or(0, |s| s.frames);
            meta.seq += loop_index * frames;
            meta.host_rx_ns += time_shift;
            meta.device_ts_ns += time_shift;
            let mut buf = loop {
                if let Some(b) = pool.try_take() {
                    break b;
                }
                if stop.load(Ordering::Relaxed) {
                    return;
                }
                // Every buffer is held downstream: wait as a camera would for a free one.
                std::thread::sleep(Duration::from_micros(200));
            };
            buf.fill_from(data);
            if tx.send(Ok(Frame { meta, payload: buf })).is_err() {
                return;
            }
        }
        if !opts.looping {
            let _ = tx.send(Err(SourceError::EndOfStream { source_name: name.to_string() }));
            return;
        }
        loop_index += 1;
    }
}

impl FrameSource for ReplaySource {
    fn name(&self) -> &str {
        &self.name
    }

    fn start(&mut self) -> Result<(), SourceError> {
        if self.running.is_none() && self.state != SourceState::Ended {
            self.running = Some(self.spawn()?);
            self.state = SourceState::Streaming;
        }
        Ok(())
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<Frame, SourceError> {
        if self.state == SourceState::Ended {
            return Err(SourceError::EndOfStream { source_name: self.name.clone() });
        }
        let Some(run) = &self.running else {
            return Err(SourceError::NotStarted { source_name: self.name.clone() });
        };
        let frame = match self.pending.take() {
            Some(f) => f,
            None => match run.rx.recv_timeout(timeout) {
                Ok(Ok(f)) => f,
                Ok(Err(e)) => {
                    if matches!(e, SourceError::EndOfStream { .. }) {
                        self.state = SourceState::Ended;
                    }
                    return Err(e);
                }
                Err(RecvTimeoutError::Timeout) => {
                    self.stats.timeouts += 1;
                    return Err(SourceError::Timeout {
                        source_name: self.name.clone(),
                        waited_ms: timeout.as_millis() as u64,
                    });
                }
                Err(RecvTimeoutError::Disconnected) => {
                    self.state = SourceState::Ended;
                    return Err(SourceError::EndOfStream { source_name: self.name.clone() });
                }
            },
        };
        if !self.wait_due(frame.meta.host_rx_ns, timeout) {
            self.pending = Some(frame);
            self.stats.timeouts += 1;
            return Err(SourceError::Timeout { source_name: self.name.clone(), waited_ms: timeout.as_millis() as u64 });
        }
        self.stats.delivered += 1;
        Ok(frame)
    }

    fn stop(&mut self) -> Result<(), SourceError> {
        if let Some(mut run) = self.running.take() {
            run.stop.store(true, Ordering::Relaxed);
            // Unblock a reader waiting to send.
            drop(run.rx);
            if let Some(t) = run.thread.take() {
                let _ = t.join();
            }
        }
        self.pending = None;
        self.clock = None;
        if self.state != SourceState::Ended {
            self.state = SourceState::Idle;
        }
        Ok(())
    }

    fn state(&self) -> SourceState {
        self.state
    }

    fn stats(&self) -> SourceStats {
        self.stats
    }
}

impl Drop for ReplaySource {
    fn drop(&mut self) {
        let _ = self.stop();
    }
}
