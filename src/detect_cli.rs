//! `stairsense detect` (boxes on a dump frame or an image), `stairsense
//! eval-detect` (verdict accuracy with Algorithm 1 on synthetic dumps) and
//! `stairsense bench detect` (fusion + letterbox + inference timing).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use stairsense::config::Config;
use stairsense::detect::eval::{evaluate_dump, FrameVerdicts, VerdictSummary};
use stairsense::detect::input::{dump_frame, png_gray, FramePlanes};
use stairsense::detect::{Detector, DetectorOptions, PostOptions, Runtime};
use stairsense::viz::Rgb;
use stairsense_drivers::dump::DumpReader;

/// Where the model, the runtime and the thresholds come from.
#[derive(clap::Args)]
pub struct ModelArgs {
    /// YOLO detect model (ultralytics ONNX export); default: the config's detector.model.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Fusion MLP (ONNX); fixed eq. 2 weights when absent.
    #[arg(long)]
    fusion_model: Option<PathBuf>,
    /// libonnxruntime.so (else the config's, else ORT_DYLIB_PATH, else the packaged copy).
    #[arg(long)]
    runtime: Option<PathBuf>,
    /// Take the [detector] settings from this daemon config.
    #[arg(long)]
    config: Option<PathBuf>,
    #[arg(long)]
    score_threshold: Option<f32>,
    #[arg(long)]
    iou_threshold: Option<f32>,
    /// ONNX Runtime intra-op threads.
    #[arg(long, default_value_t = 1)]
    threads: usize,
}

#[derive(clap::Args)]
pub struct DetectArgs {
    #[command(flatten)]
    model: ModelArgs,
    /// A dump (.mcap: its pol_left frame --frame) or a PNG (used as the grey detector image).
    input: PathBuf,
    #[arg(long, default_value_t = 0)]
    frame: u64,
    #[arg(long)]
    json: bool,
    /// Write the fused, letterboxed input with the boxes as a PNG.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write the input tensor and the raw output tensor as DIR/input.npy and DIR/output.npy.
    #[arg(long)]
    raw_out: Option<PathBuf>,
}

#[derive(clap::Args)]
pub struct EvalArgs {
    #[command(flatten)]
    model: ModelArgs,
    /// Synthetic dumps with truth (at least two pol frames each).
    #[arg(required = true)]
    dumps: Vec<PathBuf>,
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
pub struct BenchArgs {
    #[command(flatten)]
    model: ModelArgs,
    /// A dump whose first pol frame is the input (default: a synthetic gradient).
    input: Option<PathBuf>,
    #[arg(long, default_value_t = 50)]
    iterations: usize,
    #[arg(long)]
    json: bool,
}

struct Loaded {
    det: Detector,
    up: u32,
    down: u32,
}

fn load(a: &ModelArgs) -> Result<Loaded> {
    let cfg = match &a.config {
        Some(p) => Config::load(p)?.detector,
        None => Default::default(),
    };
    let model =
        a.model.clone().or(cfg.model.clone()).context("no model: give --model or a config with detector.model")?;
    let fusion = a.fusion_model.clone().or(cfg.fusion_model.clone());
    let rt = Runtime::from_config(a.runtime.as_deref().or(cfg.runtime_library.as_deref()))?;
    let post = PostOptions {
        score_threshold: a.score_threshold.unwrap_or(cfg.score_threshold),
        iou_threshold: a.iou_threshold.unwrap_or(cfg.iou_threshold),
        ..PostOptions::default()
    };
    for (name, v, lo_open, hi) in
        [("--score-threshold", post.score_threshold, 0.0, 1.0), ("--iou-threshold", post.iou_threshold, 0.0, 1.0)]
    {
        if !(v > lo_open && v <= hi) {
            bail!("{name} {v}: allowed > 0 and ≤ 1");
        }
    }
    let opts = DetectorOptions { post, threads: a.threads.max(1), ..DetectorOptions::default() };
    let det = Detector::load(rt, &model, fusion.as_deref(), opts)
        .with_context(|| format!("loading the detector {}", model.display()))?;
    let class = |n: &str| det.names().iter().position(|x| x == n).map(|i| i as u32);
    Ok(Loaded { up: class("upstairs").unwrap_or(u32::MAX), down: class("downstairs").unwrap_or(u32::MAX), det })
}

fn read_input(path: &Path, frame: u64) -> Result<(FramePlanes, Option<stairsense_drivers::dump::FrameTruth>)> {
    let is_png = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("png"));
    if is_png {
        return Ok((png_gray(path)?, None));
    }
    let reader = DumpReader::open(path)?;
    let f = dump_frame(&reader, frame)?;
    Ok((f.planes, f.truth))
}

/// A little-endian f32 .npy file of `shape`.
fn write_npy(path: &Path, shape: &[usize], data: &[f32]) -> Result<()> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let tuple = if dims.len() == 1 { format!("({},)", dims[0]) } else { format!("({})", dims.join(", ")) };
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {tuple}, }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).with_context(|| format!("{}", path.display()))?);
    f.write_all(b"\x93NUMPY\x01\x00")?;
    f.write_all(&(header.len() as u16).to_le_bytes())?;
    f.write_all(header.as_bytes())?;
    for v in data {
        f.write_all(&v.to_le_bytes())?;
    }
    f.flush()?;
    Ok(())
}

pub fn detect_cmd(a: DetectArgs) -> Result<()> {
    let mut l = load(&a.model)?;
    let (planes, truth) = read_input(&a.input, a.frame)?;
    let dets =
        l.det.detect(&planes.as_input()).with_context(|| format!("detecting in {}", a.input.display()))?.to_vec();
    let (iw, ih) = l.det.input_size();
    if let Some(dir) = &a.raw_out {
        std::fs::create_dir_all(dir).with_context(|| format!("--raw-out {}", dir.display()))?;
        write_npy(&dir.join("input.npy"), &[1, 3, ih, iw], l.det.input_tensor())?;
        let shape = match l.det.layout() {
            stairsense::detect::OutputLayout::Raw { classes, anchors } => vec![1, 4 + classes, anchors],
            stairsense::detect::OutputLayout::Nms { rows } => vec![1, rows, 6],
        };
        write_npy(&dir.join("output.npy"), &shape, l.det.raw_output())?;
    }
    if let Some(out) = &a.out {
        let gray: Vec<u8> = l.det.fused().iter().map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8).collect();
        let mut img = Rgb::from_gray(iw, ih, &gray);
        let (w, h) = planes.as_input().size();
        let lb = stairsense::detect::Letterbox::new(w, h, iw, ih);
        let (sx, sy) = (lb.content_w as f64 / w as f64, lb.content_h as f64 / h as f64);
        let to_in = |b: [f32; 4]| {
            [
                b[0] as f64 * sx + lb.pad_x as f64,
                b[1] as f64 * sy + lb.pad_y as f64,
                b[2] as f64 * sx + lb.pad_x as f64,
                b[3] as f64 * sy + lb.pad_y as f64,
            ]
        };
        for d in &dets {
            let c = if d.class == l.up {
                [0, 220, 0]
            } else if d.class == l.down {
                [255, 140, 0]
            } else {
                [80, 160, 255]
            };
            img.rect(to_in(d.bbox_px), c, 2);
        }
        img.write_png(out).with_context(|| format!("--out {}", out.display()))?;
    }
    let weights = l.det.weights();
    let fusion = if l.det.has_fusion_model() { "mlp" } else { "fixed" };
    if a.json {
        let j = serde_json::json!({
            "model": l.det.model_path().display().to_string(),
            "input_size": [iw, ih],
            "layout": l.det.layout(),
            "names": l.det.names(),
            "fusion": fusion,
            "weights": weights,
            "detections": dets.iter().map(|d| serde_json::json!({
                "class": d.class, "name": l.det.class_name(d.class), "score": d.score, "bbox_px": d.bbox_px,
            })).collect::<Vec<_>>(),
            "times_ms": l.det.times(),
            // Truth boxes are in full-sensor pixels; the products are half that.
            "truth": truth.map(|t| serde_json::json!({
                "label": t.label.name(),
                "bbox_px": t.bbox_px.map(|b| [(b[0] + 0.5) / 2.0, (b[1] + 0.5) / 2.0, (b[2] + 0.5) / 2.0, (b[3] + 0.5) / 2.0]),
            })),
        });
        println!("{}", serde_json::to_string_pretty(&j)?);
    } else {
        println!(
            "{}: {}x{} input, classes {:?}, fusion {fusion} (DoP {:.3}, I {:.3}), {:.1} ms",
            l.det.model_path().display(),
            iw,
            ih,
            l.det.names(),
            weights.dop,
            weights.intensity,
            l.det.times().total_ms()
        );
        if dets.is_empty() {
            println!("no detections");
        }
        for d in &dets {
            let b = d.bbox_px;
            println!(
                "{:<12} {:.3}  [{:.0}, {:.0}, {:.0}, {:.0}] px",
                l.det.class_name(d.class),
                d.score,
                b[0],
                b[1],
                b[2],
                b[3]
            );
        }
    }
    Ok(())
}

pub fn eval_cmd(a: EvalArgs) -> Result<()> {
    let mut l = load(&a.model)?;
    if l.up == u32::MAX || l.down == u32::MAX {
        bail!("the model's classes {:?} lack `upstairs` or `downstairs`", l.det.names());
    }
    let mut all: Vec<FrameVerdicts> = Vec::new();
    for d in &a.dumps {
        all.extend(evaluate_dump(&mut l.det, d, l.up, l.down).with_context(|| format!("evaluating {}", d.display()))?);
    }
    let mut s = VerdictSummary::default();
    let mut v = VerdictSummary::default();
    all.iter().for_each(|f| s.add(f, false));
    all.iter().for_each(|f| v.add(f, true));
    let acc = |n| VerdictSummary::accuracy(n, s.frames);
    let accuracies = |x: &VerdictSummary| {
        serde_json::json!({
            "detector": VerdictSummary::accuracy(x.detector_correct, x.frames),
            "depth": VerdictSummary::accuracy(x.depth_correct, x.frames),
            "combined": VerdictSummary::accuracy(x.combined_correct, x.frames),
        })
    };
    if a.json {
        let j = serde_json::json!({
            "summary": s,
            "accuracy": accuracies(&s),
            "summary_in_view": v,
            "accuracy_in_view": accuracies(&v),
            "frames": all,
        });
        println!("{}", serde_json::to_string_pretty(&j)?);
    } else {
        println!(
            "{} frames from {} dumps: detector {:.1} %, depth {:.1} %, combined (Algorithm 1) {:.1} % \
             (against what is in view: {:.1} / {:.1} / {:.1} %)",
            s.frames,
            a.dumps.len(),
            100.0 * acc(s.detector_correct),
            100.0 * acc(s.depth_correct),
            100.0 * acc(s.combined_correct),
            100.0 * VerdictSummary::accuracy(v.detector_correct, v.frames),
            100.0 * VerdictSummary::accuracy(v.depth_correct, v.frames),
            100.0 * VerdictSummary::accuracy(v.combined_correct, v.frames)
        );
    }
    Ok(())
}

pub fn bench_cmd(a: BenchArgs) -> Result<()> {
    let mut l = load(&a.model)?;
    let planes = match &a.input {
        Some(p) => read_input(p, 0)?.0,
        None => {
            let (w, h) = (1224, 1024);
            FramePlanes::Polar {
                width: w,
                height: h,
                intensity: (0..w * h).map(|i| ((i % w) as f32 / w as f32) * 200.0).collect(),
                dop: (0..w * h).map(|i| ((i / w) as f32 / h as f32) * 0.2).collect(),
                max_code: 255.0,
            }
        }
    };
    let input = planes.as_input();
    for _ in 0..3 {
        l.det.detect(&input)?;
    }
    let mut totals = Vec::with_capacity(a.iterations);
    let mut parts = Vec::with_capacity(a.iterations);
    for _ in 0..a.iterations.max(1) {
        let t = Instant::now();
        l.det.detect(&input)?;
        totals.push(t.elapsed().as_secs_f64() * 1e3);
        parts.push(l.det.times());
    }
    totals.sort_by(f64::total_cmp);
    let median = totals[totals.len() / 2];
    let med = |f: fn(&stairsense::detect::DetectTimes) -> f64| {
        let mut v: Vec<f64> = parts.iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (iw, ih) = l.det.input_size();
    let j = serde_json::json!({
        "model": l.det.model_path().display().to_string(),
        "input": [iw, ih],
        "threads": a.model.threads,
        "fusion": if l.det.has_fusion_model() { "mlp" } else { "fixed" },
        "iterations": totals.len(),
        "median_ms": median,
        "min_ms": totals[0],
        "median_parts_ms": {
            "preprocess": med(|t| t.preprocess_ms), "fusion": med(|t| t.fusion_ms),
            "inference": med(|t| t.inference_ms), "postprocess": med(|t| t.postprocess_ms),
        },
    });
    if a.json {
        println!("{}", serde_json::to_string_pretty(&j)?);
    } else {
        println!(
            "detect {}x{} on {} thread(s), fusion {}: median {:.2} ms, min {:.2} ms (preprocess {:.2}, fusion {:.2}, inference {:.2}, post {:.2})",
            iw,
            ih,
            a.model.threads,
            j["fusion"].as_str().unwrap_or("?"),
            median,
            totals[0],
            med(|t| t.preprocess_ms),
            med(|t| t.fusion_ms),
            med(|t| t.inference_ms),
            med(|t| t.postprocess_ms)
        );
    }
    Ok(())
}
