//! The stair model: ordered steps with riser, tread and a 3D nosing line,
//! the flight's yaw and width, from the tread levels and the organised cloud.
//!
//! Edges are found per TOF column, walking from near to far: a run of pixels
//! on one tread level that starts right above a steep rise is a nosing seen
//! from the front (going up); a run that ends where the next surface is a
//! riser or more lower is an edge seen from behind (going down). A ramp
//! rises gently and a floor ends without a drop, so neither gives an edge.
//! One robust line per level through its edge points gives the edge; all
//! edges of a flight are parallel, so they share one slope (the yaw), and
//! treads are the spacing between consecutive edges. Heights come from the
//! levels (thousands of points each), not from the edge pixels.

use super::cloud::Cloud;
use super::steps::Level;
use super::{dot, unit, Moments, Verdict, V3};

/// Building-code bounds a model must respect (FIELD-NOTES §4, widened to the
/// stress ranges and the measurement noise); configurable.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StairBounds {
    pub riser_min_mm: f32,
    pub riser_max_mm: f32,
    pub tread_min_mm: f32,
    pub tread_max_mm: f32,
    /// Largest difference between risers of one flight (codes: 10 mm, plus noise).
    pub riser_spread_mm: f32,
}

impl Default for StairBounds {
    fn default() -> Self {
        StairBounds {
            riser_min_mm: 80.0,
            riser_max_mm: 220.0,
            tread_min_mm: 180.0,
            tread_max_mm: 420.0,
            riser_spread_mm: 30.0,
        }
    }
}

/// Tuning of the edge search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelOptions {
    /// A pixel belongs to a level within this height of it.
    pub level_tol_mm: f32,
    /// A run on a level needs this many pixels to count.
    pub min_run_px: usize,
    /// Invalid or off-level pixels a run may bridge.
    pub max_gap_px: usize,
    /// A rise before a run is a riser when it climbs at least this much…
    pub rise_min_mm: f32,
    /// …and at least this many mm per mm of forward travel (1 = 45°; ramps are ≤ 0.25).
    pub rise_slope: f32,
    /// Pixels looked at before a run (rise) and after it (drop).
    pub look_px: usize,
    /// An edge line needs this many column hits.
    pub min_edge_points: usize,
    pub bounds: StairBounds,
}

impl Default for ModelOptions {
    fn default() -> Self {
        ModelOptions {
            level_tol_mm: 15.0,
            min_run_px: 4,
            max_gap_px: 2,
            rise_min_mm: 12.0,
            rise_slope: 1.0,
            look_px: 4,
            min_edge_points: 40,
            bounds: StairBounds::default(),
        }
    }
}

/// One step, nearest first.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Step {
    /// Height of the riser below this nosing (positive, also going down).
    pub riser_mm: f32,
    /// Going from this nosing to the next; 0 when the next nosing is not seen.
    pub tread_mm: f32,
    /// Horizontal distance from the camera to the nosing line.
    pub horizontal_mm: f32,
    /// Vertical distance, positive when the nosing is below the camera.
    pub vertical_mm: f32,
    /// The nosing's left and right ends, polarization camera frame, mm.
    pub edge_left_mm: V3,
    pub edge_right_mm: V3,
    /// Column hits on this edge's line.
    pub edge_points: usize,
    /// RMS distance of those hits to the line, mm.
    pub edge_rms_mm: f32,
    /// False when the nosing is below the view (the wearer is right at it):
    /// riser known from the levels, no edge, distances 0.
    pub edge_seen: bool,
}

/// A fitted flight.
#[derive(Debug, PartialEq, serde::Serialize)]
pub struct StairModel {
    pub direction: Verdict,
    pub steps: Vec<Step>,
    /// Rotation of the flight about up, counter-clockwise seen from above,
    /// relative to the camera's forward direction (0: square on).
    pub yaw_deg: f32,
    /// Length of the longest nosing seen.
    pub width_mm: f32,
    /// 0..1: edge support, line fit and riser consistency together.
    pub confidence: f32,
}

impl Clone for StairModel {
    fn clone(&self) -> Self {
        StairModel {
            direction: self.direction,
            steps: self.steps.clone(),
            yaw_deg: self.yaw_deg,
            width_mm: self.width_mm,
            confidence: self.confidence,
        }
    }

    /// Reuses `self`'s step buffer (the derived one would allocate anew).
    fn clone_from(&mut self, src: &Self) {
        self.direction = src.direction;
        self.steps.clone_from(&src.steps);
        self.yaw_deg = src.yaw_deg;
        self.width_mm = src.width_mm;
        self.confidence = src.confidence;
    }
}

/// No steps and no buffer: what `mem::take` leaves behind, allocation-free.
impl Default for StairModel {
    fn default() -> Self {
        StairModel { direction: Verdict::None, steps: Vec::new(), yaw_deg: 0.0, width_mm: 0.0, confidence: 0.0 }
    }
}

impl StairModel {
    /// No steps, with room for as many as a frame can have.
    pub fn empty() -> StairModel {
        StairModel { steps: Vec::with_capacity(MAX_LEVELS), ..StairModel::default() }
    }
}

/// Why no model came out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelReject {
    /// Levels, but no riser or drop between them (ramps, clutter).
    NoEdges,
    /// Edges, but outside the building-code bounds.
    Implausible,
}

/// The horizontal frame the model works in: up, forward (the camera axis
/// flattened) and right.
#[derive(Debug, Clone, Copy)]
struct Frame {
    up: V3,
    fwd: V3,
    right: V3,
}

impl Frame {
    fn new(up: V3) -> Option<Frame> {
        let z = [0.0, 0.0, 1.0];
        let k = dot(z, up);
        let fwd = unit([z[0] - k * up[0], z[1] - k * up[1], z[2] - k * up[2]])?;
        let right = super::cross(up, fwd);
        // up × fwd points left when up is −y: flip to the camera's +x side.
        let right = if right[0] < 0.0 { [-right[0], -right[1], -right[2]] } else { right };
        Some(Frame { up, fwd, right })
    }

    fn point(&self, x: f32, y: f32, h: f32) -> V3 {
        let (r, f, u) = (self.right, self.fwd, self.up);
        [x * r[0] + y * f[0] + h * u[0], x * r[1] + y * f[1] + h * u[1], x * r[2] + y * f[2] + h * u[2]]
    }
}

const NO_LEVEL: u8 = u8::MAX;
/// Levels beyond this many are ignored (the finder caps at 64; real flights seen are ≤ 12).
const MAX_LEVELS: usize = 32;

/// Scratch for one TOF image size.
#[derive(Debug, Clone)]
pub struct ModelFitter {
    width: usize,
    height: usize,
    /// Only every `column_step`-th column is projected and scanned.
    column_step: usize,
    /// Per pixel: the height along up (NaN: invalid); lateral and forward
    /// positions are computed only for the few pixels at run ends.
    height_mm: Vec<f32>,
    level: Vec<u8>,
    /// Column hits per level: nosings seen from the front, edges seen from behind.
    up_hits: Vec<Vec<[f32; 2]>>,
    down_hits: Vec<Vec<[f32; 2]>>,
    scratch: Vec<f32>,
    lines: Vec<Option<Line>>,
    frame: Option<Frame>,
    chain: Vec<usize>,
    used: Vec<(usize, Option<Line>)>,
    /// The up and the down candidate of the last frame.
    models: [StairModel; 2],
    lut: LevelLut,
}

/// Height → nearest level, in 1 mm bins over the levels' span: one lookup
/// per point instead of a search, then the exact tolerance test. Levels are
/// ≥ 60 mm apart (`LevelOptions::min_separation_mm`) and the tolerance is
/// far below half that, so the nearest level is the only candidate.
#[derive(Debug, Clone)]
struct LevelLut {
    lo_mm: f32,
    bins: Vec<u8>,
    heights: [f32; MAX_LEVELS],
    tol_mm: f32,
}

/// Levels lie within ±4 m (`steps::RANGE_MM`): 8 m plus the tolerances.
const LUT_BINS: usize = 8192;

impl LevelLut {
    fn new() -> LevelLut {
        LevelLut { lo_mm: 0.0, bins: Vec::with_capacity(LUT_BINS), heights: [0.0; MAX_LEVELS], tol_mm: 0.0 }
    }

    /// For `levels` sorted by height (at most `MAX_LEVELS`).
    fn build(&mut self, levels: &[Level], tol_mm: f32) {
        self.bins.clear();
        self.tol_mm = tol_mm;
        let n = levels.len().min(MAX_LEVELS);
        if n == 0 {
            return;
        }
        for (h, l) in self.heights.iter_mut().zip(levels) {
            *h = l.height_mm;
        }
        self.lo_mm = levels[0].height_mm - tol_mm - 1.0;
        let span = (levels[n - 1].height_mm + tol_mm + 1.0 - self.lo_mm).ceil().max(0.0) as usize;
        let mut j = 0;
        for b in 0..span.min(LUT_BINS) {
            let h = self.lo_mm + b as f32 + 0.5;
            while j + 1 < n && (levels[j + 1].height_mm - h).abs() < (levels[j].height_mm - h).abs() {
                j += 1;
            }
            self.bins.push(j as u8);
        }
    }

    /// The level within the tolerance of `h_mm`, if any.
    #[inline]
    fn level_of(&self, h_mm: f32) -> Option<usize> {
        let b = h_mm - self.lo_mm;
        // NaN (an invalid point) and heights below the span have no bin;
        // above 0 the cast truncates, which floors.
        if b.is_nan() || b < 0.0 {
            return None;
        }
        let l = *self.bins.get(b as usize)? as usize;
        ((self.heights[l] - h_mm).abs() <= self.tol_mm).then_some(l)
    }
}

/// y = c + b·x over the hits, with the inliers' extent along x.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Line {
    b: f32,
    c: f32,
    n: usize,
    rms: f32,
    x_min: f32,
    x_max: f32,
}

impl ModelFitter {
    /// Scratch for clouds of `width`×`height`, searching every
    /// `column_step`-th column for edges (neighbouring columns see the same
    /// edges; the rows, along which edges are located, are all used).
    pub fn new(width: usize, height: usize, column_step: usize) -> ModelFitter {
        let n = width * height;
        ModelFitter {
            width,
            height,
            column_step: column_step.max(1),
            height_mm: vec![f32::NAN; n],
            level: vec![NO_LEVEL; n],
            up_hits: (0..MAX_LEVELS).map(|_| Vec::with_capacity(width)).collect(),
            down_hits: (0..MAX_LEVELS).map(|_| Vec::with_capacity(width)).collect(),
            scratch: Vec::with_capacity(width),
            lines: Vec::with_capacity(MAX_LEVELS),
            frame: None,
            chain: Vec::with_capacity(MAX_LEVELS),
            used: Vec::with_capacity(MAX_LEVELS),
            models: [StairModel::empty(), StairModel::empty()],
            lut: LevelLut::new(),
        }
    }

    /// Projects `cloud` into the horizontal frame of `up` and assigns each
    /// point to its level (lowest first); call before `floor` and `fit`.
    pub fn prepare(&mut self, cloud: &Cloud, levels: &[Level], up: V3, opts: &ModelOptions) -> bool {
        let nl = levels.len().min(MAX_LEVELS);
        let Some(frame) = Frame::new(up) else { return false };
        if cloud.points.len() != self.width * self.height {
            return false;
        }
        self.frame = Some(frame);
        self.project(cloud, &levels[..nl], &frame, opts);
        true
    }

    /// Up refined from the levels themselves: one normal shared by all the
    /// parallel tread planes (each about its own centroid), the smallest
    /// axis of their pooled scatter. Thousands of points over metres of
    /// extent pin it to a fraction of a degree, where the mean of noisy
    /// per-pixel normals leans towards the camera at grazing angles. The
    /// levels' heights are moved onto the refined up (their centroids');
    /// points are taken within `tol_mm` of a level along `up`.
    pub fn refine_up(&mut self, cloud: &Cloud, levels: &mut [Level], up: V3, tol_mm: f32) -> Option<V3> {
        let n = levels.len().min(MAX_LEVELS);
        if n == 0 {
            return None;
        }
        self.lut.build(&levels[..n], tol_mm);
        let mut acc = [Moments::default(); MAX_LEVELS];
        for p in cloud.points.iter().filter(|p| Cloud::is_valid(**p)) {
            if let Some(l) = self.lut.level_of(dot(*p, up)) {
                acc[l].add(*p);
            }
        }
        let mut s = nalgebra::Matrix3::<f64>::zeros();
        let mut total = 0usize;
        for a in acc.iter().take(n).filter(|a| a.count() >= 30) {
            s += a.scatter();
            total += a.count();
        }
        if total < 300 {
            return None;
        }
        let eig = nalgebra::SymmetricEigen::new(s);
        let i = eig.eigenvalues.imin();
        let v = eig.eigenvectors.column(i);
        let mut r = [v[0] as f32, v[1] as f32, v[2] as f32];
        if dot(r, up) < 0.0 {
            r = [-r[0], -r[1], -r[2]];
        }
        let r = unit(r)?;
        // A large change means the levels were not treads: keep the prior.
        if dot(r, up) < 5f32.to_radians().cos() {
            return None;
        }
        // Levels with too few points to move keep their height.
        for (l, a) in levels.iter_mut().zip(acc.iter()).filter(|(_, a)| a.count() >= 30) {
            l.height_mm = dot(a.centroid(), r);
        }
        levels.sort_unstable_by(|a, b| a.height_mm.total_cmp(&b.height_mm));
        Some(r)
    }

    /// The level the wearer stands on: the one holding most points in the
    /// nearest quarter of the image (the biggest level may be a landing).
    pub fn floor(&self, levels: usize, last_row_nearest: bool) -> Option<usize> {
        let (w, h) = (self.width, self.height);
        let mut counts = [0usize; MAX_LEVELS];
        let rows = if last_row_nearest { (h - h / 4)..h } else { 0..h / 4 };
        for row in rows {
            for &l in &self.level[row * w..(row + 1) * w] {
                if (l as usize) < MAX_LEVELS {
                    counts[l as usize] += 1;
                }
            }
        }
        let n = levels.min(MAX_LEVELS);
        let (i, &c) = counts[..n].iter().enumerate().max_by_key(|(_, c)| **c)?;
        (c > 0).then_some(i)
    }

    /// Fits the flight going up or down from `floor`, after `prepare`.
    /// `last_row_nearest` says which way the image rows run (true: the last
    /// row is nearest, the usual mount).
    /// `only` limits the search to one direction.
    #[allow(clippy::too_many_arguments)]
    pub fn fit(
        &mut self,
        cloud: &Cloud,
        levels: &[Level],
        floor: usize,
        last_row_nearest: bool,
        only: Option<Verdict>,
        opts: &ModelOptions,
        out: &mut StairModel,
    ) -> Result<(), ModelReject> {
        let w = self.width;
        let nl = levels.len().min(MAX_LEVELS);
        let Some(frame) = self.frame else { return Err(ModelReject::NoEdges) };
        if floor >= nl || cloud.points.len() != self.level.len() {
            return Err(ModelReject::NoEdges);
        }
        for v in self.up_hits.iter_mut().chain(self.down_hits.iter_mut()) {
            v.clear();
        }
        for col in (0..w).step_by(self.column_step) {
            self.scan_column(cloud, &frame, col, last_row_nearest, &levels[..nl], opts);
        }
        let skip = |d: Verdict| only.is_some_and(|o| o != d);
        let up = if skip(Verdict::Upstairs) {
            Err(ModelReject::NoEdges)
        } else {
            self.build(levels, floor, Verdict::Upstairs, &frame, opts, 0)
        };
        let down = if skip(Verdict::Downstairs) {
            Err(ModelReject::NoEdges)
        } else {
            self.build(levels, floor, Verdict::Downstairs, &frame, opts, 1)
        };
        let pick = match (up, down) {
            (Ok(()), Ok(())) => Ok(if self.models[1].confidence > self.models[0].confidence { 1 } else { 0 }),
            (Ok(()), Err(_)) => Ok(0),
            (Err(_), Ok(())) => Ok(1),
            (Err(a), Err(b)) => Err(if a == ModelReject::Implausible || b == ModelReject::Implausible {
                ModelReject::Implausible
            } else {
                ModelReject::NoEdges
            }),
        }?;
        out.clone_from(&self.models[pick]);
        Ok(())
    }

    fn project(&mut self, cloud: &Cloud, levels: &[Level], f: &Frame, opts: &ModelOptions) {
        let (w, step) = (self.width, self.column_step);
        self.lut.build(levels, opts.level_tol_mm);
        self.level.fill(NO_LEVEL);
        let rows =
            cloud.points.chunks_exact(w).zip(self.height_mm.chunks_exact_mut(w)).zip(self.level.chunks_exact_mut(w));
        for ((pts, hgt), lvl) in rows {
            for col in (0..w).step_by(step) {
                // NaN for invalid points, which no level takes.
                let hh = dot(pts[col], f.up);
                hgt[col] = hh;
                if let Some(l) = self.lut.level_of(hh) {
                    lvl[col] = l as u8;
                }
            }
        }
    }

    /// One column, near to far: records the start of every level run that
    /// follows a steep rise, and the end of every run followed by a drop.
    fn scan_column(
        &mut self,
        cloud: &Cloud,
        f: &Frame,
        col: usize,
        last_row_nearest: bool,
        levels: &[Level],
        opts: &ModelOptions,
    ) {
        let (w, h) = (self.width, self.height);
        let idx = |k: usize| -> usize {
            let row = if last_row_nearest { h - 1 - k } else { k };
            row * w + col
        };
        let heights = &self.height_mm;
        // Lateral, forward, height of pixel i.
        let xyh = |i: usize| {
            let p = cloud.points[i];
            [dot(p, f.right), dot(p, f.fwd), heights[i]]
        };
        let mut k = 0;
        while k < h {
            let lv = self.level[idx(k)];
            if lv == NO_LEVEL {
                k += 1;
                continue;
            }
            // Grow the run over gaps of up to max_gap_px.
            let start = k;
            let mut end = k;
            let mut count = 1;
            let mut j = k + 1;
            while j < h && j - end <= opts.max_gap_px + 1 {
                let l = self.level[idx(j)];
                if l == lv {
                    end = j;
                    count += 1;
                } else if l != NO_LEVEL {
                    break;
                }
                j += 1;
            }
            k = end + 1;
            if count < opts.min_run_px {
                continue;
            }
            let height = levels[lv as usize].height_mm;
            let s = xyh(idx(start));
            let e = xyh(idx(end));
            // Rise: the farthest valid pixel within look_px before the run.
            let before = (1..=opts.look_px.min(start)).rev().map(|d| idx(start - d)).find(|&i| heights[i].is_finite());
            let before = before.map(xyh);
            if let Some(q) = before {
                let rise = height - q[2];
                if rise >= opts.rise_min_mm && rise >= opts.rise_slope * (s[1] - q[1]).abs() {
                    self.up_hits[lv as usize].push([s[0], s[1]]);
                }
            }
            // Drop: the first valid pixel after the run, within a riser's shadow.
            let after = (1..=(4 * opts.look_px)).take_while(|d| end + d < h).map(|d| idx(end + d));
            let after = after.into_iter().find(|&i| heights[i].is_finite()).map(xyh);
            if let Some(q) = after {
                if height - q[2] >= 0.5 * opts.bounds.riser_min_mm && q[1] > e[1] {
                    self.down_hits[lv as usize].push(onto_level(e, height));
                }
            }
        }
    }

    /// Builds the flight going `dir` from the floor into `self.models[slot]`,
    /// if the edges support one.
    fn build(
        &mut self,
        levels: &[Level],
        floor: usize,
        dir: Verdict,
        f: &Frame,
        opts: &ModelOptions,
        slot: usize,
    ) -> Result<(), ModelReject> {
        let mut chain = std::mem::take(&mut self.chain);
        let mut used = std::mem::take(&mut self.used);
        let mut model = std::mem::take(&mut self.models[slot]);
        let r = self.build_with(levels, floor, dir, f, opts, &mut chain, &mut used, &mut model);
        self.chain = chain;
        self.used = used;
        self.models[slot] = model;
        r
    }

    #[allow(clippy::too_many_arguments)]
    fn build_with(
        &mut self,
        levels: &[Level],
        floor: usize,
        dir: Verdict,
        f: &Frame,
        opts: &ModelOptions,
        chain: &mut Vec<usize>,
        used: &mut Vec<(usize, Option<Line>)>,
        model: &mut StairModel,
    ) -> Result<(), ModelReject> {
        let b = opts.bounds;
        let nl = levels.len().min(MAX_LEVELS);
        // Which levels carry this flight's edges, nearest first.
        chain.clear();
        match dir {
            Verdict::Upstairs => chain.extend(floor + 1..nl),
            _ => chain.extend((0..=floor).rev()),
        }
        self.lines.clear();
        for &lv in chain.iter() {
            let hits = if dir == Verdict::Upstairs { &self.up_hits[lv] } else { &self.down_hits[lv] };
            let line = fit_line(hits, opts.min_edge_points);
            self.lines.push(line);
        }
        // Upstairs: consecutive levels above the floor, each with a nosing
        // one riser above the last and one tread beyond it; the first one's
        // nosing may be below the view when the wearer is right at it.
        // Downstairs: the floor's own drop edge, then the lower levels that
        // show one (every other tread may hide).
        used.clear();
        let mut prev_h = levels[floor].height_mm;
        let mut prev_c: Option<f32> = None;
        for (i, &lv) in chain.iter().enumerate() {
            let hgt = levels[lv].height_mm;
            let mut line = self.lines[i];
            if dir == Verdict::Upstairs {
                let r = hgt - prev_h;
                if r < b.riser_min_mm || r > b.riser_max_mm {
                    break;
                }
                // A nosing must lie one plausible tread beyond the last.
                if let (Some(l), Some(c)) = (line, prev_c) {
                    let gap = l.c - c;
                    if gap < 0.7 * b.tread_min_mm || gap > 1.2 * b.tread_max_mm {
                        line = None;
                    }
                }
                if line.is_none() && !used.is_empty() {
                    break;
                }
                prev_h = hgt;
            } else {
                if line.is_none() {
                    if used.is_empty() {
                        break;
                    }
                    continue;
                }
                if lv != floor && steps_between(prev_h - hgt, b).is_none() {
                    break;
                }
                prev_h = hgt;
            }
            if let Some(l) = line {
                prev_c = Some(l.c);
            }
            used.push((lv, line));
        }
        // Only a leading unseen edge is kept, and only before a seen one.
        if used.first().is_some_and(|(_, l)| l.is_none()) && used.get(1).is_none_or(|(_, l)| l.is_none()) {
            used.clear();
        }
        if used.is_empty() {
            return Err(ModelReject::NoEdges);
        }
        // One slope for the whole flight: the support-weighted mean.
        let (mut sw, mut sb) = (0.0f32, 0.0f32);
        for l in used.iter().filter_map(|(_, l)| l.as_ref()) {
            let wgt = l.n as f32 * (l.x_max - l.x_min).max(1.0);
            sw += wgt;
            sb += wgt * l.b;
        }
        let slope = sb / sw.max(1e-6);
        let cos_yaw = 1.0 / (1.0 + slope * slope).sqrt();
        let steps = &mut model.steps;
        steps.clear();
        // Heights of the levels the steps sit on, for risers going down.
        let lower_of = |i: usize| -> Option<f32> {
            // The level right below `used[i]` (the next one down the chain).
            let lv = used[i].0;
            (lv > 0).then(|| levels[lv - 1].height_mm)
        };
        for (i, (lv, line)) in used.iter().enumerate() {
            let hgt = levels[*lv].height_mm;
            let riser = match dir {
                Verdict::Upstairs => {
                    hgt - if i == 0 { levels[floor].height_mm } else { levels[used[i - 1].0].height_mm }
                }
                _ => match lower_of(i) {
                    // A hidden tread between: the drop spans two risers. A
                    // deeper drop (a stairwell seen from its top, the treads
                    // in between hidden) is a drop of unknown risers: 0.
                    Some(lo) if hgt - lo > 2.0 * b.riser_max_mm => 0.0,
                    Some(lo) => steps_between(hgt - lo, b).map_or(-1.0, |m| (hgt - lo) / m as f32),
                    None => -1.0,
                },
            };
            let Some(line) = line else {
                steps.push(Step {
                    riser_mm: riser,
                    tread_mm: 0.0,
                    horizontal_mm: 0.0,
                    vertical_mm: -hgt,
                    edge_left_mm: [0.0; 3],
                    edge_right_mm: [0.0; 3],
                    edge_points: 0,
                    edge_rms_mm: 0.0,
                    edge_seen: false,
                });
                continue;
            };
            // Perpendicular distance of the line y = c + slope·x from the camera.
            let c = median_intercept(
                if dir == Verdict::Upstairs { &self.up_hits[*lv] } else { &self.down_hits[*lv] },
                slope,
                line,
                &mut self.scratch,
            );
            let horizontal = c * cos_yaw;
            let left = f.point(line.x_min, c + slope * line.x_min, hgt);
            let right = f.point(line.x_max, c + slope * line.x_max, hgt);
            steps.push(Step {
                riser_mm: riser,
                tread_mm: 0.0,
                horizontal_mm: horizontal,
                vertical_mm: -hgt,
                edge_left_mm: left,
                edge_right_mm: right,
                edge_points: line.n,
                edge_rms_mm: line.rms,
                edge_seen: true,
            });
        }
        // Treads between consecutive nosings; going down a hidden tread
        // spreads one spacing over the steps it spans.
        for i in 0..steps.len().saturating_sub(1) {
            if !(steps[i].edge_seen && steps[i + 1].edge_seen) {
                continue;
            }
            let gap = steps[i + 1].horizontal_mm - steps[i].horizontal_mm;
            let n = match dir {
                Verdict::Upstairs => 1,
                _ => steps_between(steps[i].vertical_mm - steps[i + 1].vertical_mm, b).unwrap_or(1),
            };
            steps[i + (dir != Verdict::Upstairs) as usize].tread_mm = gap / n as f32;
        }
        // Rejection: the first step must be a plausible riser; later steps
        // that are not cut the model there.
        let plausible = |s: &Step, first: bool| {
            // Going down, an unknown riser (0) is a deep drop below a real edge.
            let unknown_ok = !first || dir != Verdict::Upstairs;
            let riser_ok =
                (s.riser_mm >= b.riser_min_mm && s.riser_mm <= b.riser_max_mm) || (unknown_ok && s.riser_mm == 0.0);
            let tread_ok = s.tread_mm == 0.0 || (s.tread_mm >= b.tread_min_mm && s.tread_mm <= b.tread_max_mm);
            riser_ok && tread_ok
        };
        if dir != Verdict::Upstairs && steps[0].riser_mm < 0.0 {
            // Nothing below the floor's edge.
            return Err(ModelReject::NoEdges);
        }
        // Later steps without a plausible drop below end the flight.
        if let Some(p) = steps.iter().position(|s| s.riser_mm < 0.0) {
            steps.truncate(p);
        }
        if !plausible(&steps[0], true) {
            return Err(ModelReject::Implausible);
        }
        let r0 = steps[0].riser_mm;
        let keep = steps
            .iter()
            .skip(1)
            .position(|s| !plausible(s, false) || (s.riser_mm > 0.0 && (s.riser_mm - r0).abs() > b.riser_spread_mm))
            .map_or(steps.len(), |p| p + 1);
        steps.truncate(keep);
        if let Some(last) = steps.last_mut() {
            if dir == Verdict::Upstairs {
                last.tread_mm = 0.0;
            }
        }
        let width =
            steps.iter().filter(|s| s.edge_seen).map(|s| dist(s.edge_left_mm, s.edge_right_mm)).fold(0.0, f32::max);
        let confidence = confidence(steps, opts);
        model.direction = dir;
        model.yaw_deg = slope.atan().to_degrees();
        model.width_mm = width;
        model.confidence = confidence;
        Ok(())
    }
}

/// A drop edge's pixel (a run's far end) moved along its ray onto its
/// level's plane: at a drop, TOF pixels mix the edge with the surface far
/// below it and lie on the ray beyond the edge, a little below the level
/// (yet within its tolerance); where the ray meets the level is where the
/// edge is. (Nosings seen from the front are not moved: there the mixing is
/// with the riser, on the near side.)
fn onto_level(p: V3, level_mm: f32) -> [f32; 2] {
    let k = level_mm / p[2];
    if p[2].abs() > 100.0 && (0.8..=1.25).contains(&k) {
        [p[0] * k, p[1] * k]
    } else {
        [p[0], p[1]]
    }
}

fn dist(a: V3, b: V3) -> f32 {
    super::norm(super::sub(a, b))
}

/// How many risers a drop of `d` mm spans (1 or 2: every other tread hides
/// when looking down a flight), if any count fits the bounds.
fn steps_between(d: f32, b: StairBounds) -> Option<usize> {
    (1..=2).find(|&m| {
        let r = d / m as f32;
        r >= b.riser_min_mm && r <= b.riser_max_mm
    })
}

/// Support (hits), fit (rms) and riser consistency, each 0..1, multiplied.
fn confidence(steps: &[Step], opts: &ModelOptions) -> f32 {
    if steps.is_empty() {
        return 0.0;
    }
    let Some(first) = steps.iter().find(|s| s.edge_seen) else { return 0.0 };
    let support = 1.0 - (-(first.edge_points as f32) / (4.0 * opts.min_edge_points as f32)).exp();
    let fit = (-(first.edge_rms_mm / 25.0).powi(2)).exp();
    let risers = || steps.iter().map(|s| s.riser_mm).filter(|r| *r > 0.0);
    let k = risers().count();
    let consistency = if k >= 2 {
        let mean = risers().sum::<f32>() / k as f32;
        let var = risers().map(|r| (r - mean).powi(2)).sum::<f32>() / k as f32;
        (-(var / 100.0)).exp().max(0.2)
    } else {
        0.8
    };
    (support * fit * consistency).clamp(0.0, 1.0)
}

/// Lines steeper than this (|slope| = tan of the yaw) are no nosing: the
/// sides of a flight or a kerb run along the forward direction.
const MAX_SLOPE: f32 = 0.84; // 40°

/// A robust line through column hits: the deterministic RANSAC line (pairs
/// of hits spread across the width) with the most hits within `band_mm`,
/// refitted by least squares on those and once more on the refit's own
/// inliers. Hits on a flight's sides, flying pixels and the odd wall hit
/// do not pull it.
fn fit_line(hits: &[[f32; 2]], min_points: usize) -> Option<Line> {
    let n = hits.len();
    if n < min_points {
        return None;
    }
    let band_mm = 12.0f32;
    let count = |b: f32, c: f32| hits.iter().filter(|p| (p[1] - (c + b * p[0])).abs() <= band_mm).count();
    let mut best: Option<(usize, f32, f32)> = None;
    // A fixed LCG: the same hits always give the same line.
    let mut state = 0x2545_f491_4f6c_dd1du64 ^ n as u64;
    let mut next = |m: usize| {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((state >> 33) as usize) % m
    };
    for _ in 0..64 {
        let (i, j) = (next(n), next(n));
        let (a, b) = (hits[i], hits[j]);
        let dx = b[0] - a[0];
        if dx.abs() < 50.0 {
            continue;
        }
        let slope = (b[1] - a[1]) / dx;
        if slope.abs() > MAX_SLOPE {
            continue;
        }
        let c = a[1] - slope * a[0];
        let k = count(slope, c);
        if best.is_none_or(|(bk, _, _)| k > bk) {
            best = Some((k, slope, c));
        }
    }
    let (_, mut b, mut c) = best?;
    let mut line = None;
    for _ in 0..2 {
        let (mut m, mut sx, mut sy, mut sxx, mut sxy) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for p in hits {
            if (p[1] - (c + b * p[0])).abs() <= band_mm {
                let (x, y) = (p[0] as f64, p[1] as f64);
                m += 1.0;
                sx += x;
                sy += y;
                sxx += x * x;
                sxy += x * y;
            }
        }
        let den = m * sxx - sx * sx;
        if m < min_points as f64 || den.abs() < 1e-9 {
            return None;
        }
        b = ((m * sxy - sx * sy) / den) as f32;
        c = ((sy - b as f64 * sx) / m) as f32;
        if b.abs() > MAX_SLOPE {
            return None;
        }
        let (mut k, mut ss, mut lo, mut hi) = (0usize, 0.0f32, f32::INFINITY, f32::NEG_INFINITY);
        for p in hits {
            let r = p[1] - (c + b * p[0]);
            if r.abs() <= band_mm {
                k += 1;
                ss += r * r;
                lo = lo.min(p[0]);
                hi = hi.max(p[0]);
            }
        }
        line = Some(Line { b, c, n: k, rms: (ss / k.max(1) as f32).sqrt(), x_min: lo, x_max: hi });
    }
    line.filter(|l| l.n >= min_points)
}

/// The line's intercept refitted under the flight's common slope: the median
/// of y − slope·x over the line's inliers.
fn median_intercept(hits: &[[f32; 2]], slope: f32, line: &Line, scratch: &mut Vec<f32>) -> f32 {
    scratch.clear();
    let thresh = (3.0 * line.rms).max(12.0);
    scratch
        .extend(hits.iter().filter(|p| (p[1] - (line.c + line.b * p[0])).abs() <= thresh).map(|p| p[1] - slope * p[0]));
    if scratch.is_empty() {
        return line.c;
    }
    let mid = scratch.len() / 2;
    let (_, med, _) = scratch.select_nth_unstable_by(mid, f32::total_cmp);
    *med
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_through_noisy_hits_ignores_outliers() {
        let mut hits: Vec<[f32; 2]> =
            (0..200).map(|i| [i as f32 * 5.0 - 500.0, 1500.0 + 0.1 * (i as f32 * 5.0 - 500.0)]).collect();
        for i in (0..200).step_by(10) {
            hits[i][1] += 300.0;
        }
        let l = fit_line(&hits, 25).unwrap();
        assert!((l.b - 0.1).abs() < 1e-3 && (l.c - 1500.0).abs() < 0.5, "{l:?}");
        assert_eq!(l.n, 180);
    }

    #[test]
    fn a_drop_of_two_risers_is_two_steps() {
        let b = StairBounds::default();
        assert_eq!(steps_between(170.0, b), Some(1));
        assert_eq!(steps_between(340.0, b), Some(2));
        assert_eq!(steps_between(40.0, b), None);
        assert_eq!(steps_between(600.0, b), None);
    }
}
