//! The driver trait: everything that yields frames implements it — the real
//! cameras, the replay player, the fault injector and the fake devices.
//! One conformance suite runs against every implementation.

use std::time::Duration;

use crate::dump::DumpError;
use crate::frame::Frame;

/// Where a source stands, as health reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SourceState {
    Idle,
    Streaming,
    Stalled,
    Disconnected,
    Reconnecting,
    Ended,
}

/// Counters every source keeps.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct SourceStats {
    /// Frames handed out by `next_frame`.
    pub delivered: u64,
    /// Frames lost before delivery (device drops, injected drops, no free buffer).
    pub dropped: u64,
    /// Frames the device delivered incomplete or with a size mismatch, skipped.
    pub incomplete: u64,
    /// Times `next_frame` timed out.
    pub timeouts: u64,
    /// Completed reconnects.
    pub reconnects: u64,
}

/// A source failure. `Timeout` and `Disconnected` are transient: call
/// `next_frame` again. `EndOfStream` is final.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    #[error("{source_name}: no frame within {waited_ms} ms")]
    Timeout { source_name: String, waited_ms: u64 },
    #[error("{source_name}: end of stream")]
    EndOfStream { source_name: String },
    #[error("{source_name}: disconnected ({reason})")]
    Disconnected { source_name: String, reason: String },
    #[error("{source_name}: every frame buffer is still held by consumers; frame dropped")]
    PoolExhausted { source_name: String },
    #[error("{source_name}: not started")]
    NotStarted { source_name: String },
    #[error("{source_name}: device error in {operation}: {detail}")]
    Device { source_name: String, operation: &'static str, detail: String },
    #[error(transparent)]
    Dump(#[from] DumpError),
}

impl SourceError {
    /// Transient errors leave the source usable.
    pub fn is_transient(&self) -> bool {
        matches!(
            self,
            SourceError::Timeout { .. } | SourceError::Disconnected { .. } | SourceError::PoolExhausted { .. }
        )
    }
}

/// A frame producer. Deliberately small: configuration belongs to each
/// driver's constructor, not to the trait.
pub trait FrameSource: Send {
    /// A short name for logs and errors ("replay:upstairs.mcap", "mer502:SN123").
    fn name(&self) -> &str;
    /// Starts acquisition. Idempotent.
    fn start(&mut self) -> Result<(), SourceError>;
    /// The next frame, waiting at most `timeout`.
    fn next_frame(&mut self, timeout: Duration) -> Result<Frame, SourceError>;
    /// Stops acquisition. Idempotent. Frames already handed out stay valid.
    fn stop(&mut self) -> Result<(), SourceError>;
    fn state(&self) -> SourceState;
    fn stats(&self) -> SourceStats;
}

impl<S: FrameSource + ?Sized> FrameSource for Box<S> {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn start(&mut self) -> Result<(), SourceError> {
        (**self).start()
    }
    fn next_frame(&mut self, timeout: Duration) -> Result<Frame, SourceError> {
        (**self).next_frame(timeout)
    }
    fn stop(&mut self) -> Result<(), SourceError> {
        (**self).stop()
    }
    fn state(&self) -> SourceState {
        (**self).state()
    }
    fn stats(&self) -> SourceStats {
        (**self).stats()
    }
}
