//! From the detector's output tensor to boxes: a score threshold, class-aware
//! NMS (boxes of different classes never suppress each other, as in
//! ultralytics' default), and the way back out of the letterbox.
//!
//! Two output layouts (ultralytics YOLO11 detect exports):
//! - raw `[1, 4 + nc, N]`: per anchor cx, cy, w, h (input pixels), then nc
//!   class scores (already sigmoid, no objectness);
//! - `nms=True` `[1, K, 6]`: x1, y1, x2, y2, score, class, NMS done, rows
//!   with score 0 are padding.

use super::letterbox::Letterbox;

/// The output tensor's layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum OutputLayout {
    Raw { classes: usize, anchors: usize },
    Nms { rows: usize },
}

impl OutputLayout {
    /// Elements of the output tensor.
    pub fn len(&self) -> usize {
        match *self {
            OutputLayout::Raw { classes, anchors } => (4 + classes) * anchors,
            OutputLayout::Nms { rows } => 6 * rows,
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Post-processing options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PostOptions {
    pub score_threshold: f32,
    pub iou_threshold: f32,
    pub max_detections: usize,
}

impl Default for PostOptions {
    fn default() -> Self {
        PostOptions { score_threshold: 0.25, iou_threshold: 0.45, max_detections: 100 }
    }
}

/// One detection, in the source image's pixels (edges: [0, width]).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Detection {
    /// x_min, y_min, x_max, y_max.
    pub bbox_px: [f32; 4],
    pub class: u32,
    pub score: f32,
}

fn iou(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = iw * ih;
    let area = |r: &[f32; 4]| (r[2] - r[0]).max(0.0) * (r[3] - r[1]).max(0.0);
    let union = area(a) + area(b) - inter;
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}

/// Decodes, thresholds, suppresses and un-letterboxes into `out`, using
/// `scratch` for candidates (both keep their capacity: nothing is allocated
/// once they have grown to the anchor count).
pub fn postprocess(
    data: &[f32],
    layout: OutputLayout,
    opts: &PostOptions,
    lb: &Letterbox,
    scratch: &mut Vec<Detection>,
    out: &mut Vec<Detection>,
) {
    scratch.clear();
    out.clear();
    if data.len() != layout.len() {
        return;
    }
    let thr = opts.score_threshold;
    match layout {
        OutputLayout::Raw { classes, anchors: n } => {
            for j in 0..n {
                let mut best = (0usize, f32::NEG_INFINITY);
                for c in 0..classes {
                    let s = data[(4 + c) * n + j];
                    if s > best.1 {
                        best = (c, s);
                    }
                }
                // NaN scores never pass.
                if best.1.partial_cmp(&thr) != Some(std::cmp::Ordering::Greater) {
                    continue;
                }
                let (cx, cy, w, h) = (data[j], data[n + j], data[2 * n + j], data[3 * n + j]);
                if !(cx.is_finite() && cy.is_finite() && w.is_finite() && h.is_finite()) {
                    continue;
                }
                scratch.push(Detection {
                    bbox_px: [cx - w / 2.0, cy - h / 2.0, cx + w / 2.0, cy + h / 2.0],
                    class: best.0 as u32,
                    score: best.1,
                });
            }
            scratch.sort_unstable_by(|a, b| b.score.total_cmp(&a.score));
            for d in scratch.iter() {
                if out.len() >= opts.max_detections {
                    break;
                }
                let suppressed =
                    out.iter().any(|k| k.class == d.class && iou(&k.bbox_px, &d.bbox_px) > opts.iou_threshold);
                if !suppressed {
                    out.push(*d);
                }
            }
        }
        OutputLayout::Nms { rows } => {
            for r in data.chunks_exact(6).take(rows) {
                let score = r[4];
                let passes = score.partial_cmp(&thr) == Some(std::cmp::Ordering::Greater);
                let class_ok = r[5].is_finite() && r[5] >= 0.0;
                if !passes || !class_ok || !r[..4].iter().all(|v| v.is_finite()) {
                    continue;
                }
                if out.len() >= opts.max_detections {
                    break;
                }
                out.push(Detection { bbox_px: [r[0], r[1], r[2], r[3]], class: r[5] as u32, score });
            }
            out.sort_unstable_by(|a, b| b.score.total_cmp(&a.score));
        }
    }
    for d in out.iter_mut() {
        d.bbox_px = lb.unbox(d.bbox_px);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A raw [1, 4 + nc, N] tensor from (cx, cy, w, h, scores) per anchor.
    fn raw(anchors: &[([f32; 4], Vec<f32>)]) -> Vec<f32> {
        let n = anchors.len();
        let nc = anchors[0].1.len();
        let mut t = vec![0.0; (4 + nc) * n];
        for (j, (b, s)) in anchors.iter().enumerate() {
            for k in 0..4 {
                t[k * n + j] = b[k];
            }
            for (c, v) in s.iter().enumerate() {
                t[(4 + c) * n + j] = *v;
            }
        }
        t
    }

    #[test]
    fn threshold_and_class_aware_nms() {
        let lb = Letterbox::new(320, 320, 320, 320);
        let t = raw(&[
            ([100.0, 100.0, 50.0, 50.0], vec![0.9, 0.1]),
            ([102.0, 101.0, 50.0, 50.0], vec![0.8, 0.1]), // same class, overlaps: suppressed
            ([101.0, 100.0, 50.0, 50.0], vec![0.1, 0.7]), // other class, overlaps: kept
            ([250.0, 250.0, 20.0, 20.0], vec![0.3, 0.0]), // separate: kept
            ([50.0, 250.0, 20.0, 20.0], vec![0.2, 0.1]),  // below threshold
        ]);
        let layout = OutputLayout::Raw { classes: 2, anchors: 5 };
        let (mut s, mut out) = (Vec::new(), Vec::new());
        postprocess(&t, layout, &PostOptions::default(), &lb, &mut s, &mut out);
        let got: Vec<(u32, f32)> = out.iter().map(|d| (d.class, d.score)).collect();
        assert_eq!(got, [(0, 0.9), (1, 0.7), (0, 0.3)]);
        assert_eq!(out[0].bbox_px, [75.0, 75.0, 125.0, 125.0]);
        // Wrong length: nothing, no panic.
        postprocess(&t[1..], layout, &PostOptions::default(), &lb, &mut s, &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn nms_export_rows_and_unletterbox() {
        // 1224×1024 into 320: content 320×268 at pad_y 26.
        let lb = Letterbox::new(1224, 1024, 320, 320);
        let t = [
            0.0, 26.0, 160.0, 160.0, 0.95, 1.0, // kept
            10.0, 30.0, 20.0, 40.0, 0.1, 0.0, // below threshold
            0.0, 0.0, 0.0, 0.0, 0.0, 0.0, // padding
        ];
        let (mut s, mut out) = (Vec::new(), Vec::new());
        postprocess(&t, OutputLayout::Nms { rows: 3 }, &PostOptions::default(), &lb, &mut s, &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].class, 1);
        let b = out[0].bbox_px;
        let k = 1224.0 / 320.0;
        assert!((b[0]).abs() < 1e-3 && (b[1]).abs() < 1e-3, "{b:?}");
        assert!((b[2] - 160.0 * k).abs() < 1e-2 && (b[3] - 134.0 * 1024.0 / 268.0).abs() < 1e-2, "{b:?}");
    }

    #[test]
    fn non_finite_values_are_skipped() {
        let lb = Letterbox::new(320, 320, 320, 320);
        let t = raw(&[([f32::NAN, 1.0, 1.0, 1.0], vec![0.9]), ([10.0, 10.0, 4.0, 4.0], vec![f32::NAN])]);
        let (mut s, mut out) = (Vec::new(), Vec::new());
        postprocess(&t, OutputLayout::Raw { classes: 1, anchors: 2 }, &PostOptions::default(), &lb, &mut s, &mut out);
        assert!(out.is_empty());
    }
}
