//! One generic conformance suite for every [`FrameSource`]: replay, the fault
//! wrapper, the Aravis fake, the fake Vzense SDK and the real drivers all run
//! the same checks (as iceoryx2 does for its trait implementations).

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

use stairsense_drivers::{Frame, FrameSource, SourceError, SourceState, StreamId};

/// What the suite found wrong, with the check that failed.
#[derive(Debug, thiserror::Error)]
pub enum ConformanceError {
    #[error("check `{check}` failed: {detail}")]
    Failed { check: &'static str, detail: String },
    #[error("check `{check}`: source error: {source}")]
    Source { check: &'static str, source: SourceError },
}

/// What the suite may expect of a source.
#[derive(Debug, Clone)]
pub struct Expectations {
    /// The source ends by itself (replay without looping).
    pub finite: bool,
    /// At least this many frames must come out.
    pub min_frames: usize,
    /// Read at most this many frames.
    pub max_frames: usize,
    /// Per-call timeout.
    pub timeout: Duration,
    /// Frames held at once by the "slow consumer" check.
    pub hold: usize,
}

impl Default for Expectations {
    fn default() -> Self {
        Expectations { finite: true, min_frames: 1, max_frames: 10_000, timeout: Duration::from_secs(2), hold: 2 }
    }
}

/// Summary of a passing run.
#[derive(Debug, Clone, Default)]
pub struct ConformanceReport {
    pub frames: usize,
    pub per_stream: BTreeMap<StreamId, usize>,
}

fn fail(check: &'static str, detail: impl Into<String>) -> ConformanceError {
    ConformanceError::Failed { check, detail: detail.into() }
}

/// Runs every check against a fresh source from `make`.
pub fn run<S: FrameSource, F: FnMut() -> S>(
    mut make: F,
    exp: &Expectations,
) -> Result<ConformanceReport, ConformanceError> {
    // 1. Before start: an error, not a frame, and no panic.
    let mut s = make();
    if s.state() != SourceState::Idle {
        return Err(fail("idle before start", format!("state is {:?}", s.state())));
    }
    match s.next_frame(Duration::from_millis(10)) {
        Err(SourceError::NotStarted { .. }) => {}
        Err(e) => return Err(fail("next_frame before start", format!("expected NotStarted, got {e}"))),
        Ok(_) => return Err(fail("next_frame before start", "delivered a frame before start")),
    }
    // 2. start and stop are idempotent.
    s.start().map_err(|source| ConformanceError::Source { check: "start", source })?;
    s.start().map_err(|source| ConformanceError::Source { check: "start twice", source })?;
    if s.state() != SourceState::Streaming {
        return Err(fail("streaming after start", format!("state is {:?}", s.state())));
    }

    // 3. Stream: valid payloads, rising seq and capture time per stream; a slow
    //    consumer holding frames does not break delivery.
    let mut report = ConformanceReport::default();
    let mut last: BTreeMap<StreamId, (u64, u64)> = BTreeMap::new();
    let mut held: Vec<Arc<Frame>> = Vec::new();
    let mut ended = false;
    let mut transient = 0usize;
    while report.frames < exp.max_frames {
        let f = match s.next_frame(exp.timeout) {
            Ok(f) => f,
            Err(SourceError::EndOfStream { .. }) => {
                ended = true;
                break;
            }
            Err(e) if e.is_transient() => {
                transient += 1;
                if transient > 50 {
                    return Err(fail("stream", format!("50 transient errors in a row, last: {e}")));
                }
                continue;
            }
            Err(source) => return Err(ConformanceError::Source { check: "stream", source }),
        };
        transient = 0;
        f.check().map_err(|e| fail("payload matches declared format", e.to_string()))?;
        if let Some((seq, rx)) = last.get(&f.meta.stream) {
            if f.meta.seq <= *seq {
                return Err(fail("seq rises", format!("{} seq {} after {}", f.meta.stream, f.meta.seq, seq)));
            }
            if f.meta.host_rx_ns < *rx {
                return Err(fail(
                    "capture time rises",
                    format!("{} host_rx_ns {} after {}", f.meta.stream, f.meta.host_rx_ns, rx),
                ));
            }
        }
        last.insert(f.meta.stream, (f.meta.seq, f.meta.host_rx_ns));
        *report.per_stream.entry(f.meta.stream).or_default() += 1;
        report.frames += 1;
        let f = Arc::new(f);
        held.push(f.clone());
        if held.len() > exp.hold {
            held.remove(0);
        }
        // The frame we still hold must not be overwritten by later deliveries.
        if let Some(first) = held.first() {
            first.check().map_err(|e| fail("held frame stays intact", e.to_string()))?;
        }
    }
    if report.frames < exp.min_frames {
        return Err(fail("enough frames", format!("{} frames, expected at least {}", report.frames, exp.min_frames)));
    }
    if exp.finite {
        if !ended {
            return Err(fail("finite source ends", format!("no EndOfStream after {} frames", report.frames)));
        }
        match s.next_frame(Duration::from_millis(10)) {
            Err(SourceError::EndOfStream { .. }) => {}
            other => return Err(fail("end is final", format!("after EndOfStream got {:?}", other.map(|f| f.meta)))),
        }
    }
    let stats = s.stats();
    if stats.delivered < report.frames as u64 {
        return Err(fail(
            "stats count deliveries",
            format!("stats.delivered {} < {} frames", stats.delivered, report.frames),
        ));
    }
    // 4. Frames handed out stay valid after stop.
    s.stop().map_err(|source| ConformanceError::Source { check: "stop", source })?;
    s.stop().map_err(|source| ConformanceError::Source { check: "stop twice", source })?;
    for f in &held {
        f.check().map_err(|e| fail("frames valid after stop", e.to_string()))?;
    }
    drop(held);
    drop(s);

    // 5. A fresh source delivers again after the previous one was dropped.
    let mut s = make();
    s.start().map_err(|source| ConformanceError::Source { check: "restart", source })?;
    loop {
        match s.next_frame(exp.timeout) {
            Ok(_) => break,
            Err(e) if e.is_transient() => continue,
            Err(source) => return Err(ConformanceError::Source { check: "fresh source delivers", source }),
        }
    }
    s.stop().map_err(|source| ConformanceError::Source { check: "stop", source })?;
    Ok(report)
}
