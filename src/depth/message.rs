//! A depth result as the `stairs` message subscribers read: verdicts
//! mapped to `VERDICT_*`, the reason to `REASON_*`, steps with their flags,
//! and the foot-frame distances when the rig has a foot frame.

use stairsense_drivers::Transform;
use stairsense_msgs::{
    StairStep, StairsMsg, MAX_STEPS, REASON_FLOOR_OUT_OF_VIEW, REASON_IMPLAUSIBLE_STEPS, REASON_NONE, REASON_NO_DEPTH,
    REASON_NO_EDGES, REASON_NO_FLOOR, REASON_NO_SURFACES, REASON_SINGLE_LEVEL, STAIRS_FLAG_FROM_DEPTH,
    STAIRS_FLAG_GEOMETRY_VALID, STAIRS_FLAG_TRUNCATED, STEP_FLAG_EDGE_SEEN, STEP_FLAG_FOOT_VALID,
    STEP_FLAG_RISER_MEASURED, STEP_FLAG_TREAD_MEASURED, VERDICT_DOWNSTAIRS, VERDICT_NONE, VERDICT_UNKNOWN,
    VERDICT_UPSTAIRS,
};

use super::{DepthResult, NoStairs, StairModel, Step, Verdict};

pub fn verdict_code(v: Verdict) -> u8 {
    match v {
        Verdict::None => VERDICT_NONE,
        Verdict::Upstairs => VERDICT_UPSTAIRS,
        Verdict::Downstairs => VERDICT_DOWNSTAIRS,
    }
}

pub fn reason_code(r: NoStairs) -> u8 {
    match r {
        NoStairs::None => REASON_NONE,
        NoStairs::NoDepth => REASON_NO_DEPTH,
        NoStairs::NoSurfaces => REASON_NO_SURFACES,
        NoStairs::NoFloor => REASON_NO_FLOOR,
        NoStairs::FloorOutOfView => REASON_FLOOR_OUT_OF_VIEW,
        NoStairs::SingleLevel => REASON_SINGLE_LEVEL,
        NoStairs::NoEdges => REASON_NO_EDGES,
        NoStairs::ImplausibleSteps => REASON_IMPLAUSIBLE_STEPS,
    }
}

/// Fills `m` from `r` (the TOF frame captured at `tof_capture_ns`); `seq`
/// and `publish_ns` are the publisher's. `stability_k` scales the verdict
/// confidence: a verdict held for 2k frames counts as certain.
pub fn fill_stairs(
    m: &mut StairsMsg,
    r: &DepthResult,
    tof_capture_ns: u64,
    foot_from_pol: Option<&Transform>,
    stability_k: u32,
) {
    m.capture_ns = tof_capture_ns;
    m.verdict = r.stable.map_or(VERDICT_UNKNOWN, verdict_code);
    m.raw_verdict = verdict_code(r.verdict);
    m.reason = reason_code(r.reason);
    m.stable_frames = r.stable_frames;
    m.verdict_confidence =
        if r.stable.is_some() { (r.stable_frames as f32 / (2 * stability_k.max(1)) as f32).min(1.0) } else { 0.0 };
    m.step_count = 0;
    m.flags = 0;
    m.yaw_deg = 0.0;
    m.width_mm = 0.0;
    m.confidence = 0.0;
    m.steps = [StairStep::ZERO; MAX_STEPS];
    let Some(model) = &r.model else { return };
    fill_geometry(m, model, foot_from_pol);
}

/// The flight's geometry into `m` (steps, yaw, width, confidence, the
/// geometry flags); the verdict fields are left as they are.
pub fn fill_geometry(m: &mut StairsMsg, model: &StairModel, foot_from_pol: Option<&Transform>) {
    m.steps = [StairStep::ZERO; MAX_STEPS];
    m.flags = STAIRS_FLAG_GEOMETRY_VALID | STAIRS_FLAG_FROM_DEPTH;
    if model.steps.len() > MAX_STEPS {
        m.flags |= STAIRS_FLAG_TRUNCATED;
    }
    m.yaw_deg = model.yaw_deg;
    m.width_mm = model.width_mm;
    m.confidence = model.confidence;
    for (dst, s) in m.steps.iter_mut().zip(&model.steps) {
        *dst = step(s, foot_from_pol);
    }
    m.step_count = model.steps.len().min(MAX_STEPS) as u8;
}

fn step(s: &Step, foot_from_pol: Option<&Transform>) -> StairStep {
    let mut flags = 0;
    if s.edge_seen {
        flags |= STEP_FLAG_EDGE_SEEN;
    }
    if s.tread_mm > 0.0 {
        flags |= STEP_FLAG_TREAD_MEASURED;
    }
    if s.riser_mm > 0.0 {
        flags |= STEP_FLAG_RISER_MEASURED;
    }
    let mut out = StairStep {
        riser_mm: s.riser_mm,
        tread_mm: s.tread_mm,
        edge_distance_horizontal_mm: s.horizontal_mm,
        edge_distance_vertical_mm: s.vertical_mm,
        edge_left_mm: s.edge_left_mm,
        edge_right_mm: s.edge_right_mm,
        foot_horizontal_mm: 0.0,
        foot_vertical_mm: 0.0,
        flags,
    };
    if let (Some(t), true) = (foot_from_pol, s.edge_seen) {
        let f = |p: [f32; 3]| t.apply([p[0] as f64, p[1] as f64, p[2] as f64]);
        let (a, b) = (f(s.edge_left_mm), f(s.edge_right_mm));
        // Distance from the foot's origin to the nosing line, in its x–y plane.
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len = (dx * dx + dy * dy).sqrt();
        if len > 1.0 {
            out.foot_horizontal_mm = ((a[0] * dy - a[1] * dx).abs() / len) as f32;
            out.foot_vertical_mm = (0.5 * (a[2] + b[2])) as f32;
            out.flags |= STEP_FLAG_FOOT_VALID;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::depth::StairModel;

    #[test]
    fn a_model_fills_steps_flags_and_foot_distances() {
        let mut r = DepthResult::empty();
        r.verdict = Verdict::Upstairs;
        r.stable = Some(Verdict::Upstairs);
        r.stable_frames = 3;
        let mut model = StairModel::empty();
        model.direction = Verdict::Upstairs;
        model.steps.push(Step {
            riser_mm: 170.0,
            tread_mm: 280.0,
            horizontal_mm: 1500.0,
            vertical_mm: 1030.0,
            edge_left_mm: [-400.0, 900.0, 1400.0],
            edge_right_mm: [400.0, 900.0, 1400.0],
            edge_points: 300,
            edge_rms_mm: 3.0,
            edge_seen: true,
        });
        r.model = Some(model);
        // The foot 1.2 m below the camera, x forward (camera z), z up (−camera y).
        let foot = Transform {
            rotation: [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]],
            translation_mm: [0.0, 0.0, 1200.0],
        };
        let mut m = StairsMsg::ZERO;
        fill_stairs(&mut m, &r, 42, Some(&foot), 3);
        assert_eq!((m.verdict, m.raw_verdict, m.reason, m.step_count), (VERDICT_UPSTAIRS, VERDICT_UPSTAIRS, 0, 1));
        assert_eq!(m.capture_ns, 42);
        assert!((m.verdict_confidence - 0.5).abs() < 1e-6);
        let s = m.steps[0];
        assert_eq!(
            s.flags,
            STEP_FLAG_EDGE_SEEN | STEP_FLAG_TREAD_MEASURED | STEP_FLAG_RISER_MEASURED | STEP_FLAG_FOOT_VALID
        );
        assert!((s.foot_horizontal_mm - 1400.0).abs() < 1e-3, "{}", s.foot_horizontal_mm);
        assert!((s.foot_vertical_mm - 300.0).abs() < 1e-3, "{}", s.foot_vertical_mm);
        assert_eq!(m.flags, STAIRS_FLAG_GEOMETRY_VALID | STAIRS_FLAG_FROM_DEPTH);
    }

    #[test]
    fn no_result_yet_is_unknown_and_no_model_has_no_geometry() {
        let mut r = DepthResult::empty();
        r.reason = NoStairs::SingleLevel;
        let mut m = StairsMsg::ZERO;
        fill_stairs(&mut m, &r, 1, None, 3);
        assert_eq!(
            (m.verdict, m.raw_verdict, m.reason, m.step_count, m.flags),
            (VERDICT_UNKNOWN, VERDICT_NONE, 5, 0, 0)
        );
    }
}
