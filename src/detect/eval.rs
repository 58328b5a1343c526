//! Verdict accuracy on synthetic dumps with truth: the detector alone, the
//! depth stage alone, and both through the paper's Algorithm 1 (front frame
//! F = the previous pol frame's detector verdict, back frame B = this one's,
//! P = the depth verdict of the TOF frame nearest in time). The first pol
//! frame of a dump has no front frame and is not scored.

use std::path::{Path, PathBuf};

use stairsense_drivers::dump::{DumpReader, DumpRecord, SceneLabel};
use stairsense_drivers::StreamId;

use super::detector::Detector;
use super::fusion::PlaneInput;
use super::input::InputError;
use super::DetectError;
use crate::depth::{fuse_algorithm1, DepthAnalyzer, DepthOptions, Verdict};
use crate::polar::{self, Method, PolarConfig, PolarPipeline, RawView};

/// Why an evaluation failed.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Input(#[from] InputError),
    #[error(transparent)]
    Detect(#[from] DetectError),
    #[error("{path}: {detail}")]
    Dump { path: PathBuf, detail: String },
}

/// One scored frame.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FrameVerdicts {
    pub dump: String,
    pub frame: u64,
    /// The scene's label (what lies ahead).
    pub truth: Verdict,
    /// The label when a stair surface is in view (truth `bbox_px`), else none.
    pub truth_in_view: Verdict,
    pub detector: Verdict,
    pub depth: Verdict,
    pub combined: Verdict,
}

/// Totals over scored frames.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct VerdictSummary {
    pub frames: usize,
    pub detector_correct: usize,
    pub depth_correct: usize,
    pub combined_correct: usize,
}

impl VerdictSummary {
    /// Counts `f` against the scene label, or (`in_view`) against what is in view.
    pub fn add(&mut self, f: &FrameVerdicts, in_view: bool) {
        let t = if in_view { f.truth_in_view } else { f.truth };
        self.frames += 1;
        self.detector_correct += (f.detector == t) as usize;
        self.depth_correct += (f.depth == t) as usize;
        self.combined_correct += (f.combined == t) as usize;
    }
    pub fn accuracy(n: usize, of: usize) -> f64 {
        if of == 0 {
            0.0
        } else {
            n as f64 / of as f64
        }
    }
}

fn truth_verdict(l: SceneLabel) -> Verdict {
    match l {
        SceneLabel::Upstairs => Verdict::Upstairs,
        SceneLabel::Downstairs => Verdict::Downstairs,
        SceneLabel::None | SceneLabel::Target => Verdict::None,
    }
}

/// The detector's verdict: the best box of class `up` or `down`.
pub fn detector_verdict(
    det: &mut Detector,
    planes: &PlaneInput<'_>,
    up: u32,
    down: u32,
) -> Result<Verdict, DetectError> {
    let dets = det.detect(planes)?;
    Ok(match dets.iter().find(|d| d.class == up || d.class == down) {
        Some(d) if d.class == up => Verdict::Upstairs,
        Some(_) => Verdict::Downstairs,
        None => Verdict::None,
    })
}

/// Scores every pol frame after the first of one dump.
pub fn evaluate_dump(det: &mut Detector, path: &Path, up: u32, down: u32) -> Result<Vec<FrameVerdicts>, EvalError> {
    let reader = DumpReader::open(path).map_err(InputError::from)?;
    let dump_err = |detail: &str| EvalError::Dump { path: path.to_path_buf(), detail: detail.into() };
    let rig = reader.info().rig.clone().ok_or_else(|| dump_err("no rig in the dump"))?;
    let mut depth = DepthAnalyzer::new(&rig.tof, &rig.pol_from_tof, DepthOptions::default());
    // Pass 1: TOF verdicts by capture time; pass 2: pol frames in order.
    let mut tof: Vec<(u64, Verdict)> = Vec::new();
    let mut truths = std::collections::BTreeMap::new();
    let mut cur = reader.cursor();
    while let Some(rec) = cur.next() {
        match rec.map_err(InputError::from)? {
            DumpRecord::Frame { meta, data } if meta.stream == StreamId::TofDepth => {
                let d: Vec<u16> = data.chunks_exact(2).map(|b| u16::from_le_bytes([b[0], b[1]])).collect();
                let v = depth.analyse(&d).map(|r| r.verdict).unwrap_or(Verdict::None);
                tof.push((meta.host_rx_ns, v));
            }
            DumpRecord::Truth(t) => {
                truths.insert(t.frame, (t.label, t.bbox_px.is_some()));
            }
            _ => {}
        }
    }
    let mut out = Vec::new();
    let mut front: Option<Verdict> = None;
    let mut pipe: Option<PolarPipeline> = None;
    let mut cur = reader.cursor();
    let name = path.file_name().map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    while let Some(rec) = cur.next() {
        let DumpRecord::Frame { meta, data } = rec.map_err(InputError::from)? else { continue };
        if meta.stream != StreamId::PolLeft {
            continue;
        }
        let raw = RawView::from_frame(&meta, data).map_err(InputError::from)?;
        if pipe.is_none() {
            let mut cfg = PolarConfig::all(raw.width(), raw.height(), 1);
            (cfg.bilinear, cfg.newton, cfg.keep_angles) = (false, false, false);
            pipe = Some(PolarPipeline::new(cfg).map_err(InputError::from)?);
        }
        let Some(p) = pipe.as_mut() else { continue };
        let prod = p.process(&raw, Method::Superpixel).map_err(InputError::from)?;
        let planes = PlaneInput::Polar {
            width: prod.width,
            height: prod.height,
            intensity: &prod.intensity,
            dop: &prod.dop,
            max_code: polar::raw::max_code(meta.pixel_format) as f32,
        };
        let back = detector_verdict(det, &planes, up, down)?;
        let p_verdict = tof.iter().min_by_key(|(t, _)| t.abs_diff(meta.host_rx_ns)).map_or(Verdict::None, |(_, v)| *v);
        if let (Some(f), Some(&(label, in_view))) = (front, truths.get(&meta.seq)) {
            let truth = truth_verdict(label);
            out.push(FrameVerdicts {
                dump: name.clone(),
                frame: meta.seq,
                truth,
                truth_in_view: if in_view { truth } else { Verdict::None },
                detector: back,
                depth: p_verdict,
                combined: fuse_algorithm1(f, back, p_verdict),
            });
        }
        front = Some(back);
    }
    Ok(out)
}
