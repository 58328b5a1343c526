//! Ground truth that synthetic dumps carry, so every accuracy claim can be
//! measured. World frame: x forward (walking direction at frame 0), y left,
//! z up, millimetres; the floor in front of the rig at start is z = 0.

use serde::{Deserialize, Serialize};

use crate::rig::Transform;

/// What the scene is, as a detector should call it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SceneLabel {
    Upstairs,
    Downstairs,
    /// No stairs: floor, wall, ramp.
    None,
    /// A measurement target (V-plate, checkerboard).
    Target,
}

impl SceneLabel {
    pub const fn name(self) -> &'static str {
        match self {
            SceneLabel::Upstairs => "upstairs",
            SceneLabel::Downstairs => "downstairs",
            SceneLabel::None => "none",
            SceneLabel::Target => "target",
        }
    }
}

/// One step as built: its riser below the edge, its tread behind it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepTruth {
    pub riser_mm: f64,
    pub tread_mm: f64,
    pub nosing_mm: f64,
    /// The step's front edge (nosing tip) as a 3D segment, left end then right end, world mm.
    pub edge_world_mm: [[f64; 3]; 2],
}

/// A flight of stairs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StairTruth {
    /// Steps ordered from the nearest to the rig at frame 0.
    pub steps: Vec<StepTruth>,
    pub width_mm: f64,
    /// Rotation of the flight about world z, relative to world x, degrees.
    pub yaw_deg: f64,
    /// Horizontal distance from the world origin to the first edge along the flight axis.
    pub first_edge_mm: f64,
}

/// Scene-wide truth, in the `scene` metadata record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneTruth {
    /// Scene name as given to `synth --scene`.
    pub scene: String,
    pub label: SceneLabel,
    pub seed: u64,
    /// Present for stair scenes (upstairs, downstairs, curb).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stairs: Option<StairTruth>,
    /// Refractive index of the surfaces.
    pub refractive_index: f64,
    /// Scene-specific parameters (ramp angle, V-plate angles, board size…) and
    /// the synth arguments, for reproduction.
    #[serde(default)]
    pub params: serde_json::Value,
}

/// Per-frame truth, on `/truth/frame`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameTruth {
    /// Frame index in the sequence (0-based); equals the pol_left seq.
    pub frame: u64,
    pub host_rx_ns: u64,
    /// Pose of the left polarization camera.
    pub world_from_pol: Transform,
    pub label: SceneLabel,
    /// Box of the stairs in the full-resolution polarization image,
    /// [x_min, y_min, x_max, y_max] px, when any stair surface is visible.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bbox_px: Option<[f64; 4]>,
    /// Visible step edges projected into the full-resolution polarization image, px.
    #[serde(default)]
    pub edges_px: Vec<[[f64; 2]; 2]>,
    /// Whether dense depth/normal truth follows for this frame.
    #[serde(default)]
    pub dense: bool,
    /// Poses of the TOF frames whose mid-exposure falls in this frame's
    /// period: depth results are judged at the TOF's own instant, not the
    /// polarization frame's (they are up to 1/30 s apart while walking).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub tof_poses: Vec<TofPose>,
}

/// Where the TOF camera was for one TOF frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TofPose {
    /// The TOF frame's seq.
    pub frame: u64,
    pub world_from_tof: Transform,
}

/// Dense truth of one frame in the polarization camera (full resolution).
#[derive(Debug, Clone, PartialEq)]
pub struct DenseTruth {
    pub frame: u64,
    pub width: u32,
    pub height: u32,
    /// Depth along the optical axis (z), mm; 0 where nothing was hit.
    pub depth_mm: Vec<f32>,
    /// Unit normals in the camera frame, xyz interleaved; 0 where nothing was hit.
    pub normals: Vec<f32>,
}
