//! Normals of an organised cloud in O(N): box means from integral images
//! (the "average 3D gradient" method). The normal at a pixel is the cross
//! product of the mean horizontal and vertical 3D gradients over a window;
//! pixels across a depth discontinuity get none, so edges and flying pixels
//! do not smear into the planes.

use super::cloud::Cloud;
use super::{cross, unit, V3};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalOptions {
    /// Half the window, pixels: the gradient compares the means of two
    /// (2s+1)×s boxes on either side of the pixel.
    pub half_window: usize,
    /// When the depth changes towards one neighbour `half_window` away and
    /// towards the opposite one differ by more than this fraction of the
    /// pixel's depth, the pixel is on a discontinuity: no normal.
    pub max_depth_change: f32,
}

impl Default for NormalOptions {
    fn default() -> Self {
        NormalOptions { half_window: 6, max_depth_change: 0.04 }
    }
}

/// Reusable integral-image rows (x, y, z sums and the valid count): a ring
/// of the 2·half_window + 2 rows the windows of one output row need, so the
/// working set stays in cache instead of a whole-frame table.
#[derive(Debug, Clone)]
pub struct NormalEstimator {
    width: usize,
    height: usize,
    sums: Vec<[f64; 4]>,
    ring_rows: usize,
}

impl NormalEstimator {
    pub fn new(width: usize, height: usize) -> NormalEstimator {
        let mut e = NormalEstimator { width, height, sums: Vec::new(), ring_rows: 0 };
        e.ring_for(NormalOptions::default().half_window);
        e
    }

    /// Sizes the ring for windows of `half_window` (allocates only when it grows).
    fn ring_for(&mut self, half_window: usize) {
        let rows = 2 * half_window + 2;
        if rows != self.ring_rows {
            self.ring_rows = rows;
            self.sums.clear();
            self.sums.resize(rows * (self.width + 1), [0.0; 4]);
        }
    }

    /// Integral row `k` (the sums over rows < k).
    #[inline]
    fn row(&self, k: usize) -> &[[f64; 4]] {
        let w1 = self.width + 1;
        let at = (k % self.ring_rows) * w1;
        &self.sums[at..at + w1]
    }

    /// The sum over columns c0..c1 between integral rows `top` and `bottom`.
    #[inline(always)]
    fn box_sum(top: &[[f64; 4]], bottom: &[[f64; 4]], c0: usize, c1: usize) -> [f64; 4] {
        let (a, b, c, d) = (bottom[c1], top[c1], bottom[c0], top[c0]);
        [a[0] - b[0] - c[0] + d[0], a[1] - b[1] - c[1] + d[1], a[2] - b[2] - c[2] + d[2], a[3] - b[3] - c[3] + d[3]]
    }

    #[inline]
    fn mean(s: [f64; 4]) -> Option<[f64; 3]> {
        (s[3] > 0.5).then(|| {
            let k = 1.0 / s[3];
            [s[0] * k, s[1] * k, s[2] * k]
        })
    }

    /// Writes one unit normal per pixel into `out` (NaN where none), facing
    /// the camera. Returns how many pixels got one.
    pub fn compute(&mut self, cloud: &Cloud, opts: &NormalOptions, out: &mut [V3]) -> usize {
        self.compute_grid(cloud, opts, 1, out)
    }

    /// As `compute`, for every `step`-th pixel in both directions only
    /// (`out` is the grid, `width.div_ceil(step)` wide): the windows still
    /// average every pixel, so the grid's normals equal the full image's
    /// there, at a fraction of the cost.
    pub fn compute_grid(&mut self, cloud: &Cloud, opts: &NormalOptions, step: usize, out: &mut [V3]) -> usize {
        let (w, h) = (self.width, self.height);
        let step = step.max(1);
        let (gw, gh) = (w.div_ceil(step), h.div_ceil(step));
        if cloud.width != w || cloud.height != h || out.len() != gw * gh {
            return 0;
        }
        out.fill([f32::NAN; 3]);
        let s = opts.half_window.max(1);
        if w <= 2 * s || h <= 2 * s {
            return 0;
        }
        self.ring_for(s);
        let w1 = w + 1;
        let ring = self.ring_rows;
        self.sums[..w1].fill([0.0; 4]);
        let mut count = 0;
        for k in 1..=h {
            // Integral row k from row k − 1 and image row k − 1.
            let (prev, cur) = (((k - 1) % ring) * w1, (k % ring) * w1);
            let mut acc = [0.0f64; 4];
            self.sums[cur] = [0.0; 4];
            for c in 0..w {
                let p = cloud.points[(k - 1) * w + c];
                if Cloud::is_valid(p) {
                    acc[0] += p[0] as f64;
                    acc[1] += p[1] as f64;
                    acc[2] += p[2] as f64;
                    acc[3] += 1.0;
                }
                let above = self.sums[prev + c + 1];
                self.sums[cur + c + 1] = [above[0] + acc[0], above[1] + acc[1], above[2] + acc[2], above[3] + acc[3]];
            }
            // Image row r's windows reach integral row r + s + 1 = k.
            let Some(r) = k.checked_sub(s + 1) else { continue };
            if r < s || r >= h - s || r % step != 0 {
                continue;
            }
            count += self.row_normals(cloud, opts, r, step, &mut out[(r / step) * gw..(r / step + 1) * gw]);
        }
        count
    }

    /// The normals of image row `r` at every `step`-th column into `out`.
    fn row_normals(&self, cloud: &Cloud, opts: &NormalOptions, r: usize, step: usize, out: &mut [V3]) -> usize {
        let w = self.width;
        let s = opts.half_window.max(1);
        // Integral rows: the window's top, the pixel's own (above it, below
        // it) and the window's bottom.
        let (top, mid, below, bottom) = (self.row(r - s), self.row(r), self.row(r + 1), self.row(r + s + 1));
        let mut count = 0;
        for c in (s..w - s).filter(|c| c % step == 0) {
            let p = cloud.points[r * w + c];
            if !Cloud::is_valid(p) {
                continue;
            }
            // On any plane, oblique ones included, the depth changes about
            // equally on both sides; across an edge one side jumps.
            let limit = opts.max_depth_change * p[2];
            let z = |rr: usize, cc: usize| cloud.points[rr * w + cc][2];
            let kink = |a: f32, b: f32| a.is_finite() && b.is_finite() && ((a - p[2]) - (p[2] - b)).abs() > limit;
            if kink(z(r, c + s), z(r, c - s)) || kink(z(r + s, c), z(r - s, c)) {
                continue;
            }
            let right = Self::mean(Self::box_sum(top, bottom, c + 1, c + s + 1));
            let left = Self::mean(Self::box_sum(top, bottom, c - s, c));
            let (c0, c1) = (c - s, c + s + 1);
            let down = Self::mean(Self::box_sum(below, bottom, c0, c1));
            let up = Self::mean(Self::box_sum(top, mid, c0, c1));
            let (Some(rt), Some(lf), Some(dn), Some(u)) = (right, left, down, up) else { continue };
            let dx = [(rt[0] - lf[0]) as f32, (rt[1] - lf[1]) as f32, (rt[2] - lf[2]) as f32];
            let dy = [(dn[0] - u[0]) as f32, (dn[1] - u[1]) as f32, (dn[2] - u[2]) as f32];
            let Some(mut n) = unit(cross(dx, dy)) else { continue };
            if super::dot(n, p) > 0.0 {
                n = [-n[0], -n[1], -n[2]];
            }
            out[c / step] = n;
            count += 1;
        }
        count
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A cloud sampled from the plane n·p = d seen by a pinhole camera.
    fn plane_cloud(w: usize, h: usize, n: V3, d: f32) -> Cloud {
        let mut c = Cloud::new(w, h);
        for r in 0..h {
            for col in 0..w {
                let ray = [(col as f32 - w as f32 / 2.0) / 100.0, (r as f32 - h as f32 / 2.0) / 100.0, 1.0];
                let t = d / super::super::dot(n, ray);
                if t > 0.0 {
                    c.points[r * w + col] = [ray[0] * t, ray[1] * t, ray[2] * t];
                }
            }
        }
        c
    }

    #[test]
    fn normals_of_a_tilted_plane_match_it_and_face_the_camera() {
        let n = unit([0.0, -0.8, -0.6]).unwrap(); // a floor seen from above, camera y down
        let cloud = plane_cloud(80, 60, n, -1200.0);
        let mut est = NormalEstimator::new(80, 60);
        let mut out = vec![[0.0; 3]; 80 * 60];
        let k = est.compute(&cloud, &NormalOptions::default(), &mut out);
        assert!(k > 80 * 60 / 2, "{k} normals");
        for m in out.iter().filter(|m| m[0].is_finite()) {
            let cos = super::super::dot(*m, n);
            assert!(cos > 0.9999, "normal {m:?} vs {n:?}");
        }
    }

    #[test]
    fn grid_normals_equal_the_full_images_at_the_grid_points() {
        let n = unit([0.1, -0.8, -0.5]).unwrap();
        let mut cloud = plane_cloud(81, 61, n, -1200.0);
        // A step, so that some grid points sit on a discontinuity.
        for r in 0..61 {
            for c in 50..81 {
                let p = cloud.points[r * 81 + c];
                cloud.points[r * 81 + c] = [p[0] * 1.3, p[1] * 1.3, p[2] * 1.3];
            }
        }
        let mut est = NormalEstimator::new(81, 61);
        let mut full = vec![[0.0; 3]; 81 * 61];
        est.compute(&cloud, &NormalOptions::default(), &mut full);
        let mut grid = vec![[0.0; 3]; 41 * 31];
        let k = est.compute_grid(&cloud, &NormalOptions::default(), 2, &mut grid);
        let mut seen = 0;
        for gr in 0..31 {
            for gc in 0..41 {
                let (a, b) = (grid[gr * 41 + gc], full[gr * 2 * 81 + gc * 2]);
                assert_eq!(a[0].is_finite(), b[0].is_finite(), "({gr},{gc})");
                if a[0].is_finite() {
                    assert_eq!(a, b);
                    seen += 1;
                }
            }
        }
        assert_eq!(seen, k);
        assert!(k > 300, "{k}");
    }

    #[test]
    fn a_depth_step_gets_no_normals_at_the_edge() {
        let mut cloud = plane_cloud(80, 60, [0.0, 0.0, -1.0], -1000.0);
        for r in 0..60 {
            for c in 40..80 {
                let p = cloud.points[r * 80 + c];
                cloud.points[r * 80 + c] = [p[0] * 1.5, p[1] * 1.5, p[2] * 1.5];
            }
        }
        let mut est = NormalEstimator::new(80, 60);
        let mut out = vec![[0.0; 3]; 80 * 60];
        est.compute(&cloud, &NormalOptions::default(), &mut out);
        for r in 10..50 {
            for c in 37..43 {
                assert!(!out[r * 80 + c][0].is_finite(), "normal across the step at ({r},{c})");
            }
            assert!(out[r * 80 + 20][0].is_finite() && out[r * 80 + 60][0].is_finite());
        }
    }
}
