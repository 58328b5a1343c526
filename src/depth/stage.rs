//! The building blocks chained on one TOF frame, with preallocated buffers:
//! depth → cloud → normals → up → segmentation and tread levels → a verdict
//! with its reason. The level rule: the floor is the level with the most
//! points; levels above it one plausible riser apart mean upstairs, a level
//! below it (one or two risers down: going down, every other tread is hidden)
//! means downstairs. Eq. 3 is computed alongside for comparison.

use stairsense_drivers::{CameraModel, Transform};

use super::cloud::{CloudError, CloudStats};
use super::{
    eq3_verdict, estimate_up, Cloud, CloudBuilder, CloudOptions, Eq3Thresholds, Level, LevelFinder, LevelOptions,
    NormalEstimator, NormalOptions, SegmentOptions, Segmentation, Segmenter, Verdict,
};

/// Riser bounds a level step must fall in (building codes, FIELD-NOTES §4,
/// widened to the stress range).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RiserBounds {
    pub min_mm: f32,
    pub max_mm: f32,
}

impl Default for RiserBounds {
    fn default() -> Self {
        RiserBounds { min_mm: 80.0, max_mm: 220.0 }
    }
}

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
    /// One level only: flat ground.
    SingleLevel,
    /// Levels whose spacing is no plausible riser (a ramp, clutter).
    ImplausibleSteps,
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
    /// Consecutive level steps from the floor outwards (up or down), mm.
    pub risers_mm: Vec<f32>,
}

/// Options of the whole chain.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DepthOptions {
    pub cloud: CloudOptions,
    pub normals: NormalOptions,
    pub segment: SegmentOptions,
    pub levels: LevelOptions,
    pub eq3: Eq3Thresholds,
    pub risers: RiserBounds,
}

/// Buffers for one TOF camera.
pub struct DepthAnalyzer {
    builder: CloudBuilder,
    cloud: Cloud,
    normals: Vec<[f32; 3]>,
    estimator: NormalEstimator,
    segmenter: Segmenter,
    seg: Segmentation,
    finder: LevelFinder,
    opts: DepthOptions,
}

/// At least this many valid points / normals for a verdict.
const MIN_POINTS: usize = 2000;

impl DepthAnalyzer {
    pub fn new(tof: &CameraModel, pol_from_tof: &Transform, opts: DepthOptions) -> DepthAnalyzer {
        let (w, h) = (tof.width as usize, tof.height as usize);
        DepthAnalyzer {
            builder: CloudBuilder::new(tof, pol_from_tof),
            cloud: Cloud::new(w, h),
            normals: vec![[f32::NAN; 3]; w * h],
            estimator: NormalEstimator::new(w, h),
            segmenter: Segmenter::new(w, h),
            seg: Segmentation::default(),
            finder: LevelFinder::new(opts.levels.bin_mm),
            opts,
        }
    }

    /// Analyses one depth frame (mm, 0 = no return).
    pub fn analyse(&mut self, depth_mm: &[u16]) -> Result<DepthResult, CloudError> {
        let o = self.opts;
        let cloud = self.builder.build(depth_mm, &o.cloud, None, &mut self.cloud)?;
        let mut r = DepthResult {
            verdict: Verdict::None,
            reason: NoStairs::None,
            eq3: Verdict::None,
            cloud,
            normals: 0,
            up: [0.0, -1.0, 0.0],
            levels: Vec::new(),
            floor: None,
            risers_mm: Vec::new(),
        };
        if cloud.valid < MIN_POINTS {
            r.reason = NoStairs::NoDepth;
            return Ok(r);
        }
        r.normals = self.estimator.compute(&self.cloud, &o.normals, &mut self.normals);
        if r.normals < MIN_POINTS {
            r.reason = NoStairs::NoSurfaces;
            return Ok(r);
        }
        let up = estimate_up(&self.normals, [0.0, -1.0, 0.0]).up;
        r.up = up;
        self.segmenter.run(&self.cloud, &self.normals, up, &o.segment, &mut self.seg);
        r.eq3 = eq3_verdict(self.seg.vertical_points, self.seg.horizontal_points, self.seg.valid_points, &o.eq3);
        self.finder.find(&self.cloud, &self.normals, up, &o.levels, &mut r.levels);
        let Some(floor) = r.levels.iter().enumerate().max_by_key(|(_, l)| l.points).map(|(i, _)| i) else {
            r.reason = NoStairs::NoFloor;
            return Ok(r);
        };
        r.floor = Some(floor);
        if r.levels.len() == 1 {
            r.reason = NoStairs::SingleLevel;
            return Ok(r);
        }
        let b = o.risers;
        let fits = |d: f32, max_multiple: f32| {
            (1..=max_multiple as usize).any(|m| d >= b.min_mm * m as f32 && d <= b.max_mm * m as f32)
        };
        // Upstairs: a chain of plausible risers above the floor.
        let mut up_steps = 0;
        for pair in r.levels[floor..].windows(2) {
            let d = pair[1].height_mm - pair[0].height_mm;
            if !fits(d, 1.0) {
                break;
            }
            r.risers_mm.push(d);
            up_steps += 1;
        }
        // Downstairs: the level just below the floor, one or two risers down.
        let down = floor > 0 && fits(r.levels[floor].height_mm - r.levels[floor - 1].height_mm, 2.0);
        if up_steps >= 2 {
            r.verdict = Verdict::Upstairs;
        } else if down {
            r.risers_mm.clear();
            r.risers_mm.push(r.levels[floor].height_mm - r.levels[floor - 1].height_mm);
            r.verdict = Verdict::Downstairs;
        } else {
            r.risers_mm.clear();
            r.reason = NoStairs::ImplausibleSteps;
        }
        Ok(r)
    }
}
