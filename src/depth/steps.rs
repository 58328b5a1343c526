//! Tread levels: the heights (along up) at which horizontal surfaces pile up.
//! Treads of a noisy TOF frame often break into many small clusters, but
//! their points still share one height, so a height histogram of all
//! horizontal points finds each tread as a peak: riser heights are the
//! differences between consecutive levels.

use super::cloud::Cloud;
use super::{dot, V3};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LevelOptions {
    /// A normal within this angle of up counts as horizontal.
    pub horizontal_deg: f32,
    /// Histogram bin, mm.
    pub bin_mm: f32,
    /// A level needs at least this many points.
    pub min_points: usize,
    /// Peaks closer than this to a stronger one are dropped: below the
    /// smallest riser stress-tested (80 mm), above the shoulders a big floor
    /// leaves in the histogram (flying pixels, corner multipath).
    pub min_separation_mm: f32,
    /// Points within this of a peak refine its height.
    pub refine_mm: f32,
    /// A level within `shoulder_mm` of one with 1/`shoulder_ratio` of its
    /// points or fewer is that level's histogram shoulder, not a surface.
    pub shoulder_mm: f32,
    pub shoulder_ratio: f32,
}

impl Default for LevelOptions {
    fn default() -> Self {
        LevelOptions {
            horizontal_deg: 15.0,
            bin_mm: 5.0,
            min_points: 150,
            min_separation_mm: 60.0,
            refine_mm: 15.0,
            shoulder_mm: 75.0,
            shoulder_ratio: 100.0,
        }
    }
}

/// One horizontal level.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Level {
    /// Height along up, mm (camera at 0; the floor is negative).
    pub height_mm: f32,
    pub points: usize,
}

/// Heights from −RANGE to +RANGE mm are binned.
const RANGE_MM: f32 = 4000.0;

/// Reusable histogram.
#[derive(Debug, Clone)]
pub struct LevelFinder {
    bins: Vec<u32>,
    /// Sum of the heights in each bin, for exact level means in O(bins).
    sums: Vec<f64>,
    smooth: Vec<u32>,
    bin_mm: f32,
    /// `find_coarse`'s per-sample heights.
    coarse_h: Vec<f32>,
}

impl LevelFinder {
    pub fn new(bin_mm: f32) -> LevelFinder {
        let bin_mm = bin_mm.max(1.0);
        let n = (2.0 * RANGE_MM / bin_mm).ceil() as usize + 1;
        LevelFinder { bins: vec![0; n], sums: vec![0.0; n], smooth: vec![0; n], bin_mm, coarse_h: Vec::new() }
    }

    /// Finds the levels, lowest first, into `out`.
    pub fn find(&mut self, cloud: &Cloud, normals: &[V3], up: V3, opts: &LevelOptions, out: &mut Vec<Level>) {
        out.clear();
        self.clear();
        if normals.len() != cloud.points.len() {
            return;
        }
        let cos_h = opts.horizontal_deg.to_radians().cos();
        for (p, nv) in cloud.points.iter().zip(normals) {
            if Cloud::is_valid(*p) && nv[0].is_finite() && dot(*nv, up).abs() >= cos_h {
                self.add(dot(*p, up));
            }
        }
        self.peaks(opts, out);
    }

    /// As `find`, with the normals of a coarser grid: `coarse` holds every
    /// `d`-th point of `cloud` in both directions with its normal. A point
    /// counts as horizontal when its coarse sample (the one its `d`×`d`
    /// cell starts with) is and the point lies within `same_mm` of it along
    /// `up`: across an edge the sample's normal is not the point's.
    #[allow(clippy::too_many_arguments)]
    pub fn find_coarse(
        &mut self,
        cloud: &Cloud,
        coarse: (&Cloud, &[V3]),
        d: usize,
        up: V3,
        same_mm: f32,
        opts: &LevelOptions,
        out: &mut Vec<Level>,
    ) {
        out.clear();
        self.clear();
        let (cc, cn) = coarse;
        let (w, sw) = (cloud.width, cc.width);
        if d == 0 || sw == 0 || w == 0 || cn.len() != cc.points.len() || cc.width != w.div_ceil(d) {
            return;
        }
        let cos_h = opts.horizontal_deg.to_radians().cos();
        // Each coarse sample's height when horizontal, NaN otherwise.
        self.coarse_h.clear();
        self.coarse_h.extend(cc.points.iter().zip(cn).map(|(p, nv)| {
            let flat = Cloud::is_valid(*p) && nv[0].is_finite() && dot(*nv, up).abs() >= cos_h;
            if flat {
                dot(*p, up)
            } else {
                f32::NAN
            }
        }));
        let coarse_h = std::mem::take(&mut self.coarse_h);
        for (r, row) in cloud.points.chunks_exact(w).enumerate() {
            let Some(ch) = coarse_h.get((r / d) * sw..(r / d + 1) * sw) else { break };
            for (c, p) in row.iter().enumerate() {
                let h = dot(*p, up);
                // NaN (no point, or no horizontal sample) fails the test.
                if (h - ch[c / d]).abs() <= same_mm {
                    self.add(h);
                }
            }
        }
        self.coarse_h = coarse_h;
        self.peaks(opts, out);
    }

    fn clear(&mut self) {
        self.bins.fill(0);
        self.sums.fill(0.0);
    }

    #[inline]
    fn add(&mut self, h: f32) {
        let b = ((h + RANGE_MM) / self.bin_mm).round();
        if b >= 0.0 && (b as usize) < self.bins.len() {
            self.bins[b as usize] += 1;
            self.sums[b as usize] += h as f64;
        }
    }

    /// The histogram's peaks as levels, lowest first.
    fn peaks(&mut self, opts: &LevelOptions, out: &mut Vec<Level>) {
        let n = self.bins.len();
        // Smooth with a 1-2-3-2-1 kernel, then keep local maxima, strongest first.
        for i in 0..n {
            let mut s = 0u32;
            for (k, wgt) in [(-2i64, 1u32), (-1, 2), (0, 3), (1, 2), (2, 1)] {
                let j = i as i64 + k;
                if j >= 0 && (j as usize) < n {
                    s += wgt * self.bins[j as usize];
                }
            }
            self.smooth[i] = s;
        }
        let sep_bins = (opts.min_separation_mm / self.bin_mm).ceil() as usize;
        let refine = opts.refine_mm;
        while let Some((best, &score)) = self.smooth.iter().enumerate().max_by_key(|(_, s)| **s) {
            if score == 0 {
                break;
            }
            let lo = best.saturating_sub(sep_bins);
            let hi = (best + sep_bins + 1).min(n);
            self.smooth[lo..hi].fill(0);
            let r = (refine / self.bin_mm).round() as usize;
            let (a, b) = (best.saturating_sub(r), (best + r + 1).min(n));
            let k: usize = self.bins[a..b].iter().map(|&c| c as usize).sum();
            let sum: f64 = self.sums[a..b].iter().sum();
            if k >= opts.min_points {
                out.push(Level { height_mm: (sum / k as f64) as f32, points: k });
            }
            if out.len() >= 64 {
                break;
            }
        }
        out.sort_unstable_by(|a, b| a.height_mm.total_cmp(&b.height_mm));
        // Drop shoulders: tiny levels right next to a huge one.
        let mut i = 0;
        while i < out.len() {
            let l = out[i];
            let shoulder = out.iter().any(|m| {
                (m.height_mm - l.height_mm).abs() < opts.shoulder_mm
                    && (l.points as f32) * opts.shoulder_ratio <= m.points as f32
            });
            if shoulder {
                out.remove(i);
            } else {
                i += 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn three_noisy_levels_are_found_at_their_heights() {
        // Points on y = 600, 430, 260 (up = −y), with ±6 mm of deterministic jitter.
        let (w, h) = (100, 90);
        let mut cloud = Cloud::new(w, h);
        let mut normals = vec![[f32::NAN; 3]; w * h];
        for i in 0..w * h {
            let level = [600.0f32, 430.0, 260.0][i / (w * 30)];
            let jitter = ((i * 7919) % 13) as f32 - 6.0;
            cloud.points[i] = [(i % w) as f32, level + jitter, 1500.0 + (i / w) as f32];
            normals[i] = [0.0, -1.0, 0.0];
        }
        let mut out = Vec::new();
        LevelFinder::new(5.0).find(&cloud, &normals, [0.0, -1.0, 0.0], &LevelOptions::default(), &mut out);
        let heights: Vec<f32> = out.iter().map(|l| l.height_mm).collect();
        assert_eq!(heights.len(), 3, "{out:?}");
        for (got, want) in heights.iter().zip([-600.0f32, -430.0, -260.0]) {
            assert!((got - want).abs() < 1.0, "{heights:?}");
        }
    }
}
