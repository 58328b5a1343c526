//! The rig's walk (pose over time) and the streams' clocks.

use serde::Serialize;
use stairsense_drivers::Transform;

/// Walking motion of the rig: forward at constant speed (stopping at
/// `travel_max_mm`), with head bob at the step frequency and sway at the
/// stride frequency.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub(crate) struct Motion {
    /// Camera position at t = 0 (world mm).
    pub start_mm: [f64; 3],
    pub speed_mm_s: f64,
    pub travel_max_mm: f64,
    pub yaw_rad: f64,
    /// Pitch down (positive looks at the floor).
    pub pitch_rad: f64,
    pub step_hz: f64,
    pub bob_mm: f64,
    pub lateral_sway_mm: f64,
    pub yaw_sway_rad: f64,
    pub pitch_sway_rad: f64,
    pub roll_sway_rad: f64,
    pub phase_rad: f64,
    /// Walk backwards: start at the far end of the travel and move away from the scene.
    pub away: bool,
}

impl Motion {
    pub fn stationary(start_mm: [f64; 3], pitch_rad: f64) -> Motion {
        Motion {
            start_mm,
            speed_mm_s: 0.0,
            travel_max_mm: 0.0,
            yaw_rad: 0.0,
            pitch_rad,
            step_hz: 1.0,
            bob_mm: 0.0,
            lateral_sway_mm: 0.0,
            yaw_sway_rad: 0.0,
            pitch_sway_rad: 0.0,
            roll_sway_rad: 0.0,
            phase_rad: 0.0,
            away: false,
        }
    }

    /// world_from_pol at time `t_s`.
    pub fn world_from_pol(&self, t_s: f64) -> Transform {
        let tau = std::f64::consts::TAU;
        let step = tau * self.step_hz * t_s + self.phase_rad;
        let stride = 0.5 * step;
        let walked = self.speed_mm_s * t_s;
        let travel = match (self.away, self.travel_max_mm.is_finite() && self.travel_max_mm < 1e12) {
            (false, _) => walked.min(self.travel_max_mm).max(0.0),
            (true, true) => (self.travel_max_mm - walked).max(0.0),
            (true, false) => -walked,
        };
        let yaw = self.yaw_rad + self.yaw_sway_rad * stride.sin();
        let pitch = self.pitch_rad + self.pitch_sway_rad * (step + 0.7).sin();
        let roll = self.roll_sway_rad * (stride + 1.3).sin();
        let lateral = self.lateral_sway_mm * (stride + 0.4).sin();
        let pos = [
            self.start_mm[0] + travel * self.yaw_rad.cos() - lateral * self.yaw_rad.sin(),
            self.start_mm[1] + travel * self.yaw_rad.sin() + lateral * self.yaw_rad.cos(),
            self.start_mm[2] + self.bob_mm * step.sin(),
        ];
        camera_pose(pos, yaw, pitch, roll)
    }
}

/// A camera at `pos` looking along heading `yaw` (about world z, from x
/// towards y), pitched down by `pitch`, rolled by `roll` about its axis.
pub(crate) fn camera_pose(pos: [f64; 3], yaw: f64, pitch: f64, roll: f64) -> Transform {
    let (sy, cy) = yaw.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let f = [cp * cy, cp * sy, -sp];
    let r0 = [sy, -cy, 0.0];
    let d0 = cross(f, r0);
    let (sr, cr) = roll.sin_cos();
    let r = [cr * r0[0] + sr * d0[0], cr * r0[1] + sr * d0[1], cr * r0[2] + sr * d0[2]];
    let d = [-sr * r0[0] + cr * d0[0], -sr * r0[1] + cr * d0[1], -sr * r0[2] + cr * d0[2]];
    Transform { rotation: [[r[0], d[0], f[0]], [r[1], d[1], f[1]], [r[2], d[2], f[2]]], translation_mm: pos }
}

pub(crate) fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// Rotation about world z by `yaw`, then translation.
pub(crate) fn yaw_transform(yaw: f64, t: [f64; 3]) -> Transform {
    let (s, c) = yaw.sin_cos();
    Transform { rotation: [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], translation_mm: t }
}

/// Frame clocks of the streams.
///
/// Polarization exposures are at t_k = k / pol_fps (mid-exposure); TOF frames at
/// t_j = tof_phase_s + j / tof_fps. Each device stamps in its own clock:
/// device_ts = offset + t·(1 + drift_ppm·10⁻⁶). The host receives a frame
/// at host_base + t + latency + jitter_k (jitter < 1 period, so host times are monotonic).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub(crate) struct Timing {
    pub pol_fps: f64,
    pub tof_fps: f64,
    pub tof_phase_s: f64,
    pub host_base_ns: u64,
    pub pol_device_offset_ns: u64,
    pub right_device_offset_ns: u64,
    pub tof_device_offset_ns: u64,
    pub pol_drift_ppm: f64,
    pub right_drift_ppm: f64,
    pub tof_drift_ppm: f64,
    pub pol_latency_ns: u64,
    pub tof_latency_ns: u64,
    #[serde(skip)]
    pub pol_jitter_ns: Vec<u64>,
    #[serde(skip)]
    pub right_jitter_ns: Vec<u64>,
    #[serde(skip)]
    pub tof_jitter_ns: Vec<u64>,
}

pub(crate) fn device_ts(offset: u64, drift_ppm: f64, t_s: f64) -> u64 {
    let t_ns = (t_s * 1e9).round().max(0.0);
    offset.saturating_add((t_ns * (1.0 + drift_ppm * 1e-6)).round() as u64)
}

impl Timing {
    pub fn pol_time_s(&self, k: u32) -> f64 {
        k as f64 / self.pol_fps
    }

    pub fn tof_time_s(&self, j: u32) -> f64 {
        self.tof_phase_s + j as f64 / self.tof_fps
    }

    /// Number of TOF frames within `pol_frames` polarization periods.
    pub fn tof_frames(&self, pol_frames: u32) -> u32 {
        let span = pol_frames as f64 / self.pol_fps - self.tof_phase_s;
        ((span * self.tof_fps).ceil().max(1.0)) as u32
    }

    pub fn host_ns(&self, t_s: f64, latency: u64, jitter: u64) -> u64 {
        self.host_base_ns
            .saturating_add((t_s * 1e9).round().max(0.0) as u64)
            .saturating_add(latency)
            .saturating_add(jitter)
    }
}
