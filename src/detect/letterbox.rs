//! Letterboxing into the detector's input, as ultralytics does it: scale =
//! min(H/h, W/w), content of round(w·scale)×round(h·scale) centred, padding
//! 114/255. The planes are area-resampled (OpenCV's INTER_AREA: each output
//! pixel is the mean of the source area it covers), which is how the
//! training images were made (training/polar_planes.py).

/// Padding value of the letterbox border (ultralytics: 114 of 255).
pub const PAD_VALUE: f32 = 114.0 / 255.0;

/// Where the image sits in the detector input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Letterbox {
    pub src_w: usize,
    pub src_h: usize,
    pub input_w: usize,
    pub input_h: usize,
    /// Input pixels per source pixel.
    pub scale: f32,
    pub content_w: usize,
    pub content_h: usize,
    pub pad_x: usize,
    pub pad_y: usize,
}

impl Letterbox {
    pub fn new(src_w: usize, src_h: usize, input_w: usize, input_h: usize) -> Letterbox {
        let r = (input_w as f64 / src_w.max(1) as f64).min(input_h as f64 / src_h.max(1) as f64);
        let content_w = ((src_w as f64 * r).round() as usize).clamp(1, input_w);
        let content_h = ((src_h as f64 * r).round() as usize).clamp(1, input_h);
        Letterbox {
            src_w,
            src_h,
            input_w,
            input_h,
            scale: r as f32,
            content_w,
            content_h,
            pad_x: (input_w - content_w) / 2,
            pad_y: (input_h - content_h) / 2,
        }
    }

    /// A box in input pixels → source pixels, clipped to the source image.
    pub fn unbox(&self, b: [f32; 4]) -> [f32; 4] {
        let sx = self.content_w as f32 / self.src_w as f32;
        let sy = self.content_h as f32 / self.src_h as f32;
        let x = |v: f32| ((v - self.pad_x as f32) / sx).clamp(0.0, self.src_w as f32);
        let y = |v: f32| ((v - self.pad_y as f32) / sy).clamp(0.0, self.src_h as f32);
        [x(b[0]), y(b[1]), x(b[2]), y(b[3])]
    }
}

/// One axis of an area resample: for each output index, `taps` consecutive
/// source indices from `start` with their weights (summing to 1; trailing
/// zeros where an output covers fewer). A fixed tap count keeps the inner
/// loops simple enough to vectorise.
#[derive(Debug, Clone)]
struct Axis {
    start: Vec<usize>,
    taps: usize,
    /// dst × taps.
    weights: Vec<f32>,
}

impl Axis {
    fn new(src: usize, dst: usize) -> Axis {
        let scale = src as f64 / dst as f64;
        let mut runs: Vec<(usize, Vec<f32>)> = Vec::with_capacity(dst);
        for o in 0..dst {
            let (a, b) = (o as f64 * scale, ((o + 1) as f64 * scale).min(src as f64));
            let first = (a.floor() as usize).min(src.saturating_sub(1));
            let mut w = Vec::new();
            let mut s = first;
            while (s as f64) < b && s < src {
                let (lo, hi) = (a.max(s as f64), b.min((s + 1) as f64));
                w.push(((hi - lo).max(0.0) / (b - a)) as f32);
                s += 1;
            }
            runs.push((first, w));
        }
        let taps = runs.iter().map(|(_, w)| w.len()).max().unwrap_or(1).clamp(1, src.max(1));
        let mut start = Vec::with_capacity(dst);
        let mut weights = vec![0.0; dst * taps];
        for (o, (first, w)) in runs.into_iter().enumerate() {
            // Keep start + taps inside the source: shift the run right in its window.
            let st = first.min(src - taps);
            let off = first - st;
            for (k, v) in w.into_iter().enumerate() {
                weights[o * taps + off + k] = v;
            }
            start.push(st);
        }
        Axis { start, taps, weights }
    }
}

/// Area resampling from a fixed source size to a fixed output size, with its
/// one-row accumulator allocated once. Vertical first (whole-row multiply-adds
/// over the source, which vectorise), then horizontal on the few output rows.
#[derive(Debug, Clone)]
pub struct AreaResampler {
    src_w: usize,
    src_h: usize,
    dst_w: usize,
    dst_h: usize,
    x: Axis,
    y: Axis,
    /// One vertically resampled row, src_w wide.
    acc: Vec<f32>,
}

impl AreaResampler {
    pub fn new(src_w: usize, src_h: usize, dst_w: usize, dst_h: usize) -> AreaResampler {
        let (src_w, src_h, dst_w, dst_h) = (src_w.max(1), src_h.max(1), dst_w.max(1), dst_h.max(1));
        AreaResampler {
            src_w,
            src_h,
            dst_w,
            dst_h,
            x: Axis::new(src_w, dst_w),
            y: Axis::new(src_h, dst_h),
            acc: vec![0.0; src_w],
        }
    }

    pub fn src_size(&self) -> (usize, usize) {
        (self.src_w, self.src_h)
    }

    pub fn dst_size(&self) -> (usize, usize) {
        (self.dst_w, self.dst_h)
    }

    /// Resamples `src` (src_w×src_h, row-major) after mapping each value
    /// through `f`, into `dst` (dst_w×dst_h). Sizes are checked by the caller.
    pub fn run(&mut self, src: &[f32], f: impl Fn(f32) -> f32, dst: &mut [f32]) {
        let (sw, dw) = (self.src_w, self.dst_w);
        let (ty, tx) = (self.y.taps, self.x.taps);
        for (oy, out) in dst.chunks_exact_mut(dw).take(self.dst_h).enumerate() {
            self.acc.fill(0.0);
            let sy0 = self.y.start[oy];
            for (k, &w) in self.y.weights[oy * ty..(oy + 1) * ty].iter().enumerate() {
                if w == 0.0 {
                    continue;
                }
                let row = &src[(sy0 + k) * sw..(sy0 + k + 1) * sw];
                for (a, &v) in self.acc.iter_mut().zip(row) {
                    *a += w * f(v);
                }
            }
            for ((o, &sx0), w) in out.iter_mut().zip(&self.x.start).zip(self.x.weights.chunks_exact(tx)) {
                *o = self.acc[sx0..sx0 + tx].iter().zip(w).map(|(a, b)| a * b).sum();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn geometry_matches_ultralytics() {
        let lb = Letterbox::new(1224, 1024, 320, 320);
        assert_eq!((lb.content_w, lb.content_h, lb.pad_x, lb.pad_y), (320, 268, 0, 26));
        let lb = Letterbox::new(1224, 1024, 640, 640);
        assert_eq!((lb.content_w, lb.content_h, lb.pad_x, lb.pad_y), (640, 535, 0, 52));
        // The whole content maps back onto the whole image.
        let b = lb.unbox([0.0, 52.0, 640.0, 587.0]);
        assert!((b[0] - 0.0).abs() < 1e-3 && (b[1]).abs() < 1e-3);
        assert!((b[2] - 1224.0).abs() < 1e-3 && (b[3] - 1024.0).abs() < 1e-3);
        // Padding is clipped away.
        assert_eq!(lb.unbox([0.0, 0.0, 10.0, 10.0])[3], 0.0);
    }

    #[test]
    fn area_resample_averages_and_keeps_the_mean() {
        // Integer factor: plain 2×2 means.
        let src: Vec<f32> = (0..16).map(|v| v as f32).collect();
        let mut r = AreaResampler::new(4, 4, 2, 2);
        let mut dst = vec![0.0; 4];
        r.run(&src, |v| v, &mut dst);
        assert_eq!(dst, [2.5, 4.5, 10.5, 12.5]);
        // Fractional factor: the mean of a ramp is kept, values stay in range.
        let (w, h) = (1224, 1024);
        let src: Vec<f32> = (0..w * h).map(|i| (i % w) as f32 / w as f32).collect();
        let mut r = AreaResampler::new(w, h, 320, 268);
        let mut dst = vec![0.0; 320 * 268];
        r.run(&src, |v| v, &mut dst);
        let mean_src = src.iter().sum::<f32>() / src.len() as f32;
        let mean_dst = dst.iter().sum::<f32>() / dst.len() as f32;
        assert!((mean_src - mean_dst).abs() < 1e-4, "{mean_src} {mean_dst}");
        assert!(dst.iter().all(|v| (0.0..1.0).contains(v)));
        // A constant stays constant (weights sum to 1).
        let ones = vec![1.0; w * h];
        r.run(&ones, |v| v, &mut dst);
        assert!(dst.iter().all(|v| (v - 1.0).abs() < 1e-5));
    }
}
