//! The YOLO detector on ONNX Runtime: checks the model at load (one float
//! input [1, 3, H, W], one output in a known layout, `names` metadata), then
//! per frame fuses, letterboxes, runs and post-processes into reused buffers.
//!
//! Any ultralytics YOLO11 detect export is accepted: any input size (a
//! dynamic one takes `DetectorOptions::dynamic_imgsz`), any number of
//! classes, and `nms=True` exports. The layout is decided from a warm-up run
//! on the real output shape, so a dynamic output dimension is no problem.

use std::path::{Path, PathBuf};
use std::time::Instant;

use ort::session::Session;
use ort::value::{TensorRef, ValueType};

use super::fusion::{FusionModel, FusionWeights, PlaneInput, Preprocessor};
use super::metadata::{parse_imgsz, parse_names};
use super::postprocess::{postprocess, Detection, OutputLayout, PostOptions};
use super::runtime::Runtime;
use super::DetectError;

/// How the detector runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectorOptions {
    pub post: PostOptions,
    /// Intra-op threads of the session.
    pub threads: usize,
    /// Input side for a model whose input size is dynamic.
    pub dynamic_imgsz: usize,
}

impl Default for DetectorOptions {
    fn default() -> Self {
        DetectorOptions { post: PostOptions::default(), threads: 1, dynamic_imgsz: 640 }
    }
}

/// Time spent per part of the last frame, ms.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct DetectTimes {
    pub preprocess_ms: f64,
    pub fusion_ms: f64,
    pub inference_ms: f64,
    pub postprocess_ms: f64,
}

impl DetectTimes {
    pub fn total_ms(&self) -> f64 {
        self.preprocess_ms + self.fusion_ms + self.inference_ms + self.postprocess_ms
    }
}

/// A loaded detector (and its optional fusion model).
pub struct Detector {
    session: Session,
    fusion: Option<FusionModel>,
    input_name: String,
    model_path: PathBuf,
    input_w: usize,
    input_h: usize,
    layout: OutputLayout,
    names: Vec<String>,
    opts: DetectorOptions,
    pre: Preprocessor,
    raw: Vec<f32>,
    scratch: Vec<Detection>,
    detections: Vec<Detection>,
    weights: FusionWeights,
    times: DetectTimes,
}

fn tensor_dims(t: &ValueType) -> Option<Vec<i64>> {
    match t {
        ValueType::Tensor { ty: ort::value::TensorElementType::Float32, shape, .. } => {
            Some(shape.iter().copied().collect())
        }
        _ => None,
    }
}

impl Detector {
    /// Loads `model` (and `fusion`, else fixed weights) on `rt`.
    pub fn load(
        rt: &Runtime,
        model: &Path,
        fusion: Option<&Path>,
        opts: DetectorOptions,
    ) -> Result<Detector, DetectError> {
        let session = rt.session(model, opts.threads)?;
        let not_yolo = |detail: String| DetectError::NotYolo { path: model.to_path_buf(), detail };
        let [input] = session.inputs() else {
            return Err(not_yolo(format!("{} inputs, expected one image input", session.inputs().len())));
        };
        if session.outputs().is_empty() {
            return Err(not_yolo("no outputs".into()));
        }
        let dims = tensor_dims(input.dtype())
            .ok_or_else(|| not_yolo(format!("input `{}` is not a float tensor", input.name())))?;
        let meta = session.metadata().map_err(|e| not_yolo(format!("cannot read metadata: {e}")))?;
        if let Some(task) = meta.custom("task") {
            if task != "detect" {
                return Err(not_yolo(format!("task is `{task}`, only `detect` models are supported")));
            }
        }
        let names_text = meta.custom("names").ok_or_else(|| not_yolo("no `names` metadata".into()))?;
        let names = parse_names(&names_text)
            .map_err(|e| DetectError::Names { path: model.to_path_buf(), detail: e.to_string() })?;
        let meta_imgsz = meta.custom("imgsz").as_deref().and_then(parse_imgsz);
        drop(meta);
        if dims.len() != 4 || !(dims[0] == 1 || dims[0] < 0) || dims[1] != 3 {
            return Err(not_yolo(format!("input shape {dims:?}, expected [1, 3, H, W]")));
        }
        let side = |d: i64, m: Option<usize>| if d > 0 { d as usize } else { m.unwrap_or(opts.dynamic_imgsz) };
        let input_h = side(dims[2], meta_imgsz.map(|s| s.0));
        let input_w = side(dims[3], meta_imgsz.map(|s| s.1));
        if input_h % 32 != 0 || input_w % 32 != 0 || input_h == 0 || input_w == 0 || input_h > 4096 || input_w > 4096 {
            return Err(not_yolo(format!("input size {input_w}x{input_h} is not a positive multiple of 32 (≤ 4096)")));
        }
        let input_name = input.name().to_string();
        let fusion = fusion.map(|f| FusionModel::load(rt, f)).transpose()?;
        let mut det = Detector {
            session,
            fusion,
            input_name,
            model_path: model.to_path_buf(),
            input_w,
            input_h,
            layout: OutputLayout::Nms { rows: 0 },
            names,
            opts,
            pre: Preprocessor::new(input_w, input_h, input_w, input_h),
            raw: Vec::new(),
            scratch: Vec::new(),
            detections: Vec::new(),
            weights: FusionWeights::FIXED,
            times: DetectTimes::default(),
        };
        det.layout = det.probe_layout()?;
        det.raw = vec![0.0; det.layout.len()];
        if let OutputLayout::Raw { anchors, .. } = det.layout {
            det.scratch.reserve(anchors);
        }
        det.detections.reserve(opts.post.max_detections);
        Ok(det)
    }

    /// Runs once on the padding-only input and decides the output layout from
    /// the real shape.
    fn probe_layout(&mut self) -> Result<OutputLayout, DetectError> {
        let path = self.model_path.clone();
        let not_yolo = |detail: String| DetectError::NotYolo { path: path.clone(), detail };
        let (dims, rank) = self.run_raw()?;
        let shape = &dims[..rank.min(3)];
        let (w, h) = (self.input_w, self.input_h);
        let anchors = (w / 8) * (h / 8) + (w / 16) * (h / 16) + (w / 32) * (h / 32);
        let nc = self.names.len();
        if rank != 3 {
            return Err(not_yolo(format!(
                "output shape of rank {rank}: expected [1, 4 + {nc}, {anchors}] (raw) or [1, K, 6] (nms=True)"
            )));
        }
        match *shape {
            [1, c, n] if n == anchors && c == 4 + nc => Ok(OutputLayout::Raw { classes: nc, anchors }),
            [1, c, n] if n == anchors && c > 4 => {
                Err(not_yolo(format!("output has {} class rows but `names` lists {nc} classes", c - 4)))
            }
            [1, k, 6] if k > 0 => Ok(OutputLayout::Nms { rows: k }),
            _ => Err(not_yolo(format!(
                "output shape {shape:?}: expected [1, 4 + {nc}, {anchors}] (raw) or [1, K, 6] (nms=True) for a \
                 {w}x{h} input"
            ))),
        }
    }

    /// Runs the session on the preprocessor's input; copies the first output
    /// into `raw` when its size matches. Returns the output's first three
    /// dimensions and its rank (no allocation).
    fn run_raw(&mut self) -> Result<([usize; 3], usize), DetectError> {
        let run = |detail: String| DetectError::Run { what: "detector", detail };
        let t = TensorRef::from_array_view(([1usize, 3, self.input_h, self.input_w], self.pre.input()))
            .map_err(|e| run(e.to_string()))?;
        let out = self.session.run(ort::inputs![self.input_name.as_str() => t]).map_err(|e| run(e.to_string()))?;
        let (shape, data) =
            out[0].try_extract_tensor::<f32>().map_err(|e| run(format!("first output is not a float tensor: {e}")))?;
        let mut dims = [0usize; 3];
        for (d, &s) in dims.iter_mut().zip(shape.iter()) {
            *d = s.max(0) as usize;
        }
        if data.len() == self.raw.len() {
            self.raw.copy_from_slice(data);
        }
        Ok((dims, shape.len()))
    }

    /// Detects in one frame's planes. The returned slice lives until the next call.
    pub fn detect(&mut self, planes: &PlaneInput<'_>) -> Result<&[Detection], DetectError> {
        let t0 = Instant::now();
        self.pre.load(planes)?;
        let t1 = Instant::now();
        let gray = matches!(planes, PlaneInput::Gray { .. });
        self.weights = match (&mut self.fusion, gray) {
            (Some(f), false) => f.weights(self.pre.thumbs())?,
            _ => FusionWeights::FIXED,
        };
        self.pre.fuse(self.weights, gray);
        let t2 = Instant::now();
        let (dims, rank) = self.run_raw()?;
        if rank != 3 || dims.iter().product::<usize>() != self.layout.len() {
            return Err(DetectError::Run {
                what: "detector",
                detail: format!("output shape changed to {dims:?} (rank {rank}; expected {:?})", self.layout),
            });
        }
        let t3 = Instant::now();
        postprocess(
            &self.raw,
            self.layout,
            &self.opts.post,
            self.pre.letterbox(),
            &mut self.scratch,
            &mut self.detections,
        );
        let t4 = Instant::now();
        let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
        self.times = DetectTimes {
            preprocess_ms: ms(t0, t1),
            fusion_ms: ms(t1, t2),
            inference_ms: ms(t2, t3),
            postprocess_ms: ms(t3, t4),
        };
        Ok(&self.detections)
    }

    pub fn names(&self) -> &[String] {
        &self.names
    }
    pub fn class_name(&self, class: u32) -> &str {
        self.names.get(class as usize).map_or("?", |s| s.as_str())
    }
    pub fn input_size(&self) -> (usize, usize) {
        (self.input_w, self.input_h)
    }
    pub fn layout(&self) -> OutputLayout {
        self.layout
    }
    /// The last frame's input tensor [1, 3, H, W].
    pub fn input_tensor(&self) -> &[f32] {
        self.pre.input()
    }
    /// The last frame's fused image (H×W, [0, 1]).
    pub fn fused(&self) -> &[f32] {
        self.pre.fused()
    }
    /// The last frame's raw output tensor.
    pub fn raw_output(&self) -> &[f32] {
        &self.raw
    }
    pub fn weights(&self) -> FusionWeights {
        self.weights
    }
    pub fn times(&self) -> DetectTimes {
        self.times
    }
    pub fn has_fusion_model(&self) -> bool {
        self.fusion.is_some()
    }
    pub fn model_path(&self) -> &Path {
        &self.model_path
    }
}
