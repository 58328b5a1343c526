//! Step geometry refined on the reconstructed surface (issue 8): the depth
//! stage's flight, fitted on the coarse TOF cloud, says which levels and
//! nosings there are; where the polarization reconstruction covers them, the
//! tread heights and the riser faces are re-measured from its denser, finer
//! points, already in the polarization camera frame (no TOF extrinsic and no
//! TOF multipath bias in them).
//!
//! Per step, in the flight's horizontal frame (up, and the forward normal of
//! the nosing line):
//! - the tread's height: the robust mean height of the surface points within
//!   `band_mm` of the model's level, between its nosing and the next;
//! - the nosing's distance: the tread's near end, per window column, then
//!   the columns' median (not the riser face: nosings overhang it by up to
//!   ~30 mm);
//! - a riser follows from consecutive refined heights. Treads keep the
//!   depth stage's value: the difference of two refined nosings was worse
//!   on the tuning scenes (2.7 against 2.2 mm mean error: the TOF nosings'
//!   common bias cancels in their difference, the refined ones' scatter
//!   does not).
//!
//! Only flights going up are refined: going down the risers face away, and
//! on the tuning scenes the reconstructed treads' far ends fell 15–28 mm
//! short of the nosings and their heights 1–4 mm low (the TOF model was
//! better in both). Anything the window does not cover keeps the TOF value.
//! Pure, and no allocation once the scratch has grown to the window's size.

use stairsense_recon::{Pinhole, Roi};

use super::{cross, dot, unit, StairModel, Verdict, V3};

/// The reconstructed surface: z (mm, NaN = none) over `roi` of the
/// polarization image whose camera is `cam`, row-major (the reconstruction's
/// own output and window).
#[derive(Debug, Clone, Copy)]
pub struct Surface<'a> {
    pub depth_mm: &'a [f32],
    pub cam: Pinhole,
    pub roi: Roi,
}

/// How far from the TOF model a surface point may lie and still count.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefineOptions {
    /// Half-width of the height band around a level and of the forward band
    /// around a riser face (TOF model error plus motion between the frames).
    pub band_mm: f32,
    /// Points this close to a nosing (or, on a riser, to the levels it
    /// joins) are left out: the rounded edge belongs to neither face.
    pub margin_mm: f32,
    /// Fewer points than this on a face: that face is not refined.
    pub min_points: usize,
    /// The second pass keeps points within this of the first estimate.
    pub trim_mm: f32,
    /// Window columns a nosing needs.
    pub min_columns: usize,
    /// Beyond the last nosing seen, a tread is looked for this deep at most.
    pub max_tread_mm: f32,
}

impl Default for RefineOptions {
    fn default() -> Self {
        RefineOptions {
            band_mm: 25.0,
            margin_mm: 15.0,
            min_points: 400,
            trim_mm: 6.0,
            min_columns: 60,
            max_tread_mm: 400.0,
        }
    }
}

/// Which quantities of one step the surface re-measured.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct StepRefined {
    pub height: bool,
    pub nosing: bool,
    pub riser: bool,
}

impl StepRefined {
    pub fn any(&self) -> bool {
        self.height || self.nosing || self.riser
    }
}

/// What a refinement did, per step of the model (nearest first).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct RefineStats {
    pub steps: [StepRefined; MAX_REFINED],
    /// Surface points used (finite depth).
    pub points: usize,
    /// Steps with anything refined.
    pub refined_steps: usize,
}

/// Steps a refinement looks at (the message carries at most 16).
pub const MAX_REFINED: usize = 16;

/// Scratch sized to the largest surface seen.
#[derive(Debug, Default)]
pub struct StepRefiner {
    /// Surface points (polarization camera frame) and their window pixel.
    pts: Vec<V3>,
    /// Each point's window pixel (column, row).
    px: Vec<[u16; 2]>,
    /// Per window column: the nearest point of one tread, and its row.
    col_near: Vec<(f32, u16)>,
    /// Which face each point was taken for (`NONE`, tread `i`, `FLOOR`).
    label: Vec<u8>,
    pick: Vec<f32>,
}

const NONE: u8 = u8::MAX;
const FLOOR: u8 = 2 * MAX_REFINED as u8;

/// One face's robust position: the median of the values, then the mean of
/// those within `trim` of it. None below `min` values.
fn robust_mean(vals: &mut [f32], min: usize, trim: f32) -> Option<f32> {
    if vals.len() < min.max(1) {
        return None;
    }
    let mid = vals.len() / 2;
    let (_, med, _) = vals.select_nth_unstable_by(mid, f32::total_cmp);
    let med = *med;
    let (mut s, mut n) = (0.0f64, 0usize);
    for v in vals.iter().filter(|v| (**v - med).abs() <= trim) {
        s += f64::from(*v);
        n += 1;
    }
    (n >= min.max(1) / 2 && n > 0).then(|| (s / n as f64) as f32)
}

/// The flight's horizontal frame for an up vector (as `model::Frame`):
/// forward is the camera axis flattened, right completes it on the camera's
/// +x side; `m` is the nosing lines' forward normal for `slope` (a line
/// y = c + slope·x in (right, fwd) lies at distance c·cos(yaw)).
#[derive(Debug, Clone, Copy)]
struct Axes {
    up: V3,
    fwd: V3,
    right: V3,
    m: V3,
    slope: f32,
    cos_yaw: f32,
}

impl Axes {
    fn new(up: V3, yaw_deg: f32) -> Option<Axes> {
        let up = unit(up)?;
        let k = up[2];
        let fwd = unit([-k * up[0], -k * up[1], 1.0 - k * up[2]])?;
        let r = cross(up, fwd);
        let right = if r[0] < 0.0 { [-r[0], -r[1], -r[2]] } else { r };
        let slope = yaw_deg.to_radians().tan();
        let cos_yaw = 1.0 / (1.0 + slope * slope).sqrt();
        let m = [
            (fwd[0] - slope * right[0]) * cos_yaw,
            (fwd[1] - slope * right[1]) * cos_yaw,
            (fwd[2] - slope * right[2]) * cos_yaw,
        ];
        Some(Axes { up, fwd, right, m, slope, cos_yaw })
    }

    /// The point at lateral x on the nosing line at distance `d`, height `h`.
    fn on_line(&self, x: f32, d: f32, h: f32) -> V3 {
        let y = d / self.cos_yaw + self.slope * x;
        let (r, f, u) = (self.right, self.fwd, self.up);
        [x * r[0] + y * f[0] + h * u[0], x * r[1] + y * f[1] + h * u[1], x * r[2] + y * f[2] + h * u[2]]
    }
}

impl StepRefiner {
    pub fn new() -> StepRefiner {
        StepRefiner::default()
    }

    /// Sizes the scratch for surfaces of up to `pixels` points (so that
    /// `refine` never allocates).
    pub fn with_capacity(pixels: usize) -> StepRefiner {
        StepRefiner {
            pts: Vec::with_capacity(pixels),
            px: Vec::with_capacity(pixels),
            col_near: Vec::with_capacity(pixels.min(usize::from(u16::MAX))),
            label: Vec::with_capacity(pixels),
            pick: Vec::with_capacity(pixels),
        }
    }

    /// Refines `model` (fitted with up vector `up`, both in the polarization
    /// camera frame) on `surf` into `out` (a copy of `model` where nothing
    /// is covered).
    ///
    /// Two passes: the TOF model's levels and nosings pick each face's
    /// points, then each face is measured. Up stays the TOF model's: the
    /// reconstructed treads' own plane fits tilt by 1.5–2.6° on the tuning
    /// scenes (the TOF's up is within 0.25°).
    pub fn refine(
        &mut self,
        model: &StairModel,
        up: V3,
        surf: &Surface<'_>,
        opts: &RefineOptions,
        out: &mut StairModel,
    ) -> RefineStats {
        out.clone_from(model);
        let mut stats = RefineStats::default();
        let (roi, cam) = (surf.roi, surf.cam);
        let n = roi.len();
        let going_up = model.direction == Verdict::Upstairs;
        // Pixels are kept as u16 (no real window comes near that size).
        let too_wide = roi.width > usize::from(u16::MAX) || roi.height > usize::from(u16::MAX);
        if surf.depth_mm.len() < n || model.steps.is_empty() || !going_up || too_wide {
            return stats;
        }
        let Some(a) = Axes::new(up, model.yaw_deg) else { return stats };
        self.pts.clear();
        self.px.clear();
        for y in 0..roi.height {
            for (x, z) in surf.depth_mm[y * roi.width..(y + 1) * roi.width].iter().enumerate() {
                if z.is_finite() && *z > 0.0 {
                    let [rx, ry, _] = cam.ray((roi.col0 + x) as f64, (roi.row0 + y) as f64);
                    let (rx, ry) = (rx as f32, ry as f32);
                    self.pts.push([rx * z, ry * z, *z]);
                    self.px.push([x as u16, y as u16]);
                }
            }
        }
        stats.points = self.pts.len();
        if stats.points < opts.min_points {
            return stats;
        }
        let ns = model.steps.len().min(MAX_REFINED);
        let steps = &model.steps[..ns];
        // Pass 1: each point's face, from the TOF model.
        let floor_h = -steps[0].vertical_mm - steps[0].riser_mm;
        self.label.clear();
        for p in &self.pts {
            let (h, d) = (dot(*p, a.up), dot(*p, a.m));
            let mut l = NONE;
            for (i, s) in steps.iter().enumerate() {
                let (h0, d0) = (-s.vertical_mm, s.horizontal_mm);
                // The tread lies between its nosing and the next one beyond.
                let next = steps.get(i + 1).filter(|o| o.edge_seen).map(|o| o.horizontal_mm);
                let tread_side =
                    !s.edge_seen || (d >= d0 + opts.margin_mm && next.is_none_or(|o| d <= o - opts.margin_mm));
                if (h - h0).abs() <= opts.band_mm && tread_side {
                    l = i as u8;
                    break;
                }
            }
            if l == NONE
                && (h - floor_h).abs() <= opts.band_mm
                && (!steps[0].edge_seen || d <= steps[0].horizontal_mm - opts.margin_mm)
            {
                l = FLOOR;
            }
            self.label.push(l);
        }
        // Pass 2: each face measured.
        let mut height = [f32::NAN; MAX_REFINED];
        let mut nosing = [f32::NAN; MAX_REFINED];
        for (i, s) in steps.iter().enumerate() {
            self.pick.clear();
            let li = i as u8;
            self.pick.extend(self.pts.iter().zip(&self.label).filter(|(_, l)| **l == li).map(|(p, _)| dot(*p, a.up)));
            if let Some(hh) = robust_mean(&mut self.pick, opts.min_points, opts.trim_mm) {
                height[i] = hh;
                stats.steps[i].height = true;
            }
            if !s.edge_seen {
                continue;
            }
            // The nosing is the tread's near end (it overhangs the riser
            // face by up to ~30 mm): per window column the nearest point at
            // the tread's height, where that is not the window's own edge;
            // then the columns' median.
            let (h0, d0) = (if height[i].is_finite() { height[i] } else { -s.vertical_mm }, s.horizontal_mm);
            let far =
                steps.get(i + 1).filter(|o| o.edge_seen).map_or(d0 + 0.5 * opts.max_tread_mm, |o| o.horizontal_mm);
            self.col_near.clear();
            self.col_near.resize(roi.width, (f32::INFINITY, 0));
            for (p, q) in self.pts.iter().zip(&self.px) {
                let (h, d) = (dot(*p, a.up), dot(*p, a.m));
                if (h - h0).abs() <= opts.band_mm && d >= d0 - 2.0 * opts.band_mm && d <= far - opts.margin_mm {
                    let c = &mut self.col_near[usize::from(q[0])];
                    if d < c.0 {
                        *c = (d, q[1]);
                    }
                }
            }
            let last = roi.height.saturating_sub(1 + EDGE_ROWS);
            self.pick.clear();
            self.pick.extend(
                self.col_near
                    .iter()
                    .filter(|(d, r)| d.is_finite() && usize::from(*r) >= EDGE_ROWS && usize::from(*r) <= last)
                    .map(|(d, _)| *d),
            );
            if self.pick.len() >= opts.min_columns {
                let mid = self.pick.len() / 2;
                let (_, med, _) = self.pick.select_nth_unstable_by(mid, f32::total_cmp);
                nosing[i] = *med;
                stats.steps[i].nosing = true;
            }
        }
        self.pick.clear();
        self.pick.extend(self.pts.iter().zip(&self.label).filter(|(_, l)| **l == FLOOR).map(|(p, _)| dot(*p, a.up)));
        let floor = robust_mean(&mut self.pick, opts.min_points, opts.trim_mm);
        // Write back: a step keeps the TOF value of what the surface did not cover.
        for (i, s) in out.steps.iter_mut().take(ns).enumerate() {
            let h = if height[i].is_finite() { height[i] } else { -s.vertical_mm };
            let d = if nosing[i].is_finite() { nosing[i] } else { s.horizontal_mm };
            s.vertical_mm = -h;
            if s.edge_seen {
                s.horizontal_mm = d;
                for e in [&mut s.edge_left_mm, &mut s.edge_right_mm] {
                    *e = a.on_line(dot(*e, a.right), d, h);
                }
            }
        }
        for i in 0..ns {
            let below = if i == 0 { floor } else { Some(height[i - 1]).filter(|h| h.is_finite()) };
            if let (true, Some(lo)) = (height[i].is_finite(), below) {
                if out.steps[i].riser_mm > 0.0 {
                    out.steps[i].riser_mm = height[i] - lo;
                    stats.steps[i].riser = true;
                }
            }
        }
        stats.refined_steps = stats.steps[..ns].iter().filter(|s| s.any()).count();
        stats
    }
}

/// A tread's near end this close to the window's top or bottom row is the window's edge, not the nosing.
const EDGE_ROWS: usize = 3;

/// `model` (fitted with `up`) seen from another pose of the same camera:
/// `apply` maps points, `rotate` directions. Returns the new up; the steps'
/// distances are re-taken from their moved nosings.
pub fn model_moved(
    model: &StairModel,
    up: V3,
    apply: impl Fn(V3) -> V3,
    rotate: impl Fn(V3) -> V3,
    out: &mut StairModel,
) -> V3 {
    out.clone_from(model);
    let up2 = rotate(up);
    let Some(a) = Axes::new(up2, model.yaw_deg) else { return up2 };
    let origin_h = dot(apply([0.0; 3]), a.up);
    for s in out.steps.iter_mut() {
        if s.edge_seen {
            s.edge_left_mm = apply(s.edge_left_mm);
            s.edge_right_mm = apply(s.edge_right_mm);
            let mid = [0, 1, 2].map(|k| 0.5 * (s.edge_left_mm[k] + s.edge_right_mm[k]));
            s.vertical_mm = -dot(mid, a.up);
            s.horizontal_mm = dot(mid, a.m);
        } else {
            s.vertical_mm -= origin_h;
        }
    }
    up2
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::depth::Step;

    const FX: f64 = 1846.0;

    /// A surface on a whole `w`×`h` image with principal point (cx, cy).
    fn window(depth: &[f32], w: usize, h: usize, cx: f64, cy: f64) -> Surface<'_> {
        Surface {
            depth_mm: depth,
            cam: Pinhole { width: w, height: h, fx: FX, fy: FX, cx, cy },
            roi: Roi { col0: 0, row0: 0, width: w, height: h },
        }
    }

    /// Camera height above the floor.
    const CAM_H: f32 = 600.0;

    /// Depth of an ideal upstairs flight (camera level, first riser 1200 mm
    /// ahead, 170 mm risers, 280 mm treads) on a window.
    fn flight_depth(w: usize, h: usize, cx: f64, cy: f64, offset_mm: f32) -> Vec<f32> {
        let cam_h = f64::from(CAM_H);
        let mut out = vec![f32::NAN; w * h];
        for y in 0..h {
            for x in 0..w {
                // Camera y down, z forward; world height = -y_cam.
                let (rx, ry) = ((x as f64 - cx) / FX, (y as f64 - cy) / FX);
                let mut best = f64::INFINITY;
                for k in 0..6 {
                    let d_riser = 1200.0 + 280.0 * k as f64 + f64::from(offset_mm);
                    let (lo, hi) = (170.0 * k as f64, 170.0 * (k + 1) as f64);
                    // Riser plane z = d_riser.
                    let hgt = cam_h - ry * d_riser;
                    if hgt >= lo && hgt <= hi && d_riser < best {
                        best = d_riser;
                    }
                    // Tread k+1 at height hi, between d_riser and the next riser.
                    if ry > 0.0 {
                        let t = (cam_h - hi) / ry;
                        if t >= d_riser && t <= d_riser + 280.0 && t < best {
                            best = t;
                        }
                    }
                }
                let _ = rx;
                if best.is_finite() {
                    out[y * w + x] = best as f32;
                }
            }
        }
        out
    }

    fn step(k: usize, err_h: f32, err_d: f32) -> Step {
        let h = -CAM_H + 170.0 * (k + 1) as f32;
        let d = 1200.0 + 280.0 * k as f32;
        Step {
            riser_mm: 170.0 + if k == 0 { err_h } else { 0.0 },
            tread_mm: 280.0,
            horizontal_mm: d + err_d,
            vertical_mm: -(h + err_h),
            edge_left_mm: [-300.0, -(h + err_h), d + err_d],
            edge_right_mm: [300.0, -(h + err_h), d + err_d],
            edge_points: 100,
            edge_rms_mm: 5.0,
            edge_seen: true,
        }
    }

    #[test]
    fn a_biased_tof_model_is_pulled_onto_the_surface() {
        let (w, h) = (600usize, 500usize);
        // A window low in the image: it sees the top of the first riser, the
        // first tread, the second riser and the front of the second tread.
        let (cx, cy) = (300.0, -295.0);
        let depth = flight_depth(w, h, cx, cy, 0.0);
        let surf = window(&depth, w, h, cx, cy);
        let mut model = StairModel::empty();
        model.direction = Verdict::Upstairs;
        for k in 0..3 {
            model.steps.push(step(k, 8.0, -12.0));
        }
        let mut out = StairModel::empty();
        let mut r = StepRefiner::with_capacity(w * h);
        let st = r.refine(&model, [0.0, -1.0, 0.0], &surf, &RefineOptions::default(), &mut out);
        for k in 0..2 {
            assert!(st.steps[k].height && st.steps[k].nosing, "step {k}: {st:?}");
            let s = &out.steps[k];
            let truth_h = -CAM_H + 170.0 * (k + 1) as f32;
            assert!((-s.vertical_mm - truth_h).abs() < 0.5, "step {k}: {s:?}");
            assert!((s.horizontal_mm - (1200.0 + 280.0 * k as f32)).abs() < 0.5, "step {k}: {s:?}");
            // The edge ends moved with the nosing.
            assert!((s.edge_left_mm[2] - s.horizontal_mm).abs() < 0.5 && (s.edge_left_mm[1] + truth_h).abs() < 0.5);
        }
        // The floor is outside the window: the first riser keeps the TOF value.
        assert!(!st.steps[0].riser && out.steps[0].riser_mm == model.steps[0].riser_mm, "{st:?}");
        assert!(st.steps[1].riser && (out.steps[1].riser_mm - 170.0).abs() < 0.5, "{:?}", out.steps[1]);
        assert_eq!(out.steps[0].tread_mm, model.steps[0].tread_mm);
        // The third step is out of the window.
        let (a, b) = (out.steps[2], model.steps[2]);
        assert!(!st.steps[2].any(), "{st:?}");
        assert!((a.vertical_mm - b.vertical_mm).abs() < 0.01 && (a.horizontal_mm - b.horizontal_mm).abs() < 0.01);
        assert!((0..3).all(|k| (a.edge_left_mm[k] - b.edge_left_mm[k]).abs() < 0.01), "{a:?} vs {b:?}");
    }

    #[test]
    fn what_the_window_does_not_cover_keeps_the_tof_value() {
        let (w, h) = (100usize, 80usize);
        let depth = vec![f32::NAN; w * h];
        let surf = window(&depth, w, h, 50.0, 40.0);
        let mut model = StairModel::empty();
        model.direction = Verdict::Upstairs;
        model.steps.push(step(0, 8.0, -12.0));
        let mut out = StairModel::empty();
        let st = StepRefiner::new().refine(&model, [0.0, -1.0, 0.0], &surf, &RefineOptions::default(), &mut out);
        assert_eq!(st.refined_steps, 0);
        assert_eq!(out, model);
    }

    #[test]
    fn a_flight_going_down_is_left_as_the_tof_saw_it() {
        let (w, h) = (600usize, 500usize);
        let depth = flight_depth(w, h, 300.0, -295.0, 0.0);
        let surf = window(&depth, w, h, 300.0, -295.0);
        let mut model = StairModel::empty();
        model.direction = Verdict::Downstairs;
        model.steps.push(step(0, 8.0, -12.0));
        let mut out = StairModel::empty();
        let st = StepRefiner::new().refine(&model, [0.0, -1.0, 0.0], &surf, &RefineOptions::default(), &mut out);
        assert_eq!(st.refined_steps, 0);
        assert_eq!(out, model);
    }

    #[test]
    fn a_short_surface_or_no_flight_refines_nothing() {
        let depth = vec![1000.0f32; 10];
        let surf = window(&depth, 100, 100, 50.0, 50.0);
        let mut model = StairModel::empty();
        model.direction = Verdict::Upstairs;
        model.steps.push(step(0, 0.0, 0.0));
        let mut out = StairModel::empty();
        let st = StepRefiner::new().refine(&model, [0.0, -1.0, 0.0], &surf, &RefineOptions::default(), &mut out);
        assert_eq!((st.points, st.refined_steps), (0, 0));
        assert_eq!(out, model);
    }
}
