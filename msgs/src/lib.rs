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
//! | [`SERVICE_RECON`] | `[f32]`: [`ReconHeader::width`]` * `[`ReconHeader::height`] depth values z in mm over the ROI of the left polarization angle image, row-major, NaN = invalid (see [`ReconHeader`] for back-projection) | [`ReconHeader`] |
//! | [`SERVICE_EVENTS`] | event service: after each sample the daemon notifies [`EVENT_POLAR`], [`EVENT_STAIRS`], [`EVENT_HEALTH`] or [`EVENT_RECON`] | |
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
pub const MSG_VERSION: u32 = 3;

/// Default service prefix of the daemon.
pub const DEFAULT_PREFIX: &str = "stairsense/";

/// Service of the polarization products (`[f32]` slice + [`PolarHeader`]).
pub const SERVICE_POLAR: &str = "polar";
/// Service of the stair verdict and geometry ([`StairsMsg`]).
pub const SERVICE_STAIRS: &str = "stairs";
/// Service of the daemon's health ([`HealthMsg`]).
pub const SERVICE_HEALTH: &str = "health";
/// Service of the polarization 3-D reconstruction (`[f32]` depth slice + [`ReconHeader`]).
pub const SERVICE_RECON: &str = "recon";
/// Event service: woken after every publish on the other services.
pub const SERVICE_EVENTS: &str = "events";

/// Event id notified on [`SERVICE_EVENTS`] after a `polar` sample was sent.
pub const EVENT_POLAR: usize = 1;
/// Event id notified after a `stairs` sample was sent.
pub const EVENT_STAIRS: usize = 2;
/// Event id notified after a `health` sample was sent.
pub const EVENT_HEALTH: usize = 3;
/// Event id notified after a `recon` sample was sent.
pub const EVENT_RECON: usize = 4;
/// Event id iceoryx2 emits when a notifier (the daemon) was dropped cleanly.
pub const EVENT_PUBLISHER_GONE: usize = 14;
/// Event id iceoryx2 emits when a notifier's process died (found by dead-node cleanup).
pub const EVENT_PUBLISHER_DEAD: usize = 15;
/// Largest event id used on [`SERVICE_EVENTS`] (ids 5..=13 are free for new services).
pub const EVENT_ID_MAX: usize = 15;

/// iceoryx2 type name of [`PolarHeader`].
pub const TYPE_NAME_POLAR_HEADER: &str = "stairsense/v3/PolarHeader";
/// iceoryx2 type name of [`StairsMsg`].
pub const TYPE_NAME_STAIRS_MSG: &str = "stairsense/v3/StairsMsg";
/// iceoryx2 type name of [`HealthMsg`].
pub const TYPE_NAME_HEALTH_MSG: &str = "stairsense/v3/HealthMsg";
/// iceoryx2 type name of [`ReconHeader`].
pub const TYPE_NAME_RECON_HEADER: &str = "stairsense/v3/ReconHeader";
/// iceoryx2 type name of the `polar` slice element (Rust's name of `f32`).
pub const TYPE_NAME_POLAR_ELEMENT: &str = "f32";
/// iceoryx2 type name of the `recon` slice element (Rust's name of `f32`).
pub const TYPE_NAME_RECON_ELEMENT: &str = "f32";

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
#[type_name("stairsense/v3/PolarHeader")]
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
/// The tread's height (`edge_distance_vertical_mm`) was re-measured on the
/// polarization reconstruction ([`ReconHeader::stairs`] only).
pub const STEP_FLAG_HEIGHT_REFINED: u32 = 1 << 4;
/// The nosing's distance (`edge_distance_horizontal_mm`, the edge ends) was
/// re-measured on the reconstruction.
pub const STEP_FLAG_NOSING_REFINED: u32 = 1 << 5;
/// `riser_mm` is the difference of two heights measured on the reconstruction.
pub const STEP_FLAG_RISER_REFINED: u32 = 1 << 6;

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
#[type_name("stairsense/v3/StairStep")]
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
#[type_name("stairsense/v3/StairsMsg")]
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
#[type_name("stairsense/v3/SensorHealth")]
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
#[type_name("stairsense/v3/StageHealth")]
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
#[type_name("stairsense/v3/HealthMsg")]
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
    /// One of `RECON_STATE_*`: whether the polarization reconstruction runs.
    pub recon: u8,
    /// The latest reconstruction's `RECON_STATUS_*` and `RECON_REASON_*`
    /// (as its `recon` sample's header; `RECON_STATUS_NONE` before the first).
    pub recon_status: u8,
    pub recon_reason: u8,
    /// Always 0.
    pub _reserved1: u8,
}

/// [`HealthMsg::recon`]: no reconstruction stage (no rig, `[recon] enabled = false`, or its set-up failed: logged).
pub const RECON_STATE_OFF: u8 = 0;
/// The reconstruction stage runs; its latest result is `recon_status`.
pub const RECON_STATE_ON: u8 = 1;
/// Its latest attempt failed (an error, not a degraded input): the reason
/// is in the daemon's log; `recon_status` is the last one that succeeded.
pub const RECON_STATE_FAILED: u8 = 2;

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
        recon: RECON_STATE_OFF,
        recon_status: RECON_STATUS_NONE,
        recon_reason: RECON_REASON_NONE,
        _reserved1: 0,
    };

    /// Name of `detector` ("off", "on", "failed", "invalid").
    pub fn detector_name(&self) -> &'static str {
        match self.detector {
            DETECTOR_OFF => "off",
            DETECTOR_ON => "on",
            DETECTOR_FAILED => "failed",
            _ => "invalid",
        }
    }

    /// Name of `recon` ("off", "on", "failed", "invalid").
    pub fn recon_state_name(&self) -> &'static str {
        match self.recon {
            RECON_STATE_OFF => "off",
            RECON_STATE_ON => "on",
            RECON_STATE_FAILED => "failed",
            _ => "invalid",
        }
    }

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

// ---------------------------------------------------------------- recon

/// [`ReconHeader::status`]: no depth map this time (the payload may be
/// empty or all NaN); `reason` says why.
pub const RECON_STATUS_NONE: u8 = 0;
/// Full-quality reconstruction.
pub const RECON_STATUS_OK: u8 = 1;
/// A depth map, but built without some input; `reason` says which.
pub const RECON_STATUS_DEGRADED: u8 = 2;

/// [`ReconHeader::reason`]: nothing missing (0 whenever `status` is OK).
pub const RECON_REASON_NONE: u8 = 0;
/// The right polarization camera is absent or not delivering.
pub const RECON_REASON_NO_RIGHT_CAMERA: u8 = 1;
/// Stereo matching gave no (or too little) depth.
pub const RECON_REASON_NO_STEREO: u8 = 2;
/// Degree of polarization too low in the ROI for shape from polarization.
pub const RECON_REASON_LOW_DOP: u8 = 3;
/// No TOF depth frame was paired with the polarization frame.
pub const RECON_REASON_NO_TOF: u8 = 4;
/// No metric reference (neither stereo nor TOF) to scale the reconstruction.
pub const RECON_REASON_NO_REFERENCE: u8 = 5;
/// Largest `RECON_REASON_*` value.
pub const RECON_REASON_MAX: u8 = 5;

/// [`ReconHeader::tof_seq`] when no TOF frame went into the reconstruction.
pub const RECON_SEQ_NONE: u64 = u64::MAX;

/// Stages timed in [`ReconHeader`]: index into `stage_start_ns` / `stage_end_ns`.
/// Stereo matching of the left/right angle images.
pub const RECON_STAGE_STEREO: usize = 0;
/// The polarization reconstruction (normals, integration, metric scale).
pub const RECON_STAGE_RECONSTRUCTION: usize = 1;
/// Writing into shared memory and sending (filled by the publisher).
pub const RECON_STAGE_PUBLISH: usize = 2;
/// Number of timed stages in [`ReconHeader`].
pub const RECON_STAGES: usize = 3;

/// User header of every `recon` sample: a metric depth map of a region of
/// interest (ROI) of the left polarization camera's angle image.
///
/// The payload is a `[f32]` slice of `width * height` z values in mm (depth
/// along the optical axis of the left polarization camera, not range), rows
/// top to bottom, pixels left to right; NaN where there is no depth. Element
/// `r * width + c` belongs to the angle-image pixel `(u, v) = (roi_col0 + c,
/// roi_row0 + r)` (pixel centres at integer coordinates).
///
/// Back-projection to a 3-D point in the left polarization camera's optical
/// frame (x right, y down, z forward, mm), with the camera model carried here
/// (Brown–Conrady distortion, OpenCV order k1, k2, p1, p2, k3):
/// `(xd, yd) = ((u - cx) / fx, (v - cy) / fy)`, undistort `(xd, yd)` to
/// `(x, y)` (identity when `distortion` is all zero), then `P = z * (x, y, 1)`.
///
/// `valid_count`, `valid_fraction` and `depth_*_mm` are computed by the
/// daemon's publisher from the very payload it sends.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("stairsense/v3/ReconHeader")]
pub struct ReconHeader {
    /// [`MSG_VERSION`] of the publisher.
    pub version: u32,
    /// One of `RECON_STATUS_*`.
    pub status: u8,
    /// One of `RECON_REASON_*`: the main reason for a degraded or missing
    /// reconstruction; [`RECON_REASON_NONE`] when `status` is OK.
    pub reason: u8,
    /// Always 0.
    pub _reserved0: [u8; 2],
    /// Every reason that applies, as bits `1 << RECON_REASON_*` (includes `reason`'s bit).
    pub reason_flags: u32,
    /// Elements of the payload with a depth (finite, > 0).
    pub valid_count: u32,
    /// Sequence number of the `recon` sample, +1 per sample (a gap means samples were skipped or lost).
    pub seq: u64,
    /// `seq` of the polarization frame ([`PolarHeader::seq`]) the depth map was built from.
    pub polar_seq: u64,
    /// Sequence number of the TOF depth frame used, [`RECON_SEQ_NONE`] without one.
    pub tof_seq: u64,
    /// `CLOCK_MONOTONIC` ns when the host received that polarization frame (its `capture_ns`).
    pub capture_ns: u64,
    /// `CLOCK_MONOTONIC` ns just before the sample was sent.
    pub publish_ns: u64,
    /// `CLOCK_MONOTONIC` ns when each stage started, by `RECON_STAGE_*` index; 0 = not run.
    pub stage_start_ns: [u64; RECON_STAGES],
    /// `CLOCK_MONOTONIC` ns when each stage ended, by `RECON_STAGE_*` index; 0 = not run.
    pub stage_end_ns: [u64; RECON_STAGES],
    /// Size of the full angle image the ROI and the camera model refer to, pixels (1224×1024 for the IMX250MZR).
    pub image_width: u32,
    pub image_height: u32,
    /// First column and row of the ROI in the angle image, pixels.
    pub roi_col0: u32,
    pub roi_row0: u32,
    /// Width and height of the ROI = of the depth map, pixels.
    pub width: u32,
    pub height: u32,
    /// Focal lengths of the left angle image, pixels.
    pub fx: f64,
    pub fy: f64,
    /// Principal point of the left angle image, pixels.
    pub cx: f64,
    pub cy: f64,
    /// Lens distortion k1, k2, p1, p2, k3 (OpenCV order); all 0 = none.
    pub distortion: [f64; 5],
    /// `valid_count / (width * height)`, 0..1 (0 for an empty ROI).
    pub valid_fraction: f32,
    /// Fraction of the ROI where stereo gave a depth, 0..1 (0 without stereo).
    pub stereo_coverage: f32,
    /// Smallest, largest and mean z of the valid elements, mm; NaN when none is valid.
    pub depth_min_mm: f32,
    pub depth_max_mm: f32,
    pub depth_mean_mm: f32,
    /// Always 0.
    pub _reserved1: u32,
    /// The depth stage's result for `tof_seq` with its step geometry
    /// refined on this surface (where the ROI covers an upstairs flight):
    /// [`STAIRS_FLAG_REFINED_BY_POLARIZATION`] set when any step was, and
    /// `STEP_FLAG_*_REFINED` on each step say which quantities; the rest
    /// are the depth stage's. Its `capture_ns` and `seq` are this sample's
    /// polarization frame's (`capture_ns`, `polar_seq`). `verdict` is
    /// [`VERDICT_UNKNOWN`] and no flag is set when the depth stage had no
    /// result for that TOF frame.
    pub stairs: StairsMsg,
}

impl ReconHeader {
    pub const ZERO: ReconHeader = ReconHeader {
        version: MSG_VERSION,
        status: RECON_STATUS_NONE,
        reason: RECON_REASON_NONE,
        _reserved0: [0; 2],
        reason_flags: 0,
        valid_count: 0,
        seq: 0,
        polar_seq: 0,
        tof_seq: RECON_SEQ_NONE,
        capture_ns: 0,
        publish_ns: 0,
        stage_start_ns: [0; RECON_STAGES],
        stage_end_ns: [0; RECON_STAGES],
        image_width: 0,
        image_height: 0,
        roi_col0: 0,
        roi_row0: 0,
        width: 0,
        height: 0,
        fx: 0.0,
        fy: 0.0,
        cx: 0.0,
        cy: 0.0,
        distortion: [0.0; 5],
        valid_fraction: 0.0,
        stereo_coverage: 0.0,
        depth_min_mm: f32::NAN,
        depth_max_mm: f32::NAN,
        depth_mean_mm: f32::NAN,
        _reserved1: 0,
        stairs: StairsMsg::ZERO,
    };

    /// Elements of the payload (`width * height`).
    pub fn payload_len(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// Whether a TOF frame went into the reconstruction.
    pub fn has_tof(&self) -> bool {
        self.tof_seq != RECON_SEQ_NONE
    }

    /// The bit of a `RECON_REASON_*` value in [`ReconHeader::reason_flags`] (0 for `RECON_REASON_NONE`
    /// and for values above [`RECON_REASON_MAX`]).
    pub fn reason_flag(reason: u8) -> u32 {
        if reason == RECON_REASON_NONE || reason > RECON_REASON_MAX {
            0
        } else {
            1 << reason
        }
    }

    /// Name of a `RECON_STATUS_*` value ("none", "ok", "degraded", "invalid").
    pub fn status_name(status: u8) -> &'static str {
        match status {
            RECON_STATUS_NONE => "none",
            RECON_STATUS_OK => "ok",
            RECON_STATUS_DEGRADED => "degraded",
            _ => "invalid",
        }
    }

    /// Name of a `RECON_REASON_*` value ("none", "no_right_camera", …, "invalid").
    pub fn reason_name(reason: u8) -> &'static str {
        match reason {
            RECON_REASON_NONE => "none",
            RECON_REASON_NO_RIGHT_CAMERA => "no_right_camera",
            RECON_REASON_NO_STEREO => "no_stereo",
            RECON_REASON_LOW_DOP => "low_dop",
            RECON_REASON_NO_TOF => "no_tof",
            RECON_REASON_NO_REFERENCE => "no_reference",
            _ => "invalid",
        }
    }
}

impl Default for ReconHeader {
    fn default() -> Self {
        Self::ZERO
    }
}

/// Summary of a `recon` depth payload: what the publisher writes into
/// [`ReconHeader`] and what a subscriber can recompute to check it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthStats {
    /// Elements that are valid ([`depth_valid`]: finite and > 0).
    pub valid_count: u32,
    /// `valid_count / len` (0 for an empty slice).
    pub valid_fraction: f32,
    /// Of the valid elements, mm; NaN when none is valid.
    pub min_mm: f32,
    pub max_mm: f32,
    /// Mean (accumulated in f64), mm; NaN when none is valid.
    pub mean_mm: f32,
}

/// Whether a `recon` depth value is valid (finite and > 0).
#[inline]
pub fn depth_valid(z_mm: f32) -> bool {
    z_mm.is_finite() && z_mm > 0.0
}

impl DepthStats {
    /// The stats of a whole payload, in one pass with eight independent
    /// accumulators (about 0.1 ms for 640×512 instead of the ~0.5 ms of one
    /// serial f64 sum). The f64 sums are added in a fixed order, so the result
    /// does not depend on the machine.
    pub fn of(depth_mm: &[f32]) -> DepthStats {
        const LANES: usize = 8;
        let mut count = [0u32; LANES];
        let mut min = [f32::INFINITY; LANES];
        let mut max = [f32::NEG_INFINITY; LANES];
        let mut sum = [0f64; LANES];
        let mut add = |lane: usize, z: f32| {
            let ok = depth_valid(z);
            count[lane] = count[lane].wrapping_add(ok as u32);
            min[lane] = if ok { min[lane].min(z) } else { min[lane] };
            max[lane] = if ok { max[lane].max(z) } else { max[lane] };
            sum[lane] += if ok { z as f64 } else { 0.0 };
        };
        let chunks = depth_mm.chunks_exact(LANES);
        let tail = chunks.remainder();
        for c in chunks {
            for (lane, &z) in c.iter().enumerate() {
                add(lane, z);
            }
        }
        for (lane, &z) in tail.iter().enumerate() {
            add(lane, z);
        }
        let valid_count: u32 = count.iter().sum();
        if valid_count == 0 {
            return DepthStats {
                valid_count: 0,
                valid_fraction: 0.0,
                min_mm: f32::NAN,
                max_mm: f32::NAN,
                mean_mm: f32::NAN,
            };
        }
        DepthStats {
            valid_count,
            valid_fraction: (valid_count as f64 / depth_mm.len() as f64) as f32,
            min_mm: min.iter().copied().fold(f32::INFINITY, f32::min),
            max_mm: max.iter().copied().fold(f32::NEG_INFINITY, f32::max),
            mean_mm: (sum.iter().sum::<f64>() / valid_count as f64) as f32,
        }
    }
}

/// `depth_mm` if it is a valid depth, NaN otherwise: what the publisher
/// writes into the `recon` payload for each input value.
#[inline]
pub fn depth_or_nan(z_mm: f32) -> f32 {
    if depth_valid(z_mm) {
        z_mm
    } else {
        f32::NAN
    }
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
    pub const RECON_HEADER_SIZE: usize = 1112;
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
    assert!(size_of::<ReconHeader>() == layout::RECON_HEADER_SIZE);
    assert!(align_of::<ReconHeader>() == 8);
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
            assert_eq!(<ReconHeader as ZeroCopySend>::type_name(), TYPE_NAME_RECON_HEADER);
            assert_eq!(<f32 as ZeroCopySend>::type_name(), TYPE_NAME_POLAR_ELEMENT);
            assert_eq!(<f32 as ZeroCopySend>::type_name(), TYPE_NAME_RECON_ELEMENT);
        }
        for name in [TYPE_NAME_POLAR_HEADER, TYPE_NAME_STAIRS_MSG, TYPE_NAME_HEALTH_MSG, TYPE_NAME_RECON_HEADER] {
            assert!(name.contains(&format!("/v{MSG_VERSION}/")), "{name}");
        }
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
    fn event_ids_are_distinct_and_in_range() {
        let ids = [EVENT_POLAR, EVENT_STAIRS, EVENT_HEALTH, EVENT_RECON, EVENT_PUBLISHER_GONE, EVENT_PUBLISHER_DEAD];
        for (i, a) in ids.iter().enumerate() {
            assert!(*a <= EVENT_ID_MAX, "{a}");
            assert!(ids[i + 1..].iter().all(|b| b != a), "{a} twice");
        }
    }

    #[test]
    fn recon_names_and_flags() {
        let reasons = [
            (RECON_REASON_NONE, "none"),
            (RECON_REASON_NO_RIGHT_CAMERA, "no_right_camera"),
            (RECON_REASON_NO_STEREO, "no_stereo"),
            (RECON_REASON_LOW_DOP, "low_dop"),
            (RECON_REASON_NO_TOF, "no_tof"),
            (RECON_REASON_NO_REFERENCE, "no_reference"),
        ];
        for (i, (r, name)) in reasons.iter().enumerate() {
            assert_eq!(*r as usize, i, "reasons are 0..=MAX without holes");
            assert_eq!(ReconHeader::reason_name(*r), *name);
        }
        assert_eq!(reasons.len() - 1, RECON_REASON_MAX as usize);
        assert_eq!(ReconHeader::reason_name(RECON_REASON_MAX + 1), "invalid");
        assert_eq!(ReconHeader::status_name(RECON_STATUS_NONE), "none");
        assert_eq!(ReconHeader::status_name(RECON_STATUS_OK), "ok");
        assert_eq!(ReconHeader::status_name(RECON_STATUS_DEGRADED), "degraded");
        assert_eq!(ReconHeader::status_name(3), "invalid");
        assert_eq!(ReconHeader::reason_flag(RECON_REASON_NONE), 0);
        assert_eq!(ReconHeader::reason_flag(RECON_REASON_NO_TOF), 1 << 4);
        assert_eq!(ReconHeader::reason_flag(RECON_REASON_MAX + 1), 0);
        let h = ReconHeader::ZERO;
        assert!(!h.has_tof() && h.payload_len() == 0 && h.version == MSG_VERSION);
        assert!(h.depth_min_mm.is_nan());
    }

    #[test]
    fn depth_stats_ignore_invalid_values() {
        let s = DepthStats::of(&[f32::NAN, 1000.0, 0.0, 3000.0, -5.0, f32::INFINITY, 2000.0, f32::NAN]);
        assert_eq!(s.valid_count, 3);
        assert_eq!(s.valid_fraction, 3.0 / 8.0);
        assert_eq!((s.min_mm, s.max_mm, s.mean_mm), (1000.0, 3000.0, 2000.0));
        let none = DepthStats::of(&[f32::NAN, 0.0]);
        assert_eq!((none.valid_count, none.valid_fraction), (0, 0.0));
        assert!(none.min_mm.is_nan() && none.max_mm.is_nan() && none.mean_mm.is_nan());
        // More than one chunk of lanes, with a tail.
        let long: Vec<f32> = (0..37).map(|i| if i % 5 == 0 { f32::NAN } else { 100.0 + i as f32 }).collect();
        let l = DepthStats::of(&long);
        assert_eq!((l.valid_count, l.min_mm, l.max_mm), (29, 101.0, 136.0));
        let want: f64 = long.iter().filter(|z| !z.is_nan()).map(|&z| z as f64).sum::<f64>() / 29.0;
        assert_eq!(l.mean_mm, want as f32);
        assert_eq!(depth_or_nan(0.0).to_bits(), f32::NAN.to_bits());
        assert_eq!(depth_or_nan(f32::NEG_INFINITY).to_bits(), f32::NAN.to_bits());
        assert_eq!(depth_or_nan(1234.5), 1234.5);
        let empty = DepthStats::of(&[]);
        assert_eq!(empty.valid_count, 0);
        assert_eq!(empty.valid_fraction, 0.0);
    }

    #[test]
    fn monotonic_clock_advances() {
        let a = monotonic_ns();
        let b = monotonic_ns();
        assert!(a > 0 && b >= a);
    }
}
