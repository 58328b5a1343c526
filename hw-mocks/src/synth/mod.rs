//! Physically based synthetic scenes: a moving rig in front of stairs, floors,
//! walls, ramps, curbs and calibration targets, rendered as the raw sensor
//! streams of the real rig and written as a stairsense MCAP dump with ground truth.
//!
//! # What is rendered
//! - **Polarization camera** (full-resolution 2448×2048 IMX250MZR mosaic, and
//!   optionally the right camera of the stereo pair): one ray per pixel through
//!   the rig's pinhole model into an analytic scene made of boxes. Diffuse
//!   polarization follows the Fresnel transmission model (seed paper eq. 18,
//!   FIELD-NOTES §3) with the surface's refractive index; specular patches add
//!   a Fresnel-reflected environment term whose polarization is rotated by 90°.
//!   Each mosaic pixel sees `I(α) = (S/2)·(s0 + c·(s1·cos 2α + s2·sin 2α))`
//!   where `c` is the polarizer contrast from its extinction ratio. Shot and
//!   read noise, quantisation and packing follow [`SensorModel`].
//! - **TOF** (640×480 depth in mm and 16-bit IR) from its own pose and
//!   intrinsics, with the noise, multipath, flying-pixel and dropout model of
//!   [`TofNoiseModel`].
//!
//! # Conventions
//! - World frame as in `stairsense_drivers::dump::truth`: x forward (walking
//!   direction at frame 0), y left, z up, mm; the floor under the rig at start is z = 0.
//! - Full-resolution polarization pixel coordinates: pixel (col, row) has its
//!   centre at (col, row) (OpenCV convention); the full-resolution camera model is
//!   the rig's angle-image model with `fx·2, fy·2, cx·2 + 0.5, cy·2 + 0.5`.
//! - Polarization angles (analyser angle α, AoP) are measured in the image
//!   plane from the +u axis (columns, right) towards the +v axis (rows, down).
//!   So the 45° analyser passes light polarized along the top-left → bottom-right
//!   diagonal. AoP is wrapped to [0, π).
//!
//! # Determinism
//! Every random draw comes from a ChaCha8 stream keyed by (seed, purpose,
//! stream, frame, row band), so the output does not depend on the number of
//! threads, and no wall-clock time enters the file.

mod geometry;
mod material;
mod motion;
pub mod noise;
mod pol;
pub mod polar;
mod rng;
mod scene;
mod sequence;
mod tof;

use std::str::FromStr;

use serde::{Deserialize, Serialize};
use stairsense_drivers::dump::{DumpError, SceneLabel};
use stairsense_drivers::{MosaicLayout, PixelFormat};

pub use noise::{SensorModel, TofNoiseModel};
pub use pol::{PolEye, PolFrameStats, PolRenderer, PolTruth};
pub use scene::{
    SceneModel, BOARD_HOLD_FRAMES, BOARD_INNER_CORNERS, BOARD_SQUARE_MM, CHECKERBOARD_POL_DISTORTION,
    CHECKERBOARD_TOF_DISTORTION, POL_EXPOSURE_US, REFRACTIVE_INDEX, TOF_EXPOSURE_US,
};
pub use sequence::synthesize;
pub use tof::{tof_flags, TofRenderer, TofTruth};

/// The scenes `synth` can render. Unless stated, the rig walks forward (world
/// +x) at 0.8–1.1 m/s with the camera 1.0–1.3 m high, pitched down 25–40°,
/// with ±12–15 mm head bob at 1.7–2.0 Hz and ±1.5–2.5° yaw sway; it stops
/// short of the obstacle. Everything is drawn from the seed and recorded in
/// `SceneTruth.params`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Scene {
    /// An ascending flight of 3–8 steps (riser 100–200 mm, tread 220–370 mm with
    /// 2R + G in 550–700, nosing 0–32 mm, width 0.75–1.5 m, yaw ±10°, per-step
    /// jitter ±5 mm) starting `distance_m` (default 2 m) ahead, an upper landing
    /// and a back wall, side walls for half the seeds. Textured treads, plain risers.
    Upstairs,
    /// The rig on the top landing (z = 0) of a stairwell, walking towards a
    /// descending flight drawn like `Upstairs`, first edge 1.5 m ahead; lower floor and far wall.
    Downstairs,
    /// Level textured floor with glossy (specular) patches.
    Flat,
    /// A plain wall standing on the floor, 2.5 m ahead, yawed ±15°; camera pitched 10–20°.
    Wall,
    /// A 4–12° ramp, 2.5 m long and 1.8 m wide, starting 2 m ahead, then a landing and a wall.
    Ramp,
    /// A single 100–200 mm kerb 2 m ahead (a 3 m long step up onto a 2.5 m deep sidewalk).
    Curb,
    /// Two vertical plates forming a V of 30, 60 or 90° (`[30, 60, 90][seed % 3]`)
    /// with its apex 0.5 m in front of a stationary, level camera, opening
    /// towards it; a wall behind.
    Vplate,
    /// A checkerboard of 12×9 inner corners (13×10 squares of 10 mm, 10 mm
    /// light margin), held at a new pose every [`BOARD_HOLD_FRAMES`]
    /// polarization frames (0.8–1.45 × 0.45 m away, tilted 20–40° about a
    /// random axis, rolled ±20°; every fifth pose near the TOF image's edge,
    /// a quarter of the others 15–35 % off one side of the polarization
    /// image); stationary level camera. Both cameras
    /// render their lens distortion and an antialiased (pixel-integrated,
    /// blurred) board. Board poses in `params.scene.board_poses`, the true rig
    /// in the dump's `rig` record. `--frames 120` gives 20 poses.
    Checkerboard,
}

impl Scene {
    pub const ALL: [Scene; 8] = [
        Scene::Upstairs,
        Scene::Downstairs,
        Scene::Flat,
        Scene::Wall,
        Scene::Ramp,
        Scene::Curb,
        Scene::Vplate,
        Scene::Checkerboard,
    ];

    pub const fn name(&self) -> &'static str {
        match self {
            Scene::Upstairs => "upstairs",
            Scene::Downstairs => "downstairs",
            Scene::Flat => "flat",
            Scene::Wall => "wall",
            Scene::Ramp => "ramp",
            Scene::Curb => "curb",
            Scene::Vplate => "vplate",
            Scene::Checkerboard => "checkerboard",
        }
    }

    /// The label a detector should give the scene. A curb is a single step up.
    pub const fn label(&self) -> SceneLabel {
        match self {
            Scene::Upstairs | Scene::Curb => SceneLabel::Upstairs,
            Scene::Downstairs => SceneLabel::Downstairs,
            Scene::Flat | Scene::Wall | Scene::Ramp => SceneLabel::None,
            Scene::Vplate | Scene::Checkerboard => SceneLabel::Target,
        }
    }

    /// Whether the scene carries `StairTruth`.
    pub const fn has_stairs(&self) -> bool {
        matches!(self, Scene::Upstairs | Scene::Downstairs | Scene::Curb)
    }

    fn names() -> String {
        Scene::ALL.iter().map(|s| s.name()).collect::<Vec<_>>().join(", ")
    }
}

impl std::fmt::Display for Scene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Scene {
    type Err = SynthError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let lower = s.trim().to_ascii_lowercase();
        Scene::ALL.into_iter().find(|sc| sc.name() == lower).ok_or_else(|| SynthError::BadParameter {
            name: "scene",
            value: s.to_string(),
            allowed: Scene::names(),
        })
    }
}

/// What to synthesize.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthConfig {
    pub scene: Scene,
    /// Number of polarization frames (30 fps); the TOF runs at 15 fps over the same time.
    pub frames: u32,
    pub seed: u64,
    /// Also render the right polarization camera (50 mm baseline), stream `pol_right`.
    pub right: bool,
    /// Mono8, Mono12 or Mono12p.
    pub pixel_format: PixelFormat,
    /// Start distance to the scene (first stair edge, wall, ramp start, curb,
    /// V-plate apex, board); the scene's default when `None`.
    pub distance_m: Option<f64>,
    /// Sensor noise on (default). Off: noise-free, still quantised.
    pub noise: bool,
    /// Write dense depth + normal truth every Nth polarization frame (0 = never).
    pub dense_every: u32,
    /// The mosaic layout the synthetic sensor delivers.
    pub layout: MosaicLayout,
    /// Walk away from the scene (backwards) instead of towards it.
    pub walk_away: bool,
    /// Write only the TOF streams and the per-frame truth (no polarization
    /// images): depth-only tests over hundreds of frames in seconds.
    pub tof_only: bool,
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            scene: Scene::Upstairs,
            frames: 30,
            seed: 0,
            right: false,
            pixel_format: PixelFormat::Mono8,
            distance_m: None,
            noise: true,
            dense_every: 10,
            layout: MosaicLayout::IMX250MZR,
            walk_away: false,
            tof_only: false,
        }
    }
}

/// What `synthesize` did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SynthReport {
    /// Polarization frame periods rendered (= `cfg.frames`).
    pub frames: u32,
    /// Polarization images written (left + right).
    pub pol_frames: u32,
    /// TOF frames written (each is one depth and one IR image).
    pub tof_frames: u32,
    /// Size of the dump file.
    pub bytes: u64,
    /// Wall-clock time of the whole run, rendering and writing (report only, never in the file).
    pub render_ms: f64,
}

/// Why a synthesis failed.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error(transparent)]
    Dump(#[from] DumpError),
    #[error("pixel format {0} is not supported by synth (use Mono8, Mono12 or Mono12p)")]
    UnsupportedFormat(PixelFormat),
    #[error("bad parameter {name} = {value} (allowed: {allowed})")]
    BadParameter { name: &'static str, value: String, allowed: String },
    #[error("buffer {name} holds {got} elements, but this frame needs {expected}")]
    BufferSize { name: &'static str, expected: usize, got: usize },
    #[error("the dump writer thread stopped unexpectedly")]
    WriterGone,
}

impl SynthConfig {
    /// Checks the parameters that the scene builder does not clamp.
    pub fn validate(&self) -> Result<(), SynthError> {
        match self.pixel_format {
            PixelFormat::Mono8 | PixelFormat::Mono12 | PixelFormat::Mono12p => {}
            other => return Err(SynthError::UnsupportedFormat(other)),
        }
        if self.frames == 0 || self.frames > 100_000 {
            return Err(SynthError::BadParameter {
                name: "frames",
                value: self.frames.to_string(),
                allowed: "1..=100000".into(),
            });
        }
        if let Some(d) = self.distance_m {
            let (lo, hi) = scene::distance_range(self.scene);
            if !(d.is_finite() && d >= lo && d <= hi) {
                return Err(SynthError::BadParameter {
                    name: "distance_m",
                    value: d.to_string(),
                    allowed: format!("{lo}..={hi} m for {}", self.scene),
                });
            }
        }
        Ok(())
    }
}
