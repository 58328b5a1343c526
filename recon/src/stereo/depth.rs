//! Depth in the left camera's original pixel grid, and stereo normals from it.

use rayon::prelude::*;

use super::rectify::Rectification;
use super::Roi;

/// Row bands of the vertical box-sum pass (a few per core).
const VERTICAL_BANDS: usize = 4;

/// Largest normals radius (`StereoParams::normals_radius_px` is checked against it).
pub(crate) const MAX_NORMALS_RADIUS: usize = 32;

/// Stereo depth over an ROI of the left original image (row-major, ROI size).
#[derive(Debug, Clone)]
pub struct StereoDepth {
    roi: Roi,
    capacity: usize,
    depth_mm: Vec<f32>,
    valid: Vec<u8>,
    normals: Vec<[f32; 3]>,
    has_normals: bool,
    max_width: usize,
    /// Box-filter means (x̄, ȳ, z̄, 1 or 0 where too few points) per pixel.
    sums: Vec<[f32; 4]>,
    /// Per row band: the running column sums and the ring of horizontal sums.
    col_acc: Vec<[f64; 4]>,
    ring: Vec<[f32; 4]>,
}

impl StereoDepth {
    /// Preallocates for ROIs of up to `max_width × max_height` pixels.
    pub fn new(max_width: u32, max_height: u32) -> StereoDepth {
        let capacity = max_width as usize * max_height as usize;
        StereoDepth {
            roi: Roi::default(),
            capacity,
            depth_mm: vec![0.0; capacity],
            valid: vec![0; capacity],
            normals: vec![[0.0; 3]; capacity],
            has_normals: false,
            max_width: max_width as usize,
            sums: vec![[0.0; 4]; capacity],
            col_acc: vec![[0.0; 4]; VERTICAL_BANDS * max_width as usize],
            ring: vec![[0.0; 4]; VERTICAL_BANDS * (2 * MAX_NORMALS_RADIUS + 2) * max_width as usize],
        }
    }

    /// The ROI these planes cover.
    pub fn roi(&self) -> Roi {
        self.roi
    }

    /// Depth along the left optical axis, mm; 0 in holes.
    pub fn depth_mm(&self) -> &[f32] {
        &self.depth_mm[..self.roi.len()]
    }

    /// 1 where stereo gave a depth, 0 in holes.
    pub fn valid(&self) -> &[u8] {
        &self.valid[..self.roi.len()]
    }

    /// Unit normals in the left camera frame, facing the camera; [0, 0, 0]
    /// where there is none. Empty when the matcher computes no normals.
    pub fn normals(&self) -> &[[f32; 3]] {
        if self.has_normals {
            &self.normals[..self.roi.len()]
        } else {
            &[]
        }
    }

    /// Fraction of ROI pixels with a depth.
    pub fn coverage(&self) -> f64 {
        let n = self.roi.len();
        if n == 0 {
            return 0.0;
        }
        self.valid().iter().filter(|&&v| v != 0).count() as f64 / n as f64
    }

    /// Whether an ROI fits the preallocated planes (area and row width).
    pub(crate) fn fits(&self, roi: Roi) -> bool {
        roi.len() <= self.capacity && roi.width as usize <= self.max_width
    }

    pub(crate) fn clear(&mut self, roi: Roi) {
        self.roi = roi;
        let n = roi.len();
        self.depth_mm[..n].fill(0.0);
        self.valid[..n].fill(0);
        self.has_normals = false;
    }

    /// Samples the matching-grid disparity window (origin `x0, y0`, NaN =
    /// hole) at each ROI pixel's rectified position: bilinear where the four
    /// neighbours agree within a pixel, nearest otherwise, so depth edges do
    /// not grow flying pixels.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn fill_from_disparity(
        &mut self,
        rect: &Rectification,
        roi: Roi,
        disp: &[f32],
        x0: i32,
        y0: i32,
        w: usize,
        h: usize,
    ) {
        self.roi = roi;
        let n = roi.len();
        let lw = rect.left().width as usize;
        let cells = rect.cell_left();
        let (x0f, y0f) = (x0 as f32, y0 as f32);
        let fb = (rect.rectified().f_px * rect.baseline_mm()) as f32;
        let rw = roi.width as usize;
        self.depth_mm[..n].par_chunks_mut(rw).zip(self.valid[..n].par_chunks_mut(rw)).enumerate().for_each(
            |(j, (drow, vrow))| {
                let c0 = (roi.y as usize + j) * lw + roi.x as usize;
                for ((dz, ok), &[xs, ys, g]) in drow.iter_mut().zip(vrow.iter_mut()).zip(&cells[c0..c0 + rw]) {
                    let (xc, yc) = (xs - x0f, ys - y0f);
                    let d = sample(disp, w, h, xc, yc);
                    if d > 0.0 {
                        *dz = fb / d * g;
                        *ok = 1;
                    } else {
                        *dz = 0.0;
                        *ok = 0;
                    }
                }
            },
        );
    }

    /// Normals from box-averaged back-projected points: n = (A(u+r) − A(u−r))
    /// × (A(v+r) − A(v−r)), the paper's "difference approximate derivative"
    /// made robust to per-pixel stereo noise by the averaging.
    pub(crate) fn compute_normals(&mut self, rect: &Rectification, r: usize) {
        let roi = self.roi;
        let (w, h) = (roi.width as usize, roi.height as usize);
        let n = w * h;
        let lw = rect.left().width as usize;
        let rays = rect.rays_left();
        let (depth, valid) = (&self.depth_mm[..n], &self.valid[..n]);
        // Horizontal running sums of (x, y, z, 1) over the valid pixels of row j.
        let hrow = |j: usize, out: &mut [[f32; 4]]| {
            let v = roi.y as usize + j;
            let point = |i: usize| -> [f64; 4] {
                let k = j * w + i;
                if valid[k] == 0 {
                    return [0.0; 4];
                }
                let [rx, ry] = rays[v * lw + roi.x as usize + i];
                let z = depth[k] as f64;
                [rx as f64 * z, ry as f64 * z, z, 1.0]
            };
            let mut acc = [0.0f64; 4];
            for i in 0..(r + 1).min(w) {
                let p = point(i);
                (0..4).for_each(|c| acc[c] += p[c]);
            }
            for (i, o) in out.iter_mut().enumerate() {
                *o = [acc[0] as f32, acc[1] as f32, acc[2] as f32, acc[3] as f32];
                if i + r + 1 < w {
                    let p = point(i + r + 1);
                    (0..4).for_each(|c| acc[c] += p[c]);
                }
                if i >= r {
                    let p = point(i - r);
                    (0..4).for_each(|c| acc[c] -= p[c]);
                }
            }
        };
        // Vertical running sums in bands of rows (both cores share the pass),
        // each band with its own running column sum and a ring of the
        // 2r + 2 horizontal rows in flight (cache-resident: no full-size
        // intermediate plane), written out directly as means (count 1; 0
        // where too few points).
        let min_count = ((2 * r + 1) * (2 * r + 1) / 2) as f32;
        let bands = VERTICAL_BANDS.min(h);
        let band_rows = h.div_ceil(bands);
        let slots = 2 * r + 2;
        let ring_len = (2 * MAX_NORMALS_RADIUS + 2) * self.max_width;
        self.sums[..n]
            .par_chunks_mut(band_rows * w)
            .zip(self.col_acc.par_chunks_mut(self.max_width))
            .zip(self.ring.par_chunks_mut(ring_len))
            .enumerate()
            .for_each(|(b, ((out, col), ring))| {
                let col = &mut col[..w];
                let ring = &mut ring[..slots * w];
                let mut add = |col: &mut [[f64; 4]], jj: usize, fresh: bool| {
                    let row = &mut ring[(jj % slots) * w..(jj % slots + 1) * w];
                    if fresh {
                        hrow(jj, row);
                        for (a, p) in col.iter_mut().zip(row.iter()) {
                            (0..4).for_each(|c| a[c] += p[c] as f64);
                        }
                    } else {
                        for (a, p) in col.iter_mut().zip(row.iter()) {
                            (0..4).for_each(|c| a[c] -= p[c] as f64);
                        }
                    }
                };
                let j0 = b * band_rows;
                // The window of output row j is rows j − r ..= j + r, clipped.
                col.fill([0.0; 4]);
                for jj in j0.saturating_sub(r)..(j0 + r + 1).min(h) {
                    add(col, jj, true);
                }
                for (dj, orow) in out.chunks_exact_mut(w).enumerate() {
                    let j = j0 + dj;
                    for (o, a) in orow.iter_mut().zip(col.iter()) {
                        let s = [a[0] as f32, a[1] as f32, a[2] as f32, a[3] as f32];
                        *o = if s[3] >= min_count {
                            let inv = 1.0 / s[3];
                            [s[0] * inv, s[1] * inv, s[2] * inv, 1.0]
                        } else {
                            [s[0], s[1], s[2], 0.0]
                        };
                    }
                    if j + r + 1 < h {
                        add(col, j + r + 1, true);
                    }
                    if j >= r {
                        add(col, j - r, false);
                    }
                }
            });
        let sums = &self.sums[..n];
        let mean = |i: usize, j: usize| -> Option<[f32; 3]> {
            let s = sums[j * w + i];
            (s[3] > 0.0).then_some([s[0], s[1], s[2]])
        };
        self.normals[..n].par_chunks_mut(w).enumerate().for_each(|(j, out)| {
            for (i, nrm) in out.iter_mut().enumerate() {
                *nrm = [0.0; 3];
                if valid[j * w + i] == 0 || i < r || j < r || i + r >= w || j + r >= h {
                    continue;
                }
                let (Some(l), Some(rt), Some(t), Some(b), Some(c)) =
                    (mean(i - r, j), mean(i + r, j), mean(i, j - r), mean(i, j + r), mean(i, j))
                else {
                    continue;
                };
                let du = [rt[0] - l[0], rt[1] - l[1], rt[2] - l[2]];
                let dv = [b[0] - t[0], b[1] - t[1], b[2] - t[2]];
                let mut nv =
                    [du[1] * dv[2] - du[2] * dv[1], du[2] * dv[0] - du[0] * dv[2], du[0] * dv[1] - du[1] * dv[0]];
                let len = (nv[0] * nv[0] + nv[1] * nv[1] + nv[2] * nv[2]).sqrt();
                if !(len > 0.0 && len.is_finite()) {
                    continue;
                }
                if nv[0] * c[0] + nv[1] * c[1] + nv[2] * c[2] > 0.0 {
                    nv = [-nv[0], -nv[1], -nv[2]];
                }
                let inv = 1.0 / len;
                *nrm = [nv[0] * inv, nv[1] * inv, nv[2] * inv];
            }
        });
        self.has_normals = true;
    }
}

/// Disparity at (x, y) of a `w × h` window; ≤ 0 (or NaN) means none.
#[inline]
fn sample(disp: &[f32], w: usize, h: usize, x: f32, y: f32) -> f32 {
    if !(x > -0.5 && y > -0.5 && x < w as f32 - 0.5 && y < h as f32 - 0.5) {
        return f32::NAN;
    }
    // x, y > −0.5: truncation then clamping at 0 is the floor clamped at 0
    // (without SSE4.1, `floor` is a libm call per pixel).
    let (x0, y0) = (x.max(0.0) as usize, y.max(0.0) as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let q = [disp[y0 * w + x0], disp[y0 * w + x1], disp[y1 * w + x0], disp[y1 * w + x1]];
    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
    for v in q {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if q.iter().all(|v| !v.is_nan()) && hi - lo <= 1.0 {
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let (fx, fy) = (fx.clamp(0.0, 1.0), fy.clamp(0.0, 1.0));
        let top = q[0] + fx * (q[1] - q[0]);
        let bot = q[2] + fx * (q[3] - q[2]);
        return top + fy * (bot - top);
    }
    let (xn, yn) = (round_nonneg(x).min(w - 1), round_nonneg(y).min(h - 1));
    disp[yn * w + xn]
}

/// `x.round().max(0.0) as usize` for x > −0.5, exactly, without the libm
/// call: the fraction x − trunc(x) of a non-negative float is exact.
#[inline(always)]
fn round_nonneg(x: f32) -> usize {
    let x = x.max(0.0);
    let t = x as usize;
    t + (x - t as f32 >= 0.5) as usize
}
