//! Where a crease runs through a stereo hole.
//!
//! Across a symmetric crease (a V-plate's fold, two faces tilted the same
//! way out of the view) both faces have the same angle and degree of
//! polarization: a pixel's two candidates are the two faces' normals, and
//! only a reference tells which face it is on. In a stereo hole that
//! reference is the TOF, whose normals blur the crease over several of its
//! pixels and which multipath bends at a concave one: its crease can sit
//! many polarization pixels off. The hole's rims place it better. The
//! nearest stereo-decided pixel of each face, with its stereo depth and
//! normal, spans that face's plane; the faces meet where the planes cross,
//! so a pixel lies on the face whose plane is the nearer one at a concave
//! crease and the farther one at a convex crease. Which of the two it is,
//! the rims tell as well: each seed lies on its own, visible face, so the
//! other face's plane passes behind it at a concave crease and in front of
//! it at a convex one.

use crate::geom::{Pinhole, Roi};

/// The stereo depth the rims' planes are anchored on, and where the ROI lies.
#[derive(Debug, Clone, Copy)]
pub struct RimDepth<'a> {
    /// Stereo depth (mm) per ROI pixel; read only at stereo-decided pixels.
    pub depth_mm: &'a [f32],
    /// The stereo depth's σ over z² (1/mm): σ_z = z²·σ_d/(fx·B).
    pub sigma_per_mm: f32,
    pub cam: Pinhole,
    pub roi: Roi,
}

impl RimDepth<'_> {
    /// The ray (x, y, 1) through ROI pixel `i` of a ROI `w` wide.
    #[inline]
    pub(crate) fn ray(&self, i: usize, w: usize) -> [f32; 3] {
        let r = self.cam.ray((self.roi.col0 + i % w) as f64, (self.roi.row0 + i / w) as f64);
        [r[0] as f32, r[1] as f32, 1.0]
    }
}

/// One face's rim seed: its ray (x, y, 1), stereo depth and chosen normal.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Seed {
    pub ray: [f32; 3],
    pub z_mm: f32,
    pub normal: [f32; 3],
}

/// Depth (mm) along `ray` (x, y, 1) of the plane with normal `m` through
/// `point`; None where the ray grazes the plane (|cos| < 0.05).
#[inline]
fn plane_depth(m: [f32; 3], point: [f32; 3], ray: [f32; 3]) -> Option<f32> {
    let mr = dot(m, ray);
    let rl = dot(ray, ray).sqrt();
    (mr.abs() >= 0.05 * rl).then(|| dot(m, point) / mr)
}

#[inline]
fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
fn unit(v: [f32; 3]) -> Option<[f32; 3]> {
    let l = dot(v, v).sqrt();
    (l > 1e-6).then(|| [v[0] / l, v[1] / l, v[2] / l])
}

/// Which candidate of `cand` (at `ray`) lies on its visible face, face k
/// being the one of `cand[k]` and `seeds[k]`, and how far apart (mm) the
/// two planes are there (how sure the pick is); None when the seeds do not
/// bound a crease between them (both planes on the same side at both seeds:
/// a step or parallel faces) or a plane grazes a ray. Each face's plane
/// goes through its seed with the mean of the seed's and the pixel's normal
/// (the slope halfway, exact on a plane and second order on a bend).
pub(crate) fn crease_pick(cand: [[f32; 3]; 2], ray: [f32; 3], seeds: [Seed; 2]) -> Option<(usize, f32)> {
    let mut planes = [([0.0f32; 3], [0.0f32; 3]); 2];
    for k in 0..2 {
        let s = seeds[k];
        let c = cand[k];
        let m = unit([s.normal[0] + c[0], s.normal[1] + c[1], s.normal[2] + c[2]])?;
        planes[k] = (m, [s.ray[0] * s.z_mm, s.ray[1] * s.z_mm, s.z_mm]);
    }
    let depth = |k: usize, r: [f32; 3]| plane_depth(planes[k].0, planes[k].1, r);
    // The other face's plane at each seed: behind it (concave) or in front (convex).
    let behind0 = depth(1, seeds[0].ray)? > seeds[0].z_mm;
    let behind1 = depth(0, seeds[1].ray)? > seeds[1].z_mm;
    if behind0 != behind1 {
        return None;
    }
    let (z0, z1) = (depth(0, ray)?, depth(1, ray)?);
    if !(z0 > 0.0 && z1 > 0.0) {
        return None;
    }
    let nearer0 = z0 <= z1;
    // Concave: the nearer plane is the visible face; convex: the farther one.
    Some((if nearer0 == behind0 { 0 } else { 1 }, (z0 - z1).abs()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A V about the vertical line x = x_c at depth z_c (mm), faces tilted
    /// by ±`tilt` from the view direction: depth and normal of the ray (x, y, 1).
    /// `concave`: the crease is the farthest line (a valley), else the nearest (a ridge).
    fn v_surface(x: f32, x_c: f32, z_c: f32, tilt: f32, concave: bool) -> (f32, [f32; 3]) {
        // Face left of the crease: z = z_c + s·(X − X_c) with X = x·z, s = ±tan(tilt).
        let s = tilt.tan() * if concave { 1.0 } else { -1.0 };
        let face = |side: f32| {
            // z = z_c + side·s·(x·z − x_c·z_c)  →  z (1 − side·s·x) = z_c (1 − side·s·x_c)
            let z = z_c * (1.0 - side * s * x_c) / (1.0 - side * s * x);
            let n = unit([side * s, 0.0, -1.0]).unwrap();
            (z, n)
        };
        let (l, r) = (face(1.0), face(-1.0));
        // The ray through the crease line is x = x_c: left of it the first face.
        if x <= x_c {
            l
        } else {
            r
        }
    }

    fn seed(x: f32, x_c: f32, z_c: f32, tilt: f32, concave: bool) -> Seed {
        let (z, n) = v_surface(x, x_c, z_c, tilt, concave);
        Seed { ray: [x, 0.0, 1.0], z_mm: z, normal: n }
    }

    #[test]
    fn places_the_crease_between_the_rims() {
        for concave in [true, false] {
            for tilt_deg in [15.0f32, 30.0, 45.0, 60.0] {
                let tilt = tilt_deg.to_radians();
                let (x_c, z_c) = (0.01f32, 500.0f32);
                let seeds = [seed(-0.05, x_c, z_c, tilt, concave), seed(0.06, x_c, z_c, tilt, concave)];
                // Both faces' normals as the two candidates, at pixels on either side.
                let nl = seeds[0].normal;
                let nr = seeds[1].normal;
                for k in 0..40 {
                    let x = -0.04 + 0.0025 * k as f32;
                    if (x - x_c).abs() < 1e-4 {
                        continue;
                    }
                    let want = usize::from(x > x_c);
                    let got = crease_pick([nl, nr], [x, 0.0, 1.0], seeds).map(|p| p.0);
                    assert_eq!(got, Some(want), "concave {concave} tilt {tilt_deg} x {x}");
                    // The candidates' order does not matter: swap them and the seeds.
                    let got = crease_pick([nr, nl], [x, 0.0, 1.0], [seeds[1], seeds[0]]).map(|p| p.0);
                    assert_eq!(got, Some(1 - want), "swapped: concave {concave} tilt {tilt_deg} x {x}");
                }
            }
        }
    }

    #[test]
    fn a_depth_error_at_a_seed_moves_the_crease_by_its_share() {
        // 90° V at 0.5 m; 1 mm too far at the left seed moves the crease by 0.5 mm along X
        // (the faces' depths differ by 2 mm per mm there), i.e. by ≈ 0.001 in x.
        let tilt = 45.0f32.to_radians();
        let mut seeds = [seed(-0.05, 0.0, 500.0, tilt, true), seed(0.05, 0.0, 500.0, tilt, true)];
        seeds[0].z_mm += 1.0;
        let [nl, nr] = [seeds[0].normal, seeds[1].normal];
        let pick = |x: f32| crease_pick([nl, nr], [x, 0.0, 1.0], seeds).map(|p| p.0);
        assert_eq!(pick(-0.0025), Some(0));
        assert_eq!(pick(0.0025), Some(1));
    }

    #[test]
    fn no_pick_without_a_crease_between_the_seeds() {
        // A step: two parallel fronto-parallel faces at 500 and 600 mm.
        let n = [0.0, 0.0, -1.0];
        let seeds = [
            Seed { ray: [-0.05, 0.0, 1.0], z_mm: 500.0, normal: n },
            Seed { ray: [0.05, 0.0, 1.0], z_mm: 600.0, normal: n },
        ];
        assert_eq!(crease_pick([n, n], [0.0, 0.0, 1.0], seeds), None);
        // A grazing plane.
        let g = [1.0, 0.0, 0.0];
        let seeds = [Seed { normal: g, ..seeds[0] }, seeds[1]];
        assert_eq!(crease_pick([g, n], [0.0, 0.0, 1.0], seeds), None);
    }
}
