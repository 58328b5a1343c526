//! The recorder is a device too: [`RecordingSource`] wraps any source and
//! tees every frame it delivers into a dump, written by one named writer
//! thread. Acquisition never waits for the disk: frames are copied into a
//! preallocated pool of record buffers, and when the writer falls behind and
//! the pool is empty the frame is counted as not recorded (it still reaches
//! the consumer).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam_channel::{bounded, Sender, TrySendError};

use super::{DumpError, DumpWriter};
use crate::frame::{Frame, FrameMeta};
use crate::pool::{BufferPool, PooledBuf};
use crate::rig::Rig;
use crate::source::{FrameSource, SourceError, SourceState, SourceStats};

/// Counters of a recording.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct RecordStats {
    /// Frames written to the file.
    pub written: u64,
    /// Frames delivered but not recorded (writer behind, no record buffer free).
    pub skipped: u64,
    /// Bytes of raw payload written.
    pub payload_bytes: u64,
}

#[derive(Default)]
struct Counters {
    written: AtomicU64,
    skipped: AtomicU64,
    payload_bytes: AtomicU64,
}

/// A dump being written. Cheap to share among [`RecordingSource`]s (one file
/// for all streams); [`Recorder::finish`] flushes it.
#[derive(Clone)]
pub struct Recorder {
    inner: Arc<RecorderInner>,
}

struct RecorderInner {
    path: PathBuf,
    tx: Mutex<Option<Sender<(FrameMeta, PooledBuf)>>>,
    pool: BufferPool,
    counters: Arc<Counters>,
    thread: Mutex<Option<JoinHandle<Result<(), DumpError>>>>,
}

impl RecorderInner {
    /// Closes the queue and waits for the writer to write the index and summary.
    fn close(&self) -> Result<(), DumpError> {
        if let Ok(mut tx) = self.tx.lock() {
            tx.take();
        }
        let thread = self.thread.lock().ok().and_then(|mut t| t.take());
        match thread.map(JoinHandle::join) {
            None | Some(Ok(Ok(()))) => Ok(()),
            Some(Ok(Err(e))) => Err(e),
            Some(Err(_)) => {
                Err(DumpError::Write { path: self.path.clone(), detail: "the dump writer thread panicked".into() })
            }
        }
    }
}

/// A recording dropped without `finish` (an error path) is still closed, so
/// the file is a valid dump of what was recorded.
impl Drop for RecorderInner {
    fn drop(&mut self) {
        if let Err(e) = self.close() {
            tracing::error!(path = %self.path.display(), error = %e, "closing the recording failed");
        }
    }
}

impl Recorder {
    /// Creates `path` with `rig` and starts the writer thread. `buffers` ×
    /// `max_frame_bytes` is allocated now, once.
    pub fn create(path: &Path, rig: &Rig, buffers: usize, max_frame_bytes: usize) -> Result<Recorder, DumpError> {
        let mut writer = DumpWriter::create(path, rig, None)?;
        let buffers = buffers.max(2);
        let (tx, rx) = bounded::<(FrameMeta, PooledBuf)>(buffers);
        let counters = Arc::new(Counters::default());
        let inner = Arc::new(RecorderInner {
            path: path.to_path_buf(),
            tx: Mutex::new(Some(tx)),
            pool: BufferPool::new(buffers, max_frame_bytes),
            counters: counters.clone(),
            thread: Mutex::new(None),
        });
        // The writer holds only the counters: the queue closes when the last
        // Recorder goes (or at `finish`), and the writer then closes the file.
        let thread = std::thread::Builder::new()
            .name("record-writer".into())
            .spawn(move || {
                for (meta, buf) in rx.iter() {
                    writer.write_frame(&meta, buf.as_slice())?;
                    counters.written.fetch_add(1, Ordering::Relaxed);
                    counters.payload_bytes.fetch_add(buf.len() as u64, Ordering::Relaxed);
                }
                writer.finish()
            })
            .map_err(|source| DumpError::Io { path: path.to_path_buf(), source })?;
        if let Ok(mut t) = inner.thread.lock() {
            *t = Some(thread);
        }
        Ok(Recorder { inner })
    }

    /// Copies one frame into the recording, or counts it as skipped.
    pub fn record(&self, frame: &Frame) {
        let c = &self.inner.counters;
        let Some(mut buf) = self.inner.pool.try_take() else {
            c.skipped.fetch_add(1, Ordering::Relaxed);
            return;
        };
        if buf.fill_from(frame.data()) != frame.data().len() {
            c.skipped.fetch_add(1, Ordering::Relaxed);
            return;
        }
        let sent = match self.inner.tx.lock() {
            Ok(guard) => match guard.as_ref() {
                Some(tx) => match tx.try_send((frame.meta, buf)) {
                    Ok(()) => true,
                    Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => false,
                },
                None => false,
            },
            Err(_) => false,
        };
        if !sent {
            c.skipped.fetch_add(1, Ordering::Relaxed);
        }
    }

    pub fn stats(&self) -> RecordStats {
        let c = &self.inner.counters;
        RecordStats {
            written: c.written.load(Ordering::Relaxed),
            skipped: c.skipped.load(Ordering::Relaxed),
            payload_bytes: c.payload_bytes.load(Ordering::Relaxed),
        }
    }

    pub fn path(&self) -> &Path {
        &self.inner.path
    }

    /// Writes what is queued, the index and the summary, and closes the file.
    /// Later `record` calls are counted as skipped.
    pub fn finish(&self) -> Result<RecordStats, DumpError> {
        self.inner.close()?;
        Ok(self.stats())
    }
}

/// A source whose frames are also recorded: the player's inverse, and a
/// device like any other.
pub struct RecordingSource<S> {
    inner: S,
    recorder: Recorder,
}

impl<S: FrameSource> RecordingSource<S> {
    pub fn new(inner: S, recorder: Recorder) -> Self {
        RecordingSource { inner, recorder }
    }

    pub fn into_inner(self) -> S {
        self.inner
    }
}

impl<S: FrameSource> FrameSource for RecordingSource<S> {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn start(&mut self) -> Result<(), SourceError> {
        self.inner.start()
    }
    fn next_frame(&mut self, timeout: Duration) -> Result<Frame, SourceError> {
        let frame = self.inner.next_frame(timeout)?;
        self.recorder.record(&frame);
        Ok(frame)
    }
    fn stop(&mut self) -> Result<(), SourceError> {
        self.inner.stop()
    }
    fn state(&self) -> SourceState {
        self.inner.state()
    }
    fn stats(&self) -> SourceStats {
        self.inner.stats()
    }
}
