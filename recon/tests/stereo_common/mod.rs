//! Analytic stereo scenes for the stereo tests: textured planes seen through
//! two pinholes (with distortion), with the exact depth along any ray.
#![allow(dead_code)]

use nalgebra::{Isometry3, Rotation3, Translation3, Vector3};
use rayon::prelude::*;
use stairsense_recon::stereo::{Pinhole, Rectification};

pub const W: u32 = 1224;
pub const H: u32 = 1024;

/// The paper's angle-image camera.
pub fn paper_cam() -> Pinhole {
    Pinhole { width: W, height: H, fx: 1846.2992, fy: 1846.9653, cx: 604.0391, cy: 518.9741, distortion: [0.0; 5] }
}

/// A rig with a small rotation, a little vertical offset, different
/// intrinsics and lens distortion: what a real calibration gives.
pub fn skewed_rig() -> (Pinhole, Pinhole, Isometry3<f64>) {
    let mut l = paper_cam();
    l.distortion = [-0.08, 0.12, 0.0005, -0.0003, 0.0];
    let mut r = paper_cam();
    r.fx = 1852.0;
    r.fy = 1851.1;
    r.cx = 611.5;
    r.cy = 512.2;
    r.distortion = [-0.07, 0.09, -0.0004, 0.0002, 0.0];
    let rot = Rotation3::from_euler_angles(0.012, -0.02, 0.008);
    let iso = Isometry3::from_parts(Translation3::new(-50.0, 0.9, 1.5), rot.into());
    (l, r, iso)
}

/// The synth rig: identical cameras, pure 50 mm x baseline.
pub fn parallel_rig() -> (Pinhole, Pinhole, Isometry3<f64>) {
    let iso = Isometry3::from_parts(Translation3::new(-50.0, 0.0, 0.0), Rotation3::identity().into());
    (paper_cam(), paper_cam(), iso)
}

/// A bounded plane n·p = c (left camera frame, mm).
#[derive(Clone, Copy)]
pub struct Plane {
    pub n: Vector3<f64>,
    pub c: f64,
    /// Accepts the hit point when inside the plane's extent.
    pub bound: fn(&Vector3<f64>) -> bool,
}

pub fn unbounded(_: &Vector3<f64>) -> bool {
    true
}

pub struct Scene {
    pub planes: Vec<Plane>,
}

impl Scene {
    /// Nearest hit along o + t·dir (t > 0): (t, point).
    pub fn cast(&self, o: &Vector3<f64>, dir: &Vector3<f64>) -> Option<(f64, Vector3<f64>)> {
        let mut best: Option<(f64, Vector3<f64>)> = None;
        for p in &self.planes {
            let den = p.n.dot(dir);
            if den.abs() < 1e-12 {
                continue;
            }
            let t = (p.c - p.n.dot(o)) / den;
            if t <= 1e-6 {
                continue;
            }
            let x = o + dir * t;
            if (p.bound)(&x) && best.is_none_or(|b| t < b.0) {
                best = Some((t, x));
            }
        }
        best
    }

    pub fn fronto(z_mm: f64) -> Scene {
        Scene { planes: vec![Plane { n: Vector3::z(), c: z_mm, bound: unbounded }] }
    }

    /// z = 700 + 0.4·y: a plane tilted about x (like a ramp or a riser seen from above).
    pub fn tilted() -> Scene {
        let n = Vector3::new(0.0, -0.4, 1.0).normalize();
        Scene { planes: vec![Plane { n, c: 700.0 * n.z, bound: unbounded }] }
    }

    /// A 90° V-plate, apex line vertical at x = 0, z = 500 mm, faces going
    /// away: z = 500 + |x| (the paper's verification target).
    pub fn vplate() -> Scene {
        let a = Vector3::new(-1.0, 0.0, 1.0).normalize();
        let b = Vector3::new(1.0, 0.0, 1.0).normalize();
        fn left(p: &Vector3<f64>) -> bool {
            p.x >= 0.0
        }
        fn right(p: &Vector3<f64>) -> bool {
            p.x <= 0.0
        }
        Scene {
            planes: vec![Plane { n: a, c: 500.0 * a.z, bound: left }, Plane { n: b, c: 500.0 * b.z, bound: right }],
        }
    }

    /// A 120 mm wide board at 500 mm in front of a wall at 1000 mm.
    pub fn occluder() -> Scene {
        fn board(p: &Vector3<f64>) -> bool {
            p.x.abs() <= 60.0
        }
        Scene {
            planes: vec![
                Plane { n: Vector3::z(), c: 500.0, bound: board },
                Plane { n: Vector3::z(), c: 1000.0, bound: unbounded },
            ],
        }
    }

    /// Depth z (left frame) along the left camera's ray through (u, v).
    pub fn depth_left(&self, cam: &Pinhole, u: f64, v: f64) -> Option<f64> {
        let ray = cam.ray(u, v);
        self.cast(&Vector3::zeros(), &ray).map(|(_, p)| p.z)
    }

    /// The true matching-grid disparity at matching-grid pixel (x, y).
    pub fn rect_disparity(&self, rect: &Rectification, x: f64, y: f64) -> Option<f64> {
        let c = rect.rectified();
        let ray_rect = Vector3::new((x - c.cx) / c.f_px, (y - c.cy) / c.f_px, 1.0);
        let dir = rect.rect_from_left().inverse() * ray_rect;
        let (_, p) = self.cast(&Vector3::zeros(), &dir)?;
        let z_rect = (rect.rect_from_left() * p).z;
        Some(c.f_px * rect.baseline_mm() / z_rect)
    }
}

fn hash3(x: i64, y: i64, z: i64) -> f64 {
    let mut h = (x as u64).wrapping_mul(0x9E3779B97F4A7C15)
        ^ (y as u64).wrapping_mul(0xC2B2AE3D27D4EB4F)
        ^ (z as u64).wrapping_mul(0x165667B19E3779F9);
    h ^= h >> 29;
    h = h.wrapping_mul(0xBF58476D1CE4E5B9);
    h ^= h >> 32;
    (h >> 11) as f64 / (1u64 << 53) as f64
}

fn value_noise(p: &Vector3<f64>, cell: f64) -> f64 {
    let q = p / cell;
    let (fx, fy, fz) = (q.x.floor(), q.y.floor(), q.z.floor());
    let (tx, ty, tz) = (q.x - fx, q.y - fy, q.z - fz);
    let s = |t: f64| t * t * (3.0 - 2.0 * t);
    let (sx, sy, sz) = (s(tx), s(ty), s(tz));
    let (ix, iy, iz) = (fx as i64, fy as i64, fz as i64);
    let mut acc = 0.0;
    for dz in 0..2 {
        for dy in 0..2 {
            for dx in 0..2 {
                let w = if dx == 1 { sx } else { 1.0 - sx }
                    * if dy == 1 { sy } else { 1.0 - sy }
                    * if dz == 1 { sz } else { 1.0 - sz };
                acc += w * hash3(ix + dx, iy + dy, iz + dz);
            }
        }
    }
    acc
}

/// Surface texture (a fixed albedo pattern, so both cameras see the same).
pub fn texture(p: &Vector3<f64>) -> f64 {
    0.15 + 0.5 * value_noise(p, 6.0) + 0.25 * value_noise(p, 2.5) + 0.1 * value_noise(p, 13.0)
}

/// Renders one camera (origin and orientation: `cam_from_left`) with 2×2
/// supersampling, plus pseudo-random noise of `noise` (fraction of range).
pub fn render(scene: &Scene, cam: &Pinhole, cam_from_left: &Isometry3<f64>, noise: f64, seed: u64) -> Vec<f32> {
    let left_from_cam = cam_from_left.inverse();
    let o = left_from_cam.translation.vector;
    let w = cam.width as usize;
    (0..w * cam.height as usize)
        .into_par_iter()
        .map(|i| {
            let (u, v) = ((i % w) as f64, (i / w) as f64);
            let mut acc = 0.0;
            for (du, dv) in [(-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)] {
                let dir = left_from_cam.rotation * cam.ray(u + du, v + dv);
                acc += scene.cast(&o, &dir).map_or(0.05, |(_, p)| texture(&p));
            }
            let n = (hash3(i as i64, seed as i64, 7) + hash3(i as i64, seed as i64, 11) - 1.0) * noise * 2.45;
            (1000.0 * (acc / 4.0 + n)) as f32
        })
        .collect()
}

/// Renders both cameras.
pub fn render_pair(scene: &Scene, rig: &(Pinhole, Pinhole, Isometry3<f64>), noise: f64) -> (Vec<f32>, Vec<f32>) {
    let l = render(scene, &rig.0, &Isometry3::identity(), noise, 1);
    let r = render(scene, &rig.1, &rig.2, noise, 2);
    (l, r)
}

/// Sorted absolute values' quantile.
pub fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() - 1) as f64 * q).round() as usize]
}
