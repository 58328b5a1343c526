//! Point-set registration: Umeyama's closed form (rigid, no scale) and
//! point-to-point ICP with nearest-neighbour correspondences. The objective is
//! the paper's eq. 4, E(R, T) = (1/n) Σ ‖q_i − (R p_i + T)‖².

use nalgebra::{Matrix3, Vector3};

use crate::camera::Pose;
use crate::pose::nearest_rotation;

/// Eq. 4: the mean squared distance, mm², of q_i from `t` applied to p_i.
pub fn eq4(t: &Pose, p: &[Vector3<f64>], q: &[Vector3<f64>]) -> f64 {
    let n = p.len().max(1) as f64;
    p.iter().zip(q).map(|(a, b)| (b - t.apply(a)).norm_squared()).sum::<f64>() / n
}

/// The rigid transform minimising eq. 4 for known correspondences p_i ↔ q_i
/// (Umeyama 1991, without scale); `None` for fewer than 3 points.
pub fn umeyama(p: &[Vector3<f64>], q: &[Vector3<f64>]) -> Option<Pose> {
    if p.len() < 3 || p.len() != q.len() {
        return None;
    }
    let n = p.len() as f64;
    let mp = p.iter().fold(Vector3::zeros(), |a, x| a + x) / n;
    let mq = q.iter().fold(Vector3::zeros(), |a, x| a + x) / n;
    let mut s = Matrix3::zeros();
    for (a, b) in p.iter().zip(q) {
        s += (b - mq) * (a - mp).transpose();
    }
    let r = nearest_rotation(&(s / n));
    Some(Pose { rotation: r, translation: mq - r * mp })
}

/// ICP result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpResult {
    pub pose: Pose,
    pub iterations: usize,
    /// Correspondences that differ from the index pairing at the end.
    pub mismatched: usize,
}

/// Point-to-point ICP from `init`: each p_i pairs with its nearest q, then
/// Umeyama, until the pairs repeat, the pose stops moving (1e-9) or `max_iter`.
pub fn icp(p: &[Vector3<f64>], q: &[Vector3<f64>], init: Pose, max_iter: usize) -> IcpResult {
    let mut pose = init;
    let mut pairs: Vec<usize> = (0..p.len()).collect();
    let mut iterations = 0;
    let mut previous: Vec<usize> = Vec::new();
    for _ in 0..max_iter {
        iterations += 1;
        for (i, a) in p.iter().enumerate() {
            let ta = pose.apply(a);
            let mut best = (0usize, f64::INFINITY);
            for (j, b) in q.iter().enumerate() {
                let d = (b - ta).norm_squared();
                if d < best.1 {
                    best = (j, d);
                }
            }
            pairs[i] = best.0;
        }
        // Same pairs as last time: Umeyama would return the same pose.
        if pairs == previous {
            break;
        }
        previous.clone_from(&pairs);
        let qs: Vec<Vector3<f64>> = pairs.iter().map(|&j| q[j]).collect();
        let Some(next) = umeyama(p, &qs) else { break };
        let moved = next.rotation_error_deg(&pose).to_radians() + next.translation_error_mm(&pose) * 1e-3;
        pose = next;
        if moved < 1e-9 {
            break;
        }
    }
    let mismatched = pairs.iter().enumerate().filter(|(i, j)| i != *j).count();
    IcpResult { pose, iterations, mismatched }
}
