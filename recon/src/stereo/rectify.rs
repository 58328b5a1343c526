//! Rectification from the rig calibration: both cameras rotated onto a common
//! orientation whose x axis is the baseline (Fusiello et al. 2000), one
//! common pinhole, remap LUTs built once; and the inverse map from the left
//! camera's original pixels onto the rectified grid, because the
//! reconstruction consumes depth in the original grid.

use nalgebra::{Isometry3, Matrix3, Rotation3, Vector3};
use rayon::prelude::*;

use super::{DisparityRange, Pinhole, StereoError};

/// The common rectified camera (no distortion, square pixels).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RectifiedPinhole {
    pub width: u32,
    pub height: u32,
    pub f_px: f64,
    pub cx: f64,
    pub cy: f64,
}

/// Which camera a plane comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Eye {
    Left,
    Right,
}

/// Rectifying rotations, the common pinhole and the LUTs, for one rig.
#[derive(Debug, Clone)]
pub struct Rectification {
    left: Pinhole,
    right: Pinhole,
    rect_from_left: Rotation3<f64>,
    rect_from_right: Rotation3<f64>,
    baseline_mm: f64,
    /// At the original (angle-image) resolution.
    fine: RectifiedPinhole,
    /// At the matching resolution (`fine` / downscale).
    coarse: RectifiedPinhole,
    downscale: u32,
    /// Fine rectified pixel → source pixel (u, v) of the left / right camera.
    /// (as bilinear taps: the source offset and weights, resolved once).
    lut_left: Vec<Tap>,
    lut_right: Vec<Tap>,
    /// Left original pixel → (fine rectified u, v, z_left / z_rect).
    inv_left: Vec<[f32; 3]>,
    /// The same on the matching grid: ((u − (s − 1)/2) / s, (v − …) / s, z ratio).
    cell_left: Vec<[f32; 3]>,
    /// Left original pixel → undistorted normalised ray (x/z, y/z).
    rays_left: Vec<[f32; 2]>,
}

impl Rectification {
    /// Builds the rectification of `right_from_left` (mm) at `downscale`
    /// (1..=4: matching-grid pixel = downscale × downscale original pixels).
    pub fn new(
        left: &Pinhole,
        right: &Pinhole,
        right_from_left: &Isometry3<f64>,
        downscale: u32,
    ) -> Result<Rectification, StereoError> {
        left.check("left")?;
        right.check("right")?;
        if !(1..=4).contains(&downscale) {
            return Err(StereoError::BadDownscale(downscale));
        }
        let r = right_from_left.rotation.to_rotation_matrix();
        let t = right_from_left.translation.vector;
        // The right camera's centre in the left frame.
        let c_right = -(r.transpose() * t);
        let baseline_mm = c_right.norm();
        if !(baseline_mm.is_finite() && baseline_mm > 1e-3) {
            return Err(StereoError::BadBaseline { baseline_mm });
        }
        let x_axis = c_right / baseline_mm;
        let z_mean = Vector3::z() + r.transpose() * Vector3::z();
        let z_perp = z_mean - x_axis * z_mean.dot(&x_axis);
        if z_perp.norm() < 1e-6 {
            return Err(StereoError::BadBaseline { baseline_mm });
        }
        let z_axis = z_perp.normalize();
        let y_axis = z_axis.cross(&x_axis);
        let m = Matrix3::from_rows(&[x_axis.transpose(), y_axis.transpose(), z_axis.transpose()]);
        let rect_from_left = Rotation3::from_matrix_unchecked(m);
        let rect_from_right = rect_from_left * r.transpose();

        let f_px = 0.25 * (left.fx + left.fy + right.fx + right.fy);
        // Keep the left principal point where it was (for a rig that is
        // already parallel the left remap is the identity); the rows are
        // centred between the two cameras' principal rays.
        let pl = rect_from_left * Vector3::z();
        let pr = rect_from_right * Vector3::z();
        let cx = left.cx - f_px * pl.x / pl.z;
        let cy = 0.5 * ((left.cy - f_px * pl.y / pl.z) + (right.cy - f_px * pr.y / pr.z));
        let fine = RectifiedPinhole { width: left.width, height: left.height, f_px, cx, cy };
        let s = downscale as f64;
        let coarse = RectifiedPinhole {
            width: left.width / downscale,
            height: left.height / downscale,
            f_px: f_px / s,
            cx: (cx - 0.5 * (s - 1.0)) / s,
            cy: (cy - 0.5 * (s - 1.0)) / s,
        };

        let build_lut = |cam: &Pinhole, cam_from_rect: Rotation3<f64>| -> Vec<[f32; 2]> {
            let w = fine.width as usize;
            (0..fine.width as usize * fine.height as usize)
                .into_par_iter()
                .map(|i| {
                    let (u, v) = ((i % w) as f64, (i / w) as f64);
                    let ray = Vector3::new((u - fine.cx) / fine.f_px, (v - fine.cy) / fine.f_px, 1.0);
                    match cam.project_px(&(cam_from_rect * ray)) {
                        Some([a, b]) => [a as f32, b as f32],
                        None => [f32::NAN, f32::NAN],
                    }
                })
                .collect()
        };
        let lut_left = taps(&build_lut(left, rect_from_left.inverse()), left);
        let lut_right = taps(&build_lut(right, rect_from_right.inverse()), right);
        let lw = left.width as usize;
        let (inv_left, rays_left): (Vec<[f32; 3]>, Vec<[f32; 2]>) = (0..lw * left.height as usize)
            .into_par_iter()
            .map(|i| {
                let ray = left.ray((i % lw) as f64, (i / lw) as f64);
                let p = rect_from_left * ray;
                let (xr, yr) = (fine.f_px * p.x / p.z + fine.cx, fine.f_px * p.y / p.z + fine.cy);
                ([xr as f32, yr as f32, (1.0 / p.z) as f32], [ray.x as f32, ray.y as f32])
            })
            .unzip();
        let (sf, half) = (downscale as f32, 0.5 * (downscale as f32 - 1.0));
        let cell_left = inv_left.iter().map(|&[xf, yf, g]| [(xf - half) / sf, (yf - half) / sf, g]).collect();
        Ok(Rectification {
            left: *left,
            right: *right,
            rect_from_left,
            rect_from_right,
            baseline_mm,
            fine,
            coarse,
            downscale,
            lut_left,
            lut_right,
            inv_left,
            cell_left,
            rays_left,
        })
    }

    /// The rectified camera on the matching grid.
    pub fn rectified(&self) -> RectifiedPinhole {
        self.coarse
    }

    /// The rectified camera at the original resolution.
    pub fn rectified_full(&self) -> RectifiedPinhole {
        self.fine
    }

    pub fn downscale(&self) -> u32 {
        self.downscale
    }

    pub fn baseline_mm(&self) -> f64 {
        self.baseline_mm
    }

    pub fn left(&self) -> &Pinhole {
        &self.left
    }

    pub fn right(&self) -> &Pinhole {
        &self.right
    }

    pub fn rect_from_left(&self) -> Rotation3<f64> {
        self.rect_from_left
    }

    pub fn rect_from_right(&self) -> Rotation3<f64> {
        self.rect_from_right
    }

    /// Disparities (matching grid) that cover depths `near_mm..=far_mm` of the
    /// rectified frame, widened by one pixel each side for the sub-pixel fit.
    pub fn disparity_range(&self, near_mm: f64, far_mm: f64) -> Result<DisparityRange, StereoError> {
        let empty = StereoError::EmptyDisparityRange { near_mm, far_mm };
        if !(near_mm.is_finite() && far_mm.is_finite() && near_mm > 0.0 && far_mm >= near_mm) {
            return Err(empty);
        }
        let fb = self.coarse.f_px * self.baseline_mm;
        let max = (fb / near_mm).ceil() + 1.0;
        let min = ((fb / far_mm).floor() - 1.0).max(0.0);
        if max > (self.coarse.width as f64) || max < 1.0 {
            return Err(empty);
        }
        Ok(DisparityRange { min_px: min as u32, max_px: max as u32 })
    }

    /// The disparity range for a depth band measured by the TOF prior
    /// (`tof_near_mm..=tof_far_mm`, e.g. the ROI's TOF depth percentiles),
    /// widened by `margin_frac` of the depth each side (near × (1 − m), far ×
    /// (1 + m)) for TOF error and the scene beyond its coverage, and to at
    /// least 3 disparities. The matching cost is proportional to the count.
    pub fn tof_disparity_range(
        &self,
        tof_near_mm: f64,
        tof_far_mm: f64,
        margin_frac: f64,
    ) -> Result<DisparityRange, StereoError> {
        if !(margin_frac.is_finite() && (0.0..0.9).contains(&margin_frac)) {
            return Err(StereoError::BadParameter("margin_frac"));
        }
        let mut r = self.disparity_range(tof_near_mm * (1.0 - margin_frac), tof_far_mm * (1.0 + margin_frac))?;
        if r.count() < 3 {
            r.max_px = r.min_px + 2;
            if r.max_px as f64 > self.coarse.width as f64 {
                return Err(StereoError::EmptyDisparityRange { near_mm: tof_near_mm, far_mm: tof_far_mm });
            }
        }
        Ok(r)
    }

    /// Depth along the rectified z of a matching-grid disparity.
    pub fn rect_depth_mm(&self, disparity_px: f32) -> f32 {
        (self.coarse.f_px * self.baseline_mm) as f32 / disparity_px
    }

    /// A left original pixel on the fine rectified grid (analytic).
    pub fn rect_from_left_px(&self, u: f64, v: f64) -> [f64; 2] {
        self.to_rect(&self.left, self.rect_from_left, u, v)
    }

    /// A right original pixel on the fine rectified grid (analytic).
    pub fn rect_from_right_px(&self, u: f64, v: f64) -> [f64; 2] {
        self.to_rect(&self.right, self.rect_from_right, u, v)
    }

    /// A fine rectified pixel in the left original image (analytic).
    pub fn left_from_rect_px(&self, u: f64, v: f64) -> Option<[f64; 2]> {
        let ray = Vector3::new((u - self.fine.cx) / self.fine.f_px, (v - self.fine.cy) / self.fine.f_px, 1.0);
        self.left.project_px(&(self.rect_from_left.inverse() * ray))
    }

    /// A fine rectified pixel in the right original image (analytic).
    pub fn right_from_rect_px(&self, u: f64, v: f64) -> Option<[f64; 2]> {
        let ray = Vector3::new((u - self.fine.cx) / self.fine.f_px, (v - self.fine.cy) / self.fine.f_px, 1.0);
        self.right.project_px(&(self.rect_from_right.inverse() * ray))
    }

    fn to_rect(&self, cam: &Pinhole, rect_from_cam: Rotation3<f64>, u: f64, v: f64) -> [f64; 2] {
        let p = rect_from_cam * cam.ray(u, v);
        [self.fine.f_px * p.x / p.z + self.fine.cx, self.fine.f_px * p.y / p.z + self.fine.cy]
    }

    /// The LUT entry of a left original pixel: (fine rectified u, v, z_left / z_rect).
    pub(crate) fn inv_left(&self) -> &[[f32; 3]] {
        &self.inv_left
    }

    /// [`Self::inv_left`] on the matching grid (divided once, not per frame).
    pub(crate) fn cell_left(&self) -> &[[f32; 3]] {
        &self.cell_left
    }

    pub(crate) fn rays_left(&self) -> &[[f32; 2]] {
        &self.rays_left
    }

    /// Rectifies the whole image of one camera onto the matching grid
    /// (`rectified()` size); pixels without a source are 0 with `valid` 0.
    pub fn remap_full_left(&self, src: &[f32], out: &mut [f32], valid: &mut [u8]) -> Result<(), StereoError> {
        self.remap_full(Eye::Left, src, out, valid)
    }

    /// As [`Self::remap_full_left`], for the right camera.
    pub fn remap_full_right(&self, src: &[f32], out: &mut [f32], valid: &mut [u8]) -> Result<(), StereoError> {
        self.remap_full(Eye::Right, src, out, valid)
    }

    fn remap_full(&self, eye: Eye, src: &[f32], out: &mut [f32], valid: &mut [u8]) -> Result<(), StereoError> {
        let (w, h) = (self.coarse.width as usize, self.coarse.height as usize);
        self.check_source(eye, src)?;
        for (name, got) in [("out", out.len()), ("valid", valid.len())] {
            if got != w * h {
                return Err(StereoError::PlaneSize { name, expected: w * h, got });
            }
        }
        self.remap_window(eye, src, 0, 0, w, h, out, valid);
        Ok(())
    }

    pub(crate) fn check_source(&self, eye: Eye, src: &[f32]) -> Result<(), StereoError> {
        let cam = match eye {
            Eye::Left => &self.left,
            Eye::Right => &self.right,
        };
        let expected = cam.width as usize * cam.height as usize;
        if src.len() != expected {
            let name = if eye == Eye::Left { "left" } else { "right" };
            return Err(StereoError::PlaneSize { name, expected, got: src.len() });
        }
        Ok(())
    }

    /// Rectifies a `w × h` window of the matching grid starting at (x0, y0)
    /// (may stick out of the grid): each matching pixel is the mean of the
    /// bilinear samples at its downscale × downscale fine pixels, a box
    /// prefilter that also averages the sensor noise down.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn remap_window(
        &self,
        eye: Eye,
        src: &[f32],
        x0: i32,
        y0: i32,
        w: usize,
        h: usize,
        out: &mut [f32],
        valid: &mut [u8],
    ) {
        let (cam, lut) = match eye {
            Eye::Left => (&self.left, &self.lut_left),
            Eye::Right => (&self.right, &self.lut_right),
        };
        let sw = cam.width as usize;
        let src = &src[..sw * cam.height as usize];
        let fw = self.fine.width as usize;
        let fh = self.fine.height as i64;
        let s = self.downscale as i64;
        // Matching columns whose s fine columns are all on the fine grid.
        let i_lo = (-(x0 as i64)).clamp(0, w as i64) as usize;
        let i_hi = ((fw as i64 / s) - x0 as i64).clamp(i_lo as i64, w as i64) as usize;
        out[..w * h].par_chunks_mut(w).zip(valid[..w * h].par_chunks_mut(w)).enumerate().for_each(
            |(j, (orow, vrow))| {
                let yf0 = (y0 as i64 + j as i64) * s;
                orow.fill(0.0);
                vrow.fill(0);
                if yf0 < 0 || yf0 + s > fh {
                    return;
                }
                let xf0 = ((x0 as i64 + i_lo as i64) * s) as usize;
                let lut = &lut[yf0 as usize * fw..];
                let (orow, vrow) = (&mut orow[i_lo..i_hi], &mut vrow[i_lo..i_hi]);
                match s {
                    1 => remap_row::<1>(src, sw, lut, fw, xf0, orow, vrow),
                    2 => remap_row::<2>(src, sw, lut, fw, xf0, orow, vrow),
                    3 => remap_row::<3>(src, sw, lut, fw, xf0, orow, vrow),
                    _ => remap_row::<4>(src, sw, lut, fw, xf0, orow, vrow),
                }
            },
        );
    }
}

/// A fine rectified pixel's bilinear source: the top-left source offset
/// and the weights; `idx == u32::MAX` where the sample is outside the
/// source's pixel-centre hull.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Tap {
    idx: u32,
    fu: f32,
    fv: f32,
}

/// Resolves the (u, v) LUT into taps (exactly the old per-sample arithmetic).
fn taps(lut: &[[f32; 2]], cam: &Pinhole) -> Vec<Tap> {
    let (w, h) = (cam.width as usize, cam.height as usize);
    lut.par_iter()
        .map(|&[u, v]| {
            if !(u >= 0.0 && v >= 0.0 && u <= (w - 1) as f32 && v <= (h - 1) as f32) {
                return Tap { idx: u32::MAX, fu: 0.0, fv: 0.0 };
            }
            let (iu, iv) = ((u as usize).min(w - 2), (v as usize).min(h - 2));
            Tap { idx: (iv * w + iu) as u32, fu: u - iu as f32, fv: v - iv as f32 }
        })
        .collect()
}

/// One matching row: each pixel the mean of its S × S fine pixels' bilinear
/// samples (`lut` starts at the first fine row, `xf0` the first fine column).
#[inline(always)]
fn remap_row<const S: usize>(
    src: &[f32],
    sw: usize,
    lut: &[Tap],
    fw: usize,
    xf0: usize,
    orow: &mut [f32],
    vrow: &mut [u8],
) {
    let inv_n = 1.0 / (S * S) as f32;
    for (i, (o, v)) in orow.iter_mut().zip(vrow.iter_mut()).enumerate() {
        let xf = xf0 + i * S;
        let mut acc = 0.0f32;
        let mut ok = true;
        for b in 0..S {
            for a in 0..S {
                let t = lut[b * fw + xf + a];
                if t.idx == u32::MAX {
                    ok = false;
                    continue;
                }
                // Always inside (the tap's top-left is at most (w − 2, h − 2)).
                let Some(q) = src.get(t.idx as usize..t.idx as usize + sw + 2) else {
                    ok = false;
                    continue;
                };
                let top = q[0] + t.fu * (q[1] - q[0]);
                let bot = q[sw] + t.fu * (q[sw + 1] - q[sw]);
                acc += top + t.fv * (bot - top);
            }
        }
        *o = if ok { acc * inv_n } else { 0.0 };
        *v = ok as u8;
    }
}
