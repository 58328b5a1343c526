//! The [`FrameSource`] handle for a MER-502: starts the acquisition thread,
//! receives its frames, reports its state. `Send`, unlike Aravis objects.

use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam_channel::{bounded, Receiver, RecvTimeoutError};

use super::acq::{state_from_u8, AcqThread, Item, Shared};
use super::options::Mer502Options;
use super::setup::{default_opener, AppliedSettings, CameraOpener};
use super::Mer502Error;
use crate::frame::{Frame, StreamId};
use crate::source::{FrameSource, SourceError, SourceState, SourceStats};

/// Frames waiting for the consumer.
const FRAME_QUEUE: usize = 2;

/// How long `start` waits for the camera to open and configure.
const OPEN_TIMEOUT: Duration = Duration::from_secs(20);

/// A MER-502 (or any GenICam camera Aravis opens) as a frame source.
pub struct Mer502Source {
    name: String,
    opts: Mer502Options,
    stream_id: StreamId,
    opener: Option<CameraOpener>,
    shared: Arc<Shared>,
    rx: Option<Receiver<Item>>,
    thread: Option<JoinHandle<()>>,
    applied: Option<AppliedSettings>,
    delivered: u64,
    timeouts: u64,
    ended: bool,
}

impl Mer502Source {
    /// A source for the camera `opts` selects. Nothing is opened until `start`.
    pub fn new(opts: Mer502Options, stream_id: StreamId) -> Result<Self, Mer502Error> {
        opts.validate()?;
        let opener = default_opener(&opts);
        Ok(Self::with_opener(opts, stream_id, opener))
    }

    /// A source whose camera comes from `opener` (fake devices, tests). The
    /// configuration, streaming and reconnect paths are the same as for `new`.
    pub fn with_opener(opts: Mer502Options, stream_id: StreamId, opener: CameraOpener) -> Self {
        let who = opts
            .serial
            .clone()
            .or_else(|| opts.user_id.clone())
            .or_else(|| opts.device_id.clone())
            .unwrap_or_else(|| "first".into());
        Mer502Source {
            name: format!("mer502:{who}"),
            opts,
            stream_id,
            opener: Some(opener),
            shared: Arc::new(Shared::default()),
            rx: None,
            thread: None,
            applied: None,
            delivered: 0,
            timeouts: 0,
            ended: false,
        }
    }

    /// What the camera runs with (after `start`).
    pub fn applied(&self) -> Option<&AppliedSettings> {
        self.applied.as_ref()
    }

    /// Stream-thread priority: "realtime", "nice", "refused" or "unset".
    pub fn stream_priority(&self) -> &'static str {
        match self.shared.priority.load(Ordering::Relaxed) {
            1 => "realtime",
            2 => "nice",
            -1 => "refused",
            _ => "unset",
        }
    }

    fn start_error(&self, e: Mer502Error) -> SourceError {
        SourceError::Device { source_name: self.name.clone(), operation: "open and configure", detail: e.to_string() }
    }
}

impl FrameSource for Mer502Source {
    fn name(&self) -> &str {
        &self.name
    }

    fn start(&mut self) -> Result<(), SourceError> {
        if self.thread.is_some() {
            return Ok(());
        }
        let Some(opener) = self.opener.take() else {
            return Err(SourceError::Device {
                source_name: self.name.clone(),
                operation: "start",
                detail: "a stopped MER-502 source cannot be restarted; create a new one".into(),
            });
        };
        // Shallow: a deep queue would hand out stale frames; the thread drops
        // the oldest when it is full (newest wins).
        let (tx, rx) = bounded(FRAME_QUEUE);
        let (ready_tx, ready_rx) = bounded(1);
        self.shared.stop.store(false, Ordering::Relaxed);
        let worker = AcqThread {
            opts: self.opts.clone(),
            stream_id: self.stream_id,
            label: self.name.clone(),
            opener,
            shared: self.shared.clone(),
            tx,
            rx: rx.clone(),
            ready: ready_tx,
        };
        let thread = std::thread::Builder::new()
            .name(format!("acq-{}", self.stream_id.name()))
            .spawn(move || worker.run())
            .map_err(|e| SourceError::Device {
                source_name: self.name.clone(),
                operation: "spawn acquisition thread",
                detail: e.to_string(),
            })?;
        self.thread = Some(thread);
        match ready_rx.recv_timeout(OPEN_TIMEOUT) {
            Ok(Ok(applied)) => {
                tracing::info!(
                    camera = %self.name, model = %applied.model, serial = %applied.serial,
                    format = %applied.pixel_format, width = applied.width, height = applied.height,
                    layout = ?applied.layout.degrees(), fps = applied.fps,
                    exposure = applied.exposure_feature, gain = applied.gain_feature,
                    "camera configured"
                );
                self.applied = Some(applied);
                self.rx = Some(rx);
                Ok(())
            }
            Ok(Err(e)) => {
                self.join();
                Err(self.start_error(e))
            }
            Err(_) => {
                self.shared.stop.store(true, Ordering::Relaxed);
                self.join();
                Err(SourceError::Device {
                    source_name: self.name.clone(),
                    operation: "open and configure",
                    detail: format!("no answer within {} s", OPEN_TIMEOUT.as_secs()),
                })
            }
        }
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<Frame, SourceError> {
        let Some(rx) = &self.rx else {
            return Err(if self.ended {
                SourceError::EndOfStream { source_name: self.name.clone() }
            } else {
                SourceError::NotStarted { source_name: self.name.clone() }
            });
        };
        match rx.recv_timeout(timeout) {
            Ok(Ok(frame)) => {
                self.delivered += 1;
                Ok(frame)
            }
            Ok(Err(e)) => Err(e),
            Err(RecvTimeoutError::Timeout) => {
                self.timeouts += 1;
                Err(SourceError::Timeout { source_name: self.name.clone(), waited_ms: timeout.as_millis() as u64 })
            }
            // The thread only ends on stop or a failed first open: final.
            Err(RecvTimeoutError::Disconnected) => Err(SourceError::Device {
                source_name: self.name.clone(),
                operation: "acquisition",
                detail: "the acquisition thread ended".into(),
            }),
        }
    }

    fn stop(&mut self) -> Result<(), SourceError> {
        self.shared.stop.store(true, Ordering::Relaxed);
        self.join();
        if self.rx.take().is_some() {
            self.ended = true;
        }
        Ok(())
    }

    fn state(&self) -> SourceState {
        if self.thread.is_none() {
            return if self.ended { SourceState::Ended } else { SourceState::Idle };
        }
        state_from_u8(self.shared.state.load(Ordering::Relaxed))
    }

    fn stats(&self) -> SourceStats {
        SourceStats {
            delivered: self.delivered,
            dropped: self.shared.dropped.load(Ordering::Relaxed),
            incomplete: self.shared.incomplete.load(Ordering::Relaxed),
            timeouts: self.timeouts,
            reconnects: self.shared.reconnects.load(Ordering::Relaxed),
        }
    }
}

impl Mer502Source {
    fn join(&mut self) {
        if let Some(t) = self.thread.take() {
            if t.join().is_err() {
                tracing::error!(camera = %self.name, "acquisition thread panicked");
            }
        }
    }
}

impl Drop for Mer502Source {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        self.join();
    }
}
