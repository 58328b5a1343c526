//! Subscriber-facing message types that the stairsense daemon publishes over
//! iceoryx2 shared memory.
//!
//! This crate is what a subscriber links against: it has no drivers and no
//! ONNX Runtime, only `iceoryx2` (for the [`ZeroCopySend`] derive) and `libc`
//! (for [`monotonic_ns`]).
//!
//! # Services
//!
//! Every service name is relative to a prefix, `stairsense/` by default
//! (`<prefix>polar`, `<prefix>stairs`, …):
//!
//! | service | payload | user header |
//! | --- | --- | --- |
//! | [`SERVICE_POLAR`] | `[f32]`: [`PolarHeader::planes`] planes of `width*height` f32, row-major, in the order [`PLANE_INTENSITY`], [`PLANE_DOP`], [`PLANE_AOP`] | [`PolarHeader`] |
//! | [`SERVICE_STAIRS`] | [`StairsMsg`] | none |
//! | [`SERVICE_HEALTH`] | [`HealthMsg`] | none |
//! | [`SERVICE_EVENTS`] | event service: after each sample the daemon notifies [`EVENT_POLAR`], [`EVENT_STAIRS`] or [`EVENT_HEALTH`] | |
//!
//! # Layout rules
//!
//! Every type is `#[repr(C)]`, has no implicit padding (padding is spelled out
//! as `_reserved*` fields, always zero), and carries an iceoryx2 type name
//! `stairsense/v<MSG_VERSION>/<Type>` so that separate binaries, the Python
//! binding and C/C++ subscribers agree on it. A change of layout bumps
//! [`MSG_VERSION`] and therefore the type names: an old subscriber then fails
//! to open the service with an incompatible-type error instead of misreading
//! bytes. `include/stairsense_msgs.h` mirrors the layout for C and C++; the
//! crate's `layout` test checks both against each other.
//!
//! # Clocks and units
//!
//! Every `*_ns` timestamp is `CLOCK_MONOTONIC` of the daemon's host in
//! nanoseconds ([`monotonic_ns`] reads the same clock), so a subscriber on the
//! same host gets its receive latency as `monotonic_ns() - publish_ns`.
//! Lengths are millimetres (`*_mm`), angles degrees (`*_deg`) unless a field
//! says otherwise. 3-D points are in the optical frame of the left
//! polarization camera: x right, y down, z forward.

use iceoryx2::prelude::ZeroCopySend;

/// Layout version of every message here; part of each iceoryx2 type name.
pub const MSG_VERSION: u32 = 2;

/// Default service prefix of the daemon.
pub const DEFAULT_PREFIX: &str = "stairsense/";

/// Service of the polarization products (`[f32]` slice + [`PolarHeader`]).
pub const SERVICE_POLAR: &str = "polar";
/// Service of the stair verdict and geometry ([`StairsMsg`]).
pub const SERVICE_STAIRS: &str = "stairs";
/// Service of the daemon's health ([`HealthMsg`]).
pub const SERVICE_HEALTH: &str = "health";
/// Event service: woken after every publish on the other services.
pub const SERVICE_EVENTS: &str = "events";

/// Event id notified on [`SERVICE_EVENTS`] after a `polar` sample was sent.
pub const EVENT_POLAR: usize = 1;
/// Event id notified after a `stairs` sample was sent.
pub const EVENT_STAIRS: usize = 2;
/// Event id notified after a `health` sample was sent.
pub const EVENT_HEALTH: usize = 3;
/// Event id iceoryx2 emits when a notifier (the daemon) was dropped cleanly.
pub const EVENT_PUBLISHER_GONE: usize = 14;
/// Event id iceoryx2 emits when a notifier's process died (found by dead-node cleanup).
pub const EVENT_PUBLISHER_DEAD: usize = 15;
/// Largest event id used on [`SERVICE_EVENTS`].
pub const EVENT_ID_MAX: usize = 15;

/// iceoryx2 type name of [`PolarHeader`].
pub const TYPE_NAME_POLAR_HEADER: &str = "stairsense/v2/PolarHeader";
/// iceoryx2 type name of [`StairsMsg`].
pub const TYPE_NAME_STAIRS_MSG: &str = "stairsense/v2/StairsMsg";
/// iceoryx2 type name of [`HealthMsg`].
pub const TYPE_NAME_HEALTH_MSG: &str = "stairsense/v2/HealthMsg";
/// iceoryx2 type name of the `polar` slice element (Rust's name of `f32`).
pub const TYPE_NAME_POLAR_ELEMENT: &str = "f32";

/// `service_name(prefix, SERVICE_POLAR)` → `"stairsense/polar"`.
pub fn service_name(prefix: &str, service: &str) -> String {
    let mut s = String::with_capacity(prefix.len() + service.len());
    s.push_str(prefix);
    s.push_str(service);
    s
}

/// `CLOCK_MONOTONIC` in nanoseconds: the clock of every `*_ns` field.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    if rc != 0 {
        return 0;
    }
    (ts.tv_sec as u64).wrapping_mul(1_000_000_000).wrapping_add(ts.tv_nsec as u64)
}

// ---------------------------------------------------------------- polar

/// Index of the intensity plane (s0/2, raw code units) in the `polar` slice.
pub const PLANE_INTENSITY: u32 = 0;
/// Index of the degree-of-linear-polarization plane (0..1).
pub const PLANE_DOP: u32 = 1;
/// Index of the angle-of-linear-polarization plane (radians, [0, π)).
pub const PLANE_AOP: u32 = 2;
/// Planes the daemon publishes today.
pub const POLAR_PLANES: u32 = 3;

/// Pipeline stages timed in [`PolarHeader`]: index into `stage_start_ns` / `stage_end_ns`.
pub const STAGE_ACQUISITION: usize = 0;
/// Pairing of the left/right (and TOF) frames.
pub const STAGE_PAIRING: usize = 1;
/// The polarization core (Stokes, DoP, AoP).
pub const STAGE_POLAR: usize = 2;
/// Writing into shared memory and sending.
pub const STAGE_PUBLISH: usize = 3;
/// Number of timed stages in [`PolarHeader`].
pub const POLAR_STAGES: usize = 4;

/// User header of every `polar` sample. The payload is a `[f32]` slice of
/// `planes * width * height` elements: plane `p` starts at element
/// `p * width * height`, rows top to bottom, pixels left to right.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("stairsense/v2/PolarHeader")]
pub struct PolarHeader {
    /// [`MSG_VERSION`] of the publisher.
    pub version: u32,
    /// Number of f32 planes in the payload ([`POLAR_PLANES`] today).
    pub planes: u32,
    /// Sequence number of the published frame, +1 per sample; a gap means the
    /// daemon skipped frames (a subscriber that is too slow loses the oldest
    /// samples instead, which it also sees as a gap).
    pub seq: u64,
    /// `CLOCK_MONOTONIC` ns when the host received the source frame (`FrameMeta::host_rx_ns`).
    pub capture_ns: u64,
    /// `CLOCK_MONOTONIC` ns just before the sample was sent.
    pub publish_ns: u64,
    /// Width of every product plane, pixels (1224 for the full IMX250MZR angle image).
    pub width: u32,
    /// Height of every product plane, pixels.
    pub height: u32,
    /// Mosaic layout of the source frame, row-major angles in degrees
    /// ((0,0), (0,1), (1,0), (1,1)), e.g. `[90, 45, 135, 0]` for the IMX250MZR.
    pub layout_deg: [u16; 4],
    /// Index of the source stream (0 = pol_left, 1 = pol_right; as `StreamId::index`).
    pub stream: u32,
    /// Always 0.
    pub _reserved0: u32,
    /// `CLOCK_MONOTONIC` ns when each stage started, by `STAGE_*` index; 0 = not timed.
    pub stage_start_ns: [u64; POLAR_STAGES],
    /// `CLOCK_MONOTONIC` ns when each stage ended, by `STAGE_*` index; 0 = not timed.
    pub stage_end_ns: [u64; POLAR_STAGES],
}

impl PolarHeader {
    pub const ZERO: PolarHeader = PolarHeader {
        version: MSG_VERSION,
        planes: POLAR_PLANES,
        seq: 0,
        capture_ns: 0,
        publish_ns: 0,
        width: 0,
        height: 0,
        layout_deg: [0; 4],
        stream: 0,
        _reserved0: 0,
        stage_start_ns: [0; POLAR_STAGES],
        stage_end_ns: [0; POLAR_STAGES],
    };

    /// Elements of one plane.
    pub fn plane_len(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// Elements of the whole payload.
    pub fn payload_len(&self) -> usize {
        self.plane_len() * self.planes as usize
    }
}

impl Default for PolarHeader {
    fn default() -> Self {
        Self::ZERO
    }
}

// ---------------------------------------------------------------- stairs

/// [`StairsMsg::verdict`]: not decided yet (start-up, sensors missing).
pub const VERDICT_UNKNOWN: u8 = 0;
/// No stairs ahead.
pub const VERDICT_NONE: u8 = 1;
/// Stairs going up ahead.
pub const VERDICT_UPSTAIRS: u8 = 2;
/// Stairs going down ahead.
pub const VERDICT_DOWNSTAIRS: u8 = 3;

/// [`StairsMsg::flags`]: the step geometry (`steps`, `yaw_deg`, `width_mm`) is valid.
pub const STAIRS_FLAG_GEOMETRY_VALID: u32 = 1 << 0;
/// The geometry comes from the TOF depth image.
pub const STAIRS_FLAG_FROM_DEPTH: u32 = 1 << 1;
/// The geometry comes from polarization (shape from polarization / stereo).
pub const STAIRS_FLAG_FROM_POLARIZATION: u32 = 1 << 2;
/// Depth geometry was refined with polarization (edges, normals).
pub const STAIRS_FLAG_REFINED_BY_POLARIZATION: u32 = 1 << 3;
/// More steps were seen than [`MAX_STEPS`]; only the nearest are listed.
pub const STAIRS_FLAG_TRUNCATED: u32 = 1 << 4;

/// [`StairStep::flags`]: the nosing was seen; without it (the wearer is
/// right at the step, its edge below the view) only `riser_mm` and the
/// vertical distance are valid.
pub const STEP_FLAG_EDGE_SEEN: u32 = 1 << 0;
/// `tread_mm` was measured (the next nosing was seen too).
pub const STEP_FLAG_TREAD_MEASURED: u32 = 1 << 1;
/// `riser_mm` was measured; clear for a deep drop of unknown risers.
pub const STEP_FLAG_RISER_MEASURED: u32 = 1 << 2;
/// The foot-frame distances are valid (the rig has `foot_from_pol`).
pub const STEP_FLAG_FOOT_VALID: u32 = 1 << 3;

/// [`StairsMsg::reason`]: why the verdict is "none" (0 when it is not).
pub const REASON_NONE: u8 = 0;
pub const REASON_NO_DEPTH: u8 = 1;
pub const REASON_NO_SURFACES: u8 = 2;
pub const REASON_NO_FLOOR: u8 = 3;
pub const REASON_FLOOR_OUT_OF_VIEW: u8 = 4;
pub const REASON_SINGLE_LEVEL: u8 = 5;
pub const REASON_NO_EDGES: u8 = 6;
pub const REASON_IMPLAUSIBLE_STEPS: u8 = 7;
/// No depth frame was paired with this frame.
pub const REASON_NO_TOF: u8 = 8;

/// Steps a [`StairsMsg`] can carry.
pub const MAX_STEPS: usize = 16;

/// One step, nearest first. Edge points are the ends of the step's nosing
/// (front edge of its tread), in the left polarization camera's optical frame.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("stairsense/v2/StairStep")]
pub struct StairStep {
    /// Height of the riser below this step's nosing, mm (positive up, also for downstairs).
    pub riser_mm: f32,
    /// Depth of this step's tread, mm.
    pub tread_mm: f32,
    /// Horizontal distance from the camera to the nosing, along the walking direction, mm.
    pub edge_distance_horizontal_mm: f32,
    /// Vertical distance from the camera to the nosing, mm (positive = nosing below the camera).
    pub edge_distance_vertical_mm: f32,
    /// Left end of the nosing, (x, y, z) mm.
    pub edge_left_mm: [f32; 3],
    /// Right end of the nosing, (x, y, z) mm.
    pub edge_right_mm: [f32; 3],
    /// The nosing's horizontal and vertical distance from the foot frame
    /// (rig `foot_from_pol`), mm; 0 without one (`STEP_FLAG_FOOT_VALID` clear).
    pub foot_horizontal_mm: f32,
    pub foot_vertical_mm: f32,
    /// `STEP_FLAG_*` bits.
    pub flags: u32,
}

impl StairStep {
    pub const ZERO: StairStep = StairStep {
        riser_mm: 0.0,
        tread_mm: 0.0,
        edge_distance_horizontal_mm: 0.0,
        edge_distance_vertical_mm: 0.0,
        edge_left_mm: [0.0; 3],
        edge_right_mm: [0.0; 3],
        foot_horizontal_mm: 0.0,
        foot_vertical_mm: 0.0,
        flags: 0,
    };
}

/// The stair verdict and geometry of one frame (`stairs` service).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("stairsense/v2/StairsMsg")]
pub struct StairsMsg {
    /// [`MSG_VERSION`] of the publisher.
    pub version: u32,
    /// One of `VERDICT_*`.
    pub verdict: u8,
    /// Valid entries in `steps` (0..=[`MAX_STEPS`]).
    pub step_count: u8,
    /// One of `REASON_*`: why this frame's own verdict is "none".
    pub reason: u8,
    /// This frame's own verdict (`VERDICT_*`) before the stability filter.
    pub raw_verdict: u8,
    /// Sequence number, +1 per sample.
    pub seq: u64,
    /// `CLOCK_MONOTONIC` ns when the host received the (newest) source frame.
    pub capture_ns: u64,
    /// `CLOCK_MONOTONIC` ns just before the sample was sent.
    pub publish_ns: u64,
    /// Confidence of `verdict`, 0..1.
    pub verdict_confidence: f32,
    /// Consecutive frames with this same verdict.
    pub stable_frames: u32,
    /// Yaw of the stair edges relative to the camera's x axis, degrees (positive = turning right).
    pub yaw_deg: f32,
    /// Width of the stairs along the nosing, mm.
    pub width_mm: f32,
    /// Confidence of the geometry, 0..1.
    pub confidence: f32,
    /// `STAIRS_FLAG_*` bits.
    pub flags: u32,
    /// The first `step_count` entries are valid, nearest first; the rest are zero.
    pub steps: [StairStep; MAX_STEPS],
}

impl StairsMsg {
    pub const ZERO: StairsMsg = StairsMsg {
        version: MSG_VERSION,
        verdict: VERDICT_UNKNOWN,
        step_count: 0,
        reason: REASON_NONE,
        raw_verdict: VERDICT_UNKNOWN,
        seq: 0,
        capture_ns: 0,
        publish_ns: 0,
        verdict_confidence: 0.0,
        stable_frames: 0,
        yaw_deg: 0.0,
        width_mm: 0.0,
        confidence: 0.0,
        flags: 0,
        steps: [StairStep::ZERO; MAX_STEPS],
    };

    /// The valid steps.
    pub fn steps(&self) -> &[StairStep] {
        &self.steps[..(self.step_count as usize).min(MAX_STEPS)]
    }

    /// Name of a `REASON_*` value ("none", "no_depth", …, "invalid").
    pub fn reason_name(reason: u8) -> &'static str {
        match reason {
            REASON_NONE => "none",
            REASON_NO_DEPTH => "no_depth",
            REASON_NO_SURFACES => "no_surfaces",
            REASON_NO_FLOOR => "no_floor",
            REASON_FLOOR_OUT_OF_VIEW => "floor_out_of_view",
            REASON_SINGLE_LEVEL => "single_level",
            REASON_NO_EDGES => "no_edges",
            REASON_IMPLAUSIBLE_STEPS => "implausible_steps",
            REASON_NO_TOF => "no_tof",
            _ => "invalid",
        }
    }

    /// Name of a `VERDICT_*` value ("unknown", "none", "upstairs", "downstairs", "invalid").
    pub fn verdict_name(verdict: u8) -> &'static str {
        match verdict {
            VERDICT_UNKNOWN => "unknown",
            VERDICT_NONE => "none",
            VERDICT_UPSTAIRS => "upstairs",
            VERDICT_DOWNSTAIRS => "downstairs",
            _ => "invalid",
        }
    }
}

impl Default for StairsMsg {
    fn default() -> Self {
        Self::ZERO
    }
}

// ---------------------------------------------------------------- health

/// Sensors in [`HealthMsg::sensors`], indexed like `StreamId::index`.
pub const SENSOR_POL_LEFT: usize = 0;
pub const SENSOR_POL_RIGHT: usize = 1;
pub const SENSOR_TOF_DEPTH: usize = 2;
pub const SENSOR_TOF_IR: usize = 3;
/// Entries of [`HealthMsg::sensors`].
pub const MAX_SENSORS: usize = 4;
/// Names of the sensors by index (as `StreamId::name`).
pub const SENSOR_NAMES: [&str; MAX_SENSORS] = ["pol_left", "pol_right", "tof_depth", "tof_ir"];

/// [`SensorHealth::state`], the same order as `SourceState`.
pub const SENSOR_IDLE: u8 = 0;
pub const SENSOR_STREAMING: u8 = 1;
pub const SENSOR_STALLED: u8 = 2;
pub const SENSOR_DISCONNECTED: u8 = 3;
pub const SENSOR_RECONNECTING: u8 = 4;
pub const SENSOR_ENDED: u8 = 5;

/// Name of a `SENSOR_*` state value.
pub fn sensor_state_name(state: u8) -> &'static str {
    match state {
        SENSOR_IDLE => "idle",
        SENSOR_STREAMING => "streaming",
        SENSOR_STALLED => "stalled",
        SENSOR_DISCONNECTED => "disconnected",
        SENSOR_RECONNECTING => "reconnecting",
        SENSOR_ENDED => "ended",
        _ => "invalid",
    }
}

/// One sensor stream's state and counters (since daemon start).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("stairsense/v2/SensorHealth")]
pub struct SensorHealth {
    /// 1 when the rig has this sensor configured, 0 otherwise (then the rest is zero).
    pub present: u8,
    /// One of `SENSOR_*` states.
    pub state: u8,
    /// Always 0.
    pub _reserved0: [u8; 2],
    /// Delivered frames per second over the last health period.
    pub fps: f32,
    /// Frames delivered by the source.
    pub delivered: u64,
    /// Frames lost before delivery (device drops, no free buffer).
    pub dropped: u64,
    /// Frames delivered incomplete or with a size mismatch, skipped.
    pub incomplete: u64,
    /// Times waiting for a frame timed out.
    pub timeouts: u64,
    /// Completed reconnects.
    pub reconnects: u64,
}

/// Entries of [`HealthMsg::stages`].
pub const MAX_STAGES: usize = 8;
/// Bytes of [`StageHealth::name`].
pub const STAGE_NAME_LEN: usize = 16;
/// Bytes of [`HealthMsg::last_error`].
pub const LAST_ERROR_LEN: usize = 128;

/// One pipeline stage's timing over the last health period, and counters since start.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("stairsense/v2/StageHealth")]
pub struct StageHealth {
    /// Stage name, UTF-8, NUL-padded (no NUL when it fills all 16 bytes).
    pub name: [u8; STAGE_NAME_LEN],
    /// Median time per frame, µs.
    pub p50_us: f32,
    /// 99th percentile time per frame, µs.
    pub p99_us: f32,
    /// Longest time per frame, µs.
    pub max_us: f32,
    /// Always 0.
    pub _reserved0: u32,
    /// Frames this stage processed.
    pub frames: u64,
    /// Frames this stage dropped (queue full, deadline missed).
    pub drops: u64,
}

impl StageHealth {
    pub const ZERO: StageHealth = StageHealth {
        name: [0; STAGE_NAME_LEN],
        p50_us: 0.0,
        p99_us: 0.0,
        max_us: 0.0,
        _reserved0: 0,
        frames: 0,
        drops: 0,
    };

    /// Sets `name`, truncated to 16 bytes at a char boundary, NUL-padded.
    pub fn set_name(&mut self, name: &str) {
        write_nul_padded(&mut self.name, name);
    }

    /// `name` up to its first NUL (empty if not UTF-8).
    pub fn name_str(&self) -> &str {
        read_nul_padded(&self.name)
    }
}

/// The daemon's health, published periodically (`health` service).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("stairsense/v2/HealthMsg")]
pub struct HealthMsg {
    /// [`MSG_VERSION`] of the publisher.
    pub version: u32,
    /// Valid entries in `stages` (0..=[`MAX_STAGES`]).
    pub stage_count: u32,
    /// Sequence number, +1 per sample.
    pub seq: u64,
    /// Nanoseconds since the daemon started.
    pub uptime_ns: u64,
    /// `CLOCK_MONOTONIC` ns just before the sample was sent.
    pub publish_ns: u64,
    /// `CLOCK_MONOTONIC` ns of `last_error`; 0 = no error yet.
    pub last_error_ns: u64,
    /// Per sensor, indexed by `SENSOR_*` (= `StreamId::index`).
    pub sensors: [SensorHealth; MAX_SENSORS],
    /// The first `stage_count` entries are valid.
    pub stages: [StageHealth; MAX_STAGES],
    /// The last error message, UTF-8, NUL-padded, truncated to 128 bytes.
    pub last_error: [u8; LAST_ERROR_LEN],
    /// One of `DETECTOR_*`: whether the learned detector runs (off means
    /// the verdict is depth-only).
    pub detector: u32,
    /// Always 0.
    pub _reserved1: u32,
}

/// [`HealthMsg::detector`]: no detector configured: depth-only.
pub const DETECTOR_OFF: u32 = 0;
/// The detector runs and feeds Algorithm 1 and the depth ROI.
pub const DETECTOR_ON: u32 = 1;
/// A detector is configured but its runtime or model failed to load (or its
/// thread stopped): depth-only; the reason is in `last_error` and the log.
pub const DETECTOR_FAILED: u32 = 2;

impl HealthMsg {
    pub const ZERO: HealthMsg = HealthMsg {
        version: MSG_VERSION,
        stage_count: 0,
        seq: 0,
        uptime_ns: 0,
        publish_ns: 0,
        last_error_ns: 0,
        sensors: [SensorHealth {
            present: 0,
            state: SENSOR_IDLE,
            _reserved0: [0; 2],
            fps: 0.0,
            delivered: 0,
            dropped: 0,
            incomplete: 0,
            timeouts: 0,
            reconnects: 0,
        }; MAX_SENSORS],
        stages: [StageHealth::ZERO; MAX_STAGES],
        last_error: [0; LAST_ERROR_LEN],
        detector: DETECTOR_OFF,
        _reserved1: 0,
    };

    /// Sets `last_error` (truncated at a char boundary) and `last_error_ns`.
    pub fn set_last_error(&mut self, message: &str, at_ns: u64) {
        write_nul_padded(&mut self.last_error, message);
        self.last_error_ns = at_ns;
    }

    /// `last_error` up to its first NUL.
    pub fn last_error_str(&self) -> &str {
        read_nul_padded(&self.last_error)
    }

    /// The valid stages.
    pub fn stages(&self) -> &[StageHealth] {
        &self.stages[..(self.stage_count as usize).min(MAX_STAGES)]
    }
}

impl Default for HealthMsg {
    fn default() -> Self {
        Self::ZERO
    }
}

fn write_nul_padded(dst: &mut [u8], s: &str) {
    let mut n = s.len().min(dst.len());
    while n > 0 && !s.is_char_boundary(n) {
        n -= 1;
    }
    dst[..n].copy_from_slice(&s.as_bytes()[..n]);
    dst[n..].fill(0);
}

fn read_nul_padded(src: &[u8]) -> &str {
    let end = src.iter().position(|&b| b == 0).unwrap_or(src.len());
    std::str::from_utf8(&src[..end]).unwrap_or("")
}

// ---------------------------------------------------------------- layout

/// Sizes and alignments that `include/stairsense_msgs.h` states too.
pub mod layout {
    pub const POLAR_HEADER_SIZE: usize = 120;
    pub const STAIR_STEP_SIZE: usize = 52;
    pub const STAIRS_MSG_SIZE: usize = 888;
    pub const SENSOR_HEALTH_SIZE: usize = 48;
    pub const STAGE_HEALTH_SIZE: usize = 48;
    pub const HEALTH_MSG_SIZE: usize = 752;
}

const _: () = {
    use std::mem::{align_of, size_of};
    assert!(size_of::<PolarHeader>() == layout::POLAR_HEADER_SIZE);
    assert!(align_of::<PolarHeader>() == 8);
    assert!(size_of::<StairStep>() == layout::STAIR_STEP_SIZE);
    assert!(align_of::<StairStep>() == 4);
    assert!(size_of::<StairsMsg>() == layout::STAIRS_MSG_SIZE);
    assert!(align_of::<StairsMsg>() == 8);
    assert!(size_of::<SensorHealth>() == layout::SENSOR_HEALTH_SIZE);
    assert!(align_of::<SensorHealth>() == 8);
    assert!(size_of::<StageHealth>() == layout::STAGE_HEALTH_SIZE);
    assert!(align_of::<StageHealth>() == 8);
    assert!(size_of::<HealthMsg>() == layout::HEALTH_MSG_SIZE);
    assert!(align_of::<HealthMsg>() == 8);
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type_names_match_constants() {
        // SAFETY: type_name is only unsafe to implement, not to call.
        unsafe {
            assert_eq!(<PolarHeader as ZeroCopySend>::type_name(), TYPE_NAME_POLAR_HEADER);
            assert_eq!(<StairsMsg as ZeroCopySend>::type_name(), TYPE_NAME_STAIRS_MSG);
            assert_eq!(<HealthMsg as ZeroCopySend>::type_name(), TYPE_NAME_HEALTH_MSG);
            assert_eq!(<f32 as ZeroCopySend>::type_name(), TYPE_NAME_POLAR_ELEMENT);
        }
        assert!(TYPE_NAME_POLAR_HEADER.contains(&format!("/v{MSG_VERSION}/")));
    }

    #[test]
    fn nul_padded_strings_truncate_at_char_boundary() {
        let mut s = StageHealth::ZERO;
        s.set_name("polar");
        assert_eq!(s.name_str(), "polar");
        s.set_name("ääääääääää"); // 20 bytes
        assert_eq!(s.name_str(), "ääääääää");
        let mut h = HealthMsg::ZERO;
        h.set_last_error("boom", 7);
        assert_eq!(h.last_error_str(), "boom");
        assert_eq!(h.last_error_ns, 7);
        h.set_last_error(&"x".repeat(300), 8);
        assert_eq!(h.last_error_str().len(), LAST_ERROR_LEN);
    }

    #[test]
    fn monotonic_clock_advances() {
        let a = monotonic_ns();
        let b = monotonic_ns();
        assert!(a > 0 && b >= a);
    }
}
