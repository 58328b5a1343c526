//! The stereo matcher: all buffers allocated once in `new`, `compute_into`
//! allocates nothing.

use std::time::Instant;

use rayon::prelude::*;

use super::cost::{census, cost_volume};
use super::depth::{StereoDepth, MAX_NORMALS_RADIUS};
use super::filter::filter_speckles;
use super::rectify::{Eye, Rectification};
use super::sgm::{scan, wta, ScanBufs, ScanInput, WtaInput, WTA_BANDS};
use super::{DisparityRange, Roi, SgmPaths, StereoError, StereoParams};

/// The disparity of the last frame on the matching grid (rectified, left
/// view): `data[j * width + i]` belongs to matching-grid pixel (x0 + i, y0 + j);
/// NaN = hole.
#[derive(Debug, Clone, Copy)]
pub struct RectDisparity<'a> {
    pub x0: i32,
    pub y0: i32,
    pub width: usize,
    pub height: usize,
    pub data: &'a [f32],
}

/// What one frame did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StereoStats {
    /// Matching-grid window (with margins) that was matched.
    pub window_width: usize,
    pub window_height: usize,
    pub disparities: usize,
    /// Valid fraction of the window before / after the small-region filter.
    pub window_valid_before_filter: f64,
    pub window_valid: f64,
    /// Valid fraction of the ROI in the output grid.
    pub coverage: f64,
    /// Wall time per stage, µs: remap, census + cost, SGM, WTA + LR, speckle, depth + normals.
    pub stage_us: [u32; 6],
}

/// Semi-global matcher for one rig, preallocated for a maximum ROI and disparity count.
#[derive(Debug, Clone)]
pub struct StereoMatcher {
    rect: Rectification,
    params: StereoParams,
    w_cap: usize,
    h_cap: usize,
    d_cap: usize,
    max_roi: (u32, u32),
    img_l: Vec<f32>,
    val_l: Vec<u8>,
    img_r: Vec<f32>,
    val_r: Vec<u8>,
    cen_l: Vec<u64>,
    cv_l: Vec<u8>,
    cen_r: Vec<u64>,
    cv_r: Vec<u8>,
    cost: Vec<u8>,
    img8: Vec<u8>,
    blur_tmp: Vec<f32>,
    p2_lut: [u16; 256],
    acc_f: Vec<u16>,
    acc_b: Vec<u16>,
    scan_f: ScanBufs,
    scan_b: ScanBufs,
    disp: Vec<f32>,
    kbest: Vec<u16>,
    right_best: Vec<u32>,
    /// Per WTA band: vertical sums of the raw costs (`w × d` padded).
    wta_colsum: Vec<u16>,
    labels: Vec<u8>,
    members: Vec<u32>,
    last: Option<(i32, i32, usize, usize)>,
}

impl StereoMatcher {
    /// Allocates every buffer for ROIs up to `max_roi_width × max_roi_height`
    /// left pixels and up to `max_disparities` disparities per pixel.
    pub fn new(
        rect: Rectification,
        params: StereoParams,
        max_roi_width: u32,
        max_roi_height: u32,
        max_disparities: u32,
    ) -> Result<StereoMatcher, StereoError> {
        check_params(&params)?;
        if max_roi_width == 0 || max_roi_height == 0 {
            return Err(StereoError::BadParameter("max_roi"));
        }
        if !(3..=1024).contains(&max_disparities) {
            return Err(StereoError::BadParameter("max_disparities"));
        }
        let coarse = rect.rectified();
        let s = rect.downscale() as usize;
        let m = params.aggregation_margin_px as usize + 2;
        // The rectified image of an ROI is its size / s, a little more where
        // the rectifying rotation or distortion stretches it.
        let grow = |n: u32, lim: u32| ((n as usize).div_ceil(s) * 9 / 8 + 2 * m + 4).min(lim as usize);
        let (w_cap, h_cap) = (grow(max_roi_width, coarse.width), grow(max_roi_height, coarse.height));
        let d_cap = max_disparities as usize;
        let d_pad = d_cap.next_multiple_of(16);
        let r = params.census_radius as usize;
        let wr_cap = w_cap + d_cap - 1;
        let n = w_cap * h_cap;
        Ok(StereoMatcher {
            params,
            w_cap,
            h_cap,
            d_cap,
            max_roi: (max_roi_width, max_roi_height),
            img_l: vec![0.0; (w_cap + 2 * r) * (h_cap + 2 * r)],
            val_l: vec![0; (w_cap + 2 * r) * (h_cap + 2 * r)],
            img_r: vec![0.0; (wr_cap + 2 * r) * (h_cap + 2 * r)],
            val_r: vec![0; (wr_cap + 2 * r) * (h_cap + 2 * r)],
            cen_l: vec![0; n],
            cv_l: vec![0; n],
            cen_r: vec![0; wr_cap * h_cap],
            cv_r: vec![0; wr_cap * h_cap],
            cost: vec![0; n * d_pad],
            img8: vec![0; n],
            blur_tmp: vec![0.0; (wr_cap + 2 * r) * (h_cap + 2 * r)],
            p2_lut: [0; 256],
            acc_f: vec![0; n * d_pad],
            acc_b: vec![0; n * d_pad],
            scan_f: ScanBufs::new(w_cap, d_pad),
            scan_b: ScanBufs::new(w_cap, d_pad),
            disp: vec![f32::NAN; n],
            kbest: vec![0; n],
            right_best: vec![0; wr_cap * h_cap],
            wta_colsum: vec![0; WTA_BANDS * w_cap * d_pad],
            labels: vec![0; n],
            members: Vec::with_capacity(n),
            last: None,
            rect,
        })
    }

    pub fn rectification(&self) -> &Rectification {
        &self.rect
    }

    pub fn params(&self) -> &StereoParams {
        &self.params
    }

    /// Disparities for depths `near_mm..=far_mm` (see [`Rectification::disparity_range`]).
    pub fn disparity_range(&self, near_mm: f64, far_mm: f64) -> Result<DisparityRange, StereoError> {
        self.rect.disparity_range(near_mm, far_mm)
    }

    /// Disparities for a TOF depth band ± `margin_frac` (see [`Rectification::tof_disparity_range`]).
    pub fn tof_disparity_range(
        &self,
        tof_near_mm: f64,
        tof_far_mm: f64,
        margin_frac: f64,
    ) -> Result<DisparityRange, StereoError> {
        self.rect.tof_disparity_range(tof_near_mm, tof_far_mm, margin_frac)
    }

    /// The matching-grid disparity of the last `compute_into` (None before the first).
    pub fn rect_disparity(&self) -> Option<RectDisparity<'_>> {
        let (x0, y0, width, height) = self.last?;
        Some(RectDisparity { x0, y0, width, height, data: &self.disp[..width * height] })
    }

    /// Whether `roi` of the left original image fits this matcher's
    /// buffers (its rectified extent depends on where it is, not only on
    /// its size).
    pub fn fits(&self, roi: Roi) -> bool {
        let lc = self.rect.left();
        let in_bounds = !roi.is_empty()
            && roi.x.checked_add(roi.width).is_some_and(|e| e <= lc.width)
            && roi.y.checked_add(roi.height).is_some_and(|e| e <= lc.height);
        in_bounds && roi.width <= self.max_roi.0 && roi.height <= self.max_roi.1 && self.window(roi).is_ok()
    }

    /// Stereo depth over `roi` of the left original image from the two
    /// intensity planes (original camera grids, row-major, any linear unit).
    pub fn compute_into(
        &mut self,
        left: &[f32],
        right: &[f32],
        roi: Roi,
        range: DisparityRange,
        out: &mut StereoDepth,
    ) -> Result<StereoStats, StereoError> {
        self.rect.check_source(Eye::Left, left)?;
        self.rect.check_source(Eye::Right, right)?;
        let lc = *self.rect.left();
        let in_bounds = !roi.is_empty()
            && roi.x.checked_add(roi.width).is_some_and(|e| e <= lc.width)
            && roi.y.checked_add(roi.height).is_some_and(|e| e <= lc.height);
        if !in_bounds {
            return Err(StereoError::RoiOutOfBounds { roi, width: lc.width, height: lc.height });
        }
        if roi.width > self.max_roi.0 || roi.height > self.max_roi.1 || !out.fits(roi) {
            return Err(StereoError::RoiTooLarge { roi });
        }
        if range.max_px < range.min_px + 2 {
            return Err(StereoError::BadDisparityRange { min_px: range.min_px, max_px: range.max_px });
        }
        let d = range.count();
        if d > self.d_cap || range.max_px as usize >= self.rect.rectified().width as usize {
            return Err(StereoError::DisparityRangeTooLarge {
                min_px: range.min_px,
                max_px: range.max_px,
                capacity: self.d_cap as u32,
            });
        }
        let (x0, y0, w, h) = self.window(roi)?;
        let mut clock = Instant::now();
        let mut stage_us = [0u32; 6];
        let mut lap = |i: usize| {
            let now = Instant::now();
            stage_us[i] = (now - clock).as_micros().min(u32::MAX as u128) as u32;
            clock = now;
        };
        let p = self.params;
        let r = p.census_radius as usize;
        let wr = w + d - 1;
        let xr0 = x0 - range.max_px as i32;
        let (lw, lh) = (w + 2 * r, h + 2 * r);
        let (rw, rh) = (wr + 2 * r, h + 2 * r);
        self.rect.remap_window(Eye::Left, left, x0 - r as i32, y0 - r as i32, lw, lh, &mut self.img_l, &mut self.val_l);
        self.rect.remap_window(
            Eye::Right,
            right,
            xr0 - r as i32,
            y0 - r as i32,
            rw,
            rh,
            &mut self.img_r,
            &mut self.val_r,
        );
        if p.prefilter_radius_px > 0 {
            let pr = p.prefilter_radius_px as usize;
            box_blur(&mut self.img_l[..lw * lh], lw, lh, pr, &mut self.blur_tmp);
            box_blur(&mut self.img_r[..rw * rh], rw, rh, pr, &mut self.blur_tmp);
        }
        lap(0);
        census(&self.img_l, &self.val_l, w, h, r, &mut self.cen_l, &mut self.cv_l);
        census(&self.img_r, &self.val_r, wr, h, r, &mut self.cen_r, &mut self.cv_r);
        let max_bits = ((2 * r + 1) * (2 * r + 1) - 1) as u8;
        let dp = d.next_multiple_of(16);
        cost_volume(&self.cen_l, &self.cv_l, &self.cen_r, &self.cv_r, w, wr, h, d, dp, max_bits, &mut self.cost);

        lap(1);
        // Intensity range of the valid window, for the P2 adaptation.
        let (lo, hi) = self.img_l[..lw * lh]
            .par_iter()
            .zip(self.val_l[..lw * lh].par_iter())
            .filter(|(_, &v)| v != 0)
            .map(|(&x, _)| (x, x))
            .reduce(|| (f32::INFINITY, f32::NEG_INFINITY), |a, b| (a.0.min(b.0), a.1.max(b.1)));
        let span = if hi > lo { hi - lo } else { 1.0 };
        let q = 255.0 / span;
        let img_l = &self.img_l;
        self.img8[..w * h].par_chunks_mut(w).enumerate().for_each(|(y, row)| {
            let src = &img_l[(y + r) * lw + r..(y + r) * lw + r + w];
            for (o, &v) in row.iter_mut().zip(src) {
                *o = ((v - lo) * q).clamp(0.0, 255.0) as u8;
            }
        });
        for (k, e) in self.p2_lut.iter_mut().enumerate() {
            let p2 = p.p2 as f32 / (1.0 + k as f32 / 255.0 / p.p2_gradient_frac);
            *e = (p2 as u16).max(p.p1 + 1);
        }
        let inp = ScanInput {
            cost: &self.cost[..w * h * dp],
            img8: &self.img8[..w * h],
            w,
            h,
            d: dp,
            p1: p.p1,
            p2_lut: &self.p2_lut,
            eight: p.paths == SgmPaths::Eight,
        };
        let (acc_f, acc_b) = (&mut self.acc_f[..w * h * dp], &mut self.acc_b[..w * h * dp]);
        let (scan_f, scan_b) = (&mut self.scan_f, &mut self.scan_b);
        rayon::join(|| scan(&inp, true, scan_f, acc_f), || scan(&inp, false, scan_b, acc_b));
        lap(2);
        let wi = WtaInput {
            fwd: &self.acc_f[..w * h * dp],
            bwd: &self.acc_b[..w * h * dp],
            left_valid: &self.cv_l,
            right_valid: &self.cv_r,
            w,
            wr,
            h,
            d,
            stride: dp,
            min_px: range.min_px,
            uniqueness_percent: p.uniqueness_percent,
            lr_max_diff: p.lr_max_diff_px,
            subpixel: p.subpixel,
            cost: &self.cost[..w * h * dp],
            refine_radius: p.subpixel_radius_px as usize,
        };
        wta(&wi, &mut self.disp, &mut self.kbest, &mut self.right_best, &mut self.wta_colsum);
        let valid_frac = |disp: &[f32]| disp.iter().filter(|v| !v.is_nan()).count() as f64 / (w * h) as f64;
        let before = valid_frac(&self.disp[..w * h]);
        lap(3);
        filter_speckles(
            &mut self.disp,
            w,
            h,
            p.speckle_max_diff_px,
            p.min_region_px as usize,
            &mut self.labels,
            &mut self.members,
        );
        let after = valid_frac(&self.disp[..w * h]);
        lap(4);
        self.last = Some((x0, y0, w, h));
        out.clear(roi);
        out.fill_from_disparity(&self.rect, roi, &self.disp[..w * h], x0, y0, w, h);
        if p.normals_radius_px > 0 {
            out.compute_normals(&self.rect, p.normals_radius_px as usize);
        }
        lap(5);
        Ok(StereoStats {
            window_width: w,
            window_height: h,
            disparities: d,
            window_valid_before_filter: before,
            window_valid: after,
            coverage: out.coverage(),
            stage_us,
        })
    }

    /// The matching-grid window of an ROI: the bounding box of its border's
    /// rectified image, plus interpolation and aggregation margins, clipped
    /// to the rectified grid.
    fn window(&self, roi: Roi) -> Result<(i32, i32, usize, usize), StereoError> {
        let inv = self.rect.inv_left();
        let lw = self.rect.left().width as usize;
        let s = self.rect.downscale() as f32;
        let half = 0.5 * (s - 1.0);
        let (mut xmin, mut xmax, mut ymin, mut ymax) =
            (f32::INFINITY, f32::NEG_INFINITY, f32::INFINITY, f32::NEG_INFINITY);
        let mut visit = |u: u32, v: u32| {
            let [xf, yf, _] = inv[v as usize * lw + u as usize];
            if xf.is_finite() && yf.is_finite() {
                xmin = xmin.min(xf);
                xmax = xmax.max(xf);
                ymin = ymin.min(yf);
                ymax = ymax.max(yf);
            }
        };
        let (u1, v1) = (roi.x + roi.width - 1, roi.y + roi.height - 1);
        for u in roi.x..=u1 {
            visit(u, roi.y);
            visit(u, v1);
        }
        for v in roi.y..=v1 {
            visit(roi.x, v);
            visit(u1, v);
        }
        if !xmin.is_finite() {
            return Err(StereoError::RoiOutOfBounds { roi, width: lw as u32, height: self.rect.left().height });
        }
        let m = self.params.aggregation_margin_px as i32 + 1;
        let coarse = self.rect.rectified();
        let x0 = (((xmin - half) / s).floor() as i32 - m).max(0);
        let y0 = (((ymin - half) / s).floor() as i32 - m).max(0);
        let x1 = (((xmax - half) / s).ceil() as i32 + m).min(coarse.width as i32 - 1);
        let y1 = (((ymax - half) / s).ceil() as i32 + m).min(coarse.height as i32 - 1);
        if x1 < x0 || y1 < y0 {
            return Err(StereoError::RoiOutOfBounds { roi, width: lw as u32, height: self.rect.left().height });
        }
        let (w, h) = ((x1 - x0 + 1) as usize, (y1 - y0 + 1) as usize);
        if w > self.w_cap || h > self.h_cap {
            return Err(StereoError::RoiTooLarge { roi });
        }
        Ok((x0, y0, w, h))
    }
}

/// In-place box blur of radius `r` (clipped at the border): census bits of a
/// weakly textured surface are otherwise decided by sensor noise.
fn box_blur(img: &mut [f32], w: usize, h: usize, r: usize, tmp: &mut [f32]) {
    let tmp = &mut tmp[..w * h];
    tmp.par_chunks_mut(w).zip(img.par_chunks(w)).for_each(|(t, src)| {
        for (x, tv) in t.iter_mut().enumerate() {
            let (a, b) = (x.saturating_sub(r), (x + r).min(w - 1));
            *tv = src[a..=b].iter().sum::<f32>() / (b - a + 1) as f32;
        }
    });
    let tmp = &*tmp;
    img.par_chunks_mut(w).enumerate().for_each(|(y, out)| {
        let (a, b) = (y.saturating_sub(r), (y + r).min(h - 1));
        out.fill(0.0);
        for yy in a..=b {
            for (o, &t) in out.iter_mut().zip(&tmp[yy * w..(yy + 1) * w]) {
                *o += t;
            }
        }
        let inv = 1.0 / (b - a + 1) as f32;
        out.iter_mut().for_each(|o| *o *= inv);
    });
}

fn check_params(p: &StereoParams) -> Result<(), StereoError> {
    if !(2..=3).contains(&p.census_radius) {
        return Err(StereoError::BadParameter("census_radius"));
    }
    if p.p1 == 0 || p.p2 <= p.p1 || p.p2 > 2000 {
        return Err(StereoError::BadParameter("p1/p2"));
    }
    if !(p.p2_gradient_frac.is_finite() && p.p2_gradient_frac > 0.0) {
        return Err(StereoError::BadParameter("p2_gradient_frac"));
    }
    if !(p.speckle_max_diff_px.is_finite() && p.speckle_max_diff_px >= 0.0) {
        return Err(StereoError::BadParameter("speckle_max_diff_px"));
    }
    // Box sums of 48-bit census costs stay inside u16 up to radius 16.
    if p.prefilter_radius_px > 4 {
        return Err(StereoError::BadParameter("prefilter_radius_px"));
    }
    if p.subpixel_radius_px > 16 {
        return Err(StereoError::BadParameter("subpixel_radius_px"));
    }
    if p.uniqueness_percent > 1000 || p.aggregation_margin_px > 256 || p.normals_radius_px as usize > MAX_NORMALS_RADIUS
    {
        return Err(StereoError::BadParameter("uniqueness/margin/normals radius"));
    }
    Ok(())
}
