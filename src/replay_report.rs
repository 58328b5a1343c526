//! What `stairsense replay` prints and writes: the pipeline's summary, and
//! per frame its record next to the dump's truth when there is one.

use std::fmt;

use serde::Serialize;
use stairsense_drivers::dump::{FrameTruth, SceneTruth};
use stairsense_drivers::StreamId;

use stairsense_msgs::StairsMsg;

use crate::pipeline::{FrameRecord, PipelineSummary, Stage};
use crate::recon::{ReconError, ReconSummary};

/// One step as the `stairs` message has it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StepReport {
    pub riser_mm: f32,
    pub tread_mm: f32,
    pub edge_distance_horizontal_mm: f32,
    pub edge_distance_vertical_mm: f32,
    pub edge_left_mm: [f32; 3],
    pub edge_right_mm: [f32; 3],
    #[serde(skip_serializing_if = "Option::is_none")]
    pub foot_horizontal_mm: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub foot_vertical_mm: Option<f32>,
    pub edge_seen: bool,
    pub tread_measured: bool,
    pub riser_measured: bool,
}

/// The stairs result of one frame, as published.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StairsReport {
    /// After the stability filter ("unknown" until it settles).
    pub verdict: &'static str,
    /// This TOF frame's own verdict, and why it is "none".
    pub raw_verdict: &'static str,
    pub reason: &'static str,
    pub stable_frames: u32,
    pub verdict_confidence: f32,
    /// The TOF frame the result comes from, and its capture time.
    pub tof_seq: Option<u64>,
    pub capture_ns: u64,
    pub geometry_valid: bool,
    pub yaw_deg: f32,
    pub width_mm: f32,
    pub confidence: f32,
    pub steps: Vec<StepReport>,
}

impl StairsReport {
    pub fn new(m: &StairsMsg, tof_seq: Option<u64>) -> StairsReport {
        use stairsense_msgs::*;
        let flag = |s: &StairStep, f: u32| s.flags & f != 0;
        StairsReport {
            verdict: StairsMsg::verdict_name(m.verdict),
            raw_verdict: StairsMsg::verdict_name(m.raw_verdict),
            reason: StairsMsg::reason_name(m.reason),
            stable_frames: m.stable_frames,
            verdict_confidence: m.verdict_confidence,
            tof_seq,
            capture_ns: m.capture_ns,
            geometry_valid: m.flags & STAIRS_FLAG_GEOMETRY_VALID != 0,
            yaw_deg: m.yaw_deg,
            width_mm: m.width_mm,
            confidence: m.confidence,
            steps: m
                .steps()
                .iter()
                .map(|s| StepReport {
                    riser_mm: s.riser_mm,
                    tread_mm: s.tread_mm,
                    edge_distance_horizontal_mm: s.edge_distance_horizontal_mm,
                    edge_distance_vertical_mm: s.edge_distance_vertical_mm,
                    edge_left_mm: s.edge_left_mm,
                    edge_right_mm: s.edge_right_mm,
                    foot_horizontal_mm: flag(s, STEP_FLAG_FOOT_VALID).then_some(s.foot_horizontal_mm),
                    foot_vertical_mm: flag(s, STEP_FLAG_FOOT_VALID).then_some(s.foot_vertical_mm),
                    edge_seen: flag(s, STEP_FLAG_EDGE_SEEN),
                    tread_measured: flag(s, STEP_FLAG_TREAD_MEASURED),
                    riser_measured: flag(s, STEP_FLAG_RISER_MEASURED),
                })
                .collect(),
        }
    }
}

/// One frame of the report.
#[derive(Debug, Clone, Serialize)]
pub struct FrameReport {
    #[serde(flatten)]
    pub record: FrameRecord,
    /// Capture to publish, µs.
    pub latency_us: f64,
    pub stairs: StairsReport,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truth: Option<FrameTruth>,
    /// The reconstruction built from this frame (every n-th frame, when the
    /// stage runs), with `recon_error_mm` against the dump's dense truth.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recon: Option<ReconSummary>,
}

/// The reconstructions over the replay.
#[derive(Debug, Clone, Default, Serialize)]
pub struct ReconReport {
    pub frames: usize,
    pub ok: usize,
    pub degraded: usize,
    /// Frames with dense truth, and the error over all their pixels.
    pub with_truth: usize,
    pub recon_error_mm: Option<ReconError>,
    pub stereo_us_mean: f64,
    pub recon_us_mean: f64,
    /// Reconstructions that refined the depth stage's flight (any step).
    pub refined: usize,
}

impl ReconReport {
    fn of(all: &[ReconSummary]) -> ReconReport {
        let k = all.len().max(1) as f64;
        let errs: Vec<ReconError> = all.iter().filter_map(|r| r.recon_error_mm).collect();
        let px: usize = errs.iter().map(|e| e.pixels).sum();
        let recon_error_mm = (px > 0).then(|| ReconError {
            pixels: px,
            mean: errs.iter().map(|e| e.mean * e.pixels as f64).sum::<f64>() / px as f64,
            rmse: (errs.iter().map(|e| e.rmse * e.rmse * e.pixels as f64).sum::<f64>() / px as f64).sqrt(),
            max: errs.iter().map(|e| e.max).fold(0.0, f64::max),
        });
        ReconReport {
            frames: all.len(),
            ok: all.iter().filter(|r| r.status == "ok").count(),
            refined: all.iter().filter(|r| r.refined_steps > 0).count(),
            degraded: all.iter().filter(|r| r.status != "ok").count(),
            with_truth: errs.len(),
            recon_error_mm,
            stereo_us_mean: all.iter().map(|r| f64::from(r.stereo_us)).sum::<f64>() / k,
            recon_us_mean: all.iter().map(|r| f64::from(r.recon_us)).sum::<f64>() / k,
        }
    }
}

/// The replay report (`--report FILE.json`).
#[derive(Debug, Clone, Serialize)]
pub struct ReplayReport {
    pub dump: String,
    pub scene: Option<SceneTruth>,
    pub frames: Vec<FrameReport>,
    pub summary: PipelineSummary,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recon: Option<ReconReport>,
}

impl ReplayReport {
    /// Joins records with truth by frame index (= pol_left seq in synthetic dumps).
    pub fn new(dump: String, scene: Option<SceneTruth>, truths: &[FrameTruth], mut summary: PipelineSummary) -> Self {
        let records = std::mem::take(&mut summary.records);
        let frames = records
            .into_iter()
            .map(|record| FrameReport {
                latency_us: record.times.duration_ns(Stage::EndToEnd) as f64 / 1e3,
                stairs: StairsReport::new(&record.stairs, record.stairs_tof_seq),
                truth: truths.iter().find(|t| t.frame == record.seq).cloned(),
                recon: None,
                record,
            })
            .collect();
        ReplayReport { dump, scene, frames, summary, recon: None }
    }

    /// Joins the reconstructions (by polarization frame) and summarises them.
    pub fn with_recon(mut self, all: &[ReconSummary]) -> Self {
        for f in self.frames.iter_mut().filter(|f| f.record.stream == StreamId::PolLeft) {
            f.recon = all.iter().find(|r| r.polar_seq == f.record.seq).copied();
        }
        self.recon = Some(ReconReport::of(all));
        self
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
        if h.pairing.unpaired_right > 0 {
            writeln!(f, "  {} right-camera frames no left frame took", h.pairing.unpaired_right)?;
        }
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
        // Verdicts as published, and against the truth label when the dump has one.
        let mut counts: Vec<(&str, usize)> = Vec::new();
        for r in &self.frames {
            match counts.iter_mut().find(|(v, _)| *v == r.stairs.verdict) {
                Some((_, n)) => *n += 1,
                None => counts.push((r.stairs.verdict, 1)),
            }
        }
        let list: Vec<String> = counts.iter().map(|(v, n)| format!("{v} {n}")).collect();
        writeln!(f, "  stairs verdict (stable, per frame): {}", list.join(", "))?;
        if let Some(s) = &self.scene {
            let label = s.label.name();
            let decided: Vec<&FrameReport> = self.frames.iter().filter(|r| r.stairs.verdict != "unknown").collect();
            if label != "target" && !decided.is_empty() {
                let right = decided.iter().filter(|r| r.stairs.verdict == label).count();
                writeln!(
                    f,
                    "  against the truth ({label}): {right} of {} decided frames right ({:.1} %)",
                    decided.len(),
                    100.0 * right as f64 / decided.len() as f64
                )?;
            }
        }
        if let Some(last) = self.frames.iter().rev().find(|r| r.stairs.geometry_valid) {
            let st = &last.stairs;
            writeln!(
                f,
                "  last geometry (frame {}): {} steps, yaw {:.1}°, width {:.0} mm, confidence {:.2}",
                last.record.seq,
                st.steps.len(),
                st.yaw_deg,
                st.width_mm,
                st.confidence
            )?;
            for (i, s) in st.steps.iter().enumerate() {
                let edge = if s.edge_seen {
                    format!(
                        "edge {:.0} mm ahead, {:.0} mm below",
                        s.edge_distance_horizontal_mm, s.edge_distance_vertical_mm
                    )
                } else {
                    "edge below the view".to_string()
                };
                let tread = if s.tread_measured { format!("{:.0} mm", s.tread_mm) } else { "—".into() };
                writeln!(f, "    step {}: riser {:.0} mm, tread {tread}, {edge}", i + 1, s.riser_mm)?;
            }
        }
        if let Some(r) = &self.recon {
            writeln!(
                f,
                "  reconstruction: {} frames ({} ok, {} degraded), stereo {:.1} ms, surface {:.1} ms",
                r.frames,
                r.ok,
                r.degraded,
                r.stereo_us_mean / 1e3,
                r.recon_us_mean / 1e3
            )?;
            if let Some(e) = &r.recon_error_mm {
                writeln!(
                    f,
                    "    against dense truth ({} frames, {} px): mean {:.2} mm, rmse {:.2} mm, max {:.1} mm",
                    r.with_truth, e.pixels, e.mean, e.rmse, e.max
                )?;
            }
            let last_refined = self.frames.iter().rev().find_map(|f| f.recon.filter(|r| r.refined_steps > 0));
            if let Some(l) = last_refined {
                write!(f, "    step geometry refined on {} of them", r.refined)?;
                if let Some([hz, vt]) = l.refined_first_edge_mm {
                    write!(f, " (frame {}: first nosing {hz:.0} mm ahead, {vt:.0} mm below)", l.polar_seq)?;
                }
                writeln!(f)?;
            }
            if let Some(reason) = self.frames.iter().rev().find_map(|f| f.recon.and_then(|r| r.reason)) {
                writeln!(f, "    last degraded reason: {reason}")?;
            }
        }
        if let Some(e) = &h.last_error {
            writeln!(f, "  last error: {e}")?;
        }
        Ok(())
    }
}
