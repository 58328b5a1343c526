//! Board poses: planar homographies (normalised DLT), their decomposition into
//! a rotation and translation, and the pose refined by Levenberg–Marquardt on
//! the reprojection error (PnP for a planar target).

use nalgebra::{DMatrix, Matrix3, Rotation3, Vector3};

use crate::camera::{Intrinsics, Pose};
use crate::lm::{minimize, BlockProblem};

/// Hartley normalisation: centroid to the origin, mean distance √2.
fn normaliser(pts: &[[f64; 2]]) -> Matrix3<f64> {
    let n = pts.len().max(1) as f64;
    let (mx, my) = pts.iter().fold((0.0, 0.0), |(a, b), p| (a + p[0], b + p[1]));
    let (mx, my) = (mx / n, my / n);
    let d = pts.iter().map(|p| (p[0] - mx).hypot(p[1] - my)).sum::<f64>() / n;
    let s = if d > 1e-12 { std::f64::consts::SQRT_2 / d } else { 1.0 };
    Matrix3::new(s, 0.0, -s * mx, 0.0, s, -s * my, 0.0, 0.0, 1.0)
}

/// The homography H with dst ~ H·src (DLT on normalised points); `None` with
/// fewer than 4 points or a degenerate configuration.
pub fn homography(src: &[[f64; 2]], dst: &[[f64; 2]]) -> Option<Matrix3<f64>> {
    if src.len() < 4 || src.len() != dst.len() {
        return None;
    }
    let (ts, td) = (normaliser(src), normaliser(dst));
    let mut a = DMatrix::<f64>::zeros(2 * src.len().max(5), 9);
    for (k, (s, d)) in src.iter().zip(dst).enumerate() {
        let p = ts * Vector3::new(s[0], s[1], 1.0);
        let q = td * Vector3::new(d[0], d[1], 1.0);
        let (x, y, u, v) = (p.x / p.z, p.y / p.z, q.x / q.z, q.y / q.z);
        let r1 = [-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u];
        let r2 = [0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v];
        for c in 0..9 {
            a[(2 * k, c)] = r1[c];
            a[(2 * k + 1, c)] = r2[c];
        }
    }
    let svd = a.svd(false, true);
    let vt = svd.v_t?;
    let (imin, _) = svd.singular_values.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1))?;
    let h = vt.row(imin);
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let hm = td.try_inverse()? * hn * ts;
    let s = hm[(2, 2)];
    (s.abs() > 1e-15 && hm.iter().all(|v| v.is_finite())).then(|| hm / s)
}

/// The nearest rotation to `m` (SVD projection onto SO(3)).
pub fn nearest_rotation(m: &Matrix3<f64>) -> Rotation3<f64> {
    let svd = m.svd(true, true);
    match (svd.u, svd.v_t) {
        (Some(u), Some(vt)) => {
            let mut d = Matrix3::identity();
            if (u * vt).determinant() < 0.0 {
                d[(2, 2)] = -1.0;
            }
            Rotation3::from_matrix_unchecked(u * d * vt)
        }
        _ => Rotation3::identity(),
    }
}

/// Decomposes a homography from the board plane (mm) to normalised image
/// coordinates into `cam_from_board` (board in front of the camera).
pub fn pose_from_homography(h: &Matrix3<f64>) -> Pose {
    let (h1, h2, h3) = (h.column(0).into_owned(), h.column(1).into_owned(), h.column(2).into_owned());
    let mut lambda = 2.0 / (h1.norm() + h2.norm());
    if h3.z * lambda < 0.0 {
        lambda = -lambda;
    }
    let r1 = h1 * lambda;
    let r2 = h2 * lambda;
    let r3 = r1.cross(&r2);
    let m = Matrix3::from_columns(&[r1, r2, r3]);
    Pose { rotation: nearest_rotation(&m), translation: h3 * lambda }
}

/// Reprojection residuals (pixels, u then v per point) of board points under `pose`.
pub fn reprojection(intr: &Intrinsics, pose: &Pose, obj: &[[f64; 3]], img: &[[f64; 2]], out: &mut [f64]) {
    for (k, (o, m)) in obj.iter().zip(img).enumerate() {
        let p = pose.apply(&Vector3::new(o[0], o[1], o[2]));
        match intr.project(&p) {
            Some(q) => {
                out[2 * k] = q[0] - m[0];
                out[2 * k + 1] = q[1] - m[1];
            }
            None => {
                out[2 * k] = 1e6;
                out[2 * k + 1] = 1e6;
            }
        }
    }
}

/// Initial pose of a planar board with known intrinsics: undistorted
/// normalised points, homography, decomposition.
pub fn initial_board_pose(intr: &Intrinsics, obj: &[[f64; 3]], img: &[[f64; 2]]) -> Option<Pose> {
    let src: Vec<[f64; 2]> = obj.iter().map(|o| [o[0], o[1]]).collect();
    let dst: Vec<[f64; 2]> = img.iter().map(|p| intr.undistort_px(p[0], p[1])).collect();
    homography(&src, &dst).map(|h| pose_from_homography(&h))
}

/// `cam_from_board` by LM on the reprojection error from the homography
/// estimate; returns the pose and the RMS error per coordinate, px.
pub fn board_pose(intr: &Intrinsics, obj: &[[f64; 3]], img: &[[f64; 2]]) -> Result<(Pose, f64), String> {
    let init = initial_board_pose(intr, obj, img).ok_or("homography failed (too few or collinear corners)")?;
    let f = move |_k: usize, g: &[f64], _l: &[f64], out: &mut [f64]| {
        reprojection(intr, &Pose::from_params(g), obj, img, out);
    };
    let prob = BlockProblem::new(6, 0, vec![2 * obj.len()], &f, init.to_params().to_vec());
    let (x, rms) = minimize(prob)?;
    Ok((Pose::from_params(&x), rms))
}
