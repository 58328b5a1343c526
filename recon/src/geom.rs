//! Small camera types of our own, so the crate does not depend on `drivers`
//! (the root crate converts its `CameraModel` / `Transform`).

use crate::ReconError;

/// A distortion-free pinhole camera (pixel units of the image the planes are in).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pinhole {
    pub width: usize,
    pub height: usize,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Pinhole {
    /// The normalised ray (x, y, 1) through pixel (col, row).
    #[inline]
    pub fn ray(&self, col: f64, row: f64) -> [f64; 3] {
        [(col - self.cx) / self.fx, (row - self.cy) / self.fy, 1.0]
    }

    /// Pixel (col, row) of a camera-frame point; None behind the camera.
    #[inline]
    pub fn project(&self, p: [f64; 3]) -> Option<[f64; 2]> {
        (p[2] > 1e-9).then(|| [self.fx * p[0] / p[2] + self.cx, self.fy * p[1] / p[2] + self.cy])
    }

    pub(crate) fn validate(&self) -> Result<(), ReconError> {
        for (name, v) in [("fx", self.fx), ("fy", self.fy)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ReconError::Parameter { name, value: v });
            }
        }
        for (name, v) in [("cx", self.cx), ("cy", self.cy)] {
            if !v.is_finite() {
                return Err(ReconError::Parameter { name, value: v });
            }
        }
        Ok(())
    }
}

/// A window of the polarization image (the stair ROI), in its pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Roi {
    pub col0: usize,
    pub row0: usize,
    pub width: usize,
    pub height: usize,
}

/// The smallest ROI side: the solvers and the Canny/normal stencils need a few pixels.
pub const ROI_MIN_SIDE: usize = 8;

impl Roi {
    pub fn len(&self) -> usize {
        self.width * self.height
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Fails when the ROI is too small or leaves the camera's image.
    pub fn check_in(&self, cam: &Pinhole) -> Result<(), ReconError> {
        if self.width < ROI_MIN_SIDE || self.height < ROI_MIN_SIDE {
            return Err(ReconError::RoiTooSmall { width: self.width, height: self.height, min: ROI_MIN_SIDE });
        }
        let fits = self.col0.checked_add(self.width).is_some_and(|c| c <= cam.width)
            && self.row0.checked_add(self.height).is_some_and(|r| r <= cam.height);
        if fits {
            Ok(())
        } else {
            Err(ReconError::RoiOutside {
                col0: self.col0,
                row0: self.row0,
                width: self.width,
                height: self.height,
                image_width: cam.width,
                image_height: cam.height,
            })
        }
    }
}

/// A rigid transform `a_from_b`: p_a = R·p_b + t (mm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidTransform {
    pub rotation: [[f64; 3]; 3],
    pub translation_mm: [f64; 3],
}

impl RigidTransform {
    pub const IDENTITY: RigidTransform =
        RigidTransform { rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], translation_mm: [0.0; 3] };

    #[inline]
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let r = &self.rotation;
        let t = &self.translation_mm;
        [
            r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + t[0],
            r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + t[1],
            r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + t[2],
        ]
    }
}
