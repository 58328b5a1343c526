//! Latency bookkeeping per stage, allocation-free after set-up.

use hdrhistogram::Histogram;
use serde::Serialize;

/// The stages in order; indexes into per-stage arrays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// Source delivery to the camera-edge queue.
    Acquisition,
    Pairing,
    Polar,
    /// Stairs from the paired TOF frame (issue 6).
    Depth,
    Publish,
    /// Whole path: edge entry to published.
    EndToEnd,
}

impl Stage {
    pub const ALL: [Stage; 6] =
        [Stage::Acquisition, Stage::Pairing, Stage::Polar, Stage::Depth, Stage::Publish, Stage::EndToEnd];
    pub const fn name(self) -> &'static str {
        match self {
            Stage::Acquisition => "acquisition",
            Stage::Pairing => "pairing",
            Stage::Polar => "polar",
            Stage::Depth => "depth",
            Stage::Publish => "publish",
            Stage::EndToEnd => "end_to_end",
        }
    }
}

/// Start and end of each stage for one frame, CLOCK_MONOTONIC ns.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct StageTimes {
    /// When the acquisition thread got the frame from its source.
    pub acquired_ns: u64,
    pub pairing_start_ns: u64,
    pub pairing_end_ns: u64,
    pub polar_start_ns: u64,
    pub polar_end_ns: u64,
    pub depth_start_ns: u64,
    pub depth_end_ns: u64,
    pub publish_start_ns: u64,
    pub publish_end_ns: u64,
}

impl StageTimes {
    /// Duration of `stage`, ns (queueing before a stage counts toward it).
    pub fn duration_ns(&self, stage: Stage) -> u64 {
        let d = |a: u64, b: u64| b.saturating_sub(a);
        match stage {
            Stage::Acquisition => 0,
            Stage::Pairing => d(self.acquired_ns, self.pairing_end_ns),
            Stage::Polar => d(self.pairing_end_ns, self.polar_end_ns),
            // The depth stage starts on a TOF frame when the pairing hands it over.
            Stage::Depth => d(self.pairing_end_ns, self.depth_end_ns),
            Stage::Publish => d(self.depth_end_ns.max(self.polar_end_ns), self.publish_end_ns),
            Stage::EndToEnd => d(self.acquired_ns, self.publish_end_ns),
        }
    }
}

/// Percentiles of one stage.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct LatencySummary {
    pub frames: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
}

/// One histogram per stage, 1 µs to 10 s at 3 significant digits.
pub struct StageLatencies {
    hist: Vec<Histogram<u64>>,
}

impl StageLatencies {
    pub fn new() -> Result<Self, hdrhistogram::CreationError> {
        let hist = Stage::ALL.iter().map(|_| Histogram::new_with_bounds(1, 10_000_000, 3)).collect::<Result<_, _>>()?;
        Ok(StageLatencies { hist })
    }

    pub fn record(&mut self, t: &StageTimes) {
        for (i, s) in Stage::ALL.iter().enumerate() {
            // Records without a TOF frame of their own had no depth work.
            if *s == Stage::Acquisition || (*s == Stage::Depth && t.depth_end_ns == 0) {
                continue;
            }
            let us = (t.duration_ns(*s) / 1000).max(1);
            if let Some(h) = self.hist.get_mut(i) {
                h.saturating_record(us);
            }
        }
    }

    pub fn summary(&self, stage: Stage) -> LatencySummary {
        let i = Stage::ALL.iter().position(|s| *s == stage).unwrap_or(0);
        match self.hist.get(i) {
            Some(h) if !h.is_empty() => LatencySummary {
                frames: h.len(),
                p50_us: h.value_at_quantile(0.5) as f64,
                p99_us: h.value_at_quantile(0.99) as f64,
                max_us: h.max() as f64,
            },
            _ => LatencySummary::default(),
        }
    }
}
