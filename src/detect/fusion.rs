//! The fusion front end (seed paper Fig. 2, eq. 2): I_final = DoP_weight·P +
//! I_weight·I on the normalised planes, clamped to [0, 1], letterboxed into
//! the detector input (three identical channels: YOLO expects RGB).
//!
//! Normalisation (training/polar_planes.py must agree): I = intensity /
//! max_code (intensity is s0/2 in raw codes), P = min(DoP / DOP_FULL_SCALE, 1).
//! Both planes are area-resampled to the letterbox content size first (fusion
//! is per pixel, so this equals fusing then resampling, at a fraction of the
//! cost). The weights come from the fusion MLP (a small ONNX model that sees
//! a THUMB_PX² thumbnail of the planes), or are the fixed fallback.

use std::path::{Path, PathBuf};

use ort::session::Session;
use ort::value::{TensorRef, ValueType};

use super::letterbox::{AreaResampler, Letterbox, PAD_VALUE};
use super::runtime::Runtime;
use super::DetectError;

/// DoP that maps to 1 in the normalised DoP plane (diffuse DoP rarely exceeds it).
pub const DOP_FULL_SCALE: f32 = 0.25;
/// Side of the thumbnail the fusion MLP sees.
pub const THUMB_PX: usize = 64;

/// The two weights of eq. 2.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct FusionWeights {
    pub dop: f32,
    pub intensity: f32,
}

impl FusionWeights {
    /// The fallback when no fusion model is configured: the mean of the
    /// shipped MLP's weights over its 420 training images (σ 0.020 / 0.031;
    /// models/README.md).
    pub const FIXED: FusionWeights = FusionWeights { dop: 0.779, intensity: 0.572 };
}

/// What the fused image is made from.
#[derive(Debug, Clone, Copy)]
pub enum PlaneInput<'a> {
    /// Polarization products at one resolution: intensity (raw codes, s0/2)
    /// and DoP, with the sensor's full-scale code.
    Polar { width: usize, height: usize, intensity: &'a [f32], dop: &'a [f32], max_code: f32 },
    /// An already fused (or plain grey) image in [0, 1].
    Gray { width: usize, height: usize, gray: &'a [f32] },
}

impl PlaneInput<'_> {
    pub fn size(&self) -> (usize, usize) {
        match *self {
            PlaneInput::Polar { width, height, .. } | PlaneInput::Gray { width, height, .. } => (width, height),
        }
    }

    fn check(&self) -> Result<(), DetectError> {
        let (w, h) = self.size();
        let n = w * h;
        let ok = match self {
            PlaneInput::Polar { intensity, dop, max_code, .. } => {
                intensity.len() == n && dop.len() == n && *max_code > 0.0 && max_code.is_finite()
            }
            PlaneInput::Gray { gray, .. } => gray.len() == n,
        };
        if w == 0 || h == 0 || !ok {
            return Err(DetectError::BadInput {
                what: "detector planes",
                detail: format!("planes do not match their size {w}x{h} (or max_code ≤ 0)"),
            });
        }
        Ok(())
    }
}

/// `v` clamped to [0, 1], NaN to 0 (`f32::max` returns the non-NaN operand);
/// branch-free, so the resampling loops vectorise.
#[inline]
#[allow(clippy::manual_clamp)] // clamp would keep NaN
fn finite01(v: f32) -> f32 {
    v.max(0.0).min(1.0)
}

/// Preallocated preprocessing for one source size and one input size:
/// resampled planes, thumbnails and the input tensor.
#[derive(Debug)]
pub struct Preprocessor {
    lb: Letterbox,
    content: AreaResampler,
    thumb: AreaResampler,
    dop_c: Vec<f32>,
    int_c: Vec<f32>,
    /// [1, 2, THUMB, THUMB]: normalised DoP, then intensity.
    thumbs: Vec<f32>,
    /// [1, 3, H, W], RGB in [0, 1].
    input: Vec<f32>,
}

impl Preprocessor {
    pub fn new(src_w: usize, src_h: usize, input_w: usize, input_h: usize) -> Preprocessor {
        let lb = Letterbox::new(src_w, src_h, input_w, input_h);
        let (cw, ch) = (lb.content_w, lb.content_h);
        Preprocessor {
            lb,
            content: AreaResampler::new(src_w, src_h, cw, ch),
            thumb: AreaResampler::new(cw, ch, THUMB_PX, THUMB_PX),
            dop_c: vec![0.0; cw * ch],
            int_c: vec![0.0; cw * ch],
            thumbs: vec![0.0; 2 * THUMB_PX * THUMB_PX],
            input: vec![PAD_VALUE; 3 * input_w * input_h],
        }
    }

    pub fn letterbox(&self) -> &Letterbox {
        &self.lb
    }

    /// The input tensor's data, [1, 3, H, W].
    pub fn input(&self) -> &[f32] {
        &self.input
    }

    /// The fusion MLP's input, [1, 2, THUMB_PX, THUMB_PX].
    pub fn thumbs(&self) -> &[f32] {
        &self.thumbs
    }

    /// Step 1: resample the planes to the content size (and the thumbnails).
    pub fn load(&mut self, planes: &PlaneInput<'_>) -> Result<(), DetectError> {
        planes.check()?;
        if planes.size() != self.content.src_size() {
            let (w, h) = planes.size();
            *self = Preprocessor::new(w, h, self.lb.input_w, self.lb.input_h);
        }
        match *planes {
            PlaneInput::Polar { intensity, dop, max_code, .. } => {
                let inv = 1.0 / max_code;
                // NaN (a broken frame) becomes 0 rather than spreading into the input.
                self.content.run(intensity, |v| finite01(v * inv), &mut self.int_c);
                self.content.run(dop, |v| finite01(v / DOP_FULL_SCALE), &mut self.dop_c);
            }
            PlaneInput::Gray { gray, .. } => {
                self.content.run(gray, finite01, &mut self.int_c);
                self.dop_c.fill(0.0);
            }
        }
        let t = THUMB_PX * THUMB_PX;
        let (td, ti) = self.thumbs.split_at_mut(t);
        self.thumb.run(&self.dop_c, |v| v, td);
        self.thumb.run(&self.int_c, |v| v, ti);
        Ok(())
    }

    /// Step 2: eq. 2 with `w` into the letterboxed input tensor. For a
    /// `Gray` input the weights are ignored (the image is used as it is).
    pub fn fuse(&mut self, w: FusionWeights, gray: bool) {
        let lb = self.lb;
        let plane = lb.input_w * lb.input_h;
        let (wd, wi) = if gray { (0.0, 1.0) } else { (w.dop, w.intensity) };
        let (c0, rest) = self.input.split_at_mut(plane);
        for (y, (drow, irow)) in
            self.dop_c.chunks_exact(lb.content_w).zip(self.int_c.chunks_exact(lb.content_w)).enumerate()
        {
            let start = (y + lb.pad_y) * lb.input_w + lb.pad_x;
            let out = &mut c0[start..start + lb.content_w];
            for ((o, d), i) in out.iter_mut().zip(drow).zip(irow) {
                *o = (wd * d + wi * i).clamp(0.0, 1.0);
            }
        }
        let (c1, c2) = rest.split_at_mut(plane);
        c1.copy_from_slice(c0);
        c2.copy_from_slice(c0);
    }

    /// The fused image (channel 0 of the input), H×W, for pictures.
    pub fn fused(&self) -> &[f32] {
        &self.input[..self.lb.input_w * self.lb.input_h]
    }
}

/// The fusion MLP as an ONNX model: input [1, 2, 64, 64], output [1, 2].
pub struct FusionModel {
    session: Session,
    input_name: String,
    path: PathBuf,
}

impl FusionModel {
    pub fn load(rt: &Runtime, path: &Path) -> Result<FusionModel, DetectError> {
        let session = rt.session(path, 1)?;
        let bad = |detail: String| DetectError::NotFusion { path: path.to_path_buf(), detail };
        let [input] = session.inputs() else {
            return Err(bad(format!("{} inputs, expected 1", session.inputs().len())));
        };
        let [output] = session.outputs() else {
            return Err(bad(format!("{} outputs, expected 1", session.outputs().len())));
        };
        let dims = |t: &ValueType| match t {
            ValueType::Tensor { shape, .. } => Some(shape.iter().copied().collect::<Vec<i64>>()),
            _ => None,
        };
        let t = THUMB_PX as i64;
        let want_in = [1, 2, t, t];
        match dims(input.dtype()) {
            Some(d) if d.len() == 4 && d.iter().zip(want_in).all(|(a, b)| *a == b || *a < 0) => {}
            other => return Err(bad(format!("input shape {other:?}"))),
        }
        match dims(output.dtype()) {
            Some(d) if d.len() == 2 && (d[1] == 2 || d[1] < 0) => {}
            other => return Err(bad(format!("output shape {other:?}"))),
        }
        Ok(FusionModel { input_name: input.name().to_string(), session, path: path.to_path_buf() })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The weights for one frame's thumbnails (Preprocessor::thumbs).
    pub fn weights(&mut self, thumbs: &[f32]) -> Result<FusionWeights, DetectError> {
        let run = |detail: String| DetectError::Run { what: "fusion model", detail };
        let t =
            TensorRef::from_array_view(([1usize, 2, THUMB_PX, THUMB_PX], thumbs)).map_err(|e| run(e.to_string()))?;
        let out = self.session.run(ort::inputs![self.input_name.as_str() => t]).map_err(|e| run(e.to_string()))?;
        let (_, w) = out[0].try_extract_tensor::<f32>().map_err(|e| run(e.to_string()))?;
        match w {
            [d, i] if d.is_finite() && i.is_finite() => Ok(FusionWeights { dop: *d, intensity: *i }),
            other => Err(run(format!("expected two finite weights, got {other:?}"))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq2_in_the_letterboxed_input() {
        let (w, h) = (8, 4);
        let intensity = vec![127.5; w * h];
        let dop = vec![0.125; w * h];
        let mut p = Preprocessor::new(w, h, 8, 8);
        p.load(&PlaneInput::Polar { width: w, height: h, intensity: &intensity, dop: &dop, max_code: 255.0 }).unwrap();
        p.fuse(FusionWeights { dop: 0.4, intensity: 1.0 }, false);
        // I = 0.5, P = 0.5: 0.4·0.5 + 1.0·0.5 = 0.7 in the content rows 2..6, padding elsewhere.
        let lb = *p.letterbox();
        assert_eq!((lb.pad_y, lb.content_h), (2, 4));
        for c in 0..3 {
            let ch = &p.input()[c * 64..(c + 1) * 64];
            assert!(ch[..16].iter().all(|v| *v == PAD_VALUE));
            assert!(ch[16..48].iter().all(|v| (v - 0.7).abs() < 1e-6), "{ch:?}");
            assert!(ch[48..].iter().all(|v| *v == PAD_VALUE));
        }
        // Clamped to 1.
        p.fuse(FusionWeights { dop: 2.0, intensity: 2.0 }, false);
        assert!(p.fused()[16..48].iter().all(|v| *v == 1.0));
    }

    #[test]
    fn bad_planes_are_errors() {
        let mut p = Preprocessor::new(8, 4, 8, 8);
        let short = vec![0.0; 10];
        assert!(p.load(&PlaneInput::Gray { width: 8, height: 4, gray: &short }).is_err());
        let ok = vec![0.0; 32];
        let e = p.load(&PlaneInput::Polar { width: 8, height: 4, intensity: &ok, dop: &ok, max_code: 0.0 });
        assert!(e.is_err());
        assert!(p.load(&PlaneInput::Gray { width: 0, height: 4, gray: &[] }).is_err());
        // A new size rebuilds the buffers instead of failing.
        let other = vec![0.5; 6 * 6];
        p.load(&PlaneInput::Gray { width: 6, height: 6, gray: &other }).unwrap();
        assert_eq!(p.letterbox().src_w, 6);
    }
}
