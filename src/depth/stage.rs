//! The building blocks chained on one TOF frame, with preallocated buffers:
//! depth → cloud → normals → up → segmentation and tread levels → the stair
//! model → a verdict with its reason. The floor is the level the wearer
//! stands on: tracked over frames (it moves only by the gait's bob until
//! the wearer steps onto another level), and found in the nearest part of
//! the image when there is no track. A flight whose edges the model finds
//! above it (nosings over steep risers) means upstairs, one whose drop edges
//! it finds at and below it means downstairs. Eq. 3 is computed alongside
//! for comparison.

use stairsense_drivers::{CameraModel, Transform};

use super::cloud::{CloudError, CloudStats, DepthSample, PixelRoi};
use super::model::{ModelFitter, ModelOptions, ModelReject, StairModel};
use super::verdict::fuse_algorithm1;
use super::{
    eq3_verdict, estimate_up, Cloud, CloudBuilder, CloudOptions, Eq3Thresholds, Level, LevelFinder, LevelOptions,
    NormalEstimator, NormalOptions, SegmentOptions, Segmentation, Segmenter, StableVerdict, Verdict,
};

/// Why a frame gave no stairs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum NoStairs {
    /// Stairs were found: no reason.
    None,
    /// Too few valid depth pixels (all invalid, out of range, cut).
    NoDepth,
    /// Too few normals (a single depth everywhere is still a plane; noise or holes are not).
    NoSurfaces,
    /// No horizontal level with enough points.
    NoFloor,
    /// The tracked floor is out of view (the wearer is right at an edge).
    FloorOutOfView,
    /// One level only: flat ground.
    SingleLevel,
    /// Levels, but no riser or drop edge between them (a ramp, clutter).
    NoEdges,
    /// Edges whose risers or treads fall outside the building-code bounds.
    ImplausibleSteps,
}

impl NoStairs {
    pub const fn name(self) -> &'static str {
        match self {
            NoStairs::None => "none",
            NoStairs::NoDepth => "no_depth",
            NoStairs::NoSurfaces => "no_surfaces",
            NoStairs::NoFloor => "no_floor",
            NoStairs::FloorOutOfView => "floor_out_of_view",
            NoStairs::SingleLevel => "single_level",
            NoStairs::NoEdges => "no_edges",
            NoStairs::ImplausibleSteps => "implausible_steps",
        }
    }
}

/// What one frame gave.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DepthResult {
    pub verdict: Verdict,
    pub reason: NoStairs,
    /// Eq. 3 on the same frame, for comparison.
    pub eq3: Verdict,
    pub cloud: CloudStats,
    pub normals: usize,
    pub up: [f32; 3],
    /// The levels, lowest first, and which one is the floor.
    pub levels: Vec<Level>,
    pub floor: Option<usize>,
    /// The flight, when there is one.
    pub model: Option<StairModel>,
    /// The verdict after the stability filter (None until it has settled:
    /// "unknown"), and for how many frames it has held.
    pub stable: Option<Verdict>,
    pub stable_frames: u32,
    /// Algorithm 1's verdict (the detector's front and back frames with the
    /// point cloud's); equals `verdict` without a detector.
    pub fused: Verdict,
    /// Whether `stable` is held through a frame that lost sight of the
    /// stairs right in front (their first edge passed below the view).
    pub held: bool,
    pub timings: DepthTimings,
}

/// The stability filter's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StabilityOptions {
    /// A new verdict needs this many consecutive frames (the paper's
    /// stability requirement; 3 frames = 0.2 s at 15 fps).
    pub k: u32,
    /// A stairs verdict is held through frames that see no stairs while
    /// the last seen first edge was nearer than this…
    pub hold_mm: f32,
    /// …for at most this many frames (1 s at 15 fps: one stair gait cycle).
    pub hold_frames: u32,
}

impl Default for StabilityOptions {
    fn default() -> Self {
        StabilityOptions { k: 3, hold_mm: 1500.0, hold_frames: 15 }
    }
}

impl DepthResult {
    /// A result with room for the levels of any frame.
    pub fn empty() -> DepthResult {
        DepthResult { levels: Vec::with_capacity(64), ..DepthResult::empty_no_alloc() }
    }

    /// Back to `empty`'s values, keeping the buffers.
    fn reset(&mut self) {
        let mut levels = std::mem::take(&mut self.levels);
        levels.clear();
        *self = DepthResult { levels, model: self.model.take(), ..DepthResult::empty_no_alloc() };
    }

    fn empty_no_alloc() -> DepthResult {
        DepthResult {
            verdict: Verdict::None,
            reason: NoStairs::None,
            eq3: Verdict::None,
            cloud: CloudStats::default(),
            normals: 0,
            up: [0.0, -1.0, 0.0],
            levels: Vec::new(),
            floor: None,
            model: None,
            stable: None,
            stable_frames: 0,
            fused: Verdict::None,
            held: false,
            timings: DepthTimings::default(),
        }
    }
}

/// Options of the whole chain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthOptions {
    /// 1 or 2. The levels run on every `decimate`-th pixel in both
    /// directions, and normals (from windows over every pixel), up, the
    /// segmentation and the up refinement on every second of those: the
    /// surfaces they find span thousands of pixels, so a fraction of them
    /// gives the same surfaces in a fraction of the time.
    /// The edge search runs on every `decimate`-th column but every row:
    /// edges are located along the rows (towards the stairs), and
    /// neighbouring columns only repeat them. Point counts in the options
    /// are of the full image; they are scaled.
    pub decimate: usize,
    pub cloud: CloudOptions,
    pub normals: NormalOptions,
    pub segment: SegmentOptions,
    pub levels: LevelOptions,
    pub eq3: Eq3Thresholds,
    pub model: ModelOptions,
    pub stability: StabilityOptions,
}

impl Default for DepthOptions {
    fn default() -> Self {
        DepthOptions {
            decimate: 2,
            cloud: CloudOptions::default(),
            normals: NormalOptions::default(),
            segment: SegmentOptions::default(),
            levels: LevelOptions::default(),
            eq3: Eq3Thresholds::default(),
            model: ModelOptions::default(),
            stability: StabilityOptions::default(),
        }
    }
}

/// Wall time of each part of one frame, µs.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct DepthTimings {
    pub cloud_us: u32,
    pub normals_us: u32,
    pub up_us: u32,
    pub segment_us: u32,
    pub levels_us: u32,
    pub model_us: u32,
}

/// Buffers for one TOF camera.
pub struct DepthAnalyzer {
    builder: CloudBuilder,
    cloud: Cloud,
    /// Every `decimate`-th point of `cloud` in both directions (the levels' points).
    grid: Cloud,
    /// Every `SEGMENT_STEP`-th point of `grid`: the horizontal/vertical
    /// segmentation (eq. 3's shares) needs the large surfaces only, and so
    /// do up and its refinement; the only normals computed are these.
    seg_grid: Cloud,
    seg_normals: Vec<[f32; 3]>,
    estimator: NormalEstimator,
    segmenter: Segmenter,
    seg: Segmentation,
    finder: LevelFinder,
    fitter: ModelFitter,
    /// The TOF image's down axis in the polarization frame.
    tof_down: [f32; 3],
    floor: FloorTrack,
    stable: StableVerdict,
    stable_frames: u32,
    /// The last model's first-edge distance and the frames since it.
    last_edge: Option<(f32, u32)>,
    /// A model buffer kept for the next frame.
    spare: Option<StairModel>,
    /// The detector's ROI for the next frames (TOF pixels), if any.
    roi: Option<PixelRoi>,
    /// The detector's front and back verdicts for Algorithm 1, if it runs.
    detection: Option<(Verdict, Verdict)>,
    opts: DepthOptions,
    /// `opts` with point counts and windows scaled to the decimated grids.
    scaled: DepthOptions,
}

/// At least this many valid points / normals (of the full image) for a verdict.
const MIN_POINTS: usize = 2000;

/// A grid point within this height of its segmentation-grid sample is on
/// the sample's surface for the levels (a riser's points beside a tread
/// edge fall outside; treads are ≥ 60 mm apart).
const SAME_SURFACE_MM: f32 = 10.0;

/// The segmentation grid's step on the normals' grid.
const SEGMENT_STEP: usize = 2;

/// `opts` for normals and levels on every `d`-th pixel and the edge search
/// on every `d`-th column.
fn scaled(opts: DepthOptions, d: usize) -> DepthOptions {
    let mut o = opts;
    o.levels.min_points = (opts.levels.min_points / (d * d)).max(1);
    o.model.min_edge_points = (opts.model.min_edge_points / d).max(3);
    let sd = d * SEGMENT_STEP;
    o.segment.min_points = (opts.segment.min_points / (sd * sd)).max(1);
    o
}

impl DepthAnalyzer {
    pub fn new(tof: &CameraModel, pol_from_tof: &Transform, opts: DepthOptions) -> DepthAnalyzer {
        let (w, h) = (tof.width as usize, tof.height as usize);
        let d = opts.decimate.clamp(1, 2);
        let (gw, gh) = (w.div_ceil(d), h.div_ceil(d));
        let (sw, sh) = (gw.div_ceil(SEGMENT_STEP), gh.div_ceil(SEGMENT_STEP));
        DepthAnalyzer {
            builder: CloudBuilder::new(tof, pol_from_tof),
            cloud: Cloud::new(w, h),
            grid: Cloud::new(gw, gh),
            seg_grid: Cloud::new(sw, sh),
            seg_normals: vec![[f32::NAN; 3]; sw * sh],
            estimator: NormalEstimator::new(w, h),
            segmenter: Segmenter::new(sw, sh),
            seg: Segmentation::default(),
            finder: LevelFinder::new(opts.levels.bin_mm),
            fitter: ModelFitter::new(w, h, d),
            tof_down: [0, 1, 2].map(|i| pol_from_tof.rotation[i][1] as f32),
            floor: FloorTrack::default(),
            stable: StableVerdict::new(opts.stability.k),
            stable_frames: 0,
            last_edge: None,
            spare: Some(StairModel::empty()),
            roi: None,
            detection: None,
            opts,
            scaled: scaled(opts, d),
        }
    }

    /// The segmentation of the last frame (labels per grid point, planes).
    pub fn segmentation(&self) -> &Segmentation {
        &self.seg
    }

    /// The decimation of the normals' grid (1: every TOF pixel).
    pub fn decimate(&self) -> usize {
        self.opts.decimate.clamp(1, 2)
    }

    /// TOF pixels per segmentation label, in both directions.
    pub fn segmentation_step(&self) -> usize {
        self.decimate() * SEGMENT_STEP
    }

    /// The cloud of the last frame.
    pub fn cloud(&self) -> &Cloud {
        &self.cloud
    }

    /// Restricts the next frames to the detector's ROI (None: the whole frame).
    pub fn set_roi(&mut self, roi: Option<PixelRoi>) {
        self.roi = roi;
    }

    /// The detector's front and back frame verdicts: the stability filter
    /// then takes Algorithm 1's fusion of them with the point-cloud verdict
    /// (None: depth-only).
    pub fn set_detection(&mut self, front_back: Option<(Verdict, Verdict)>) {
        self.detection = front_back;
    }

    /// Forgets the floor track and the verdict history (a new recording).
    pub fn reset(&mut self) {
        self.floor = FloorTrack::default();
        self.stable = StableVerdict::new(self.opts.stability.k);
        self.stable_frames = 0;
        self.last_edge = None;
    }

    /// Analyses one depth frame (mm, 0 = no return), the next in time.
    pub fn analyse<D: DepthSample>(&mut self, depth_mm: &[D]) -> Result<DepthResult, CloudError> {
        let mut r = DepthResult::empty();
        self.analyse_into(depth_mm, &mut r)?;
        Ok(r)
    }

    /// As `analyse`, into a result kept between frames: no allocation once
    /// its buffers have grown to what the frames need.
    pub fn analyse_into<D: DepthSample>(&mut self, depth_mm: &[D], r: &mut DepthResult) -> Result<(), CloudError> {
        // The last model's buffer becomes the spare; reset keeps capacities.
        if let Some(m) = r.model.take() {
            self.spare = Some(m);
        }
        r.reset();
        self.analyse_frame(depth_mm, r)?;
        let st = self.opts.stability;
        let before = self.stable.current();
        // Stairs do not vanish when their first edge passes below the view.
        let lost_sight = matches!(
            r.reason,
            NoStairs::NoEdges | NoStairs::SingleLevel | NoStairs::FloorOutOfView | NoStairs::NoFloor
        );
        let near = self.last_edge.is_some_and(|(d, age)| d <= st.hold_mm && age < st.hold_frames);
        r.held = r.verdict == Verdict::None
            && self.detection.is_none_or(|(_, back)| back == Verdict::None)
            && before != Verdict::None
            && lost_sight
            && near;
        r.fused = match self.detection {
            Some((front, back)) => fuse_algorithm1(front, back, r.verdict),
            None => r.verdict,
        };
        let input = if r.held { before } else { r.fused };
        let v = self.stable.push(input);
        r.stable = self.stable.settled().then_some(v);
        self.stable_frames = if v == before { self.stable_frames + 1 } else { 1 };
        r.stable_frames = self.stable_frames;
        self.last_edge = match (&r.model, self.last_edge) {
            (Some(m), _) => m.steps.first().map(|s| (s.horizontal_mm, 0)),
            (None, Some((d, age))) => Some((d, age + 1)),
            (None, None) => None,
        };
        Ok(())
    }

    fn analyse_frame<D: DepthSample>(&mut self, depth_mm: &[D], r: &mut DepthResult) -> Result<(), CloudError> {
        let o = self.scaled;
        let d = self.decimate();
        let t0 = std::time::Instant::now();
        let mut lap = {
            let mut last = t0;
            move || {
                let now = std::time::Instant::now();
                let us = (now - last).as_micros().min(u32::MAX as u128) as u32;
                last = now;
                us
            }
        };
        let cloud = self.builder.build(depth_mm, &o.cloud, self.roi, &mut self.cloud)?;
        decimate(&self.cloud.points, self.cloud.width, d, &mut self.grid.points, self.grid.width, [f32::NAN; 3]);
        r.cloud = cloud;
        r.timings.cloud_us = lap();
        if cloud.valid < MIN_POINTS {
            r.reason = NoStairs::NoDepth;
            return Ok(());
        }
        // Normals only where they are used: the segmentation grid (the
        // surfaces, the levels, up), from windows over every pixel.
        let sd = d * SEGMENT_STEP;
        r.normals = self.estimator.compute_grid(&self.cloud, &o.normals, sd, &mut self.seg_normals);
        r.timings.normals_us = lap();
        if r.normals < MIN_POINTS / (sd * sd) {
            r.reason = NoStairs::NoSurfaces;
            return Ok(());
        }
        let mut up = estimate_up(&self.seg_normals, [0.0, -1.0, 0.0]).up;
        r.up = up;
        r.timings.up_us = lap();
        let gw = self.grid.width;
        decimate(&self.grid.points, gw, SEGMENT_STEP, &mut self.seg_grid.points, self.seg_grid.width, [f32::NAN; 3]);
        self.segmenter.run(&self.seg_grid, &self.seg_normals, up, &o.segment, &mut self.seg);
        r.eq3 = eq3_verdict(self.seg.vertical_points, self.seg.horizontal_points, self.seg.valid_points, &o.eq3);
        r.timings.segment_us = lap();
        // Levels from every grid point (heights), classed by its 2×2 cell's
        // segmentation-grid normal where the point lies on that surface.
        let coarse = (&self.seg_grid, &self.seg_normals[..]);
        self.finder.find_coarse(&self.grid, coarse, SEGMENT_STEP, up, SAME_SURFACE_MM, &o.levels, &mut r.levels);
        r.timings.levels_us = lap();
        // Rows run near to far from the bottom when image-down points down.
        let last_row_nearest = super::dot(self.tof_down, up) <= 0.0;
        // Up again from the levels' own planes (on the segmentation grid:
        // plenty of points), the levels moved onto it, then every pixel
        // projected.
        if let Some(up2) = self.fitter.refine_up(&self.seg_grid, &mut r.levels, up, o.model.level_tol_mm) {
            up = up2;
            r.up = up;
        }
        if !self.fitter.prepare(&self.cloud, &r.levels, up, &o.model) {
            r.reason = NoStairs::NoFloor;
            return Ok(());
        }
        let near = self.fitter.floor(r.levels.len(), last_row_nearest);
        // Right at the top of a flight the landing is out of view; the
        // flight below it still is: start from its highest visible tread.
        let (floor, only) = match self.floor.choose(&r.levels, near) {
            Ok(f) => (f, None),
            Err(NoStairs::FloorOutOfView) => {
                let below = self
                    .floor
                    .height_mm
                    .and_then(|t| r.levels.iter().rposition(|l| l.height_mm < t - 0.5 * o.model.bounds.riser_min_mm));
                match below {
                    Some(b) => (b, Some(Verdict::Downstairs)),
                    None => {
                        r.reason = NoStairs::FloorOutOfView;
                        return Ok(());
                    }
                }
            }
            Err(reason) => {
                r.reason = reason;
                return Ok(());
            }
        };
        r.floor = Some(floor);
        if r.levels.len() == 1 {
            r.reason = NoStairs::SingleLevel;
            return Ok(());
        }
        let mut model = self.spare.take().unwrap_or_default();
        match self.fitter.fit(&self.cloud, &r.levels, floor, last_row_nearest, only, &o.model, &mut model) {
            Ok(()) => {
                r.verdict = model.direction;
                r.model = Some(model);
            }
            Err(e) => {
                r.reason = match e {
                    ModelReject::NoEdges => NoStairs::NoEdges,
                    ModelReject::Implausible => NoStairs::ImplausibleSteps,
                };
                self.spare = Some(model);
            }
        }
        r.timings.model_us = lap();
        Ok(())
    }
}

/// Every `d`-th element of the row-major `src` (`w` wide) in both
/// directions into `dst` (`gw` wide); `missing` where `src` has none.
fn decimate<T: Copy>(src: &[T], w: usize, d: usize, dst: &mut [T], gw: usize, missing: T) {
    if d <= 1 || gw == 0 {
        dst.copy_from_slice(src);
        return;
    }
    for (gr, row) in dst.chunks_exact_mut(gw).enumerate() {
        let srow = src.get(gr * d * w..(gr * d + 1) * w).unwrap_or(&[]);
        for (gc, v) in row.iter_mut().enumerate() {
            *v = srow.get(gc * d).copied().unwrap_or(missing);
        }
    }
}

/// The floor height over frames.
#[derive(Debug, Clone, Copy, Default)]
struct FloorTrack {
    height_mm: Option<f32>,
    /// Consecutive frames whose nearest level disagreed with the track.
    misses: u32,
}

/// The floor moves by the gait's bob (±15 mm) and the up estimate's noise
/// between frames; a level this close to the track is the same floor.
const FLOOR_GATE_MM: f32 = 60.0;
/// After this many frames of disagreement the nearest level becomes the
/// floor when it is one step away: the wearer has stepped onto it…
const FLOOR_REACQUIRE: u32 = 8;
const FLOOR_STEP_MM: f32 = 300.0;
/// …and whatever it is after this many (3 s): the track is lost.
const FLOOR_LOST: u32 = 45;

impl FloorTrack {
    /// Whether the nearest level at `h` may replace the track now.
    fn reacquire(&self, h: f32) -> bool {
        let misses = self.misses + 1;
        match self.height_mm {
            None => true,
            Some(t) => {
                (misses >= FLOOR_REACQUIRE && (h - t).abs() <= FLOOR_STEP_MM + FLOOR_GATE_MM) || misses >= FLOOR_LOST
            }
        }
    }

    /// The floor among `levels`, given the level that dominates the nearest rows.
    fn choose(&mut self, levels: &[Level], near: Option<usize>) -> Result<usize, NoStairs> {
        let tracked = self.height_mm.and_then(|t| {
            levels
                .iter()
                .enumerate()
                .map(|(i, l)| (i, (l.height_mm - t).abs()))
                .filter(|(_, d)| *d <= FLOOR_GATE_MM)
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map(|(i, _)| i)
        });
        let pick = match (tracked, near) {
            (Some(t), Some(n)) if t == n => Some(t),
            (Some(t), _) => {
                // Still in view, though not the nearest: keep it.
                self.misses = 0;
                Some(t)
            }
            (None, Some(n)) if self.reacquire(levels[n].height_mm) => Some(n),
            (None, Some(_)) => {
                self.misses += 1;
                return Err(NoStairs::FloorOutOfView);
            }
            (None, None) => return Err(NoStairs::NoFloor),
        };
        if let Some(i) = pick {
            let h = levels[i].height_mm;
            self.height_mm = Some(match self.height_mm {
                Some(t) if (t - h).abs() <= FLOOR_GATE_MM => 0.7 * t + 0.3 * h,
                _ => h,
            });
            self.misses = 0;
        }
        pick.ok_or(NoStairs::NoFloor)
    }
}
