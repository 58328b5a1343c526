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

/// Reusable integral images (x, y, z sums and the valid count).
#[derive(Debug, Clone)]
pub struct NormalEstimator {
    width: usize,
    height: usize,
    sums: Vec<[f64; 4]>,
}

impl NormalEstimator {
    pub fn new(width: usize, height: usize) -> NormalEstimator {
        NormalEstimator { width, height, sums: vec![[0.0; 4]; (width + 1) * (height + 1)] }
    }

    #[inline]
    fn box_sum(&self, r0: usize, c0: usize, r1: usize, c1: usize) -> [f64; 4] {
        let w1 = self.width + 1;
        let (a, b, c, d) =
            (self.sums[r1 * w1 + c1], self.sums[r0 * w1 + c1], self.sums[r1 * w1 + c0], self.sums[r0 * w1 + c0]);
        [a[0] - b[0] - c[0] + d[0], a[1] - b[1] - c[1] + d[1], a[2] - b[2] - c[2] + d[2], a[3] - b[3] - c[3] + d[3]]
    }

    #[inline]
    fn mean(s: [f64; 4]) -> Option<[f64; 3]> {
        (s[3] > 0.5).then(|| [s[0] / s[3], s[1] / s[3], s[2] / s[3]])
    }

    /// Writes one unit normal per pixel into `out` (NaN where none), facing
    /// the camera. Returns how many pixels got one.
    pub fn compute(&mut self, cloud: &Cloud, opts: &NormalOptions, out: &mut [V3]) -> usize {
        let (w, h) = (self.width, self.height);
        if cloud.width != w || cloud.height != h || out.len() != w * h {
            return 0;
        }
        let w1 = w + 1;
        for r in 0..h {
            let mut row = [0.0f64; 4];
            for c in 0..w {
                let p = cloud.points[r * w + c];
                if Cloud::is_valid(p) {
                    row[0] += p[0] as f64;
                    row[1] += p[1] as f64;
                    row[2] += p[2] as f64;
                    row[3] += 1.0;
                }
                let above = self.sums[r * w1 + c + 1];
                self.sums[(r + 1) * w1 + c + 1] =
                    [above[0] + row[0], above[1] + row[1], above[2] + row[2], above[3] + row[3]];
            }
        }
        let s = opts.half_window.max(1);
        let mut count = 0;
        out.fill([f32::NAN; 3]);
        if w <= 2 * s || h <= 2 * s {
            return 0;
        }
        for r in s..h - s {
            for c in s..w - s {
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
                let (r0, r1) = (r - s, r + s + 1);
                let right = Self::mean(self.box_sum(r0, c + 1, r1, c + s + 1));
                let left = Self::mean(self.box_sum(r0, c - s, r1, c));
                let (c0, c1) = (c - s, c + s + 1);
                let down = Self::mean(self.box_sum(r + 1, c0, r + s + 1, c1));
                let up = Self::mean(self.box_sum(r - s, c0, r, c1));
                let (Some(rt), Some(lf), Some(dn), Some(u)) = (right, left, down, up) else { continue };
                let dx = [(rt[0] - lf[0]) as f32, (rt[1] - lf[1]) as f32, (rt[2] - lf[2]) as f32];
                let dy = [(dn[0] - u[0]) as f32, (dn[1] - u[1]) as f32, (dn[2] - u[2]) as f32];
                let Some(mut n) = unit(cross(dx, dy)) else { continue };
                if super::dot(n, p) > 0.0 {
                    n = [-n[0], -n[1], -n[2]];
                }
                out[r * w + c] = n;
                count += 1;
            }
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
