//! Intrinsics by Zhang's method: homographies per view, the closed-form
//! intrinsics (zero skew), poses from the homographies, then joint
//! Levenberg–Marquardt over fx, fy, cx, cy, k1, k2, p1, p2, k3 and every
//! view's pose on the reprojection error.

use nalgebra::{DMatrix, Matrix3, Vector3};
use serde::Serialize;

use crate::camera::{Intrinsics, Pose};
use crate::lm::{minimize, BlockProblem};
use crate::pose::{homography, pose_from_homography, reprojection};
use crate::CalibError;

/// Fewest views Zhang's method is run on (the closed form needs 3 without the
/// skew constraint; more make the distortion estimate meaningful).
pub const MIN_VIEWS: usize = 4;
/// Views whose board normals all lie within this angle are degenerate.
pub const PARALLEL_DEG: f64 = 3.0;

/// One view: board points (mm, z = 0) and their detected pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct View {
    /// The view's number in the recording (for messages and the report).
    pub id: usize,
    pub obj: Vec<[f64; 3]>,
    pub img: Vec<[f64; 2]>,
}

/// One camera's calibration.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CameraCalibration {
    pub intrinsics: Intrinsics,
    /// The views' ids, in the order of the input.
    pub view_ids: Vec<usize>,
    /// `cam_from_board` per view, in the order of the input.
    #[serde(skip)]
    pub poses: Vec<Pose>,
    /// RMS reprojection error per view (over both coordinates), px.
    pub rms_px: Vec<f64>,
    /// RMS over all views, px.
    pub rms_px_all: f64,
    /// Residual vectors per view (projected − detected), px.
    #[serde(skip)]
    pub residuals: Vec<Vec<[f64; 2]>>,
    /// Views dropped as outliers: id and their RMS error, px.
    pub rejected: Vec<(usize, f64)>,
}

fn vij(h: &Matrix3<f64>, i: usize, j: usize) -> [f64; 6] {
    let (a, b) = (h.column(i), h.column(j));
    [
        a[0] * b[0],
        a[0] * b[1] + a[1] * b[0],
        a[1] * b[1],
        a[2] * b[0] + a[0] * b[2],
        a[2] * b[1] + a[1] * b[2],
        a[2] * b[2],
    ]
}

/// The closed form on homographies of normalised pixel coordinates.
fn closed_form(hs: &[Matrix3<f64>]) -> Option<(f64, f64, f64, f64)> {
    let mut v = DMatrix::<f64>::zeros(2 * hs.len() + 1, 6);
    for (k, h) in hs.iter().enumerate() {
        let v12 = vij(h, 0, 1);
        let v11 = vij(h, 0, 0);
        let v22 = vij(h, 1, 1);
        for c in 0..6 {
            v[(2 * k, c)] = v12[c];
            v[(2 * k + 1, c)] = v11[c] - v22[c];
        }
    }
    // Zero skew: B12 = 0.
    v[(2 * hs.len(), 1)] = 1.0;
    let svd = v.svd(false, true);
    let vt = svd.v_t?;
    let (imin, _) = svd.singular_values.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1))?;
    let mut b: Vec<f64> = vt.row(imin).iter().copied().collect();
    if b[0] < 0.0 {
        b.iter_mut().for_each(|x| *x = -*x);
    }
    let (b11, b12, b22, b13, b23, b33) = (b[0], b[1], b[2], b[3], b[4], b[5]);
    let den = b11 * b22 - b12 * b12;
    if den <= 0.0 || b11 <= 0.0 {
        return None;
    }
    let v0 = (b12 * b13 - b11 * b23) / den;
    let lambda = b33 - (b13 * b13 + v0 * (b12 * b13 - b11 * b23)) / b11;
    let alpha2 = lambda / b11;
    let beta2 = lambda * b11 / den;
    if alpha2 <= 0.0 || beta2 <= 0.0 {
        return None;
    }
    let (alpha, beta) = (alpha2.sqrt(), beta2.sqrt());
    let gamma = -b12 * alpha2 * beta / lambda;
    let u0 = gamma * v0 / beta - b13 * alpha2 / lambda;
    [alpha, beta, u0, v0].iter().all(|x| x.is_finite()).then_some((alpha, beta, u0, v0))
}

/// Spread of the board normals (max angle to their mean), degrees, from the
/// homographies under a rough camera guess (enough to see parallel views).
fn normal_spread_deg(hs: &[Matrix3<f64>], guess: &Matrix3<f64>) -> f64 {
    let Some(kinv) = guess.try_inverse() else { return 0.0 };
    let normals: Vec<Vector3<f64>> =
        hs.iter().map(|h| pose_from_homography(&(kinv * h)).rotation * Vector3::z()).collect();
    let mean = normals.iter().fold(Vector3::zeros(), |a, n| a + n);
    if mean.norm() < 1e-12 {
        return 180.0;
    }
    let mean = mean.normalize();
    normals.iter().map(|n| n.dot(&mean).clamp(-1.0, 1.0).acos().to_degrees()).fold(0.0, f64::max)
}

/// A view whose RMS error exceeds this many times the median (and 0.5 px)
/// is dropped and the camera recalibrated (a mislabelled or bad detection).
pub const OUTLIER_FACTOR: f64 = 5.0;

/// [`calibrate_camera_once`], then drops outlier views one at a time (the
/// worst first, at most a quarter of them) and recalibrates; the dropped
/// views are listed in `rejected`.
pub fn calibrate_camera(
    camera: &str,
    views: &[View],
    width: usize,
    height: usize,
) -> Result<CameraCalibration, CalibError> {
    let mut kept: Vec<View> = views.to_vec();
    let mut rejected = Vec::new();
    loop {
        let mut cal = calibrate_camera_once(camera, &kept, width, height)?;
        let mut sorted = cal.rms_px.clone();
        sorted.sort_by(f64::total_cmp);
        let median = sorted.get(sorted.len() / 2).copied().unwrap_or(0.0);
        let worst = cal.rms_px.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map(|(k, r)| (k, *r));
        match worst {
            Some((k, r))
                if r > (OUTLIER_FACTOR * median).max(0.5)
                    && rejected.len() < views.len() / 4
                    && kept.len() > MIN_VIEWS =>
            {
                rejected.push((kept[k].id, r));
                kept.remove(k);
            }
            _ => {
                cal.rejected = rejected;
                return Ok(cal);
            }
        }
    }
}

/// Calibrates one camera (`camera` names it in errors) from its views.
pub fn calibrate_camera_once(
    camera: &str,
    views: &[View],
    width: usize,
    height: usize,
) -> Result<CameraCalibration, CalibError> {
    let ids: Vec<usize> = views.iter().map(|v| v.id).collect();
    if views.len() < MIN_VIEWS {
        return Err(CalibError::TooFewViews { camera: camera.into(), got: views.len(), need: MIN_VIEWS, views: ids });
    }
    // Pixels normalised to about [-1, 1] for a well-conditioned closed form.
    let s = 2.0 / (width + height) as f64;
    let (c0x, c0y) = (width as f64 / 2.0, height as f64 / 2.0);
    let norm = Matrix3::new(s, 0.0, -s * c0x, 0.0, s, -s * c0y, 0.0, 0.0, 1.0);
    let mut hs = Vec::with_capacity(views.len());
    let mut hs_px = Vec::with_capacity(views.len());
    for v in views {
        if v.obj.len() != v.img.len() || v.obj.len() < 8 {
            return Err(CalibError::BadView {
                camera: camera.into(),
                view: v.id,
                detail: format!("{} corners, at least 8 needed", v.obj.len().min(v.img.len())),
            });
        }
        let src: Vec<[f64; 2]> = v.obj.iter().map(|o| [o[0], o[1]]).collect();
        let h = homography(&src, &v.img).ok_or_else(|| CalibError::BadView {
            camera: camera.into(),
            view: v.id,
            detail: "no homography (corners collinear)".into(),
        })?;
        hs.push(norm * h);
        hs_px.push(h);
    }
    let f_guess = (width.max(height)) as f64;
    let guess = Matrix3::new(f_guess, 0.0, c0x, 0.0, f_guess, c0y, 0.0, 0.0, 1.0);
    let spread = normal_spread_deg(&hs_px, &guess);
    if spread < PARALLEL_DEG {
        return Err(CalibError::Degenerate { camera: camera.into(), views: ids, spread_deg: spread });
    }
    let (a, b, u0, v0) = closed_form(&hs).ok_or_else(|| CalibError::Degenerate {
        camera: camera.into(),
        views: views.iter().map(|v| v.id).collect(),
        spread_deg: spread,
    })?;
    let k0 = Intrinsics { fx: a / s, fy: b / s, cx: (u0 + s * c0x) / s, cy: (v0 + s * c0y) / s, distortion: [0.0; 5] };
    let kinv = k0.k_matrix().try_inverse().ok_or_else(|| CalibError::Numeric {
        what: format!("{camera} intrinsics"),
        detail: "singular closed-form K".into(),
    })?;
    let poses0: Vec<Pose> = hs_px.iter().map(|h| pose_from_homography(&(kinv * h))).collect();
    let mut x0 = k0.to_params().to_vec();
    for p in &poses0 {
        x0.extend_from_slice(&p.to_params());
    }
    let f = |k: usize, g: &[f64], l: &[f64], out: &mut [f64]| {
        reprojection(&Intrinsics::from_params(g), &Pose::from_params(l), &views[k].obj, &views[k].img, out);
    };
    let rows: Vec<usize> = views.iter().map(|v| 2 * v.obj.len()).collect();
    let prob = BlockProblem::new(9, 6, rows, &f, x0);
    let (x, rms_all) = minimize(prob)
        .map_err(|detail| CalibError::Numeric { what: format!("{camera} intrinsics refinement"), detail })?;
    let intrinsics = Intrinsics::from_params(&x[..9]);
    let poses: Vec<Pose> = (0..views.len()).map(|k| Pose::from_params(&x[9 + 6 * k..15 + 6 * k])).collect();
    let mut rms_px = Vec::with_capacity(views.len());
    let mut residuals = Vec::with_capacity(views.len());
    for (v, p) in views.iter().zip(&poses) {
        let mut r = vec![0.0; 2 * v.obj.len()];
        reprojection(&intrinsics, p, &v.obj, &v.img, &mut r);
        rms_px.push((r.iter().map(|e| e * e).sum::<f64>() / r.len() as f64).sqrt());
        residuals.push(r.chunks_exact(2).map(|c| [c[0], c[1]]).collect());
    }
    if intrinsics.fx <= 0.0 || intrinsics.fy <= 0.0 {
        return Err(CalibError::Numeric {
            what: format!("{camera} intrinsics"),
            detail: "negative focal length".into(),
        });
    }
    Ok(CameraCalibration {
        intrinsics,
        view_ids: ids,
        poses,
        rms_px,
        rms_px_all: rms_all,
        residuals,
        rejected: Vec::new(),
    })
}
