//! `pol_from_tof` from the two cameras' board poses (seed paper §III-A):
//! per-view corner clouds in each camera, the Zhang estimate (mean of the
//! per-view relative poses) as ICP's start, ICP, then the improved GWO on
//! eq. 4. Baselines: Umeyama's closed form refined by LM on both cameras'
//! reprojection errors (the stereo-calibration objective), and the plain GWO.

use std::time::Instant;

use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

use crate::camera::{Intrinsics, Pose};
use crate::corners::BoardSpec;
use crate::gwo::{gwo, improved_gwo, GwoConfig, GwoResult};
use crate::lm::{minimize, BlockProblem};
use crate::pose::{board_pose, nearest_rotation, reprojection};
use crate::register::{eq4, icp, umeyama};
use crate::zhang::{CameraCalibration, View};
use crate::CalibError;

/// Settings of the extrinsic step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ExtrinsicsConfig {
    pub gwo: GwoConfig,
    /// Half-width of the GWO search box around the ICP result: rotation, degrees.
    pub search_deg: f64,
    /// Half-width of the search box: translation, mm.
    pub search_mm: f64,
    /// Refine the TOF intrinsics in the joint LM and use them for the TOF's
    /// board poses (the clouds every method registers).
    pub refine_tof_intrinsics: bool,
}

impl Default for ExtrinsicsConfig {
    fn default() -> Self {
        ExtrinsicsConfig {
            gwo: GwoConfig { wolves: 30, iterations: 600, seed: 0 },
            search_deg: 0.5,
            search_mm: 2.0,
            refine_tof_intrinsics: true,
        }
    }
}

/// One method's `pol_from_tof` and what it cost.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MethodResult {
    pub method: String,
    #[serde(skip)]
    pub pol_from_tof: Pose,
    /// √(eq. 4) over all views' corner clouds, mm.
    pub registration_rms_mm: f64,
    pub time_ms: f64,
    /// Objective evaluations (GWO), iterations (ICP), or 0.
    pub evaluations: usize,
}

/// Fewest views seen by both cameras.
pub const MIN_JOINT_VIEWS: usize = 3;

/// Every method's result, and the per-view registration residuals of the chosen one.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExtrinsicsResult {
    /// Ids of the views seen by both cameras, in the order of `per_view_rms_mm`.
    pub joint_views: Vec<usize>,
    /// The TOF intrinsics the clouds were made with (joint-refined or Zhang's).
    pub tof_intrinsics: Intrinsics,
    #[serde(skip)]
    pub zhang_init: Pose,
    pub zhang_init_rms_mm: f64,
    pub icp: MethodResult,
    pub icp_mismatched_pairs: usize,
    pub umeyama_lm: MethodResult,
    pub gwo: MethodResult,
    pub improved_gwo: MethodResult,
    /// √(eq. 4) per view for the improved GWO, mm.
    pub per_view_rms_mm: Vec<f64>,
    pub gwo_history: Vec<f64>,
    pub improved_gwo_history: Vec<f64>,
}

/// The stage being run, for a progress display.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    Icp,
    UmeyamaLm,
    Gwo,
    ImprovedGwo,
}

fn chordal_mean(poses: &[Pose]) -> Pose {
    let mut m = Matrix3::zeros();
    let mut t = Vector3::zeros();
    for p in poses {
        m += p.rotation.matrix();
        t += p.translation;
    }
    Pose { rotation: nearest_rotation(&m), translation: t / poses.len().max(1) as f64 }
}

fn perturbed(base: &Pose, x: &[f64]) -> Pose {
    let d = Pose::from_params(x);
    Pose { rotation: d.rotation * base.rotation, translation: base.translation + d.translation }
}

fn timed<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let t0 = Instant::now();
    let v = f();
    (v, t0.elapsed().as_secs_f64() * 1e3)
}

/// Calibrates `pol_from_tof` from the views both cameras calibrated on (same
/// id = same board pose); `pol_views`/`tof_views` are the views the
/// calibrations were made from (each camera may have views of its own).
#[allow(clippy::too_many_arguments)]
pub fn calibrate_extrinsics(
    board: &BoardSpec,
    pol: &CameraCalibration,
    tof: &CameraCalibration,
    pol_views: &[View],
    tof_views: &[View],
    cfg: &ExtrinsicsConfig,
    progress: &mut dyn FnMut(Stage, usize, usize),
) -> Result<ExtrinsicsResult, CalibError> {
    // The joint views: ids calibrated in both cameras.
    let joint: Vec<(usize, usize, usize)> = pol
        .view_ids
        .iter()
        .enumerate()
        .filter_map(|(a, id)| tof.view_ids.iter().position(|t| t == id).map(|b| (*id, a, b)))
        .collect();
    let find = |views: &[View], id: usize| views.iter().position(|v| v.id == id);
    let joint: Vec<(usize, usize, usize, usize, usize)> = joint
        .into_iter()
        .filter_map(|(id, a, b)| Some((id, a, b, find(pol_views, id)?, find(tof_views, id)?)))
        .collect();
    if joint.len() < MIN_JOINT_VIEWS {
        return Err(CalibError::MismatchedViews {
            pol: pol.view_ids.len(),
            tof: tof.view_ids.len(),
            joint: joint.iter().map(|j| j.0).collect(),
            need: MIN_JOINT_VIEWS,
        });
    }
    let n = joint.len();
    let pol_poses: Vec<Pose> = joint.iter().map(|j| pol.poses[j.1]).collect();
    let tof_poses: Vec<Pose> = joint.iter().map(|j| tof.poses[j.2]).collect();
    let pol_views: Vec<&View> = joint.iter().map(|j| &pol_views[j.3]).collect();
    let tof_views_all = tof_views;
    let tof_views: Vec<&View> = joint.iter().map(|j| &tof_views[j.4]).collect();
    // Corner clouds: every board corner through each camera's board pose.
    let obj: Vec<Vector3<f64>> = (0..board.inner_rows)
        .flat_map(|j| (0..board.inner_cols).map(move |i| (i, j)))
        .map(|(i, j)| {
            let o = board.object_point(i, j);
            Vector3::new(o[0], o[1], o[2])
        })
        .collect();
    let clouds = |tof_poses: &[Pose]| {
        let mut p_all = Vec::with_capacity(n * obj.len());
        let mut q_all = Vec::with_capacity(n * obj.len());
        for k in 0..n {
            for o in &obj {
                p_all.push(tof_poses[k].apply(o));
                q_all.push(pol_poses[k].apply(o));
            }
        }
        (p_all, q_all)
    };
    let (p0, q0) = clouds(&tof_poses);

    // Joint refinement (the Umeyama + LM baseline): LM on both cameras'
    // reprojection errors over pol_from_tof and every pol_from_board, and the
    // TOF intrinsics when asked (the polarization camera's far finer board
    // poses then constrain them better than the TOF's own views do).
    progress(Stage::UmeyamaLm, 0, 1);
    let pi = pol.intrinsics;
    let refine = cfg.refine_tof_intrinsics;
    let n_g = if refine { 15 } else { 6 };
    let (joint_res, um_ms) = timed(|| -> Result<(Pose, Intrinsics), String> {
        let init = umeyama(&p0, &q0).ok_or("Umeyama needs 3 points")?;
        let t0 = tof.intrinsics;
        // With the TOF intrinsics free, the TOF's own views (not seen by the
        // polarization camera) join as blocks with their tof_from_board.
        let extra: Vec<(&View, Pose)> = if refine {
            tof.view_ids
                .iter()
                .zip(&tof.poses)
                .filter(|(id, _)| !joint.iter().any(|j| j.0 == **id))
                .filter_map(|(id, p)| tof_views_all.iter().find(|v| v.id == *id).map(|v| (v, *p)))
                .collect()
        } else {
            Vec::new()
        };
        let f = |k: usize, g: &[f64], l: &[f64], out: &mut [f64]| {
            let ti = if refine { Intrinsics::from_params(&g[6..15]) } else { t0 };
            if k >= n {
                let v = extra[k - n].0;
                reprojection(&ti, &Pose::from_params(l), &v.obj, &v.img, out);
                return;
            }
            let pol_from_board = Pose::from_params(l);
            let tof_from_board = Pose::from_params(&g[..6]).inverse().compose(&pol_from_board);
            let np = 2 * pol_views[k].obj.len();
            reprojection(&pi, &pol_from_board, &pol_views[k].obj, &pol_views[k].img, &mut out[..np]);
            reprojection(&ti, &tof_from_board, &tof_views[k].obj, &tof_views[k].img, &mut out[np..]);
        };
        let mut rows: Vec<usize> = (0..n).map(|k| 2 * (pol_views[k].obj.len() + tof_views[k].obj.len())).collect();
        rows.extend(extra.iter().map(|(v, _)| 2 * v.obj.len()));
        let mut x0 = init.to_params().to_vec();
        if refine {
            x0.extend_from_slice(&t0.to_params());
        }
        for p in &pol_poses {
            x0.extend_from_slice(&p.to_params());
        }
        for (_, p) in &extra {
            x0.extend_from_slice(&p.to_params());
        }
        let (x, _) = minimize(BlockProblem::new(n_g, 6, rows, &f, x0))?;
        let ti = if refine { Intrinsics::from_params(&x[6..15]) } else { t0 };
        Ok((Pose::from_params(&x[..6]), ti))
    });
    let (um_pose, tof_intrinsics) =
        joint_res.map_err(|detail| CalibError::Numeric { what: "Umeyama + LM".into(), detail })?;
    progress(Stage::UmeyamaLm, 1, 1);
    // The TOF's board poses with the intrinsics in use, and the clouds from them.
    let tof_poses: Vec<Pose> = if refine {
        tof_views
            .iter()
            .zip(&tof_poses)
            .map(|(v, old)| board_pose(&tof_intrinsics, &v.obj, &v.img).map(|r| r.0).unwrap_or(*old))
            .collect()
    } else {
        tof_poses
    };
    let (p_all, q_all) = clouds(&tof_poses);
    let umeyama_lm = MethodResult {
        method: if refine {
            "Umeyama + LM (joint reprojection, TOF intrinsics)"
        } else {
            "Umeyama + LM (joint reprojection)"
        }
        .into(),
        pol_from_tof: um_pose,
        registration_rms_mm: eq4(&um_pose, &p_all, &q_all).sqrt(),
        time_ms: um_ms,
        evaluations: 0,
    };
    let rel: Vec<Pose> = (0..n).map(|k| pol_poses[k].compose(&tof_poses[k].inverse())).collect();
    let zhang_init = chordal_mean(&rel);
    let zhang_init_rms_mm = eq4(&zhang_init, &p_all, &q_all).sqrt();

    progress(Stage::Icp, 0, 1);
    let (icp_res, icp_ms) = timed(|| icp(&p_all, &q_all, zhang_init, 100));
    progress(Stage::Icp, 1, 1);
    let icp_pose = icp_res.pose;
    let icp_m = MethodResult {
        method: "ICP (from Zhang)".into(),
        pol_from_tof: icp_pose,
        registration_rms_mm: eq4(&icp_pose, &p_all, &q_all).sqrt(),
        time_ms: icp_ms,
        evaluations: icp_res.iterations,
    };

    // The GWOs search a box around the ICP result on eq. 4.
    let r = cfg.search_deg.to_radians();
    let s = cfg.search_mm;
    let lo = [-r, -r, -r, -s, -s, -s];
    let hi = [r, r, r, s, s, s];
    let fitness = |x: &[f64]| eq4(&perturbed(&icp_pose, x), &p_all, &q_all);
    let run = |name: &str, res: GwoResult, ms: f64| -> MethodResult {
        let pose = perturbed(&icp_pose, &res.best);
        MethodResult {
            method: name.into(),
            pol_from_tof: pose,
            registration_rms_mm: res.fitness.max(0.0).sqrt(),
            time_ms: ms,
            evaluations: res.evaluations,
        }
    };
    let (g_res, g_ms) = timed(|| gwo(&fitness, &lo, &hi, &cfg.gwo, &mut |i, t| progress(Stage::Gwo, i, t)));
    let gwo_history: Vec<f64> = g_res.history.iter().map(|f| f.max(0.0).sqrt()).collect();
    let gwo_m = run("GWO (plain)", g_res, g_ms);
    let (ig_res, ig_ms) =
        timed(|| improved_gwo(&fitness, &lo, &hi, &cfg.gwo, &mut |i, t| progress(Stage::ImprovedGwo, i, t)));
    let improved_gwo_history: Vec<f64> = ig_res.history.iter().map(|f| f.max(0.0).sqrt()).collect();
    let ig_m = run("improved GWO (paper)", ig_res, ig_ms);
    let per_view_rms_mm = (0..n)
        .map(|k| {
            let r = k * obj.len()..(k + 1) * obj.len();
            eq4(&ig_m.pol_from_tof, &p_all[r.clone()], &q_all[r]).sqrt()
        })
        .collect();
    Ok(ExtrinsicsResult {
        joint_views: joint.iter().map(|j| j.0).collect(),
        tof_intrinsics,
        zhang_init,
        zhang_init_rms_mm,
        icp: icp_m,
        icp_mismatched_pairs: icp_res.mismatched,
        umeyama_lm,
        gwo: gwo_m,
        improved_gwo: ig_m,
        per_view_rms_mm,
        gwo_history,
        improved_gwo_history,
    })
}
