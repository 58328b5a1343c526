//! Pinhole intrinsics with Brown–Conrady distortion (OpenCV order k1, k2, p1,
//! p2, k3) and rigid poses as rotation vector + translation.

use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

/// Camera intrinsics at the image's resolution.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub distortion: [f64; 5],
}

impl Intrinsics {
    /// The 9 parameters the refinement moves: fx, fy, cx, cy, k1, k2, p1, p2, k3.
    pub fn to_params(&self) -> [f64; 9] {
        let d = self.distortion;
        [self.fx, self.fy, self.cx, self.cy, d[0], d[1], d[2], d[3], d[4]]
    }

    pub fn from_params(p: &[f64]) -> Intrinsics {
        Intrinsics { fx: p[0], fy: p[1], cx: p[2], cy: p[3], distortion: [p[4], p[5], p[6], p[7], p[8]] }
    }

    /// Distorts a normalised point (x/z, y/z).
    #[inline]
    pub fn distort(&self, x: f64, y: f64) -> [f64; 2] {
        let [k1, k2, p1, p2, k3] = self.distortion;
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        [
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        ]
    }

    /// Projects a camera-frame point; `None` behind the camera.
    #[inline]
    pub fn project(&self, p: &Vector3<f64>) -> Option<[f64; 2]> {
        if p.z <= 1e-9 {
            return None;
        }
        let [xd, yd] = self.distort(p.x / p.z, p.y / p.z);
        Some([self.fx * xd + self.cx, self.fy * yd + self.cy])
    }

    /// The normalised undistorted coordinates of pixel (u, v) (fixed-point inversion).
    pub fn undistort_px(&self, u: f64, v: f64) -> [f64; 2] {
        let xd = (u - self.cx) / self.fx;
        let yd = (v - self.cy) / self.fy;
        let (mut x, mut y) = (xd, yd);
        for _ in 0..30 {
            let [dx, dy] = self.distort(x, y);
            x -= dx - xd;
            y -= dy - yd;
        }
        [x, y]
    }

    pub fn k_matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }
}

/// A rigid transform `a_from_b`: p_a = R p_b + t (mm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub rotation: Rotation3<f64>,
    pub translation: Vector3<f64>,
}

impl Pose {
    pub fn identity() -> Pose {
        Pose { rotation: Rotation3::identity(), translation: Vector3::zeros() }
    }

    /// From [rx, ry, rz, tx, ty, tz] (rotation vector in radians, mm).
    pub fn from_params(p: &[f64]) -> Pose {
        Pose {
            rotation: Rotation3::from_scaled_axis(Vector3::new(p[0], p[1], p[2])),
            translation: Vector3::new(p[3], p[4], p[5]),
        }
    }

    pub fn to_params(&self) -> [f64; 6] {
        let w = self.rotation.scaled_axis();
        [w.x, w.y, w.z, self.translation.x, self.translation.y, self.translation.z]
    }

    #[inline]
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p + self.translation
    }

    pub fn inverse(&self) -> Pose {
        let r = self.rotation.inverse();
        Pose { rotation: r, translation: -(r * self.translation) }
    }

    /// `self ∘ other`: first `other`, then `self`.
    pub fn compose(&self, other: &Pose) -> Pose {
        Pose {
            rotation: self.rotation * other.rotation,
            translation: self.rotation * other.translation + self.translation,
        }
    }

    /// Rotation angle between two poses, degrees.
    pub fn rotation_error_deg(&self, other: &Pose) -> f64 {
        (self.rotation.inverse() * other.rotation).angle().to_degrees()
    }

    /// Distance between the translations, mm.
    pub fn translation_error_mm(&self, other: &Pose) -> f64 {
        (self.translation - other.translation).norm()
    }

    /// Row-major rotation matrix.
    pub fn rotation_rows(&self) -> [[f64; 3]; 3] {
        let m = self.rotation.matrix();
        [[m[(0, 0)], m[(0, 1)], m[(0, 2)]], [m[(1, 0)], m[(1, 1)], m[(1, 2)]], [m[(2, 0)], m[(2, 1)], m[(2, 2)]]]
    }

    /// From a row-major rotation (re-orthonormalised) and a translation.
    pub fn from_rows(r: [[f64; 3]; 3], t: [f64; 3]) -> Pose {
        let m = Matrix3::new(r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2]);
        Pose { rotation: Rotation3::from_matrix(&m), translation: Vector3::new(t[0], t[1], t[2]) }
    }
}
