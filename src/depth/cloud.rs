//! TOF depth to an organised point cloud in the polarization camera frame.
//!
//! The undistorted ray of every TOF pixel is computed once per camera model,
//! so a frame costs one multiply-add per coordinate: P_pol = R·(z·ray) + t.

use stairsense_drivers::{CameraModel, Transform};

use super::V3;

/// What the builder keeps or drops.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CloudOptions {
    /// Points closer than this (in the polarization camera, along its axis)
    /// are dropped: the wearer's own legs and feet.
    pub near_cut_mm: f32,
    /// Points farther than this are dropped (beyond the TOF's useful range).
    pub far_cut_mm: f32,
}

impl Default for CloudOptions {
    fn default() -> Self {
        CloudOptions { near_cut_mm: 300.0, far_cut_mm: 5000.0 }
    }
}

/// A region of interest in TOF pixels, half-open.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelRoi {
    pub col0: u32,
    pub row0: u32,
    pub col1: u32,
    pub row1: u32,
}

/// An organised cloud: one point per TOF pixel, NaN where invalid.
#[derive(Debug, Clone)]
pub struct Cloud {
    pub width: usize,
    pub height: usize,
    pub points: Vec<V3>,
}

impl Cloud {
    pub fn new(width: usize, height: usize) -> Cloud {
        Cloud { width, height, points: vec![[f32::NAN; 3]; width * height] }
    }

    #[inline]
    pub fn at(&self, row: usize, col: usize) -> V3 {
        self.points[row * self.width + col]
    }

    #[inline]
    pub fn is_valid(p: V3) -> bool {
        p[2].is_finite()
    }
}

/// Why points were dropped, per frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct CloudStats {
    pub valid: usize,
    /// Depth 0 (no return) or saturated.
    pub no_return: usize,
    pub near_cut: usize,
    pub far_cut: usize,
    pub outside_roi: usize,
}

/// Why a frame could not be turned into a cloud.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CloudError {
    #[error("depth frame has {got} pixels, the TOF camera model {width}x{height} needs {expected}")]
    Size { got: usize, expected: usize, width: u32, height: u32 },
}

/// One depth pixel, mm.
pub trait DepthSample: Copy {
    /// The depth, or `None` when the pixel holds no measurement.
    fn depth_mm(self) -> Option<f32>;
}

impl DepthSample for u16 {
    #[inline]
    fn depth_mm(self) -> Option<f32> {
        (self != 0 && self != u16::MAX).then_some(self as f32)
    }
}

impl DepthSample for f32 {
    #[inline]
    fn depth_mm(self) -> Option<f32> {
        (self.is_finite() && self > 0.0).then_some(self)
    }
}

/// Precomputed rays and the TOF→polarization transform.
#[derive(Debug, Clone)]
pub struct CloudBuilder {
    width: usize,
    height: usize,
    /// Undistorted normalised (x/z, y/z) per pixel.
    rays: Vec<[f32; 2]>,
    rotation: [[f32; 3]; 3],
    translation_mm: [f32; 3],
}

impl CloudBuilder {
    /// Undistorts every pixel centre of `tof` once.
    pub fn new(tof: &CameraModel, pol_from_tof: &Transform) -> CloudBuilder {
        let (w, h) = (tof.width as usize, tof.height as usize);
        let mut rays = Vec::with_capacity(w * h);
        for row in 0..h {
            for col in 0..w {
                let xd = (col as f64 - tof.cx) / tof.fx;
                let yd = (row as f64 - tof.cy) / tof.fy;
                let [x, y] = tof.undistort(xd, yd);
                rays.push([x as f32, y as f32]);
            }
        }
        let r = pol_from_tof.rotation;
        let rotation = r.map(|row| row.map(|v| v as f32));
        let translation_mm = pol_from_tof.translation_mm.map(|v| v as f32);
        CloudBuilder { width: w, height: h, rays, rotation, translation_mm }
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    /// Fills `out` (sized `width`×`height`) from depth in mm: `u16` as the
    /// cameras deliver it (0 and 65535 invalid), or `f32` from a converted
    /// stream (NaN, ±inf and ≤ 0 invalid).
    pub fn build<D: DepthSample>(
        &self,
        depth_mm: &[D],
        opts: &CloudOptions,
        roi: Option<PixelRoi>,
        out: &mut Cloud,
    ) -> Result<CloudStats, CloudError> {
        let expected = self.width * self.height;
        if depth_mm.len() != expected || out.points.len() != expected {
            return Err(CloudError::Size {
                got: depth_mm.len().min(out.points.len()),
                expected,
                width: self.width as u32,
                height: self.height as u32,
            });
        }
        out.width = self.width;
        out.height = self.height;
        let mut st = CloudStats::default();
        let (r, t) = (&self.rotation, &self.translation_mm);
        for (i, ((&d, ray), p)) in depth_mm.iter().zip(&self.rays).zip(out.points.iter_mut()).enumerate() {
            *p = [f32::NAN; 3];
            if let Some(roi) = roi {
                let (row, col) = ((i / self.width) as u32, (i % self.width) as u32);
                if col < roi.col0 || col >= roi.col1 || row < roi.row0 || row >= roi.row1 {
                    st.outside_roi += 1;
                    continue;
                }
            }
            let Some(z) = d.depth_mm() else {
                st.no_return += 1;
                continue;
            };
            let q = [ray[0] * z, ray[1] * z, z];
            let pol = [
                r[0][0] * q[0] + r[0][1] * q[1] + r[0][2] * q[2] + t[0],
                r[1][0] * q[0] + r[1][1] * q[1] + r[1][2] * q[2] + t[1],
                r[2][0] * q[0] + r[2][1] * q[1] + r[2][2] * q[2] + t[2],
            ];
            if pol[2] < opts.near_cut_mm {
                st.near_cut += 1;
                continue;
            }
            if pol[2] > opts.far_cut_mm {
                st.far_cut += 1;
                continue;
            }
            *p = pol;
            st.valid += 1;
        }
        Ok(st)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam() -> CameraModel {
        CameraModel { width: 64, height: 48, fx: 50.0, fy: 50.0, cx: 32.0, cy: 24.0, distortion: [0.0; 5] }
    }

    #[test]
    fn a_flat_wall_comes_out_at_its_depth_shifted_by_the_extrinsics() {
        let t = Transform { translation_mm: [10.0, -5.0, 2.0], ..Transform::IDENTITY };
        let b = CloudBuilder::new(&cam(), &t);
        let depth = vec![1000u16; 64 * 48];
        let mut c = Cloud::new(64, 48);
        let st = b.build(&depth, &CloudOptions::default(), None, &mut c).unwrap();
        assert_eq!(st.valid, 64 * 48);
        let p = c.at(24, 32);
        assert!((p[0] - 10.0).abs() < 1e-3 && (p[1] + 5.0).abs() < 1e-3 && (p[2] - 1002.0).abs() < 1e-3);
        let q = c.at(24, 42);
        assert!((q[0] - (10.0 + 1000.0 * 10.0 / 50.0)).abs() < 1e-2);
    }

    #[test]
    fn invalid_near_far_and_roi_are_dropped_and_counted() {
        let b = CloudBuilder::new(&cam(), &Transform::IDENTITY);
        let mut depth = vec![1000u16; 64 * 48];
        depth[0] = 0;
        depth[1] = 100;
        depth[2] = 9000;
        let mut c = Cloud::new(64, 48);
        let st = b.build(&depth, &CloudOptions::default(), None, &mut c).unwrap();
        assert_eq!((st.no_return, st.near_cut, st.far_cut), (1, 1, 1));
        assert!(!Cloud::is_valid(c.at(0, 0)));
        let roi = PixelRoi { col0: 10, row0: 10, col1: 20, row1: 20 };
        let st = b.build(&depth, &CloudOptions::default(), Some(roi), &mut c).unwrap();
        assert_eq!(st.valid, 100);
        assert_eq!(st.outside_roi, 64 * 48 - 100);
        assert!(b.build(&depth[..10], &CloudOptions::default(), None, &mut c).is_err());
    }
}
