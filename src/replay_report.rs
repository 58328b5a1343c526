//! What `stairsense replay` prints and writes: the pipeline's summary, and
//! per frame its record next to the dump's truth when there is one.

use std::fmt;

use serde::Serialize;
use stairsense_drivers::dump::{FrameTruth, SceneTruth};
use stairsense_drivers::StreamId;

use crate::pipeline::{FrameRecord, PipelineSummary, Stage};

/// One frame of the report.
#[derive(Debug, Clone, Serialize)]
pub struct FrameReport {
    #[serde(flatten)]
    pub record: FrameRecord,
    /// Capture to publish, µs.
    pub latency_us: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truth: Option<FrameTruth>,
}

/// The replay report (`--report FILE.json`).
#[derive(Debug, Clone, Serialize)]
pub struct ReplayReport {
    pub dump: String,
    pub scene: Option<SceneTruth>,
    pub frames: Vec<FrameReport>,
    pub summary: PipelineSummary,
}

impl ReplayReport {
    /// Joins records with truth by frame index (= pol_left seq in synthetic dumps).
    pub fn new(dump: String, scene: Option<SceneTruth>, truths: &[FrameTruth], mut summary: PipelineSummary) -> Self {
        let records = std::mem::take(&mut summary.records);
        let frames = records
            .into_iter()
            .map(|record| FrameReport {
                latency_us: record.times.duration_ns(Stage::EndToEnd) as f64 / 1e3,
                truth: truths.iter().find(|t| t.frame == record.seq).cloned(),
                record,
            })
            .collect();
        ReplayReport { dump, scene, frames, summary }
    }
}

impl fmt::Display for ReplayReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let h = &self.summary.health;
        writeln!(f, "replayed {}: {} polarization frames through the pipeline", self.dump, self.summary.frames)?;
        if let Some(s) = &self.scene {
            writeln!(f, "  scene (truth): {} — {}", s.scene, s.label.name())?;
        }
        for s in &h.sources {
            writeln!(
                f,
                "  source {}: {:?}, {} delivered, {} dropped, {} reconnects",
                s.name, s.state, s.delivered, s.dropped, s.reconnects
            )?;
        }
        for id in StreamId::ALL {
            let (i, n) = (id.index(), id.name());
            if h.edge_frames[i] > 0 {
                writeln!(f, "  {n:<10} {} frames at the edge, {} dropped there", h.edge_frames[i], h.edge_drops[i])?;
            }
        }
        writeln!(
            f,
            "  pairing (±tolerance): {} paired, {} polarization frames without TOF, {} TOF frames without polarization",
            h.pairing.paired, h.pairing.unpaired_pol, h.pairing.unpaired_tof
        )?;
        if h.bad_frames > 0 {
            writeln!(f, "  {} bad frames (counted, skipped)", h.bad_frames)?;
        }
        for (stage, l) in &h.stages {
            if l.frames > 0 {
                writeln!(
                    f,
                    "  latency {:<11} p50 {:>8.0} µs  p99 {:>8.0} µs  max {:>8.0} µs",
                    stage.name(),
                    l.p50_us,
                    l.p99_us,
                    l.max_us
                )?;
            }
        }
        let dops: Vec<f32> = self.frames.iter().filter(|r| !r.record.polar_error).map(|r| r.record.mean_dop).collect();
        if !dops.is_empty() {
            let mean = dops.iter().sum::<f32>() / dops.len() as f32;
            writeln!(f, "  polarization: mean DoP {mean:.4} over valid pixels")?;
        }
        let depths: Vec<f64> = self.frames.iter().filter_map(|r| r.record.tof_median_mm).map(f64::from).collect();
        if !depths.is_empty() {
            writeln!(
                f,
                "  depth: median of paired TOF frames {:.0} mm",
                depths.iter().sum::<f64>() / depths.len() as f64
            )?;
        }
        writeln!(f, "  stairs verdict: not computed yet (the depth-stairs stage is not built)")?;
        if let Some(e) = &h.last_error {
            writeln!(f, "  last error: {e}")?;
        }
        Ok(())
    }
}
