//! `stairsense calibrate`: a recorded calibration run (checkerboard seen by the
//! polarization camera and the TOF) → the rig file, a JSON report and a
//! residual picture. The algorithms live in `stairsense-calib`; this module
//! reads the dump, finds the stills, pairs the cameras and writes results.
//!
//! Views: the board is held still for a while at each pose. Consecutive
//! polarization frames whose intensity barely changes form a still; a TOF
//! frame belongs to a still when the polarization frame nearest in capture
//! time (the daemon's pairing rule) and both its neighbours are in it. The
//! frames of a still are averaged (less noise), one view per still.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;
use stairsense_calib::corners::CornerError;
use stairsense_calib::extrinsics::{ExtrinsicsResult, MethodResult, Stage};
use stairsense_calib::gwo::GwoConfig;
use stairsense_calib::image::ImageView;
use stairsense_calib::{
    calibrate_camera, calibrate_extrinsics, detect_board, BoardSpec, CalibError, CameraCalibration, CornerConfig,
    Detection, ExtrinsicsConfig, Intrinsics, Pose, View,
};
use stairsense_drivers::dump::{DumpError, DumpReader, DumpRecord};
use stairsense_drivers::{CameraModel, FrameMeta, PixelFormat, Rig, StreamId, Transform};

use crate::polar::{self, Method, PolarConfig, PolarPipeline, RawView};
use crate::viz::{self, Rgb, VizError};

/// Why `calibrate` failed.
#[derive(Debug, thiserror::Error)]
pub enum CalibrateError {
    #[error(transparent)]
    Dump(#[from] DumpError),
    #[error(transparent)]
    Polar(#[from] polar::PolarError),
    #[error(transparent)]
    Calib(#[from] CalibError),
    #[error(transparent)]
    Viz(#[from] VizError),
    #[error("{path}: {detail}")]
    Input { path: PathBuf, detail: String },
    #[error("no board found in any view: {0}")]
    NoBoard(String),
}

/// Which `pol_from_tof` goes into the rig file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RigMethod {
    /// The paper's improved grey wolf optimiser on eq. 4.
    ImprovedGwo,
    /// The plain grey wolf optimiser.
    Gwo,
    /// Umeyama + LM on both cameras' reprojection errors.
    UmeyamaLm,
}

/// What to do.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrateOptions {
    pub board: BoardSpec,
    /// Write each view's averaged images (16-bit PNG) here, for other detectors.
    pub export_views: Option<PathBuf>,
    pub seed: u64,
    pub method: RigMethod,
    pub gwo_iterations: usize,
    pub wolves: usize,
}

/// A view's outcome in one camera.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CameraView {
    pub frames: usize,
    /// Detected corners: board (i, j) and pixel (u, v).
    pub detected: Vec<(usize, usize, f64, f64)>,
    pub corners: usize,
    pub complete: bool,
    /// Why no board (when `corners` is 0).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rms_px: Option<f64>,
}

/// One still.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ViewReport {
    pub view: usize,
    /// Polarization frame indices of the still (first, last).
    pub pol_frames: [u64; 2],
    pub pol: CameraView,
    pub tof: CameraView,
    /// √(eq. 4) of this view's corner clouds under the rig's pol_from_tof, mm.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub registration_rms_mm: Option<f64>,
}

/// A row of the method table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MethodRow {
    pub method: String,
    pub registration_rms_mm: f64,
    pub time_ms: f64,
    pub evaluations: usize,
    pub rotation_rows: [[f64; 3]; 3],
    pub translation_mm: [f64; 3],
    /// Against the dump's truth (synthetic dumps).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truth: Option<TruthErrors>,
}

/// Errors of a `pol_from_tof` against the truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TruthErrors {
    pub rotation_deg: f64,
    pub translation_mm: f64,
    /// RMS displacement of the TOF corner clouds between the estimated and the true transform, mm.
    pub corner_rms_mm: f64,
}

/// Errors of intrinsics against the truth, percent of the true value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct IntrinsicsErrors {
    pub fx_pct: f64,
    pub fy_pct: f64,
    pub cx_pct: f64,
    pub cy_pct: f64,
    pub max_pct: f64,
}

/// One camera's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CameraReport {
    /// Zhang's intrinsics from this camera's own views.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub zhang_intrinsics: Option<Intrinsics>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub zhang_truth: Option<IntrinsicsErrors>,
    pub views: Vec<usize>,
    /// Views dropped as outliers (id, RMS px).
    pub rejected: Vec<(usize, f64)>,
    pub intrinsics: Intrinsics,
    pub rms_px: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truth: Option<IntrinsicsErrors>,
}

/// The JSON report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CalibrationReport {
    pub board: BoardSpec,
    pub seed: u64,
    pub rig_method: RigMethod,
    pub gwo: GwoConfig,
    pub views: Vec<ViewReport>,
    pub pol: CameraReport,
    pub tof: CameraReport,
    pub joint_views: Vec<usize>,
    /// √(eq. 4) over all joint views under the rig's pol_from_tof, mm.
    pub registration_rms_mm: f64,
    pub zhang_init_rms_mm: f64,
    pub icp_mismatched_pairs: usize,
    pub methods: Vec<MethodRow>,
    pub gwo_history_mm: Vec<f64>,
    pub improved_gwo_history_mm: Vec<f64>,
    pub timings_ms: BTreeMap<String, f64>,
}

/// Everything `calibrate` produces.
pub struct CalibrateOutput {
    pub rig: Rig,
    pub report: CalibrationReport,
    pub residuals: Rgb,
}

/// A progress event: stage name, done, total.
pub type Progress<'a> = dyn FnMut(&str, usize, usize) + 'a;

struct Still {
    first: u64,
    last: u64,
    sum: Vec<f32>,
    frames: usize,
    tof_sum: Vec<f32>,
    tof_frames: usize,
}

const POL_STREAM: StreamId = StreamId::PolLeft;
const TOF_STREAM: StreamId = StreamId::TofIr;

/// Whether two intensity images differ by motion (not noise): more than
/// 0.5 % of sampled pixels change by over 15 % of the image's range.
fn moved(a: &[f32], b: &[f32], range: f32) -> bool {
    let step = 7;
    let (mut n, mut big) = (0usize, 0usize);
    for (x, y) in a.iter().step_by(step).zip(b.iter().step_by(step)) {
        n += 1;
        if (x - y).abs() > 0.15 * range {
            big += 1;
        }
    }
    big * 200 > n
}

fn range_of(v: &[f32]) -> f32 {
    let mut s: Vec<f32> = v.iter().step_by(13).copied().collect();
    s.sort_by(f32::total_cmp);
    if s.is_empty() {
        return 1.0;
    }
    (s[s.len() * 98 / 100] - s[s.len() * 2 / 100]).max(1e-6)
}

fn ir_values(meta: &FrameMeta, data: &[u8]) -> Option<Vec<f32>> {
    if meta.pixel_format != PixelFormat::Mono16 || data.len() != meta.width as usize * meta.height as usize * 2 {
        return None;
    }
    Some(data.chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]]) as f32).collect())
}

/// The stills, and the polarization (angle image) and TOF image sizes.
type Stills = (Vec<Still>, [usize; 2], [usize; 2]);

/// Reads the stills of a calibration run.
fn read_stills(reader: &DumpReader, progress: &mut Progress<'_>) -> Result<Stills, CalibrateError> {
    let path = reader.path().to_path_buf();
    let n_pol = reader.info().streams.get(&POL_STREAM).map_or(0, |s| s.frames) as usize;
    let n_tof = reader.info().streams.get(&TOF_STREAM).map_or(0, |s| s.frames) as usize;
    if n_pol == 0 {
        return Err(CalibrateError::Input { path, detail: "no pol_left frames: not a calibration recording".into() });
    }
    let mut pipe: Option<(PolarPipeline, usize, usize)> = None;
    let mut stills: Vec<Still> = Vec::new();
    let mut prev: Option<Vec<f32>> = None;
    let mut range = 1.0f32;
    // Per pol frame: (host time, still index); TOF frames kept until the end.
    let mut pol_frames: Vec<(u64, usize)> = Vec::with_capacity(n_pol);
    let mut tof: Vec<(u64, Vec<f32>)> = Vec::with_capacity(n_tof);
    let mut tof_size = [0usize; 2];
    let mut pol_size = [0usize; 2];
    let mut cur = reader.cursor();
    let mut k = 0u64;
    while let Some(rec) = cur.next() {
        match rec? {
            DumpRecord::Frame { meta, data } if meta.stream == POL_STREAM => {
                let raw = RawView::from_frame(&meta, data)?;
                let (w, h) = (raw.width(), raw.height());
                if pipe.as_ref().is_none_or(|p| p.1 != w || p.2 != h) {
                    let mut cfg = PolarConfig::all(w, h, 1);
                    cfg.bilinear = false;
                    cfg.newton = false;
                    cfg.keep_angles = false;
                    pipe = Some((PolarPipeline::new(cfg)?, w, h));
                }
                let Some((p, _, _)) = pipe.as_mut() else { continue };
                let prod = p.process(&raw, Method::Superpixel)?;
                pol_size = [prod.width, prod.height];
                let img = &prod.intensity;
                let new_still = match &prev {
                    None => {
                        range = range_of(img);
                        true
                    }
                    Some(pv) => pv.len() != img.len() || moved(pv, img, range),
                };
                if new_still {
                    stills.push(Still {
                        first: k,
                        last: k,
                        sum: img.clone(),
                        frames: 1,
                        tof_sum: Vec::new(),
                        tof_frames: 0,
                    });
                } else if let Some(s) = stills.last_mut() {
                    s.last = k;
                    s.frames += 1;
                    for (a, b) in s.sum.iter_mut().zip(img) {
                        *a += b;
                    }
                }
                prev = Some(img.clone());
                pol_frames.push((meta.host_rx_ns, stills.len() - 1));
                k += 1;
                progress("reading", k as usize, n_pol);
            }
            DumpRecord::Frame { meta, data } if meta.stream == TOF_STREAM => {
                let Some(v) = ir_values(&meta, data) else {
                    return Err(CalibrateError::Input {
                        path,
                        detail: format!(
                            "tof_ir frame {}: {} {}x{} with {} bytes, expected Mono16",
                            meta.seq,
                            meta.pixel_format.name(),
                            meta.width,
                            meta.height,
                            data.len()
                        ),
                    });
                };
                tof_size = [meta.width as usize, meta.height as usize];
                tof.push((meta.host_rx_ns, v));
            }
            _ => {}
        }
    }
    // TOF frames → stills: the nearest pol frame and both neighbours in one still.
    for (host, ir) in tof {
        let Some(idx) = (0..pol_frames.len()).min_by_key(|&i| pol_frames[i].0.abs_diff(host)) else { continue };
        if idx == 0 || idx + 1 >= pol_frames.len() {
            continue;
        }
        let s = pol_frames[idx].1;
        if pol_frames[idx - 1].1 != s || pol_frames[idx + 1].1 != s {
            continue;
        }
        let st = &mut stills[s];
        if st.tof_sum.is_empty() {
            st.tof_sum = ir;
        } else if st.tof_sum.len() == ir.len() {
            for (a, b) in st.tof_sum.iter_mut().zip(&ir) {
                *a += b;
            }
        } else {
            continue;
        }
        st.tof_frames += 1;
    }
    Ok((stills, pol_size, tof_size))
}

fn views_from(board: &BoardSpec, id: usize, d: &Detection) -> View {
    View {
        id,
        obj: d.corners.iter().map(|c| board.object_point(c.i, c.j)).collect(),
        img: d.corners.iter().map(|c| c.px).collect(),
    }
}

fn model(intr: &Intrinsics, size: [usize; 2]) -> CameraModel {
    CameraModel {
        width: size[0] as u32,
        height: size[1] as u32,
        fx: intr.fx,
        fy: intr.fy,
        cx: intr.cx,
        cy: intr.cy,
        distortion: intr.distortion,
    }
}

fn to_transform(p: &Pose) -> Transform {
    Transform { rotation: p.rotation_rows(), translation_mm: [p.translation.x, p.translation.y, p.translation.z] }
}

fn from_transform(t: &Transform) -> Pose {
    Pose::from_rows(t.rotation, t.translation_mm)
}

fn intr_errors(est: &Intrinsics, truth: &CameraModel) -> IntrinsicsErrors {
    let pct = |a: f64, b: f64| 100.0 * ((a - b) / b).abs();
    let e = IntrinsicsErrors {
        fx_pct: pct(est.fx, truth.fx),
        fy_pct: pct(est.fy, truth.fy),
        cx_pct: pct(est.cx, truth.cx),
        cy_pct: pct(est.cy, truth.cy),
        max_pct: 0.0,
    };
    IntrinsicsErrors { max_pct: e.fx_pct.max(e.fy_pct).max(e.cx_pct).max(e.cy_pct), ..e }
}

/// Runs the calibration on an opened dump.
pub fn calibrate(
    reader: &DumpReader,
    opts: &CalibrateOptions,
    progress: &mut Progress<'_>,
) -> Result<CalibrateOutput, CalibrateError> {
    let mut timings = BTreeMap::new();
    let t0 = std::time::Instant::now();
    let (stills, pol_size, tof_size) = read_stills(reader, progress)?;
    timings.insert("read_and_decode".to_string(), t0.elapsed().as_secs_f64() * 1e3);
    let board = opts.board;
    let ccfg = CornerConfig::default();
    let t1 = std::time::Instant::now();
    let mut reports = Vec::with_capacity(stills.len());
    let (mut pol_views, mut tof_views) = (Vec::new(), Vec::new());
    let describe = |r: Result<Detection, CornerError>| r.map_err(|e| e.to_string());
    for (id, s) in stills.iter().enumerate() {
        progress("corners", id + 1, stills.len());
        let pol_img: Vec<f32> = s.sum.iter().map(|v| v / s.frames as f32).collect();
        let tof_img: Vec<f32> = s.tof_sum.iter().map(|v| v / s.tof_frames.max(1) as f32).collect();
        if let Some(dir) = &opts.export_views {
            write_png16(&dir.join(format!("view{id:02}_pol.png")), pol_size, &pol_img)?;
            if s.tof_frames > 0 {
                write_png16(&dir.join(format!("view{id:02}_tof.png")), tof_size, &tof_img)?;
            }
        }
        let pol = describe(detect_board(
            &ImageView { width: pol_size[0], height: pol_size[1], data: &pol_img },
            &board,
            &ccfg,
        ));
        let tof = if s.tof_frames == 0 {
            Err("no TOF frame during this still".to_string())
        } else {
            describe(detect_board(
                &ImageView { width: tof_size[0], height: tof_size[1], data: &tof_img },
                &board,
                &ccfg,
            ))
        };
        let cam_view = |r: &Result<Detection, String>, frames: usize| match r {
            Ok(d) => CameraView {
                frames,
                detected: d.corners.iter().map(|c| (c.i, c.j, c.px[0], c.px[1])).collect(),
                corners: d.corners.len(),
                complete: d.complete,
                error: None,
                rms_px: None,
            },
            Err(e) => CameraView {
                frames,
                detected: Vec::new(),
                corners: 0,
                complete: false,
                error: Some(e.clone()),
                rms_px: None,
            },
        };
        reports.push(ViewReport {
            view: id,
            pol_frames: [s.first, s.last],
            pol: cam_view(&pol, s.frames),
            tof: cam_view(&tof, s.tof_frames),
            registration_rms_mm: None,
        });
        if let Ok(d) = &pol {
            pol_views.push(views_from(&board, id, d));
        }
        if let Ok(d) = &tof {
            tof_views.push(views_from(&board, id, d));
        }
    }
    timings.insert("corners".to_string(), t1.elapsed().as_secs_f64() * 1e3);
    if pol_views.is_empty() && tof_views.is_empty() {
        let why: Vec<String> = reports
            .iter()
            .take(5)
            .map(|r| format!("view {}: {}", r.view, r.pol.error.clone().unwrap_or_default()))
            .collect();
        return Err(CalibrateError::NoBoard(format!("{} views; {}", reports.len(), why.join("; "))));
    }
    let t2 = std::time::Instant::now();
    let pol_cal = calibrate_camera("polarization camera", &pol_views, pol_size[0], pol_size[1])?;
    let tof_cal = calibrate_camera("TOF", &tof_views, tof_size[0], tof_size[1])?;
    timings.insert("intrinsics".to_string(), t2.elapsed().as_secs_f64() * 1e3);
    let ecfg = ExtrinsicsConfig {
        gwo: GwoConfig { wolves: opts.wolves, iterations: opts.gwo_iterations, seed: opts.seed },
        ..ExtrinsicsConfig::default()
    };
    let ext = calibrate_extrinsics(&board, &pol_cal, &tof_cal, &pol_views, &tof_views, &ecfg, &mut |s, i, n| {
        let name = match s {
            Stage::Icp => "ICP",
            Stage::UmeyamaLm => "Umeyama + LM",
            Stage::Gwo => "GWO",
            Stage::ImprovedGwo => "improved GWO",
        };
        progress(name, i, n);
    })?;
    let chosen = match opts.method {
        RigMethod::ImprovedGwo => &ext.improved_gwo,
        RigMethod::Gwo => &ext.gwo,
        RigMethod::UmeyamaLm => &ext.umeyama_lm,
    };
    for (cal, which) in [(&pol_cal, 0), (&tof_cal, 1)] {
        for (id, rms) in cal.view_ids.iter().zip(&cal.rms_px) {
            if let Some(r) = reports.get_mut(*id) {
                if which == 0 {
                    r.pol.rms_px = Some(*rms);
                } else {
                    r.tof.rms_px = Some(*rms);
                }
            }
        }
    }
    let per_view = per_view_rms(&board, &pol_cal, &tof_cal, &ext, &chosen.pol_from_tof);
    for (id, rms) in &per_view {
        if let Some(r) = reports.get_mut(*id) {
            r.registration_rms_mm = Some(*rms);
        }
    }
    let truth = reader.info().rig.clone();
    let tof_clouds = clouds(&board, &tof_cal, &ext.joint_views);
    let truth_err = |m: &MethodResult| {
        truth.as_ref().map(|t| {
            let tp = from_transform(&t.pol_from_tof);
            let n = tof_clouds.len().max(1) as f64;
            let sq: f64 = tof_clouds.iter().map(|p| (m.pol_from_tof.apply(p) - tp.apply(p)).norm_squared()).sum();
            TruthErrors {
                rotation_deg: m.pol_from_tof.rotation_error_deg(&tp),
                translation_mm: m.pol_from_tof.translation_error_mm(&tp),
                corner_rms_mm: (sq / n).sqrt(),
            }
        })
    };
    let row = |m: &MethodResult| MethodRow {
        method: m.method.clone(),
        registration_rms_mm: m.registration_rms_mm,
        time_ms: m.time_ms,
        evaluations: m.evaluations,
        rotation_rows: m.pol_from_tof.rotation_rows(),
        translation_mm: [m.pol_from_tof.translation.x, m.pol_from_tof.translation.y, m.pol_from_tof.translation.z],
        truth: truth_err(m),
    };
    let methods = vec![row(&ext.icp), row(&ext.umeyama_lm), row(&ext.gwo), row(&ext.improved_gwo)];
    timings.insert("total".to_string(), t0.elapsed().as_secs_f64() * 1e3);
    let rig = Rig {
        pol_left: model(&pol_cal.intrinsics, pol_size),
        pol_right: None,
        tof: model(&ext.tof_intrinsics, tof_size),
        pol_from_tof: to_transform(&chosen.pol_from_tof),
        right_from_left: None,
        foot_from_pol: None,
    };
    let residuals = residual_picture(&pol_cal, &tof_cal, &pol_views, &tof_views, pol_size, tof_size);
    let report = CalibrationReport {
        board,
        seed: opts.seed,
        rig_method: opts.method,
        gwo: ecfg.gwo,
        views: reports,
        pol: CameraReport {
            zhang_intrinsics: None,
            zhang_truth: None,
            views: pol_cal.view_ids.clone(),
            rejected: pol_cal.rejected.clone(),
            intrinsics: pol_cal.intrinsics,
            rms_px: pol_cal.rms_px_all,
            truth: truth.as_ref().map(|t| intr_errors(&pol_cal.intrinsics, &t.pol_left)),
        },
        tof: CameraReport {
            zhang_intrinsics: Some(tof_cal.intrinsics),
            zhang_truth: truth.as_ref().map(|t| intr_errors(&tof_cal.intrinsics, &t.tof)),
            views: tof_cal.view_ids.clone(),
            rejected: tof_cal.rejected.clone(),
            intrinsics: ext.tof_intrinsics,
            rms_px: tof_cal.rms_px_all,
            truth: truth.as_ref().map(|t| intr_errors(&ext.tof_intrinsics, &t.tof)),
        },
        joint_views: ext.joint_views.clone(),
        registration_rms_mm: chosen.registration_rms_mm,
        zhang_init_rms_mm: ext.zhang_init_rms_mm,
        icp_mismatched_pairs: ext.icp_mismatched_pairs,
        methods,
        gwo_history_mm: ext.gwo_history.clone(),
        improved_gwo_history_mm: ext.improved_gwo_history.clone(),
        timings_ms: timings,
    };
    Ok(CalibrateOutput { rig, report, residuals })
}

/// Every board corner of the joint views through the TOF's board poses.
fn clouds(board: &BoardSpec, tof: &CameraCalibration, joint: &[usize]) -> Vec<nalgebra::Vector3<f64>> {
    let mut out = Vec::new();
    for id in joint {
        let Some(k) = tof.view_ids.iter().position(|v| v == id) else { continue };
        for j in 0..board.inner_rows {
            for i in 0..board.inner_cols {
                let o = board.object_point(i, j);
                out.push(tof.poses[k].apply(&nalgebra::Vector3::new(o[0], o[1], o[2])));
            }
        }
    }
    out
}

fn per_view_rms(
    board: &BoardSpec,
    pol: &CameraCalibration,
    tof: &CameraCalibration,
    ext: &ExtrinsicsResult,
    pol_from_tof: &Pose,
) -> Vec<(usize, f64)> {
    let mut out = Vec::new();
    for id in &ext.joint_views {
        let (Some(a), Some(b)) = (pol.view_ids.iter().position(|v| v == id), tof.view_ids.iter().position(|v| v == id))
        else {
            continue;
        };
        let mut sq = 0.0;
        let n = board.corners();
        for j in 0..board.inner_rows {
            for i in 0..board.inner_cols {
                let o = board.object_point(i, j);
                let o = nalgebra::Vector3::new(o[0], o[1], o[2]);
                sq += (pol.poses[a].apply(&o) - pol_from_tof.apply(&tof.poses[b].apply(&o))).norm_squared();
            }
        }
        out.push((*id, (sq / n as f64).sqrt()));
    }
    out
}

/// Both cameras side by side at the TOF's scale: each detected corner as a
/// dot and its reprojection residual as a line magnified 100×, one colour per view.
fn residual_picture(
    pol: &CameraCalibration,
    tof: &CameraCalibration,
    pol_views: &[View],
    tof_views: &[View],
    pol_size: [usize; 2],
    tof_size: [usize; 2],
) -> Rgb {
    let ps = 0.5;
    let pw = (pol_size[0] as f64 * ps) as usize;
    let ph = (pol_size[1] as f64 * ps) as usize;
    let (w, h) = (pw + 10 + tof_size[0], ph.max(tof_size[1]));
    let mut img = Rgb { width: w, height: h, data: vec![24; w * h * 3] };
    let n_views = pol_views.len().max(tof_views.len()).max(1);
    let mut draw = |cal: &CameraCalibration, views: &[View], scale: f64, x0: f64| {
        for (k, (id, res)) in cal.view_ids.iter().zip(&cal.residuals).enumerate() {
            let Some(v) = views.iter().find(|v| v.id == *id) else { continue };
            let c = viz::turbo(k as f64 / n_views as f64);
            for (p, r) in v.img.iter().zip(res) {
                let a = [x0 + p[0] * scale, p[1] * scale];
                let b = [a[0] + 100.0 * r[0] * scale, a[1] + 100.0 * r[1] * scale];
                img.line(a, b, c, 1);
                img.put(a[0] as i64, a[1] as i64, [255, 255, 255]);
            }
        }
    };
    draw(pol, pol_views, ps, 0.0);
    draw(tof, tof_views, 1.0, (pw + 10) as f64);
    img
}

/// A 16-bit grey PNG of `v` scaled so its maximum is 65535 (the scale does
/// not move corners).
fn write_png16(path: &Path, size: [usize; 2], v: &[f32]) -> Result<(), CalibrateError> {
    let io = |e: String| CalibrateError::Input { path: path.to_path_buf(), detail: e };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| io(e.to_string()))?;
    }
    let max = v.iter().copied().fold(1e-6f32, f32::max);
    let bytes: Vec<u8> =
        v.iter().flat_map(|x| ((x / max * 65535.0).round().clamp(0.0, 65535.0) as u16).to_be_bytes()).collect();
    let file = std::fs::File::create(path).map_err(|e| io(e.to_string()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), size[0] as u32, size[1] as u32);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Sixteen);
    let mut w = enc.write_header().map_err(|e| io(e.to_string()))?;
    w.write_image_data(&bytes).map_err(|e| io(e.to_string()))
}

/// Writes the outputs; returns the paths written.
pub fn write_outputs(
    out: &CalibrateOutput,
    rig_path: &Path,
    report_path: Option<&Path>,
    png_path: &Path,
) -> Result<Vec<PathBuf>, CalibrateError> {
    let io = |path: &Path, e: String| CalibrateError::Input { path: path.to_path_buf(), detail: e };
    let toml = out.rig.to_toml().map_err(|e| io(rig_path, e.to_string()))?;
    let header = "# Written by `stairsense calibrate`: intrinsics (angle image for the polarization camera), \
                  distortion k1 k2 p1 p2 k3, pol_from_tof in mm.\n";
    std::fs::write(rig_path, format!("{header}{toml}")).map_err(|e| io(rig_path, e.to_string()))?;
    let mut written = vec![rig_path.to_path_buf()];
    if let Some(p) = report_path {
        let json = serde_json::to_string_pretty(&out.report).map_err(|e| io(p, e.to_string()))?;
        std::fs::write(p, json).map_err(|e| io(p, e.to_string()))?;
        written.push(p.to_path_buf());
    }
    out.residuals.write_png(png_path)?;
    written.push(png_path.to_path_buf());
    Ok(written)
}
