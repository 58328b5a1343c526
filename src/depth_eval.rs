//! Judging the depth stage against a synthetic dump's truth: the verdict of
//! every TOF frame (raw, eq. 3 and stable), and the stair model's risers,
//! treads, edge distances and yaw against the true flight seen from the TOF
//! frame's own pose. Used by the accuracy tests and `stairsense bench depth`.

use std::collections::HashMap;
use std::path::Path;

use stairsense_drivers::dump::{DumpError, DumpReader, DumpRecord, SceneLabel, StairTruth};
use stairsense_drivers::{StreamId, Transform};

use crate::depth::{DepthAnalyzer, DepthOptions, StairModel, Verdict};

/// Why a dump could not be judged.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Dump(#[from] DumpError),
    #[error("{0}: the dump has no rig")]
    NoRig(String),
    #[error("{0}: the dump has no scene truth (not a synthetic dump)")]
    NoTruth(String),
    #[error("{path}: TOF frame {seq}: {detail}")]
    Frame { path: String, seq: u64, detail: String },
}

/// One step's errors, estimate minus truth.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct StepError {
    /// The truth step's index (nearest first at frame 0).
    pub truth_index: usize,
    /// The model step's index.
    pub model_index: usize,
    /// The true horizontal distance of its nosing from the camera.
    pub truth_horizontal_mm: f64,
    /// None when the model's riser is unknown (a deep drop).
    pub riser_mm: Option<f64>,
    /// None when the model gives no tread for this step or the truth has none.
    pub tread_mm: Option<f64>,
    pub horizontal_mm: f64,
    pub vertical_mm: f64,
}

/// One TOF frame.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FrameEval {
    pub seq: u64,
    pub label: SceneLabel,
    pub verdict: Verdict,
    pub eq3: Verdict,
    /// None while the filter has not settled (published as unknown).
    pub stable: Option<Verdict>,
    pub held: bool,
    pub reason: &'static str,
    /// Steps matched to truth, nearest first.
    pub steps: Vec<StepError>,
    /// Yaw, estimate minus truth, degrees.
    pub yaw_deg: Option<f64>,
    /// Model steps that matched no true step.
    pub unmatched_steps: usize,
    pub analyse_ms: f64,
    pub timings: crate::depth::DepthTimings,
    /// Level heights (lowest first), the floor among them, and the model.
    pub levels_mm: Vec<f32>,
    pub floor: Option<usize>,
    pub model: Option<StairModel>,
}

/// What the true flight looks like from one camera pose.
#[derive(Debug, Clone, Copy)]
struct TrueEdge {
    horizontal_mm: f64,
    vertical_mm: f64,
    riser_mm: f64,
    tread_mm: Option<f64>,
}

/// The true edges in the horizontal frame of `pol_from_world` (true up; the
/// camera axis flattened as forward): the model's own conventions.
fn true_edges(stairs: &StairTruth, label: SceneLabel, pol_from_world: &Transform) -> (Vec<TrueEdge>, f64) {
    let up = pol_from_world.rotate([0.0, 0.0, 1.0]);
    let z = [0.0, 0.0, 1.0];
    let k = dot(z, up);
    let fwd = unit([z[0] - k * up[0], z[1] - k * up[1], z[2] - k * up[2]]);
    let mut right = cross(up, fwd);
    if right[0] < 0.0 {
        right = [-right[0], -right[1], -right[2]];
    }
    let n = stairs.steps.len();
    let mut yaw = 0.0;
    let edges = stairs
        .steps
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let a = pol_from_world.apply(s.edge_world_mm[0]);
            let b = pol_from_world.apply(s.edge_world_mm[1]);
            let (xa, ya) = (dot(a, right), dot(a, fwd));
            let (xb, yb) = (dot(b, right), dot(b, fwd));
            let slope = (yb - ya) / (xb - xa);
            yaw = slope.atan().to_degrees();
            let c = ya - slope * xa;
            let h = 0.5 * (dot(a, up) + dot(b, up));
            // Upstairs: the top step's tread is the landing; downstairs: the first's.
            let tread = match label {
                SceneLabel::Upstairs if i + 1 < n => Some(s.tread_mm),
                SceneLabel::Downstairs if i > 0 => Some(s.tread_mm),
                _ => None,
            };
            TrueEdge {
                horizontal_mm: c / (1.0 + slope * slope).sqrt(),
                vertical_mm: -h,
                riser_mm: s.riser_mm,
                tread_mm: tread,
            }
        })
        .collect();
    (edges, yaw)
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn unit(a: [f64; 3]) -> [f64; 3] {
    let n = dot(a, a).sqrt().max(1e-12);
    [a[0] / n, a[1] / n, a[2] / n]
}

/// Model steps matched to the nearest true nosing (within 150 mm
/// horizontally and 60 mm vertically).
fn match_steps(model: &StairModel, truth: &[TrueEdge]) -> (Vec<StepError>, usize) {
    let mut out = Vec::new();
    let mut unmatched = 0;
    for (model_index, s) in model.steps.iter().enumerate().filter(|(_, s)| s.edge_seen) {
        let best = truth
            .iter()
            .enumerate()
            .filter(|(_, t)| (t.vertical_mm - s.vertical_mm as f64).abs() < 60.0)
            .min_by(|a, b| {
                let da = (a.1.horizontal_mm - s.horizontal_mm as f64).abs();
                let db = (b.1.horizontal_mm - s.horizontal_mm as f64).abs();
                da.total_cmp(&db)
            })
            .filter(|(_, t)| (t.horizontal_mm - s.horizontal_mm as f64).abs() < 150.0);
        let Some((i, t)) = best else {
            unmatched += 1;
            continue;
        };
        out.push(StepError {
            truth_index: i,
            model_index,
            truth_horizontal_mm: t.horizontal_mm,
            riser_mm: (s.riser_mm > 0.0).then_some(s.riser_mm as f64 - t.riser_mm),
            tread_mm: match (s.tread_mm > 0.0, t.tread_mm) {
                (true, Some(tt)) => Some(s.tread_mm as f64 - tt),
                _ => None,
            },
            horizontal_mm: s.horizontal_mm as f64 - t.horizontal_mm,
            vertical_mm: s.vertical_mm as f64 - t.vertical_mm,
        });
    }
    (out, unmatched)
}

/// A model's steps matched to the true flight seen from `pol_from_world`
/// (and the model's steps that matched none).
pub fn steps_against_truth(
    model: &StairModel,
    stairs: &StairTruth,
    label: SceneLabel,
    pol_from_world: &Transform,
) -> (Vec<StepError>, usize) {
    let (edges, _) = true_edges(stairs, label, pol_from_world);
    match_steps(model, &edges)
}

/// Runs the depth stage over every TOF frame of a synthetic dump.
pub fn evaluate_dump(path: &Path, opts: DepthOptions) -> Result<Vec<FrameEval>, EvalError> {
    let name = path.display().to_string();
    let reader = DumpReader::open(path)?;
    let rig = reader.info().rig.clone().ok_or_else(|| EvalError::NoRig(name.clone()))?;
    let scene = reader.info().scene.clone().ok_or_else(|| EvalError::NoTruth(name.clone()))?;
    let mut poses: HashMap<u64, Transform> = HashMap::new();
    for t in reader.truths()? {
        for p in t.tof_poses {
            poses.insert(p.frame, p.world_from_tof);
        }
    }
    let tof_from_pol = rig.pol_from_tof.inverse();
    let mut analyzer = DepthAnalyzer::new(&rig.tof, &rig.pol_from_tof, opts);
    let mut depth = Vec::new();
    let mut out = Vec::new();
    let mut cur = reader.cursor();
    while let Some(rec) = cur.next() {
        let DumpRecord::Frame { meta, data } = rec? else { continue };
        if meta.stream != StreamId::TofDepth {
            continue;
        }
        let seq = meta.seq;
        let frame_err = |detail: String| EvalError::Frame { path: name.clone(), seq, detail };
        let world_from_tof = poses.get(&seq).ok_or_else(|| frame_err("no truth pose".into()))?;
        depth.clear();
        depth.extend(data.chunks_exact(2).map(|b| u16::from_le_bytes([b[0], b[1]])));
        let t0 = std::time::Instant::now();
        let r = analyzer.analyse(&depth).map_err(|e| frame_err(e.to_string()))?;
        let analyse_ms = t0.elapsed().as_secs_f64() * 1e3;
        let st = r.stable;
        let pol_from_world = world_from_tof.compose(&tof_from_pol).inverse();
        let (steps, yaw_deg, unmatched) = match (&r.model, &scene.stairs) {
            (Some(m), Some(stairs)) => {
                let (edges, yaw) = true_edges(stairs, scene.label, &pol_from_world);
                let (s, u) = match_steps(m, &edges);
                (s, Some(m.yaw_deg as f64 - yaw), u)
            }
            (Some(m), None) => (Vec::new(), None, m.steps.len()),
            _ => (Vec::new(), None, 0),
        };
        out.push(FrameEval {
            seq,
            label: scene.label,
            verdict: r.verdict,
            eq3: r.eq3,
            stable: st,
            held: r.held,
            reason: r.reason.name(),
            steps,
            yaw_deg,
            unmatched_steps: unmatched,
            analyse_ms,
            timings: r.timings,
            levels_mm: r.levels.iter().map(|l| l.height_mm).collect(),
            floor: r.floor,
            model: r.model.clone(),
        });
    }
    Ok(out)
}

/// Whether a verdict is right for a scene label.
pub fn correct(label: SceneLabel, v: Verdict) -> bool {
    matches!(
        (label, v),
        (SceneLabel::Upstairs, Verdict::Upstairs)
            | (SceneLabel::Downstairs, Verdict::Downstairs)
            | (SceneLabel::None, Verdict::None)
            | (SceneLabel::Target, _)
    )
}

/// Mean of |e| and its 95th percentile.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct ErrStats {
    pub n: usize,
    pub mean_abs: f64,
    /// Mean signed error: the bias.
    pub mean: f64,
    pub p95_abs: f64,
    pub max_abs: f64,
}

impl ErrStats {
    pub fn of(errs: &[f64]) -> ErrStats {
        if errs.is_empty() {
            return ErrStats::default();
        }
        let mut a: Vec<f64> = errs.iter().map(|e| e.abs()).collect();
        a.sort_by(f64::total_cmp);
        let n = a.len();
        let p95 = a[((0.95 * n as f64).ceil() as usize).clamp(1, n) - 1];
        ErrStats {
            n,
            mean_abs: a.iter().sum::<f64>() / n as f64,
            mean: errs.iter().sum::<f64>() / n as f64,
            p95_abs: p95,
            max_abs: a[n - 1],
        }
    }
}

/// Accuracy over many frames.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Summary {
    pub frames: usize,
    /// Fraction of frames with the right verdict: the level/edge rule, eq. 3, and after the stability filter.
    pub verdict_accuracy: f64,
    pub eq3_accuracy: f64,
    pub stable_accuracy: f64,
    /// Frames before the filter first settled (unknown, left out of `stable_accuracy`).
    pub unsettled_frames: usize,
    /// Frames whose stairs verdict was held with the stairs out of view.
    pub held_frames: usize,
    /// Frames of no-stairs scenes that gave a stairs verdict.
    pub false_stairs: usize,
    /// Steps with their nosing 0.8–2.5 m ahead.
    pub riser_mm: ErrStats,
    pub tread_mm: ErrStats,
    /// The nearest model step's nosing: horizontal distance error.
    pub first_edge_mm: ErrStats,
    pub yaw_deg: ErrStats,
    /// Model steps that matched no true nosing.
    pub unmatched_steps: usize,
    pub analyse_ms_mean: f64,
}

/// Step-size errors count for nosings this far ahead (the acceptance range).
pub const RANGE_MM: (f64, f64) = (800.0, 2500.0);

impl Summary {
    pub fn of<'a>(frames: impl IntoIterator<Item = &'a FrameEval>) -> Summary {
        let frames: Vec<&FrameEval> = frames.into_iter().collect();
        let judged: Vec<&&FrameEval> = frames.iter().filter(|f| f.label != SceneLabel::Target).collect();
        let n = judged.len().max(1) as f64;
        let acc =
            |pick: fn(&FrameEval) -> Verdict| judged.iter().filter(|f| correct(f.label, pick(f))).count() as f64 / n;
        let settled: Vec<&&&FrameEval> = judged.iter().filter(|f| f.stable.is_some()).collect();
        let stable_ok = settled.iter().filter(|f| f.stable.is_some_and(|v| correct(f.label, v))).count();
        let in_range = |s: &&StepError| s.truth_horizontal_mm >= RANGE_MM.0 && s.truth_horizontal_mm <= RANGE_MM.1;
        let risers: Vec<f64> =
            frames.iter().flat_map(|f| f.steps.iter().filter(in_range).filter_map(|s| s.riser_mm)).collect();
        let treads: Vec<f64> =
            frames.iter().flat_map(|f| f.steps.iter().filter(in_range).filter_map(|s| s.tread_mm)).collect();
        let first: Vec<f64> =
            frames.iter().filter_map(|f| f.steps.first().filter(in_range).map(|s| s.horizontal_mm)).collect();
        let yaw: Vec<f64> = frames.iter().filter_map(|f| f.yaw_deg).collect();
        Summary {
            frames: frames.len(),
            verdict_accuracy: acc(|f| f.verdict),
            eq3_accuracy: acc(|f| f.eq3),
            stable_accuracy: stable_ok as f64 / settled.len().max(1) as f64,
            unsettled_frames: judged.len() - settled.len(),
            held_frames: judged.iter().filter(|f| f.held).count(),
            false_stairs: judged.iter().filter(|f| f.label == SceneLabel::None && f.verdict != Verdict::None).count(),
            riser_mm: ErrStats::of(&risers),
            tread_mm: ErrStats::of(&treads),
            first_edge_mm: ErrStats::of(&first),
            yaw_deg: ErrStats::of(&yaw),
            unmatched_steps: frames.iter().map(|f| f.unmatched_steps).sum(),
            analyse_ms_mean: frames.iter().map(|f| f.analyse_ms).sum::<f64>() / frames.len().max(1) as f64,
        }
    }
}
