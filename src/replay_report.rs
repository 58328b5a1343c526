//! What `stairsense replay` finds in a dump: every frame through the source
//! trait and the polarization core, with per-stream health. Bad frames are
//! counted and reported, never fatal. (The daemon issue turns this into the
//! staged pipeline; the stair stages add their verdicts.)

use std::collections::BTreeMap;
use std::fmt;
use std::time::{Duration, Instant};

use serde::Serialize;
use stairsense_drivers::monitor::StreamMonitor;
use stairsense_drivers::{FrameSource, SourceError, StreamId};

use crate::polar::{Method, PolarConfig, PolarPipeline, RawView, MASK_DARK, MASK_SATURATED};

/// Per-stream results.
#[derive(Debug, Clone, Default, Serialize)]
pub struct StreamFindings {
    pub frames: u64,
    pub bad_frames: u64,
    pub monitor: StreamMonitor,
    /// Polarization: mean DoP over valid pixels, per frame.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub mean_dop: Vec<f32>,
    /// Polarization: fraction of valid (neither dark nor saturated) pixels.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub valid_fraction: Vec<f32>,
    /// TOF depth: median of valid depths, mm, per frame.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub median_depth_mm: Vec<u16>,
    /// TOF depth: fraction of pixels with a return.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub return_fraction: Vec<f32>,
    pub process_ms_max: f64,
}

/// The replay summary.
#[derive(Debug, Clone, Serialize)]
pub struct ReplayReport {
    pub source: String,
    pub streams: BTreeMap<StreamId, StreamFindings>,
    /// Distinct errors met, with counts (transient source errors, bad frames).
    pub errors: BTreeMap<String, u64>,
    pub first_error: Option<String>,
    pub wall_s: f64,
}

/// Replays `source` to its end (or `max_frames`), processing every frame.
pub fn run(source: &mut dyn FrameSource, max_frames: Option<u64>) -> Result<ReplayReport, SourceError> {
    source.start()?;
    let t0 = Instant::now();
    let mut streams: BTreeMap<StreamId, StreamFindings> = BTreeMap::new();
    let mut errors: BTreeMap<String, u64> = BTreeMap::new();
    let mut first_error = None;
    let mut pipes: BTreeMap<(StreamId, usize, usize), PolarPipeline> = BTreeMap::new();
    let mut scratch: Vec<u16> = Vec::new();
    let mut delivered = 0u64;
    let mut note = |kind: String, msg: String, first: &mut Option<String>| {
        *errors.entry(kind).or_default() += 1;
        first.get_or_insert(msg);
    };
    loop {
        if max_frames.is_some_and(|m| delivered >= m) {
            break;
        }
        let frame = match source.next_frame(Duration::from_secs(3)) {
            Ok(f) => f,
            Err(SourceError::EndOfStream { .. }) => break,
            Err(e) if e.is_transient() => {
                let kind = match &e {
                    SourceError::Timeout { .. } => "timeout",
                    SourceError::Disconnected { .. } => "disconnected",
                    _ => "pool exhausted",
                };
                note(kind.into(), e.to_string(), &mut first_error);
                continue;
            }
            Err(e) => return Err(e),
        };
        delivered += 1;
        let meta = frame.meta;
        let s = streams.entry(meta.stream).or_default();
        s.frames += 1;
        s.monitor.observe(&meta);
        if let Err(e) = frame.check() {
            s.bad_frames += 1;
            note("bad frame".into(), e.to_string(), &mut first_error);
            continue;
        }
        let tp = Instant::now();
        match meta.stream {
            StreamId::PolLeft | StreamId::PolRight => {
                let raw = match RawView::from_frame(&meta, frame.data()) {
                    Ok(r) => r,
                    Err(e) => {
                        s.bad_frames += 1;
                        note("bad frame".into(), format!("{} frame {}: {e}", meta.stream, meta.seq), &mut first_error);
                        continue;
                    }
                };
                let key = (meta.stream, raw.width(), raw.height());
                if !pipes.contains_key(&key) {
                    let mut cfg = PolarConfig::all(raw.width(), raw.height(), 1);
                    cfg.bilinear = false;
                    cfg.newton = false;
                    cfg.keep_angles = false;
                    match PolarPipeline::new(cfg) {
                        Ok(p) => {
                            pipes.insert(key, p);
                        }
                        Err(e) => {
                            note("polar".into(), e.to_string(), &mut first_error);
                            continue;
                        }
                    }
                }
                let Some(pipe) = pipes.get_mut(&key) else { continue };
                match pipe.process(&raw, Method::Superpixel) {
                    Ok(p) => {
                        let (mut sum, mut n) = (0.0f64, 0usize);
                        for (d, m) in p.dop.iter().zip(&p.mask) {
                            if m & (MASK_DARK | MASK_SATURATED) == 0 {
                                sum += *d as f64;
                                n += 1;
                            }
                        }
                        s.mean_dop.push(if n > 0 { (sum / n as f64) as f32 } else { 0.0 });
                        s.valid_fraction.push(n as f32 / p.dop.len().max(1) as f32);
                    }
                    Err(e) => {
                        s.bad_frames += 1;
                        note("polar".into(), e.to_string(), &mut first_error);
                    }
                }
            }
            StreamId::TofDepth => {
                scratch.clear();
                scratch.extend(frame.data().chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]])).filter(|d| *d > 0));
                let total = (meta.width as usize * meta.height as usize).max(1);
                s.return_fraction.push(scratch.len() as f32 / total as f32);
                let median = if scratch.is_empty() {
                    0
                } else {
                    let mid = scratch.len() / 2;
                    *scratch.select_nth_unstable(mid).1
                };
                s.median_depth_mm.push(median);
            }
            StreamId::TofIr => {}
        }
        s.process_ms_max = s.process_ms_max.max(tp.elapsed().as_secs_f64() * 1e3);
    }
    source.stop()?;
    Ok(ReplayReport { source: source.name().to_string(), streams, errors, first_error, wall_s: t0.elapsed().as_secs_f64() })
}

fn mean<T: Copy + Into<f64>>(v: &[T]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().map(|x| (*x).into()).sum::<f64>() / v.len() as f64)
}

impl fmt::Display for ReplayReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "replayed {} in {:.2} s", self.source, self.wall_s)?;
        for (id, s) in &self.streams {
            write!(f, "  {:<10} {:>4} frames, {} bad, {} missing, {} timestamp anomalies", id.name(), s.frames, s.bad_frames, s.monitor.missing, s.monitor.ts_jumps + s.monitor.ts_reversals)?;
            if let Some(fps) = s.monitor.fps() {
                write!(f, ", {fps:.1} fps")?;
            }
            writeln!(f)?;
            if let (Some(d), Some(v)) = (mean(&s.mean_dop), mean(&s.valid_fraction)) {
                writeln!(f, "             mean DoP {:.4} over valid pixels ({:.1} % valid), max {:.1} ms per frame", d, v * 100.0, s.process_ms_max)?;
            }
            if let (Some(d), Some(r)) = (mean(&s.median_depth_mm), mean(&s.return_fraction)) {
                writeln!(f, "             median depth {:.0} mm, returns on {:.1} % of pixels", d, r * 100.0)?;
            }
        }
        if self.errors.is_empty() {
            writeln!(f, "  no errors")?;
        } else {
            for (k, n) in &self.errors {
                writeln!(f, "  {n} × {k}")?;
            }
            if let Some(e) = &self.first_error {
                writeln!(f, "  first: {e}")?;
            }
        }
        Ok(())
    }
}
