//! The sensor rig: intrinsics and distortion per camera, and the extrinsics
//! between them. Serialised as the rig TOML the daemon reads and the
//! calibration tool writes.
//!
//! Conventions: camera frames are x right, y down, z forward, in millimetres.
//! `a_from_b` maps a point in frame b to frame a. The polarization camera's
//! model is that of the 1224×1024 angle image (as the paper gives it); a
//! full-resolution mosaic pixel u maps to angle-image coordinate (u − 0.5)/2.

use serde::{Deserialize, Serialize};

/// A pinhole camera with Brown–Conrady distortion (OpenCV order k1, k2, p1, p2, k3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraModel {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    #[serde(default)]
    pub distortion: [f64; 5],
}

/// A rigid transform, rotation row-major, translation in mm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Transform {
    pub rotation: [[f64; 3]; 3],
    pub translation_mm: [f64; 3],
}

/// The whole rig.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rig {
    pub pol_left: CameraModel,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pol_right: Option<CameraModel>,
    pub tof: CameraModel,
    pub pol_from_tof: Transform,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub right_from_left: Option<Transform>,
    /// The wearer's foot frame (x forward, y left, z up, on the sole) seen
    /// from the polarization camera: step distances are also given from it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub foot_from_pol: Option<Transform>,
}

impl CameraModel {
    /// The model of the full-resolution mosaic, from the model of the angle
    /// image (one superpixel per 2×2 cell): u = 2·u_sp + 0.5.
    pub fn mosaic_from_angle_image(&self) -> CameraModel {
        CameraModel {
            width: self.width * 2,
            height: self.height * 2,
            fx: self.fx * 2.0,
            fy: self.fy * 2.0,
            cx: self.cx * 2.0 + 0.5,
            cy: self.cy * 2.0 + 0.5,
            distortion: self.distortion,
        }
    }

    /// Projects a camera-frame point (no distortion) to pixel coordinates.
    pub fn project(&self, p: [f64; 3]) -> Option<[f64; 2]> {
        if p[2] <= 0.0 {
            return None;
        }
        Some([self.fx * p[0] / p[2] + self.cx, self.fy * p[1] / p[2] + self.cy])
    }

    /// The ray through pixel (u, v), z = 1 (no distortion).
    pub fn ray(&self, u: f64, v: f64) -> [f64; 3] {
        [(u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0]
    }

    /// Applies the distortion model to a normalised point (x/z, y/z).
    pub fn distort(&self, x: f64, y: f64) -> [f64; 2] {
        let [k1, k2, p1, p2, k3] = self.distortion;
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        [
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        ]
    }

    /// Removes distortion from a normalised point by fixed-point iteration.
    pub fn undistort(&self, xd: f64, yd: f64) -> [f64; 2] {
        let (mut x, mut y) = (xd, yd);
        for _ in 0..20 {
            let [dx, dy] = self.distort(x, y);
            x -= dx - xd;
            y -= dy - yd;
        }
        [x, y]
    }
}

impl Transform {
    pub const IDENTITY: Transform =
        Transform { rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], translation_mm: [0.0; 3] };

    /// From a rotation vector (axis × angle, radians) by Rodrigues' formula.
    pub fn from_rotvec(w: [f64; 3], translation_mm: [f64; 3]) -> Transform {
        let theta = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
        if theta < 1e-15 {
            return Transform { rotation: Transform::IDENTITY.rotation, translation_mm };
        }
        let k = [w[0] / theta, w[1] / theta, w[2] / theta];
        let (s, c) = theta.sin_cos();
        let v = 1.0 - c;
        let rotation = [
            [c + k[0] * k[0] * v, k[0] * k[1] * v - k[2] * s, k[0] * k[2] * v + k[1] * s],
            [k[1] * k[0] * v + k[2] * s, c + k[1] * k[1] * v, k[1] * k[2] * v - k[0] * s],
            [k[2] * k[0] * v - k[1] * s, k[2] * k[1] * v + k[0] * s, c + k[2] * k[2] * v],
        ];
        Transform { rotation, translation_mm }
    }

    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let r = &self.rotation;
        let t = &self.translation_mm;
        [
            r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + t[0],
            r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + t[1],
            r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + t[2],
        ]
    }

    pub fn rotate(&self, v: [f64; 3]) -> [f64; 3] {
        let r = &self.rotation;
        [
            r[0][0] * v[0] + r[0][1] * v[1] + r[0][2] * v[2],
            r[1][0] * v[0] + r[1][1] * v[1] + r[1][2] * v[2],
            r[2][0] * v[0] + r[2][1] * v[1] + r[2][2] * v[2],
        ]
    }

    /// The inverse transform (rotation transposed).
    pub fn inverse(&self) -> Transform {
        let r = &self.rotation;
        let rt = [[r[0][0], r[1][0], r[2][0]], [r[0][1], r[1][1], r[2][1]], [r[0][2], r[1][2], r[2][2]]];
        let t = self.translation_mm;
        let inv_t = [
            -(rt[0][0] * t[0] + rt[0][1] * t[1] + rt[0][2] * t[2]),
            -(rt[1][0] * t[0] + rt[1][1] * t[1] + rt[1][2] * t[2]),
            -(rt[2][0] * t[0] + rt[2][1] * t[1] + rt[2][2] * t[2]),
        ];
        Transform { rotation: rt, translation_mm: inv_t }
    }

    /// `self ∘ other`: first `other`, then `self`.
    pub fn compose(&self, other: &Transform) -> Transform {
        let a = &self.rotation;
        let b = &other.rotation;
        let mut r = [[0.0; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
            }
        }
        Transform { rotation: r, translation_mm: self.apply(other.translation_mm) }
    }
}

impl Rig {
    /// The seed paper's rig (FIELD-NOTES §1): its intrinsics, its TOF→polarization
    /// extrinsics, and a 50 mm stereo baseline along x.
    pub fn paper_default(with_right: bool) -> Rig {
        let pol = CameraModel {
            width: 1224,
            height: 1024,
            fx: 1846.2992,
            fy: 1846.9653,
            cx: 604.0391,
            cy: 518.9741,
            distortion: [0.0; 5],
        };
        Rig {
            pol_left: pol,
            pol_right: with_right.then_some(pol),
            tof: CameraModel {
                width: 640,
                height: 480,
                fx: 456.4448,
                fy: 457.1441,
                cx: 336.2882,
                cy: 252.9748,
                distortion: [0.0; 5],
            },
            // The paper's R is the identity up to off-diagonal terms of at most
            // 0.007; this is the exact rotation of that size.
            pol_from_tof: Transform::from_rotvec([0.002, -0.004, 0.007], [-91.0947, 16.5543, -22.8737]),
            right_from_left: with_right
                .then_some(Transform { rotation: Transform::IDENTITY.rotation, translation_mm: [-50.0, 0.0, 0.0] }),
            foot_from_pol: None,
        }
    }

    pub fn to_toml(&self) -> Result<String, toml::ser::Error> {
        toml::to_string(self)
    }

    pub fn from_toml(s: &str) -> Result<Rig, toml::de::Error> {
        toml::from_str(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_round_trip_and_inverse() {
        let rig = Rig::paper_default(true);
        let s = rig.to_toml().unwrap();
        assert_eq!(Rig::from_toml(&s).unwrap(), rig);
        let t = rig.pol_from_tof;
        let p = [10.0, -20.0, 1500.0];
        let back = t.inverse().apply(t.apply(p));
        for k in 0..3 {
            assert!((back[k] - p[k]).abs() < 1e-9, "{back:?}");
        }
        assert!(Rig::from_toml(&s.replace("fx", "fxx")).is_err());
    }

    #[test]
    fn undistort_inverts_distort() {
        let mut cam = Rig::paper_default(false).tof;
        cam.distortion = [-0.12, 0.05, 0.001, -0.0005, 0.0];
        let [xd, yd] = cam.distort(0.3, -0.2);
        let [x, y] = cam.undistort(xd, yd);
        assert!((x - 0.3).abs() < 1e-9 && (y + 0.2).abs() < 1e-9);
    }
}
