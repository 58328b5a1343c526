//! The whole chain for one ROI: normal candidates → disambiguation against
//! stereo (eq. 19) and TOF (eq. 20) → perspective log-depth gradients →
//! integration with the fused depth prior → metric depth (z, mm).
//!
//! Everything is allocated in `Reconstructor::new`; `reconstruct_into`
//! never allocates (rayon's join inside the DCT uses stack jobs). Missing
//! inputs degrade the result with a reason instead of failing.

use crate::disambig::{normals_from_depth_into, DisambigParams, DisambigStats, Disambiguated, Disambiguator, RefField};
use crate::geom::{Pinhole, RigidTransform, Roi};
use crate::integrate::dct::DctPoisson;
use crate::integrate::fc::FrankotChellappa;
use crate::integrate::screened::{ScreenedParams, ScreenedPoisson, SolveStats};
use crate::integrate::{log_gradients_from_normals, GradientField};
use crate::normals::{NormalCandidates, NormalEstimator, NormalParams};
use crate::prior::{DepthPrior, PriorBuilder, PriorParams, PriorStats};
use crate::{check_len, ReconError};
use rayon::prelude::*;

/// The integrator (the screened one is the pipeline's; the others are ablations).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Solver {
    /// Weighted, cut at prior discontinuities, screened by the prior.
    Screened,
    /// Unweighted DCT Neumann Poisson; the prior only sets the scale.
    Dct,
    /// Periodic FFT baseline; the prior only sets the scale.
    FrankotChellappa,
}

/// How the azimuth is chosen (ablations).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Disambiguation {
    /// Eq. 19 against stereo, eq. 20 against TOF in the stereo holes.
    Full,
    /// Against stereo only (TOF ignored for the choice).
    StereoOnly,
    /// None: always the φ candidate (the paper's "no correction").
    None,
}

/// Settings of the chain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReconParams {
    pub normals: NormalParams,
    pub prior: PriorParams,
    pub disambig: DisambigParams,
    pub screened: ScreenedParams,
    pub solver: Solver,
    pub disambiguation: Disambiguation,
    /// σ of a polarization log-depth gradient (per px): sets how much the
    /// prior weighs against the gradients.
    pub grad_sigma: f32,
    /// Zenith (deg) from which `grad_sigma` holds for a polarization normal;
    /// nearer frontal its σ grows with the diffuse model's sensitivity of the
    /// gradient to DoP noise (`gradnoise`). 0 = one σ for every zenith.
    pub grad_zenith_ref_deg: f32,
    /// σ of the TOF prior: σ_z = hypot(tof_sigma_floor_mm, tof_sigma_rel·z). The
    /// floor is the part that does not shrink with distance (multipath at
    /// concave corners, flying pixels, the rig's residual): without it a
    /// near scene trusts a biased TOF, with a purely relative σ a far one
    /// under-trusts it.
    pub tof_sigma_rel: f32,
    pub tof_sigma_floor_mm: f32,
    /// The wearer's speed bound (mm/s): a TOF frame `tof_age_ms` older than
    /// the polarization frame adds speed × age to its σ (the rig moved and
    /// nothing compensates it).
    pub tof_motion_mm_per_s: f32,
    /// Factor on the TOF prior weight inside stereo holes when stereo exists.
    pub tof_hole_scale: f32,
    /// Stereo depth σ from a disparity σ (px) and the baseline: σ_z/z = z·σ_d/(fx·B).
    pub stereo_sigma_disp_px: f32,
    pub stereo_baseline_mm: f32,
    /// Stencil radius (px) of the stereo normals when the matcher gives only depth.
    pub stereo_normal_radius: usize,
    /// Below this fraction of ROI pixels with usable polarization: prior only.
    pub min_pol_fraction: f32,
    /// Cut the gradient field at depth jumps of the prior (dilated by this, px; 0 = no cut).
    pub cut_dilate_px: usize,
    /// The solve runs on the ROI grown by this on every side, then to
    /// FFT-friendly sizes (inside the image), and the ROI is cut out of it:
    /// a pixel on a window's border has gradients on one side only and leans
    /// on the prior more (on the 90° tuning plates the border ring's max
    /// error was 1.4× that 20–30 px inside). 0 = the ROI alone.
    pub margin_px: usize,
}

impl Default for ReconParams {
    fn default() -> Self {
        ReconParams {
            normals: NormalParams::default(),
            prior: PriorParams::default(),
            disambig: DisambigParams::default(),
            screened: ScreenedParams::default(),
            solver: Solver::Screened,
            disambiguation: Disambiguation::Full,
            grad_sigma: 1.7e-4,
            grad_zenith_ref_deg: 45.0,
            tof_sigma_rel: 0.0025,
            tof_sigma_floor_mm: 10.0,
            tof_motion_mm_per_s: 1000.0,
            tof_hole_scale: 0.01,
            stereo_sigma_disp_px: 0.3,
            stereo_baseline_mm: 50.0,
            stereo_normal_radius: 4,
            min_pol_fraction: 0.05,
            cut_dilate_px: 2,
            margin_px: 16,
        }
    }
}

/// Why a result is degraded (it is still the best available surface).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Degraded {
    /// No right camera: TOF alone disambiguates and anchors.
    NoRightCamera,
    /// Stereo absent or without valid pixels: TOF only.
    NoStereo,
    /// Polarization unusable almost everywhere (low DoP, dark, specular): the prior itself.
    LowDop,
    /// No TOF points in the ROI: stereo alone.
    NoTof,
    /// Neither stereo nor TOF: no scale and no azimuth; no output.
    NoReference,
}

impl Degraded {
    pub fn reason(self) -> &'static str {
        match self {
            Degraded::NoRightCamera => "no right camera: TOF only",
            Degraded::NoStereo => "no valid stereo: TOF only",
            Degraded::LowDop => "DoP too low: prior only",
            Degraded::NoTof => "no TOF in the ROI: stereo only",
            Degraded::NoReference => "no stereo and no TOF: no surface",
        }
    }
}

/// Ok, or degraded with the first reason that applies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    Ok,
    Degraded(Degraded),
}

/// The polarization planes of the whole angle image (`cam.width × cam.height`).
#[derive(Debug, Clone, Copy)]
pub struct PolInput<'a> {
    pub dop: &'a [f32],
    pub aop: &'a [f32],
    /// ≠ 0 = invalid pixel.
    pub mask: &'a [u8],
}

/// The stereo matcher's output on the ROI grid.
#[derive(Debug, Clone, Copy)]
pub struct StereoInput<'a> {
    pub depth_mm: &'a [f32],
    pub valid: &'a [u8],
    /// The matcher's own normals, if it has them; else taken from `depth_mm`.
    pub normals: Option<RefField<'a>>,
}

/// One frame's inputs.
#[derive(Debug, Clone, Copy)]
pub struct ReconInput<'a> {
    pub pol: PolInput<'a>,
    /// TOF points in the TOF frame (mm, non-finite = none), any count.
    pub tof_points_mm: Option<&'a [[f32; 3]]>,
    pub stereo: Option<StereoInput<'a>>,
    /// Whether the rig has a right camera at all (decides the degraded reason).
    pub right_camera: bool,
    /// How much older the TOF frame is than the polarization frame, ms (0 when
    /// `pol_from_tof` already compensates the motion between them).
    pub tof_age_ms: f32,
}

/// Wall time per stage of one `reconstruct_into` call (µs; 0 = stage skipped).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StageTimes {
    /// Normal candidates from DoP/AoP (pooling, zenith LUT).
    pub normals_us: u32,
    /// TOF prior (splat, hole fill, plane fits, upsampling).
    pub prior_us: u32,
    /// Stereo holes (Canny) and stereo normals.
    pub stereo_us: u32,
    /// Eq. 19/20 disambiguation (with the TOF leak check).
    pub disambig_us: u32,
    /// Fused ln z prior and its weights.
    pub fuse_us: u32,
    /// Log-depth gradients, cuts and edge weights.
    pub gradients_us: u32,
    /// Integration (screened Poisson or ablation solver).
    pub solve_us: u32,
    /// The whole call.
    pub total_us: u32,
}

impl StageTimes {
    /// Stage names, in the order of `as_array`.
    pub const NAMES: [&'static str; 8] =
        ["normals", "prior", "stereo", "disambig", "fuse", "gradients", "solve", "total"];

    pub fn as_array(&self) -> [u32; 8] {
        [
            self.normals_us,
            self.prior_us,
            self.stereo_us,
            self.disambig_us,
            self.fuse_us,
            self.gradients_us,
            self.solve_us,
            self.total_us,
        ]
    }

    /// Per-stage medians of a run of frames (for the benchmarks' breakdowns), as "name µs" pairs.
    pub fn median_line(frames: &[StageTimes]) -> String {
        Self::rank_line(frames, |n| n / 2)
    }

    /// Per-stage minima (the least disturbed frame of each stage: on a shared
    /// machine the figure that changes least between runs).
    pub fn min_line(frames: &[StageTimes]) -> String {
        Self::rank_line(frames, |_| 0)
    }

    fn rank_line(frames: &[StageTimes], rank: impl Fn(usize) -> usize) -> String {
        let mut col: Vec<u32> = Vec::with_capacity(frames.len());
        let mut parts = Vec::with_capacity(8);
        for (k, name) in Self::NAMES.iter().enumerate() {
            col.clear();
            col.extend(frames.iter().map(|t| t.as_array()[k]));
            col.sort_unstable();
            let v = col.get(rank(col.len())).copied().unwrap_or(0);
            parts.push(format!("{name} {v}"));
        }
        format!("{} us", parts.join(" "))
    }
}

/// Microseconds since `t0`, saturating.
fn us_since(t0: std::time::Instant) -> u32 {
    u32::try_from(t0.elapsed().as_micros()).unwrap_or(u32::MAX)
}

/// Per-frame figures.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ReconStats {
    pub times: StageTimes,
    pub prior: PriorStats,
    pub disambig: DisambigStats,
    pub solve: SolveStats,
    pub pol_fraction: f32,
    pub grazing: usize,
}

/// The result on the ROI grid.
#[derive(Debug, Clone)]
pub struct ReconOutput {
    pub width: usize,
    pub height: usize,
    /// z in the polarization camera frame, mm; NaN where `valid` = 0.
    pub depth_mm: Vec<f32>,
    pub valid: Vec<u8>,
    pub status: Status,
    pub stats: ReconStats,
}

impl ReconOutput {
    pub fn new(roi: &Roi) -> Self {
        let n = roi.len();
        ReconOutput {
            width: roi.width,
            height: roi.height,
            depth_mm: vec![f32::NAN; n],
            valid: vec![0; n],
            status: Status::Degraded(Degraded::NoReference),
            stats: ReconStats::default(),
        }
    }
}

/// The preallocated chain for one camera and ROI size.
#[derive(Debug)]
pub struct Reconstructor {
    cam: Pinhole,
    /// The window reported (`ReconOutput`'s grid).
    roi: Roi,
    /// The window solved: `roi` grown by `margin_px`, the grid of every
    /// buffer here and of the stereo input.
    win: Roi,
    params: ReconParams,
    normals: NormalEstimator,
    cands: NormalCandidates,
    prior_builder: PriorBuilder,
    prior: DepthPrior,
    dis: Disambiguator,
    chosen: Disambiguated,
    stereo_n: Vec<[f32; 3]>,
    stereo_nv: Vec<u8>,
    weight: Vec<f32>,
    cut: Vec<u8>,
    cut_tmp: Vec<u8>,
    cut_tmp2: Vec<u8>,
    grads: GradientField,
    lp: Vec<f32>,
    lambda: Vec<f32>,
    x: Vec<f32>,
    /// Per row band: (Σ num, Σ den) of the fused prior (summed in band order).
    band_sums: Vec<[f64; 2]>,
    screened: ScreenedPoisson,
    fc: Option<FrankotChellappa>,
    dct_only: Option<DctPoisson>,
    /// Per-zenith gain of a polarization gradient's weight against the prior,
    /// applied as a 1/gain heavier prior (None: one σ).
    zen_gain: Option<crate::gradnoise::ZenithGain>,
}

impl Reconstructor {
    /// `cam`: the polarization angle image; `roi`: the window reported (the
    /// one solved is `window()`).
    pub fn new(cam: Pinhole, roi: Roi, pol_from_tof: RigidTransform, params: ReconParams) -> Result<Self, ReconError> {
        cam.validate()?;
        roi.check_in(&cam)?;
        let win = solve_window(&roi, params.margin_px, &cam);
        for (name, v) in [
            ("grad_sigma", params.grad_sigma),
            ("tof_sigma_rel", params.tof_sigma_rel),
            ("tof_sigma_floor_mm", params.tof_sigma_floor_mm),
            ("stereo_sigma_disp_px", params.stereo_sigma_disp_px),
            ("stereo_baseline_mm", params.stereo_baseline_mm),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ReconError::Parameter { name, value: f64::from(v) });
            }
        }
        let v = params.tof_motion_mm_per_s;
        if !(v.is_finite() && v >= 0.0) {
            return Err(ReconError::Parameter { name: "tof_motion_mm_per_s", value: f64::from(v) });
        }
        let zr = params.grad_zenith_ref_deg;
        if !(zr.is_finite() && (0.0..90.0).contains(&zr)) {
            return Err(ReconError::Parameter { name: "grad_zenith_ref_deg", value: f64::from(zr) });
        }
        let normals = NormalEstimator::new(cam, win, params.normals)?;
        let zen_gain = (zr > 0.0).then(|| {
            crate::gradnoise::ZenithGain::new(f64::from(params.normals.refractive_index), f64::from(zr).to_radians())
        });
        let (w, h) = (win.width, win.height);
        let n = w * h;
        Ok(Reconstructor {
            cam,
            roi,
            win,
            params,
            normals,
            cands: NormalCandidates::new(w, h),
            prior_builder: PriorBuilder::new(cam, win, pol_from_tof, params.prior)?,
            prior: DepthPrior::new(w, h),
            dis: Disambiguator::new(w, h, params.disambig)?,
            chosen: Disambiguated::new(w, h),
            stereo_n: vec![[0.0, 0.0, -1.0]; n],
            stereo_nv: vec![0; n],
            weight: vec![0.0; n],
            cut: vec![0; n],
            cut_tmp: vec![0; n],
            cut_tmp2: vec![0; n],
            grads: GradientField::new(w, h),
            lp: vec![0.0; n],
            lambda: vec![0.0; n],
            x: vec![0.0; n],
            band_sums: vec![[0.0; 2]; h.div_ceil(crate::normals::ROW_BAND)],
            screened: ScreenedPoisson::new(w, h, params.screened)?,
            fc: (params.solver == Solver::FrankotChellappa).then(|| FrankotChellappa::new(w, h)).transpose()?,
            dct_only: (params.solver == Solver::Dct).then(|| DctPoisson::new(w, h)).transpose()?,
            zen_gain,
        })
    }

    /// The window reported.
    pub fn roi(&self) -> Roi {
        self.roi
    }

    /// The window solved, which the stereo input covers (the ROI inside it).
    pub fn window(&self) -> Roi {
        self.win
    }

    /// The window solved for a ROI moved to start at `col0`, `row0`.
    pub fn window_at(&self, col0: usize, row0: usize) -> Roi {
        solve_window(&Roi { col0, row0, ..self.roi }, self.params.margin_px, &self.cam)
    }

    /// Moves the window, its size unchanged, to start at `col0`, `row0`
    /// (to follow the detector's stairs). Allocates nothing; the viewing
    /// rays are recomputed when it moves.
    pub fn move_to(&mut self, col0: usize, row0: usize) -> Result<(), ReconError> {
        let roi = Roi { col0, row0, ..self.roi };
        roi.check_in(&self.cam)?;
        let win = self.window_at(col0, row0);
        self.normals.move_to(win);
        self.prior_builder.move_to(win);
        (self.roi, self.win) = (roi, win);
        Ok(())
    }

    /// `src` (on `window()`'s grid) cut to the ROI, into `dst`.
    pub fn crop_into<T: Copy>(&self, src: &[T], dst: &mut [T]) -> Result<(), ReconError> {
        self.roi.cut_into(&self.win, src, dst)
    }

    /// The last frame's candidates, prior and choices on `window()`'s grid
    /// (for evaluation and display).
    pub fn candidates(&self) -> &NormalCandidates {
        &self.cands
    }
    pub fn prior(&self) -> &DepthPrior {
        &self.prior
    }
    pub fn chosen(&self) -> &Disambiguated {
        &self.chosen
    }

    /// One frame: `input.stereo` on `window()`'s grid, `out` on the ROI's.
    /// Errors only for wrongly sized inputs; missing data degrades `out.status`.
    pub fn reconstruct_into(&mut self, input: &ReconInput<'_>, out: &mut ReconOutput) -> Result<Status, ReconError> {
        let (w, h) = (self.win.width, self.win.height);
        let n = w * h;
        check_len("out.depth_mm", self.roi.len(), out.depth_mm.len())?;
        check_len("out.valid", self.roi.len(), out.valid.len())?;
        if let Some(s) = input.stereo {
            check_len("stereo.depth_mm", n, s.depth_mm.len())?;
            check_len("stereo.valid", n, s.valid.len())?;
        }
        out.width = self.roi.width;
        out.height = self.roi.height;
        out.stats = ReconStats::default();
        let t_start = std::time::Instant::now();
        // The three inputs are independent: normals, TOF prior and stereo
        // reference run side by side (each is parallel itself; together the
        // serial parts of one, such as the z-buffer and Canny's hysteresis,
        // overlap the others' work). Each stage's time is its own wall time.
        let Reconstructor { cam, win, params, normals, cands, prior_builder, prior, dis, stereo_n, stereo_nv, .. } =
            self;
        let (normals_res, (prior_res, stereo_res)) = rayon::join(
            || {
                let t = std::time::Instant::now();
                normals.estimate_into(input.pol.dop, input.pol.aop, input.pol.mask, cands).map(|()| us_since(t))
            },
            || {
                rayon::join(
                    || -> Result<(Option<PriorStats>, u32), ReconError> {
                        let t = std::time::Instant::now();
                        let st = match input.tof_points_mm {
                            Some(pts) => Some(prior_builder.build_into(pts, prior)?),
                            None => None,
                        };
                        Ok((st, us_since(t)))
                    },
                    || -> Result<(bool, u32), ReconError> {
                        let t = std::time::Instant::now();
                        let Some(s) = input.stereo else { return Ok((false, us_since(t))) };
                        let ok = s.valid.iter().zip(s.depth_mm).any(|(v, z)| *v != 0 && z.is_finite() && *z > 0.0);
                        if ok {
                            dis.stereo_holes_into(s.depth_mm, s.valid)?;
                            match s.normals {
                                Some(f) => {
                                    check_len("stereo.normals", n, f.normals.len())?;
                                    check_len("stereo.normals_valid", n, f.valid.len())?;
                                    stereo_n.copy_from_slice(f.normals);
                                    stereo_nv.copy_from_slice(f.valid);
                                }
                                None => normals_from_depth_into(
                                    cam,
                                    win,
                                    s.depth_mm,
                                    s.valid,
                                    params.stereo_normal_radius,
                                    params.prior.jump_rel,
                                    stereo_n,
                                    stereo_nv,
                                )?,
                            }
                        }
                        Ok((ok, us_since(t)))
                    },
                )
            },
        );
        out.stats.times.normals_us = normals_res?;
        let (prior_stats, prior_us) = prior_res?;
        let (stereo_ok, stereo_us) = stereo_res?;
        out.stats.times.stereo_us = stereo_us;
        let t = std::time::Instant::now();
        let mut tof_ok = false;
        if let Some(st) = prior_stats {
            out.stats.prior = st;
            tof_ok = st.cells_measured > 0;
        }
        if !tof_ok {
            self.prior.valid.fill(0);
            self.prior.edge.fill(0);
            self.prior.weight.fill(0.0);
            self.prior.depth_mm.fill(f32::NAN);
        }
        out.stats.times.prior_us = prior_us.saturating_add(us_since(t));
        let t = std::time::Instant::now();
        let status = if !stereo_ok && !tof_ok {
            Status::Degraded(Degraded::NoReference)
        } else if !input.right_camera {
            Status::Degraded(Degraded::NoRightCamera)
        } else if !stereo_ok {
            Status::Degraded(Degraded::NoStereo)
        } else if !tof_ok {
            Status::Degraded(Degraded::NoTof)
        } else {
            Status::Ok
        };
        if status == Status::Degraded(Degraded::NoReference) {
            out.depth_mm.fill(f32::NAN);
            out.valid.fill(0);
            out.status = status;
            out.stats.times.total_us = us_since(t_start);
            return Ok(status);
        }

        // Disambiguation.
        // TOF sees past the plates' edges from its own viewpoint (91 mm away): in
        // the stereo holes, TOF depths outside the stereo's depth range (± a jump)
        // are such leaks and are dropped from the prior, the cuts and eq. 20.
        if let (true, true, Some(s)) = (stereo_ok, tof_ok, input.stereo) {
            // Min and max do not depend on the order: the same in parallel.
            let (lo, hi) = s
                .valid
                .par_iter()
                .zip(s.depth_mm.par_iter())
                .filter(|(v, z)| **v != 0 && z.is_finite() && **z > 0.0)
                .map(|(_, z)| (*z, *z))
                .reduce(|| (f32::INFINITY, 0.0f32), |a, b| (a.0.min(b.0), a.1.max(b.1)));
            let pj = self.params.prior;
            let (lo, hi) = (lo - pj.jump_mm(lo), hi + pj.jump_mm(hi));
            let pr = &mut self.prior;
            pr.valid.par_iter_mut().zip(pr.edge.par_iter_mut()).zip(pr.depth_mm.par_iter()).for_each(|((v, e), z)| {
                if *v != 0 && !(*z >= lo && *z <= hi) {
                    *v = 0;
                    *e = 0;
                }
            });
        }
        let stereo_ref = stereo_ok.then_some(RefField { normals: &self.stereo_n, valid: &self.stereo_nv });
        let tof_ref = tof_ok.then_some(RefField { normals: &self.prior.normals, valid: &self.prior.valid });
        match self.params.disambiguation {
            Disambiguation::Full => {
                let holes = stereo_ok.then(|| self.dis.holes());
                // The hole mask is borrowed from the disambiguator itself: copy it out first.
                let holes_copy: Option<&[u8]> = match holes {
                    Some(hm) => {
                        self.cut_tmp.copy_from_slice(hm);
                        Some(&self.cut_tmp)
                    }
                    None => None,
                };
                // The rims' stereo depth places creases running through the holes.
                let sigma_per_mm =
                    self.params.stereo_sigma_disp_px / (self.cam.fx as f32 * self.params.stereo_baseline_mm);
                let rims = input.stereo.filter(|_| stereo_ok).map(|s| crate::crease::RimDepth {
                    depth_mm: s.depth_mm,
                    sigma_per_mm,
                    cam: self.cam,
                    roi: self.win,
                });
                out.stats.disambig =
                    self.dis.resolve_into(&self.cands, stereo_ref, holes_copy, tof_ref, rims, &mut self.chosen)?;
            }
            Disambiguation::StereoOnly => {
                let r = if stereo_ok { stereo_ref } else { tof_ref };
                out.stats.disambig = self.dis.resolve_into(&self.cands, r, None, None, None, &mut self.chosen)?;
            }
            Disambiguation::None => {
                let r = if stereo_ok { stereo_ref } else { tof_ref };
                out.stats.disambig = self.dis.resolve_into(&self.cands, r, None, None, None, &mut self.chosen)?;
                for i in 0..n {
                    if self.cands.weight[i] > 0.0 {
                        self.chosen.normals[i] = self.cands.cand[i][0];
                    }
                }
            }
        }
        let pol_px = self.cands.weight.par_iter().filter(|w| **w > 0.0).count();
        out.stats.pol_fraction = pol_px as f32 / n as f32;
        let low_dop = out.stats.pol_fraction < self.params.min_pol_fraction;
        out.stats.times.disambig_us = us_since(t);
        let t = std::time::Instant::now();

        // Fused prior in ln z, with its weights relative to the gradients.
        let g2 = self.params.grad_sigma * self.params.grad_sigma;
        let chunk = w * crate::normals::ROW_BAND;
        let (params, fx) = (self.params, self.cam.fx as f32);
        let motion_mm = params.tof_motion_mm_per_s * input.tof_age_ms.abs().min(1e4) * 1e-3;
        let prior = &self.prior;
        let stereo = input.stereo.filter(|_| stereo_ok);
        // The weights as one division per source and pixel:
        // TOF g²/((floor/z)² + rel² + (motion/z)²) = g²z²/(floor² + motion² + rel²z²),
        // stereo g²/σ_z² with σ_z = z·σ_d/(fx·B): (g²(fx·B/σ_d)²)/z².
        let tof_fm2 = params.tof_sigma_floor_mm * params.tof_sigma_floor_mm + motion_mm * motion_mm;
        let tof_rel2 = params.tof_sigma_rel * params.tof_sigma_rel;
        let stereo_k = {
            let s = fx * params.stereo_baseline_mm / params.stereo_sigma_disp_px;
            g2 * s * s
        };
        // Frontal polarization normals' larger gradient σ, as a heavier prior
        // there (the same ratio as lighter gradients, but the edge weights stay
        // near 1, where the solver's unweighted DCT preconditioner is exact).
        let frontal = self.zen_gain.as_ref().map(|zg| (zg, &self.chosen.source[..], &self.cands.zenith_rad[..]));
        let fc = FuseCtx { prior, stereo, params, tof_ok, stereo_ok, g2, tof_fm2, tof_rel2, stereo_k, frontal };
        self.lp
            .par_chunks_mut(chunk)
            .zip(self.lambda.par_chunks_mut(chunk))
            .zip(self.band_sums.par_iter_mut())
            .enumerate()
            .for_each(|(band, ((lp, lam), bs))| {
                *bs = fuse_band(&fc, band * chunk, lp, lam);
            });
        let (mut lsum, mut lw) = (0.0f64, 0.0f64);
        for bs in &self.band_sums {
            lsum += bs[0];
            lw += bs[1];
        }
        let lref = if lw > 0.0 { (lsum / lw) as f32 } else { 0.0 };
        self.lp.par_iter_mut().for_each(|v| *v -= lref);

        if low_dop {
            // Prior only: the fused prior depth itself.
            let (lam, lp) = (&self.lambda, &self.lp);
            self.write_out(out, |i| (lam[i] > 0.0).then(|| (lp[i] + lref).exp()));
            let s = Status::Degraded(Degraded::LowDop);
            out.status = s;
            out.stats.times.fuse_us = us_since(t);
            out.stats.times.total_us = us_since(t_start);
            return Ok(s);
        }

        out.stats.times.fuse_us = us_since(t);
        let t = std::time::Instant::now();
        // Gradients, cut at the prior's depth jumps.
        self.weight.copy_from_slice(&self.chosen.weight);
        out.stats.grazing =
            log_gradients_from_normals(&self.cam, &self.win, &self.chosen.normals, &mut self.weight, &mut self.grads)?;
        let cut = if self.params.cut_dilate_px > 0 {
            let prior = &self.prior;
            let pj = params.prior;
            self.cut_tmp.par_chunks_mut(w).enumerate().for_each(|(y, crow)| {
                let b = y * w;
                let edge = &prior.edge[b..b + w];
                let Some(s) = stereo else {
                    for (co, e) in crow.iter_mut().zip(edge) {
                        *co = u8::from(tof_ok && *e != 0);
                    }
                    return;
                };
                // TOF jumps only where stereo cannot speak (its own jumps are
                // sharper); stereo jumps between 4-neighbours. Row slices,
                // without per-pixel `Option` tests; the last column and row
                // have no right or lower neighbour to jump to.
                let (v, z) = (&s.valid[b..b + w], &s.depth_mm[b..b + w]);
                let below = (y + 1 < h).then(|| (&s.valid[b + w..b + 2 * w], &s.depth_mm[b + w..b + 2 * w]));
                let jumps = |z0: f32, vk: u8, zk: f32| vk != 0 && (zk - z0).abs() > pj.jump_mm(z0);
                for x in 0..w {
                    let (vi, z0) = (v[x], z[x]);
                    let tof_cut = tof_ok && edge[x] != 0 && vi == 0;
                    let stereo_cut = vi != 0
                        && z0.is_finite()
                        && ((x + 1 < w && jumps(z0, v[x + 1], z[x + 1]))
                            || below.is_some_and(|(vd, zd)| jumps(z0, vd[x], zd[x])));
                    crow[x] = u8::from(tof_cut || stereo_cut);
                }
            });
            crate::disambig::dilate(&self.cut_tmp, &mut self.cut, &mut self.cut_tmp2, w, h, self.params.cut_dilate_px);
            Some(&self.cut[..])
        } else {
            None
        };
        self.grads.edges_from_pixels(&self.weight, cut)?;
        out.stats.times.gradients_us = us_since(t);
        let t = std::time::Instant::now();

        match self.params.solver {
            Solver::Screened => {
                out.stats.solve = self.screened.solve_into(&self.grads, &self.lp, &self.lambda, &mut self.x)?;
            }
            Solver::Dct | Solver::FrankotChellappa => {
                match (&mut self.dct_only, &mut self.fc) {
                    (Some(d), _) if self.params.solver == Solver::Dct => d.integrate_into(&self.grads, &mut self.x)?,
                    (_, Some(f)) => f.integrate_into(&self.grads, &mut self.x)?,
                    _ => return Err(ReconError::Parameter { name: "solver", value: 0.0 }),
                }
                // One scale factor from the prior (a constant in ln z).
                let (mut num, mut den) = (0.0f64, 0.0f64);
                for i in 0..n {
                    if self.lambda[i] > 0.0 {
                        num += f64::from(self.lambda[i]) * f64::from(self.lp[i] - self.x[i]);
                        den += f64::from(self.lambda[i]);
                    }
                }
                let c = if den > 0.0 { (num / den) as f32 } else { 0.0 };
                for v in self.x.iter_mut() {
                    *v += c;
                }
            }
        }
        out.stats.times.solve_us = us_since(t);
        let (src, lam, xs) = (&self.chosen.source, &self.lambda, &self.x);
        self.write_out(out, |i| {
            let ok = src[i] != crate::disambig::SRC_NONE || lam[i] > 0.0;
            (ok && xs[i].is_finite()).then(|| (xs[i] + lref).exp())
        });
        out.status = status;
        out.stats.times.total_us = us_since(t_start);
        Ok(status)
    }

    /// The ROI's depth from `z` of each window pixel (None = no depth).
    fn write_out(&self, out: &mut ReconOutput, z: impl Fn(usize) -> Option<f32> + Sync) {
        let (rw, ww) = (self.roi.width, self.win.width);
        let (ox, oy) = (self.roi.col0 - self.win.col0, self.roi.row0 - self.win.row0);
        out.valid.par_chunks_mut(rw).zip(out.depth_mm.par_chunks_mut(rw)).enumerate().for_each(|(y, (vr, dr))| {
            let b = (y + oy) * ww + ox;
            for (x, (v, d)) in vr.iter_mut().zip(dr.iter_mut()).enumerate() {
                let zi = z(b + x);
                *v = u8::from(zi.is_some());
                *d = zi.unwrap_or(f32::NAN);
            }
        });
    }
}

/// `roi` grown by `margin` on every side and then to FFT-friendly sizes
/// (the solver's DCTs), inside the image.
fn solve_window(roi: &Roi, margin: usize, cam: &Pinhole) -> Roi {
    if margin == 0 {
        return *roi;
    }
    let size = |s: usize| crate::geom::fft_friendly(s.saturating_add(2 * margin));
    roi.grown_to(size(roi.width), size(roi.height), cam.width, cam.height)
}

/// The least zenith gain applied (a prior at most 20× heavier): below it,
/// about 11° at n = 1.5, the DoP ramp has already all but zeroed the pixel.
const MIN_FRONTAL_GAIN: f32 = 0.05;

/// What the fused prior's bands read (`fuse_band`).
struct FuseCtx<'a> {
    prior: &'a DepthPrior,
    stereo: Option<StereoInput<'a>>,
    params: ReconParams,
    tof_ok: bool,
    stereo_ok: bool,
    g2: f32,
    /// floor² + motion², rel² of the TOF's σ; the stereo weight's g²(fx·B/σ_d)².
    tof_fm2: f32,
    tof_rel2: f32,
    stereo_k: f32,
    /// The zenith gain with the chosen normals' sources and the candidates' zenith.
    frontal: Option<(&'a crate::gradnoise::ZenithGain, &'a [u8], &'a [f32])>,
}

/// One band of the fused prior in ln z and its weights, from pixel `i0` on;
/// returns the band's [Σ num, Σ den] (for the reference level). Compiled also
/// for AVX2 and chosen at run time (the shipped build targets baseline
/// x86-64): the same operations in the same order, so the same bits.
#[multiversion::multiversion(targets("x86_64+avx+avx2+fma"))]
fn fuse_band<'a>(fc: &FuseCtx<'a>, i0: usize, lp: &mut [f32], lam: &mut [f32]) -> [f64; 2] {
    let FuseCtx { prior, stereo, params, tof_ok, stereo_ok, g2, tof_fm2, tof_rel2, stereo_k, frontal } = *fc;
    let (mut lsum, mut lw) = (0.0f64, 0.0f64);
    for k in 0..lp.len() {
        let i = i0 + k;
        let (mut num, mut den) = (0.0f32, 0.0f32);
        // Stereo where it has a match; TOF only where it agrees with it (TOF
        // sees past occluders from its own viewpoint and has multipath bias).
        let zs = stereo.map(|s| (s.valid[i] != 0, s.depth_mm[i]));
        let tof_agrees = |zt: f32| match zs {
            Some((true, z)) if z.is_finite() => (zt - z).abs() <= params.prior.jump_mm(z),
            _ => true,
        };
        if tof_ok && prior.valid[i] != 0 {
            let z = prior.depth_mm[i];
            if z.is_finite() && z > 0.0 && tof_agrees(z) {
                // In stereo holes, with stereo elsewhere, the TOF only anchors
                // pieces cut off from the stereo (its bias must not bend the shape).
                let hole_scale = if stereo_ok && !matches!(zs, Some((true, _))) { params.tof_hole_scale } else { 1.0 };
                let l = hole_scale * prior.weight[i] * g2 * (z * z) / (tof_fm2 + tof_rel2 * (z * z));
                num += l * z.ln();
                den += l;
            }
        }
        if let Some(s) = stereo {
            let z = s.depth_mm[i];
            if s.valid[i] != 0 && z.is_finite() && z > 0.0 {
                let l = stereo_k / (z * z);
                num += l * z.ln();
                den += l;
            }
        }
        if let Some((zg, src, zen)) = frontal {
            if crate::disambig::is_pol_source(src[i]) {
                let f = 1.0 / zg.gain(zen[i]).max(MIN_FRONTAL_GAIN);
                num *= f;
                den *= f;
            }
        }
        if den > 0.0 {
            lp[k] = num / den;
            lam[k] = den;
            lsum += f64::from(num);
            lw += f64::from(den);
        } else {
            lp[k] = f32::NAN;
            lam[k] = 0.0;
        }
    }
    [lsum, lw]
}
