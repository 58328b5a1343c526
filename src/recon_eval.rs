//! Judging the polarization reconstruction (issue 8, `stairsense_recon`) on
//! synthetic frames rendered in memory with the synth renderer's realistic
//! polarization and TOF noise: V-plates at 0.5 m and staircases at 1–2 m,
//! against the renderer's dense truth.
//!
//! The stereo reference here is a STAND-IN of the matcher: the true depth
//! turned into disparity, blurred over a matching window, with
//! window-correlated disparity noise, a pixel-locking bias, failures at
//! depth jumps and random holes (see `StereoStandIn`), so that the chain is
//! judged against a stereo error of known size. The real matcher
//! (`stairsense_recon::stereo`) is judged on rendered pairs in its own tests
//! and runs in the daemon (`tests/recon_cli.rs`).

use stairsense_drivers::dump::{DenseTruth, SceneLabel, StairTruth};
use stairsense_drivers::{CameraModel, PixelFormat, Rig, Transform};
use stairsense_hw_mocks::synth::{PolEye, PolRenderer, Scene, SceneModel, SynthConfig, TofRenderer};
use stairsense_recon::surface::{ReconInput, ReconOutput, ReconParams, Reconstructor, Status, StereoInput};
use stairsense_recon::{Pinhole, RigidTransform, Roi};

use crate::depth::cloud::{Cloud, CloudBuilder, CloudOptions};
use crate::polar::{Method, PolarConfig, PolarPipeline, RawView};

/// Why a case could not be evaluated.
#[derive(Debug, thiserror::Error)]
pub enum ReconEvalError {
    #[error("synth: {0}")]
    Synth(String),
    #[error("polar: {0}")]
    Polar(String),
    #[error("recon: {0}")]
    Recon(#[from] stairsense_recon::ReconError),
    #[error("{0}")]
    Other(String),
}

/// The pipeline's defaults with the sensor's known analyser contrast
/// (extinction ratio 300: a sensor reads DoP·c, c = 299/301) undone.
pub fn eval_params() -> ReconParams {
    let mut p = ReconParams::default();
    p.normals.dop_gain = (1.0 / stairsense_hw_mocks::synth::SensorModel::IMX250MZR.contrast()) as f32;
    p
}

/// One rendered frame, on the angle-image grid (1224×1024).
#[derive(Debug, Clone)]
pub struct Frame {
    pub cam: CameraModel,
    pub dop: Vec<f32>,
    pub aop: Vec<f32>,
    pub mask: Vec<u8>,
    /// TOF points in the TOF frame (mm, NaN = none).
    pub tof_points_mm: Vec<[f32; 3]>,
    /// The true relative pose pol(k) ← tof(j) of the frames used (motion compensated).
    pub pol_from_tof: Transform,
    /// True z (mm) per angle pixel, NaN where its 2×2 mosaic cell straddles surfaces or saw nothing.
    pub truth_depth_mm: Vec<f32>,
    /// True normals per angle pixel (camera frame).
    pub truth_normals: Vec<[f32; 3]>,
    /// Stair pixels' bounding box in angle pixels, if any.
    pub stair_bbox: Option<[f64; 4]>,
    /// V-plate opening angle, when the scene is a V-plate.
    pub v_angle_deg: Option<f64>,
    /// The TOF frame's depth image (mm, 0 = none), for the depth stage.
    pub tof_depth_mm: Vec<u16>,
    /// The rig (static calibration, as the daemon has it).
    pub rig: Rig,
    pub label: SceneLabel,
    pub stairs: Option<StairTruth>,
    /// The true poses pol ← world at the polarization frame's time and at the TOF frame's.
    pub pol_from_world: Transform,
    pub pol_from_world_at_tof: Transform,
}

/// Renders polarization frame `k` of a scene and the TOF frame nearest in time.
pub fn render_frame(scene: Scene, seed: u64, distance_m: Option<f64>, k: u32) -> Result<Frame, ReconEvalError> {
    let cfg = SynthConfig {
        scene,
        seed,
        frames: k + 2,
        distance_m,
        dense_every: 1,
        pixel_format: PixelFormat::Mono12p,
        ..SynthConfig::default()
    };
    let model = SceneModel::build(&cfg).map_err(|e| ReconEvalError::Synth(e.to_string()))?;
    let left = PolRenderer::new(&model, PolEye::Left).map_err(|e| ReconEvalError::Synth(e.to_string()))?;
    let mut raw = vec![0u8; left.raw_len()];
    let mut dense =
        DenseTruth { frame: k as u64, width: left.width(), height: left.height(), depth_mm: vec![], normals: vec![] };
    let stats = left.render(k, &mut raw, None, Some(&mut dense)).map_err(|e| ReconEvalError::Synth(e.to_string()))?;
    let (mw, mh) = (left.width() as usize, left.height() as usize);
    let view = RawView::new(&raw, left.width(), left.height(), cfg.pixel_format, cfg.layout)
        .map_err(|e| ReconEvalError::Polar(e.to_string()))?;
    let pcfg = PolarConfig {
        superpixel: true,
        bilinear: false,
        newton: false,
        keep_angles: false,
        ..PolarConfig::all(mw, mh, 2)
    };
    let mut pipe = PolarPipeline::new(pcfg).map_err(|e| ReconEvalError::Polar(e.to_string()))?;
    let prod = pipe.process(&view, Method::Superpixel).map_err(|e| ReconEvalError::Polar(e.to_string()))?;
    let cam = model.rig().pol_left;
    let (w, h) = (cam.width as usize, cam.height as usize);
    if prod.width != w || prod.height != h {
        return Err(ReconEvalError::Other(format!("products {}x{} vs camera {w}x{h}", prod.width, prod.height)));
    }
    // Truth per angle pixel: harmonic mean of the 2×2 cell (exact at the centre for a plane).
    let mut truth_depth_mm = vec![f32::NAN; w * h];
    let mut truth_normals = vec![[0.0f32; 3]; w * h];
    for r in 0..h {
        for c in 0..w {
            if let Some(z) = crate::recon::truth_z_at(&dense, c, r) {
                let i = 3 * ((2 * r) * mw + 2 * c);
                truth_depth_mm[r * w + c] = z;
                truth_normals[r * w + c] = [dense.normals[i], dense.normals[i + 1], dense.normals[i + 2]];
            }
        }
    }
    // The TOF frame nearest in time, and the true relative pose (the rig moves on stairs).
    let t = model.pol_time_s(k);
    let j = (0..model.tof_frames())
        .min_by(|a, b| {
            let da = (model.tof_time_s(*a) - t).abs();
            let db = (model.tof_time_s(*b) - t).abs();
            da.total_cmp(&db)
        })
        .ok_or_else(|| ReconEvalError::Other("no TOF frame".into()))?;
    let tof = TofRenderer::new(&model);
    let mut depth = vec![0u16; tof.pixels()];
    let mut ir = vec![0u16; tof.pixels()];
    tof.render(j, &mut depth, &mut ir, None).map_err(|e| ReconEvalError::Synth(e.to_string()))?;
    let rig = model.rig();
    let builder = CloudBuilder::new(&rig.tof, &Transform::IDENTITY);
    let mut cloud = Cloud::new(rig.tof.width as usize, rig.tof.height as usize);
    let opts = CloudOptions { near_cut_mm: 150.0, far_cut_mm: 5000.0 };
    builder.build(&depth, &opts, None, &mut cloud).map_err(|e| ReconEvalError::Other(e.to_string()))?;
    let pol_from_tof = stats.world_from_cam.inverse().compose(&model.world_from_tof(j));
    let v_angle_deg =
        model.scene_truth().params.get("scene").and_then(|s| s.get("v_angle_deg")).and_then(|v| v.as_f64());
    let v_angle_deg = v_angle_deg.or_else(|| (scene == Scene::Vplate).then(|| [30.0, 60.0, 90.0][(seed % 3) as usize]));
    let truth = model.scene_truth();
    Ok(Frame {
        tof_depth_mm: depth,
        rig: rig.clone(),
        label: truth.label,
        stairs: truth.stairs.clone(),
        pol_from_world: stats.world_from_cam.inverse(),
        pol_from_world_at_tof: model.world_from_pol_at(model.tof_time_s(j)).inverse(),
        cam,
        dop: prod.dop.clone(),
        aop: prod.aop.clone(),
        mask: prod.mask.clone(),
        tof_points_mm: cloud.points,
        pol_from_tof,
        truth_depth_mm,
        truth_normals,
        stair_bbox: stats.stair_bbox_px.map(|b| [b[0] / 2.0, b[1] / 2.0, b[2] / 2.0, b[3] / 2.0]),
        v_angle_deg,
    })
}

pub fn pinhole(cam: &CameraModel) -> Pinhole {
    Pinhole { width: cam.width as usize, height: cam.height as usize, fx: cam.fx, fy: cam.fy, cx: cam.cx, cy: cam.cy }
}

pub fn rigid(t: &Transform) -> RigidTransform {
    RigidTransform { rotation: t.rotation, translation_mm: t.translation_mm }
}

/// A `width`×`height` ROI centred on (col, row), clamped into the image.
pub fn roi_around(cam: &CameraModel, col: f64, row: f64, width: usize, height: usize) -> Roi {
    let (iw, ih) = (cam.width as usize, cam.height as usize);
    let (width, height) = (width.min(iw), height.min(ih));
    let c0 = (col - width as f64 / 2.0).round().clamp(0.0, (iw - width) as f64) as usize;
    let r0 = (row - height as f64 / 2.0).round().clamp(0.0, (ih - height) as f64) as usize;
    Roi { col0: c0, row0: r0, width, height }
}

/// The ROI of a frame: centred on the stair bbox, else on the principal point.
pub fn frame_roi(f: &Frame, width: usize, height: usize) -> Roi {
    match f.stair_bbox {
        Some(b) => roi_around(&f.cam, 0.5 * (b[0] + b[2]), 0.5 * (b[1] + b[3]), width, height),
        None => roi_around(&f.cam, f.cam.cx, f.cam.cy, width, height),
    }
}

/// How the stereo stand-in is made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StereoStandIn {
    pub baseline_mm: f64,
    /// Disparity σ after aggregation, px.
    pub sigma_disp_px: f64,
    /// Matching window (px, odd): the true disparity and the noise are box-filtered over it.
    pub window_px: usize,
    /// Amplitude of the pixel-locking bias a·sin(2π·d), px.
    pub locking_px: f64,
    /// Pixels within this of a true depth jump (> 2 %) have no match.
    pub edge_fail_px: usize,
    /// Random circular holes per ROI and their radius range (px).
    pub holes: usize,
    pub hole_radius_px: [f64; 2],
}

impl Default for StereoStandIn {
    fn default() -> Self {
        StereoStandIn {
            baseline_mm: 50.0,
            sigma_disp_px: 0.25,
            window_px: 9,
            locking_px: 0.05,
            edge_fail_px: 4,
            holes: 6,
            hole_radius_px: [15.0, 45.0],
        }
    }
}

/// Deterministic Gaussian noise without a dependency (SplitMix64 + Box–Muller).
struct Gauss(u64);
impl Gauss {
    fn next_u(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        ((z >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let (u, v) = (self.next_u(), self.next_u());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

fn box_blur(src: &[f64], dst: &mut [f64], w: usize, h: usize, r: usize) {
    let mut tmp = vec![0.0; w * h];
    for y in 0..h {
        for x in 0..w {
            let (a, b) = (x.saturating_sub(r), (x + r + 1).min(w));
            tmp[y * w + x] = src[y * w + a..y * w + b].iter().sum::<f64>() / (b - a) as f64;
        }
    }
    for y in 0..h {
        for x in 0..w {
            let (a, b) = (y.saturating_sub(r), (y + r + 1).min(h));
            dst[y * w + x] = (a..b).map(|yy| tmp[yy * w + x]).sum::<f64>() / (b - a) as f64;
        }
    }
}

/// How far around the ROI the stereo stand-in reaches (px): at least the
/// reconstruction's `margin_px`, whose solve window is cut out of it.
pub const STANDIN_MARGIN_PX: usize = 48;

/// The stereo stand-in on `window` (the ROI grown by `STANDIN_MARGIN_PX`
/// inside the image), and its ROI cut.
#[derive(Debug, Clone)]
pub struct StandInDepth {
    pub window: Roi,
    pub depth_mm: Vec<f32>,
    pub valid: Vec<u8>,
    /// Depth and validity on the ROI grid.
    pub roi: (Vec<f32>, Vec<u8>),
}

impl StandInDepth {
    /// Depth and validity cut to `win` (inside `window`).
    pub fn cut(&self, win: &Roi) -> Result<(Vec<f32>, Vec<u8>), ReconEvalError> {
        let (mut d, mut v) = (vec![f32::NAN; win.len()], vec![0u8; win.len()]);
        win.cut_into(&self.window, &self.depth_mm, &mut d)?;
        win.cut_into(&self.window, &self.valid, &mut v)?;
        Ok((d, v))
    }
}

/// The stereo stand-in's depth and validity on the ROI and around it.
///
/// Made on the window grown by the matching window and the failure band
/// (clipped to the image), then cropped: the real matcher aggregates over
/// margins around its window, so its windows are not cut at the border and
/// its noise there has the stated σ and no slant bias. The ROI's own noise
/// and holes are drawn first, in ROI order, the noise of the ROI's own
/// margin from a second stream, and the rest of the window's (noise and
/// holes, those kept off the ROI) from a third: growing the window leaves
/// the ROI's inputs as they were.
pub fn stereo_standin(f: &Frame, roi: &Roi, s: &StereoStandIn, seed: u64) -> StandInDepth {
    let (iw, ih) = (f.cam.width as usize, f.cam.height as usize);
    let win = roi.grown(STANDIN_MARGIN_PX, iw, ih);
    let (rw, rh) = (roi.width, roi.height);
    let r = s.window_px / 2;
    let m = r + s.edge_fail_px + 1;
    // The grid: the window and its margin; inside it, the ROI's own margin.
    let (c0, r0) = (win.col0.saturating_sub(m), win.row0.saturating_sub(m));
    let (c1, r1) = ((win.col0 + win.width + m).min(iw), (win.row0 + win.height + m).min(ih));
    let (oc0, or0) = (roi.col0.saturating_sub(m), roi.row0.saturating_sub(m));
    let (oc1, or1) = ((roi.col0 + rw + m).min(iw), (roi.row0 + rh + m).min(ih));
    let (w, h) = (c1 - c0, r1 - r0);
    let (ox, oy) = (roi.col0 - c0, roi.row0 - r0);
    let (wx, wy) = (win.col0 - c0, win.row0 - r0);
    let fb = f.cam.fx * s.baseline_mm;
    let mut d = vec![0.0f64; w * h];
    let mut ok = vec![1u8; w * h];
    for y in 0..h {
        for x in 0..w {
            let z = f.truth_depth_mm[(r0 + y) * iw + c0 + x];
            if z.is_finite() && z > 0.0 {
                d[y * w + x] = fb / f64::from(z);
            } else {
                ok[y * w + x] = 0;
            }
        }
    }
    // Fill truth gaps (2×2 cells on edges) from the left neighbour so the blur sees no zeros.
    for y in 0..h {
        for x in 1..w {
            if ok[y * w + x] == 0 {
                d[y * w + x] = d[y * w + x - 1];
            }
        }
    }
    let mut db = vec![0.0; w * h];
    box_blur(&d, &mut db, w, h, r);
    let mut g = Gauss(seed ^ 0x5EED_57E2);
    let mut g_margin = Gauss(seed ^ 0x3A26_17B5);
    let mut g_ring = Gauss(seed ^ 0x71C9_0D4B);
    // White noise blurred over the window has σ/(2r+1): scale it back to sigma_disp_px.
    let scale = s.sigma_disp_px * (2 * r + 1) as f64;
    let mut white = vec![0.0; w * h];
    for y in 0..rh {
        for x in 0..rw {
            white[(oy + y) * w + ox + x] = g.normal() * scale;
        }
    }
    let in_roi = |x: usize, y: usize| (oy..oy + rh).contains(&y) && (ox..ox + rw).contains(&x);
    for y in (or0 - r0)..(or1 - r0) {
        for x in (oc0 - c0)..(oc1 - c0) {
            if !in_roi(x, y) {
                white[y * w + x] = g_margin.normal() * scale;
            }
        }
    }
    for y in 0..h {
        for x in 0..w {
            let in_own = (or0 - r0..or1 - r0).contains(&y) && (oc0 - c0..oc1 - c0).contains(&x);
            if !in_own {
                white[y * w + x] = g_ring.normal() * scale;
            }
        }
    }
    let mut nb = vec![0.0; w * h];
    box_blur(&white, &mut nb, w, h, r);
    let mut fail = vec![0u8; w * h];
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let z0 = fb / d[i];
            let jump = |j: usize| (fb / d[j] - z0).abs() > 0.02 * z0;
            if ok[i] == 0 || (x + 1 < w && jump(i + 1)) || (y + 1 < h && jump(i + w)) {
                fail[i] = 1;
            }
        }
    }
    let e = s.edge_fail_px;
    let (ww, wh) = (win.width, win.height);
    let mut valid = vec![1u8; ww * wh];
    for y in 0..h {
        for x in 0..w {
            if fail[y * w + x] != 0 {
                // The band around a failure, within the window.
                for yy in y.saturating_sub(e).max(wy)..(y + e + 1).min(wy + wh) {
                    for xx in x.saturating_sub(e).max(wx)..(x + e + 1).min(wx + ww) {
                        valid[(yy - wy) * ww + xx - wx] = 0;
                    }
                }
            }
        }
    }
    // Holes, centred in ROI coordinates; window pixel (x, y) is ROI (x − dx, y − dy).
    let (dx0, dy0) = ((roi.col0 - win.col0) as f64, (roi.row0 - win.row0) as f64);
    let hole = |valid: &mut [u8], cx: f64, cy: f64, rad: f64, off_roi: bool| {
        for y in 0..wh {
            for x in 0..ww {
                let (px, py) = (x as f64 - dx0, y as f64 - dy0);
                let inside = px >= 0.0 && py >= 0.0 && px < rw as f64 && py < rh as f64;
                let (ddx, ddy) = (px - cx, py - cy);
                if ddx * ddx + ddy * ddy <= rad * rad && !(off_roi && inside) {
                    valid[y * ww + x] = 0;
                }
            }
        }
    };
    for _ in 0..s.holes {
        let (cx, cy) = (g.next_u() * rw as f64, g.next_u() * rh as f64);
        let rad = s.hole_radius_px[0] + g.next_u() * (s.hole_radius_px[1] - s.hole_radius_px[0]);
        hole(&mut valid, cx, cy, rad, false);
    }
    // The rest of the window as holey as the ROI (per area).
    let ring = (s.holes as f64 * (win.len() - roi.len()) as f64 / roi.len() as f64).round() as usize;
    for _ in 0..ring {
        let (cx, cy) = (g_ring.next_u() * ww as f64 - dx0, g_ring.next_u() * wh as f64 - dy0);
        let rad = s.hole_radius_px[0] + g_ring.next_u() * (s.hole_radius_px[1] - s.hole_radius_px[0]);
        hole(&mut valid, cx, cy, rad, true);
    }
    let depth: Vec<f32> = (0..ww * wh)
        .map(|i| {
            if valid[i] == 0 {
                return f32::NAN;
            }
            let j = (wy + i / ww) * w + wx + i % ww;
            let dd = db[j] + nb[j] + s.locking_px * (std::f64::consts::TAU * db[j]).sin();
            (fb / dd) as f32
        })
        .collect();
    let mut out = StandInDepth { window: win, depth_mm: depth, valid, roi: (Vec::new(), Vec::new()) };
    // The ROI lies inside its own grown window by construction.
    if let Ok(c) = out.cut(roi) {
        out.roi = c;
    }
    out
}

/// Error statistics over a pixel set.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct ErrStats {
    pub pixels: usize,
    /// Pixels of the set without an estimate (counted as failures, not skipped).
    pub missing: usize,
    pub mean_abs_mm: f64,
    pub max_abs_mm: f64,
    pub rmse_mm: f64,
    pub p99_abs_mm: f64,
}

/// |est − truth| over the ROI pixels where `select` holds and the truth exists.
pub fn err_stats(est: &[f32], f: &Frame, roi: &Roi, select: impl Fn(usize, [f32; 3]) -> bool) -> ErrStats {
    let iw = f.cam.width as usize;
    let mut errs = Vec::new();
    let mut missing = 0;
    for y in 0..roi.height {
        for x in 0..roi.width {
            let gi = (roi.row0 + y) * iw + roi.col0 + x;
            let zt = f.truth_depth_mm[gi];
            if !zt.is_finite() || !select(gi, f.truth_normals[gi]) {
                continue;
            }
            let ze = est[y * roi.width + x];
            if ze.is_finite() {
                errs.push(f64::from((ze - zt).abs()));
            } else {
                missing += 1;
            }
        }
    }
    if errs.is_empty() {
        return ErrStats { missing, ..ErrStats::default() };
    }
    let n = errs.len() as f64;
    let mean = errs.iter().sum::<f64>() / n;
    let rmse = (errs.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
    let max = errs.iter().copied().fold(0.0, f64::max);
    errs.sort_by(f64::total_cmp);
    let p99 = errs[((errs.len() - 1) as f64 * 0.99) as usize];
    ErrStats { pixels: errs.len(), missing, mean_abs_mm: mean, max_abs_mm: max, rmse_mm: rmse, p99_abs_mm: p99 }
}

/// Which references a run gets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Inputs {
    pub stereo: bool,
    pub tof: bool,
}

/// One reconstruction of a frame.
pub fn run(
    f: &Frame,
    roi: Roi,
    params: ReconParams,
    inputs: Inputs,
    stereo: &StandInDepth,
) -> Result<(ReconOutput, Vec<f32>, Status), ReconEvalError> {
    let (rec, out, status) = reconstruct(f, roi, params, inputs, stereo)?;
    let mut tof = vec![f32::NAN; roi.len()];
    rec.crop_into(&rec.prior().depth_mm, &mut tof)?;
    Ok((out, tof, status))
}

/// `run`, keeping the reconstructor (its candidates, chosen normals and prior).
pub fn reconstruct(
    f: &Frame,
    roi: Roi,
    params: ReconParams,
    inputs: Inputs,
    stereo: &StandInDepth,
) -> Result<(Reconstructor, ReconOutput, Status), ReconEvalError> {
    let mut rec = Reconstructor::new(pinhole(&f.cam), roi, rigid(&f.pol_from_tof), params)?;
    let mut out = ReconOutput::new(&roi);
    let (sd, sv) = stereo.cut(&rec.window())?;
    let input = ReconInput {
        pol: stairsense_recon::surface::PolInput { dop: &f.dop, aop: &f.aop, mask: &f.mask },
        tof_points_mm: inputs.tof.then_some(&f.tof_points_mm[..]),
        stereo: inputs.stereo.then_some(StereoInput { depth_mm: &sd, valid: &sv, normals: None }),
        right_camera: inputs.stereo,
        // `pol_from_tof` is the true pose at the two frames' times: no motion left.
        tof_age_ms: 0.0,
    };
    let status = rec.reconstruct_into(&input, &mut out)?;
    Ok((rec, out, status))
}

/// Step geometry of one frame, the depth stage's against the same flight
/// refined on the reconstruction, each against the truth seen from its own
/// frame's pose (the TOF frame's and the polarization frame's).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StepComparison {
    pub depth_only: Vec<crate::depth_eval::StepError>,
    pub refined: Vec<crate::depth_eval::StepError>,
    /// The depth stage's flight moved into the polarization frame, before refinement.
    pub moved: Vec<crate::depth_eval::StepError>,
    pub stats: crate::depth::refine::RefineStats,
    /// The depth stage found a flight.
    pub model: bool,
    /// Angles (degrees) from the true up at the polarization frame's time of
    /// the depth stage's up, before and after moving its flight into that frame.
    pub up_error_deg: [f64; 2],
    /// Wall time of the refinement (one thread, scratch preallocated).
    pub refine_us: u64,
}

/// Runs the depth stage on the frame's TOF image (one frame: no stability
/// filter), refines its flight on `out`, and matches both to the truth.
pub fn compare_steps(f: &Frame, roi: &Roi, out: &ReconOutput) -> Result<StepComparison, ReconEvalError> {
    use crate::depth::refine::{RefineOptions, StepRefiner, Surface};
    use crate::depth::{DepthAnalyzer, DepthOptions, StairModel};
    let mut analyzer = DepthAnalyzer::new(&f.rig.tof, &f.rig.pol_from_tof, DepthOptions::default());
    let r = analyzer.analyse(&f.tof_depth_mm).map_err(|e| ReconEvalError::Other(e.to_string()))?;
    let (Some(m), Some(stairs)) = (&r.model, &f.stairs) else {
        return Ok(StepComparison {
            depth_only: vec![],
            moved: vec![],
            refined: vec![],
            stats: Default::default(),
            model: r.model.is_some(),
            up_error_deg: [f64::NAN; 2],
            refine_us: 0,
        });
    };
    let surf = Surface { depth_mm: &out.depth_mm, cam: pinhole(&f.cam), roi: *roi };
    // The flight moved into this polarization frame by the same true
    // relative pose the reconstruction's prior used (the rig walks between
    // the TOF frame and this one).
    let pol_k_from_pol_j = f.pol_from_tof.compose(&f.rig.pol_from_tof.inverse());
    let conv = |v: [f64; 3]| [v[0] as f32, v[1] as f32, v[2] as f32];
    let wide = |v: [f32; 3]| [f64::from(v[0]), f64::from(v[1]), f64::from(v[2])];
    let mut moved = StairModel::empty();
    let up_k = crate::depth::refine::model_moved(
        m,
        r.up,
        |p| conv(pol_k_from_pol_j.apply(wide(p))),
        |v| conv(pol_k_from_pol_j.rotate(wide(v))),
        &mut moved,
    );
    let mut refined = StairModel::empty();
    let mut refiner = StepRefiner::with_capacity(out.depth_mm.len());
    let t0 = std::time::Instant::now();
    let stats = refiner.refine(&moved, up_k, &surf, &RefineOptions::default(), &mut refined);
    let refine_us = t0.elapsed().as_micros() as u64;
    let (depth_only, _) = crate::depth_eval::steps_against_truth(m, stairs, f.label, &f.pol_from_world_at_tof);
    let (moved_only, _) = crate::depth_eval::steps_against_truth(&moved, stairs, f.label, &f.pol_from_world);
    let (refined, _) = crate::depth_eval::steps_against_truth(&refined, stairs, f.label, &f.pol_from_world);
    let t = f.pol_from_world.rotate([0.0, 0.0, 1.0]);
    let ang = |u: [f32; 3]| {
        let c = (f64::from(u[0]) * t[0] + f64::from(u[1]) * t[1] + f64::from(u[2]) * t[2]).clamp(-1.0, 1.0);
        c.acos().to_degrees()
    };
    let up_error_deg = [ang(r.up), ang(up_k)];
    Ok(StepComparison { depth_only, moved: moved_only, refined, stats, model: true, up_error_deg, refine_us })
}
