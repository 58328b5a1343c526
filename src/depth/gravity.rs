//! The up direction, from the dominant horizontal surfaces: treads and floor
//! normals cluster around "up", risers and walls are perpendicular to it.
//! Starting from a prior (the camera's −Y, i.e. the rig roughly upright),
//! the estimate is the mean of the normals within a shrinking cone.

use super::{dot, unit, V3};

/// An up estimate and how many normals support it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Up {
    pub up: V3,
    /// Normals within the final cone, as a fraction of those given.
    pub support: f32,
}

/// Every STRIDE-th normal is used: neighbouring normals are not independent
/// (they share most of their window), so this loses nothing but time.
const STRIDE: usize = 3;

/// `prior` must be a unit vector; `normals` may contain NaNs (skipped).
pub fn estimate_up(normals: &[V3], prior: V3) -> Up {
    let mut up = prior;
    let mut support = 0.0;
    let sample = || normals.iter().step_by(STRIDE).filter(|n| n[0].is_finite());
    let total = sample().count().max(1) as f32;
    for cone_deg in [45.0f32, 25.0, 12.0, 8.0] {
        let cos_min = cone_deg.to_radians().cos();
        let mut sum = [0.0f64; 3];
        let mut k = 0usize;
        for n in sample() {
            if dot(*n, up) >= cos_min {
                sum[0] += n[0] as f64;
                sum[1] += n[1] as f64;
                sum[2] += n[2] as f64;
                k += 1;
            }
        }
        if k < 16 / STRIDE + 1 {
            break;
        }
        match unit([sum[0] as f32, sum[1] as f32, sum[2] as f32]) {
            Some(u) => up = u,
            None => break,
        }
        support = k as f32 / total;
    }
    Up { up, support }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn up_follows_the_horizontal_majority_not_the_prior() {
        let truth = unit([0.0, -0.9, -0.3]).unwrap();
        let wall = unit([0.0, 0.3, -0.9]).unwrap();
        let mut normals = vec![truth; 600];
        normals.extend(std::iter::repeat_n(wall, 400));
        normals.extend(std::iter::repeat_n([f32::NAN; 3], 50));
        let up = estimate_up(&normals, [0.0, -1.0, 0.0]);
        assert!(dot(up.up, truth) > 0.9999, "{up:?}");
        // Support is counted on every STRIDE-th normal: 200 of 334 samples here.
        assert!((up.support - 200.0 / 334.0).abs() < 1e-4, "{}", up.support);
    }

    #[test]
    fn no_normals_keep_the_prior() {
        let up = estimate_up(&[[f32::NAN; 3]; 10], [0.0, -1.0, 0.0]);
        assert_eq!(up.up, [0.0, -1.0, 0.0]);
        assert_eq!(up.support, 0.0);
    }
}
