//! Scene construction: geometry, materials, stair truth, the rig's walk and
//! the clocks, all drawn deterministically from the seed.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde_json::json;
use stairsense_drivers::dump::{SceneTruth, StairTruth, StepTruth};
use stairsense_drivers::{CameraModel, FrameMeta, PixelFormat, Rig, StreamId, Transform};

use super::geometry::{BoxPrim, ConcaveEdge, Geometry};
use super::material::{Albedo, Material};
use super::motion::{camera_pose, device_ts, yaw_transform, Motion, Timing};
use super::noise::{SensorModel, TofNoiseModel};
use super::rng::{stream, Purpose};
use super::{Scene, SynthConfig, SynthError};

// Material indices.
const M_FLOOR: u16 = 0;
const M_TREAD: u16 = 1;
const M_RISER: u16 = 2;
const M_WALL: u16 = 3;
const M_PLATE: u16 = 4;
const M_BOARD: u16 = 5;
const M_BOARD_SIDE: u16 = 6;
const M_RAMP: u16 = 7;
const M_CURB: u16 = 8;
const M_SIDEWALK: u16 = 9;

/// Refractive index of every surface synth renders.
pub const REFRACTIVE_INDEX: f64 = 1.5;
/// Exposure of the polarization cameras (metadata), µs.
pub const POL_EXPOSURE_US: f32 = 4000.0;
/// Exposure of the TOF (metadata), µs.
pub const TOF_EXPOSURE_US: f32 = 600.0;
/// Nosing (tread slab lip) thickness, mm.
const NOSE_THICK_MM: f64 = 30.0;
const FAR: f64 = 30_000.0;

/// Lighting: Lambertian with a directional light and an ambient term; glossy
/// patches reflect a uniform environment of radiance `ENV`.
pub(crate) const AMBIENT: f32 = 0.3;
pub(crate) const DIFFUSE: f32 = 0.7;
pub(crate) const ENV: f32 = 1.0;
/// Radiance seen where a ray hits nothing (unpolarized).
pub(crate) const BACKGROUND: f32 = 0.2;

/// Default and allowed start distances, m.
pub(crate) fn distance_range(scene: Scene) -> (f64, f64) {
    match scene {
        Scene::Upstairs | Scene::Downstairs | Scene::Wall => (0.6, 8.0),
        Scene::Flat | Scene::Ramp | Scene::Curb => (0.5, 10.0),
        Scene::Vplate => (0.3, 2.0),
        Scene::Checkerboard => (0.35, 1.5),
    }
}

fn default_distance(scene: Scene) -> f64 {
    match scene {
        Scene::Upstairs => 2.0,
        Scene::Downstairs => 1.5,
        Scene::Flat => 2.0,
        Scene::Wall => 2.5,
        Scene::Ramp | Scene::Curb => 2.0,
        Scene::Vplate => 0.5,
        Scene::Checkerboard => 0.45,
    }
}

/// Everything needed to render a sequence: the scene, the rig, its walk, the
/// clocks and the noise models. Built deterministically from a [`SynthConfig`].
#[derive(Debug, Clone)]
pub struct SceneModel {
    cfg: SynthConfig,
    rig: Rig,
    truth: SceneTruth,
    sensor: SensorModel,
    tof_model: TofNoiseModel,
    pub(crate) geometry: Geometry,
    pub(crate) materials: Vec<Material>,
    pub(crate) concave: Vec<ConcaveEdge>,
    pub(crate) motion: Motion,
    pub(crate) timing: Timing,
    /// Light direction (towards the light), world, unit.
    pub(crate) light_world: [f64; 3],
    /// Front edges of the steps, world mm (left end, right end).
    pub(crate) edges_world: Vec<[[f64; 3]; 2]>,
    tof_frames: u32,
}

fn u(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    if hi <= lo {
        lo
    } else {
        rng.gen_range(lo..hi)
    }
}

fn materials(rng: &mut ChaCha8Rng, scene: Scene) -> Vec<Material> {
    let n = REFRACTIVE_INDEX as f32;
    let mut seed = || rng.gen::<u32>();
    let noise = |base: f32, contrast: f32, scale_mm: f32, octaves: u32, seed: u32| Albedo::Noise {
        base,
        contrast,
        scale_mm,
        octaves,
        seed,
    };
    let mut floor = Material::matte("floor", noise(0.5, 0.22, 60.0, 3, seed()), n);
    floor.gloss = if scene == Scene::Flat { 0.9 } else { 0.6 };
    floor.patch_mm = 450.0;
    let tread = Material::matte("tread", noise(0.58, 0.25, 45.0, 3, seed()), n);
    let riser = Material::matte("riser", noise(0.8, 0.03, 150.0, 1, seed()), n);
    let wall = Material::matte("wall", noise(0.72, 0.04, 200.0, 2, seed()), n);
    let plate = Material::matte("plate", noise(0.65, 0.08, 80.0, 2, seed()), n);
    let board = Material::matte(
        "board",
        Albedo::Checker {
            square_mm: BOARD_SQUARE_MM as f32,
            nx: BOARD_INNER_CORNERS[0] + 1,
            ny: BOARD_INNER_CORNERS[1] + 1,
            dark: 0.06,
            light: 0.85,
        },
        n,
    );
    let board_side = Material::matte("board_side", noise(0.5, 0.05, 100.0, 1, seed()), n);
    let ramp = Material::matte("ramp", noise(0.5, 0.2, 50.0, 3, seed()), n);
    let curb = Material::matte("curb", noise(0.62, 0.15, 40.0, 3, seed()), n);
    let mut sidewalk = Material::matte("sidewalk", noise(0.55, 0.2, 70.0, 3, seed()), n);
    sidewalk.gloss = 0.4;
    vec![floor, tread, riser, wall, plate, board, board_side, ramp, curb, sidewalk]
}

struct Built {
    geometry: Geometry,
    concave: Vec<ConcaveEdge>,
    motion: Motion,
    stairs: Option<StairTruth>,
    edges_world: Vec<[[f64; 3]; 2]>,
    params: serde_json::Value,
}

fn floor_box(z_top: f64) -> BoxPrim {
    BoxPrim::new([-FAR, -FAR, z_top - 1000.0], [FAR, FAR, z_top], M_FLOOR, M_FLOOR, false)
}

fn walking(rng: &mut ChaCha8Rng, travel_max_mm: f64, pitch_deg: (f64, f64)) -> Motion {
    let step_hz = u(rng, 1.7, 2.0);
    Motion {
        start_mm: [0.0, 0.0, u(rng, 1000.0, 1300.0)],
        speed_mm_s: u(rng, 800.0, 1100.0),
        travel_max_mm: travel_max_mm.max(0.0),
        yaw_rad: 0.0,
        pitch_rad: u(rng, pitch_deg.0, pitch_deg.1).to_radians(),
        step_hz,
        bob_mm: u(rng, 12.0, 15.0),
        lateral_sway_mm: u(rng, 8.0, 15.0),
        yaw_sway_rad: u(rng, 1.5, 2.5).to_radians(),
        pitch_sway_rad: u(rng, 0.5, 1.0).to_radians(),
        roll_sway_rad: u(rng, 0.3, 0.7).to_radians(),
        phase_rad: u(rng, 0.0, std::f64::consts::TAU),
        away: false,
    }
}

/// Per-step values: nominal ± 5 mm (so a flight varies by ≤ 10 mm), clamped to the range.
fn jitter(rng: &mut ChaCha8Rng, nominal: f64, lo: f64, hi: f64) -> f64 {
    let v = (nominal + u(rng, -5.0, 5.0)).clamp(lo, hi);
    (v * 10.0).round() / 10.0
}

struct FlightDraw {
    n: usize,
    risers: Vec<f64>,
    treads: Vec<f64>,
    nosings: Vec<f64>,
    width: f64,
    yaw_deg: f64,
    nominal: [f64; 3],
}

fn draw_flight(rng: &mut ChaCha8Rng) -> FlightDraw {
    let n = rng.gen_range(3..=8usize);
    let riser = u(rng, 100.0, 200.0);
    // Comfortable flights: 2R + G within 550–700 mm (UK rule), inside the test ranges.
    let g_lo = (550.0 - 2.0 * riser).max(220.0);
    let g_hi = (700.0 - 2.0 * riser).min(370.0);
    let tread = u(rng, g_lo, g_hi);
    let nosing = if rng.gen_bool(0.25) { 0.0 } else { u(rng, 5.0, 32.0) };
    let mut risers = Vec::with_capacity(n);
    let mut treads = Vec::with_capacity(n);
    let mut nosings = Vec::with_capacity(n);
    for _ in 0..n {
        risers.push(jitter(rng, riser, 100.0, 200.0));
        treads.push(jitter(rng, tread, 220.0, 370.0));
        nosings.push(if nosing == 0.0 { 0.0 } else { (nosing + u(rng, -2.0, 2.0)).clamp(0.0, 32.0).round() });
    }
    FlightDraw {
        n,
        risers,
        treads,
        nosings,
        width: u(rng, 750.0, 1500.0).round(),
        yaw_deg: (u(rng, -10.0, 10.0) * 10.0).round() / 10.0,
        nominal: [riser, tread, nosing],
    }
}

fn edge_world(t: &Transform, s: f64, half_w: f64, z: f64) -> [[f64; 3]; 2] {
    [t.apply([s, half_w, z]), t.apply([s, -half_w, z])]
}

fn concave_line(t: &Transform, s: f64, half_w: f64, z: f64, opening_rad: f64) -> ConcaveEdge {
    ConcaveEdge { a: t.apply([s, half_w, z]), b: t.apply([s, -half_w, z]), opening_rad }
}

fn build_upstairs(rng: &mut ChaCha8Rng, dist_mm: f64) -> Built {
    let f = draw_flight(rng);
    let walls = rng.gen_bool(0.5);
    let landing = u(rng, 900.0, 1400.0).round();
    let yaw = f.yaw_deg.to_radians();
    let flight = yaw_transform(yaw, [0.0, 0.0, 0.0]);
    let hw = f.width / 2.0;
    let mut edges = Vec::with_capacity(f.n);
    let mut z = 0.0;
    let mut zs = Vec::new();
    let mut e = dist_mm;
    for k in 0..f.n {
        z += f.risers[k];
        zs.push(z);
        edges.push(e);
        e += f.treads[k];
    }
    let top = zs[f.n - 1];
    let e_last = edges[f.n - 1];
    let mut boxes = Vec::new();
    let mut concave = Vec::new();
    let mut steps = Vec::new();
    let mut edges_world = Vec::new();
    let half_pi = std::f64::consts::FRAC_PI_2;
    for k in 0..f.n {
        let riser_s = edges[k] + f.nosings[k];
        let end = if k + 1 < f.n { edges[k + 1] + f.nosings[k + 1] } else { e_last + f.nominal[1] };
        let mut b = BoxPrim::new([riser_s, -hw, -50.0], [end, hw, zs[k]], M_RISER, M_TREAD, true);
        b.materials[1] = M_RISER;
        boxes.push(b);
        if f.nosings[k] > 0.5 {
            let mut nb =
                BoxPrim::new([edges[k], -hw, zs[k] - NOSE_THICK_MM], [riser_s, hw, zs[k]], M_TREAD, M_TREAD, true);
            nb.materials[4] = M_RISER;
            boxes.push(nb);
        }
        let below = if k == 0 { 0.0 } else { zs[k - 1] };
        concave.push(concave_line(&flight, riser_s, hw, below, half_pi));
        let tread_mm = if k + 1 < f.n { f.treads[k] } else { landing };
        let ew = edge_world(&flight, edges[k], hw, zs[k]);
        edges_world.push(ew);
        steps.push(StepTruth { riser_mm: f.risers[k], tread_mm, nosing_mm: f.nosings[k], edge_world_mm: ew });
    }
    // Upper landing (beyond the top step's nominal tread) and the wall behind it.
    let land_end = e_last + landing;
    boxes.push(BoxPrim::new([e_last + f.nominal[1], -hw, -50.0], [land_end, hw, top], M_RISER, M_FLOOR, false));
    let wall_hw = hw + 1500.0;
    boxes.push(BoxPrim::new(
        [land_end, -wall_hw, -50.0],
        [land_end + 200.0, wall_hw, top + 2600.0],
        M_WALL,
        M_WALL,
        false,
    ));
    concave.push(concave_line(&flight, land_end, hw, top, half_pi));
    if walls {
        for side in [-1.0, 1.0] {
            let (y0, y1) = if side > 0.0 { (hw, hw + 150.0) } else { (-hw - 150.0, -hw) };
            boxes.push(BoxPrim::new([dist_mm - 400.0, y0, -50.0], [land_end, y1, top + 2600.0], M_WALL, M_WALL, false));
        }
    }
    let mut geometry = Geometry::default();
    geometry.add(Transform::IDENTITY, vec![floor_box(0.0)]);
    geometry.add(flight, boxes);
    let motion = walking(rng, dist_mm - 600.0, (25.0, 40.0));
    let stairs = StairTruth { steps, width_mm: f.width, yaw_deg: f.yaw_deg, first_edge_mm: dist_mm };
    let params = json!({
        "steps": f.n,
        "nominal_riser_mm": f.nominal[0], "nominal_tread_mm": f.nominal[1], "nominal_nosing_mm": f.nominal[2],
        "nosing_thickness_mm": NOSE_THICK_MM,
        "landing_mm": landing, "side_walls": walls,
        "tread_convention": "tread_mm is the going from this edge to the next; the top step's tread_mm is the upper landing depth",
    });
    Built { geometry, concave, motion, stairs: Some(stairs), edges_world, params }
}

fn build_downstairs(rng: &mut ChaCha8Rng, dist_mm: f64) -> Built {
    let f = draw_flight(rng);
    let yaw = f.yaw_deg.to_radians();
    let flight = yaw_transform(yaw, [0.0, 0.0, 0.0]);
    let hw = f.width / 2.0;
    let behind = 3000.0;
    // Edge k at s = E_k, height z_k = −Σ_{j<k} r_j; its riser (set back towards
    // the rig by the nosing) drops r_k to the next tread.
    let mut es = Vec::with_capacity(f.n);
    let mut zs = Vec::with_capacity(f.n);
    let (mut e, mut z) = (dist_mm, 0.0);
    for k in 0..f.n {
        es.push(e);
        zs.push(z);
        z -= f.risers[k];
        e += f.treads[k];
    }
    let bottom = z;
    let deep = bottom - 300.0;
    let rs: Vec<f64> = (0..f.n).map(|k| es[k] - f.nosings[k]).collect();
    let mut boxes = Vec::new();
    let mut concave = Vec::new();
    let mut steps = Vec::new();
    let mut edges_world = Vec::new();
    let half_pi = std::f64::consts::FRAC_PI_2;
    for k in 0..f.n {
        // The tread at z_k runs from the riser above (or the landing) to riser k.
        let start = if k == 0 { -behind } else { rs[k - 1] };
        let mut b = BoxPrim::new(
            [start, -hw, deep],
            [rs[k], hw, zs[k]],
            M_RISER,
            if k == 0 { M_FLOOR } else { M_TREAD },
            k > 0,
        );
        b.materials[0] = M_RISER;
        boxes.push(b);
        if f.nosings[k] > 0.5 {
            let mut nb = BoxPrim::new(
                [rs[k], -hw, zs[k] - NOSE_THICK_MM],
                [es[k], hw, zs[k]],
                M_TREAD,
                if k == 0 { M_FLOOR } else { M_TREAD },
                true,
            );
            nb.materials[4] = M_RISER;
            boxes.push(nb);
        }
        concave.push(concave_line(&flight, rs[k], hw, zs[k] - f.risers[k], half_pi));
        let tread_mm = if k == 0 { dist_mm + behind } else { es[k] - es[k - 1] };
        let ew = edge_world(&flight, es[k], hw, zs[k]);
        edges_world.push(ew);
        steps.push(StepTruth { riser_mm: f.risers[k], tread_mm, nosing_mm: f.nosings[k], edge_world_mm: ew });
    }
    let last = rs[f.n - 1];
    let far_wall = last + 2500.0;
    // Lower floor, the wall at its far end, and the stairwell's side walls.
    boxes.push(BoxPrim::new(
        [last, -hw - 1500.0, bottom - 1000.0],
        [far_wall, hw + 1500.0, bottom],
        M_FLOOR,
        M_FLOOR,
        false,
    ));
    boxes.push(BoxPrim::new(
        [far_wall, -hw - 1500.0, bottom - 50.0],
        [far_wall + 200.0, hw + 1500.0, 2600.0],
        M_WALL,
        M_WALL,
        false,
    ));
    for side in [-1.0, 1.0] {
        let (y0, y1) = if side > 0.0 { (hw, hw + 150.0) } else { (-hw - 150.0, -hw) };
        boxes.push(BoxPrim::new([-behind, y0, bottom - 50.0], [far_wall, y1, 2600.0], M_WALL, M_WALL, false));
    }
    concave.push(concave_line(&flight, far_wall, hw, bottom, half_pi));
    let mut geometry = Geometry::default();
    geometry.add(flight, boxes);
    let motion = walking(rng, dist_mm - 400.0, (30.0, 40.0));
    let stairs = StairTruth { steps, width_mm: f.width, yaw_deg: f.yaw_deg, first_edge_mm: dist_mm };
    let params = json!({
        "steps": f.n,
        "nominal_riser_mm": f.nominal[0], "nominal_tread_mm": f.nominal[1], "nominal_nosing_mm": f.nominal[2],
        "nosing_thickness_mm": NOSE_THICK_MM,
        "landing_behind_rig_mm": behind, "lower_floor_z_mm": bottom, "side_walls": true,
        "tread_convention": "steps nearest first; tread_mm is the tread at the edge's height, from the previous edge (for the first edge: the top landing, from 3 m behind the start)",
    });
    Built { geometry, concave, motion, stairs: Some(stairs), edges_world, params }
}

fn build_curb(rng: &mut ChaCha8Rng, dist_mm: f64) -> Built {
    let riser = (u(rng, 100.0, 200.0) * 10.0).round() / 10.0;
    let yaw_deg = (u(rng, -10.0, 10.0) * 10.0).round() / 10.0;
    let depth = 2500.0;
    let width = 3000.0;
    let hw = width / 2.0;
    let t = yaw_transform(yaw_deg.to_radians(), [0.0, 0.0, 0.0]);
    let boxes = vec![
        BoxPrim::new([dist_mm, -hw, -50.0], [dist_mm + depth, hw, riser], M_CURB, M_SIDEWALK, true),
        BoxPrim::new(
            [dist_mm + depth, -hw - 2000.0, -50.0],
            [dist_mm + depth + 200.0, hw + 2000.0, riser + 2600.0],
            M_WALL,
            M_WALL,
            false,
        ),
    ];
    let concave = vec![
        concave_line(&t, dist_mm, hw, 0.0, std::f64::consts::FRAC_PI_2),
        concave_line(&t, dist_mm + depth, hw, riser, std::f64::consts::FRAC_PI_2),
    ];
    let ew = edge_world(&t, dist_mm, hw, riser);
    let steps = vec![StepTruth { riser_mm: riser, tread_mm: depth, nosing_mm: 0.0, edge_world_mm: ew }];
    let mut geometry = Geometry::default();
    geometry.add(Transform::IDENTITY, vec![floor_box(0.0)]);
    geometry.add(t, boxes);
    let motion = walking(rng, dist_mm - 500.0, (25.0, 40.0));
    let stairs = StairTruth { steps, width_mm: width, yaw_deg, first_edge_mm: dist_mm };
    let params = json!({ "curb_height_mm": riser, "sidewalk_depth_mm": depth, "curb_length_mm": width });
    Built { geometry, concave, motion, stairs: Some(stairs), edges_world: vec![ew], params }
}

fn build_flat(rng: &mut ChaCha8Rng) -> Built {
    let mut geometry = Geometry::default();
    geometry.add(Transform::IDENTITY, vec![floor_box(0.0)]);
    let motion = walking(rng, f64::MAX, (25.0, 40.0));
    Built { geometry, concave: vec![], motion, stairs: None, edges_world: vec![], params: json!({ "floor_z_mm": 0.0 }) }
}

fn build_wall(rng: &mut ChaCha8Rng, dist_mm: f64) -> Built {
    let yaw_deg = (u(rng, -15.0, 15.0) * 10.0).round() / 10.0;
    let t = yaw_transform(yaw_deg.to_radians(), [0.0, 0.0, 0.0]);
    let boxes = vec![BoxPrim::new([dist_mm, -4000.0, -50.0], [dist_mm + 200.0, 4000.0, 2800.0], M_WALL, M_WALL, false)];
    let concave = vec![concave_line(&t, dist_mm, 4000.0, 0.0, std::f64::consts::FRAC_PI_2)];
    let mut geometry = Geometry::default();
    geometry.add(Transform::IDENTITY, vec![floor_box(0.0)]);
    geometry.add(t, boxes);
    let along = dist_mm * yaw_deg.to_radians().cos();
    let motion = walking(rng, along - 800.0, (10.0, 20.0));
    let n = t.rotate([-1.0, 0.0, 0.0]);
    let params = json!({
        "wall_distance_mm": dist_mm, "wall_yaw_deg": yaw_deg, "wall_height_mm": 2800.0,
        "wall_plane_world": { "normal": n, "point": t.apply([dist_mm, 0.0, 0.0]) },
    });
    Built { geometry, concave, motion, stairs: None, edges_world: vec![], params }
}

fn build_ramp(rng: &mut ChaCha8Rng, dist_mm: f64) -> Built {
    let angle_deg = (u(rng, 4.0, 12.0) * 10.0).round() / 10.0;
    let yaw_deg = (u(rng, -8.0, 8.0) * 10.0).round() / 10.0;
    let a = angle_deg.to_radians();
    let run = 2500.0;
    let width = 1800.0;
    let hw = width / 2.0;
    let rise = run * a.tan();
    let flight = yaw_transform(yaw_deg.to_radians(), [0.0, 0.0, 0.0]);
    // The ramp's own frame: x up the slope from the foot line, z its surface normal.
    let (s, c) = a.sin_cos();
    let tilt =
        Transform { rotation: [[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]], translation_mm: [dist_mm, 0.0, 0.0] };
    let ramp_frame = flight.compose(&tilt);
    let slope = run / c;
    let mut geometry = Geometry::default();
    geometry.add(Transform::IDENTITY, vec![floor_box(0.0)]);
    geometry.add(ramp_frame, vec![BoxPrim::new([0.0, -hw, -400.0], [slope, hw, 0.0], M_RAMP, M_RAMP, false)]);
    let top_end = dist_mm + run + 3000.0;
    geometry.add(
        flight,
        vec![
            BoxPrim::new([dist_mm + run, -hw, -50.0], [top_end, hw, rise], M_RAMP, M_FLOOR, false),
            BoxPrim::new(
                [top_end, -hw - 2000.0, -50.0],
                [top_end + 200.0, hw + 2000.0, rise + 2600.0],
                M_WALL,
                M_WALL,
                false,
            ),
        ],
    );
    let concave = vec![concave_line(&flight, dist_mm, hw, 0.0, std::f64::consts::PI - a)];
    let motion = walking(rng, dist_mm - 300.0, (25.0, 40.0));
    let params = json!({
        "ramp_angle_deg": angle_deg, "ramp_start_mm": dist_mm, "ramp_run_mm": run, "ramp_rise_mm": rise,
        "ramp_width_mm": width, "ramp_yaw_deg": yaw_deg,
    });
    Built { geometry, concave, motion, stairs: None, edges_world: vec![], params }
}

fn build_vplate(rng: &mut ChaCha8Rng, seed: u64, dist_mm: f64) -> Built {
    let v_deg = [30.0, 60.0, 90.0][(seed % 3) as usize];
    let beta = (v_deg / 2.0f64).to_radians();
    let h = u(rng, 1000.0, 1200.0).round();
    let (plate_len, plate_h, thick) = (220.0, 300.0, 5.0);
    let apex = [dist_mm, 0.0, h];
    let (sb, cb) = beta.sin_cos();
    let mut geometry = Geometry::default();
    geometry.add(Transform::IDENTITY, vec![floor_box(0.0)]);
    let mut normals = Vec::new();
    for side in [1.0, -1.0] {
        // Local x from the apex along the plate towards the camera, local y
        // into the plate (the inner face is y = 0), z = x × y.
        let ux = [-cb, side * sb, 0.0];
        let inner = [-sb, -side * cb, 0.0];
        let uy = [-inner[0], -inner[1], -inner[2]];
        let uz = super::motion::cross(ux, uy);
        let rot = [[ux[0], uy[0], uz[0]], [ux[1], uy[1], uz[1]], [ux[2], uy[2], uz[2]]];
        let t = Transform { rotation: rot, translation_mm: apex };
        let mut b =
            BoxPrim::new([0.0, 0.0, -plate_h / 2.0], [plate_len, thick, plate_h / 2.0], M_PLATE, M_PLATE, false);
        b.materials = [M_PLATE; 6];
        geometry.add(t, vec![b]);
        normals.push(inner);
    }
    geometry.add(
        Transform::IDENTITY,
        vec![BoxPrim::new([dist_mm + 700.0, -4000.0, -50.0], [dist_mm + 900.0, 4000.0, 2800.0], M_WALL, M_WALL, false)],
    );
    let concave = vec![ConcaveEdge {
        a: [dist_mm, 0.0, h - plate_h / 2.0],
        b: [dist_mm, 0.0, h + plate_h / 2.0],
        opening_rad: v_deg.to_radians(),
    }];
    let motion = Motion::stationary([0.0, 0.0, h], 0.0);
    let params = json!({
        "v_angle_deg": v_deg, "apex_distance_mm": dist_mm,
        "apex_line_world_mm": [[dist_mm, 0.0, h - plate_h / 2.0], [dist_mm, 0.0, h + plate_h / 2.0]],
        "plate_length_mm": plate_len, "plate_height_mm": plate_h, "plate_thickness_mm": thick,
        "plate_normals_world": normals, "background_wall_mm": dist_mm + 700.0,
        "angle_choice": "v_angle_deg = [30, 60, 90][seed % 3]",
    });
    Built { geometry, concave, motion, stairs: None, edges_world: vec![], params }
}

fn rot_z(a: f64) -> [[f64; 3]; 3] {
    let (s, c) = a.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}
fn mat_mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    r
}

/// Polarization frames each checkerboard pose is held for (0.2 s at 30 fps):
/// a calibration run holds the board still, and a still spans at least one TOF
/// frame with still polarization frames on both sides.
pub const BOARD_HOLD_FRAMES: u32 = 6;
/// Inner corners of the synthetic board (OpenCV convention) and its square.
pub const BOARD_INNER_CORNERS: [u32; 2] = [12, 9];
pub const BOARD_SQUARE_MM: f64 = 10.0;

/// Lens distortion (k1, k2, p1, p2, k3) of the checkerboard scene's rig: an
/// 8 mm lens on the polarization camera, the DCAM550's wide-angle lens.
pub const CHECKERBOARD_POL_DISTORTION: [f64; 5] = [-0.09, 0.14, 0.0006, -0.0004, 0.0];
pub const CHECKERBOARD_TOF_DISTORTION: [f64; 5] = [-0.17, 0.04, 0.0009, -0.0005, 0.0];

/// Rotation by `angle` about the unit axis `k` (Rodrigues).
fn rot_axis(k: [f64; 3], angle: f64) -> [[f64; 3]; 3] {
    Transform::from_rotvec([k[0] * angle, k[1] * angle, k[2] * angle], [0.0; 3]).rotation
}

fn build_checkerboard(seed: u64, frames: u32, dist_mm: f64, cam: &CameraModel, pol_from_tof: &Transform) -> Built {
    let h = 1100.0;
    let cam_pose = camera_pose([0.0, 0.0, h], 0.0, 0.0, 0.0);
    let sq = BOARD_SQUARE_MM;
    let (nx, ny, margin, thick) = (BOARD_INNER_CORNERS[0] + 1, BOARD_INNER_CORNERS[1] + 1, 10.0, 3.0);
    let (bw, bh) = (sq * nx as f64, sq * ny as f64);
    let n_poses = frames.div_ceil(BOARD_HOLD_FRAMES);
    let mut poses = Vec::with_capacity(frames as usize);
    let mut pose_json = Vec::with_capacity(n_poses as usize);
    for p in 0..n_poses {
        let mut rng = stream(seed, Purpose::Board, p as u64, 0, 0);
        let d = u(&mut rng, 0.8, 1.45) * dist_mm;
        // Tilt 20–40° about a random in-plane axis, roll ±20°: no two views parallel.
        let phi = u(&mut rng, 0.0, std::f64::consts::TAU);
        let tilt = u(&mut rng, 20.0, 40.0).to_radians();
        let roll = u(&mut rng, -20.0, 20.0).to_radians();
        let rot = mat_mul(&cam_pose.rotation, &mat_mul(&rot_axis([phi.cos(), phi.sin(), 0.0], tilt), &rot_z(roll)));
        let half_w = d * (cam.width as f64 / 2.0) / cam.fx;
        let half_h = d * (cam.height as f64 / 2.0) / cam.fy;
        let reach = (bw.hypot(bh) / 2.0 + margin) * 1.05;
        // Every fifth pose covers the TOF's periphery (its intrinsics need the
        // image edges; the polarization camera sees little or none of it). A
        // quarter of the others run off one side of the polarization image by
        // 15–35 % of the board.
        let tof_edge = p % 5 == 2;
        let partial = !tof_edge && rng.gen_bool(0.25);
        let (ox, oy, d) = if tof_edge {
            let side = rng.gen_range(0..4u32);
            let along = u(&mut rng, -0.5, 0.5);
            let (ax, ay) = match side {
                0 => (u(&mut rng, 22.0, 26.0), along * 15.0),
                1 => (-u(&mut rng, 22.0, 26.0), along * 15.0),
                2 => (along * 20.0, u(&mut rng, 16.0, 19.0)),
                _ => (along * 20.0, -u(&mut rng, 16.0, 19.0)),
            };
            let c_tof = [d * ax.to_radians().tan(), d * ay.to_radians().tan(), d];
            let c = pol_from_tof.apply(c_tof);
            (c[0], c[1], c[2])
        } else if partial {
            let out = u(&mut rng, 0.15, 0.35);
            let side = rng.gen_range(0..4u32);
            let along = u(&mut rng, -0.3, 0.3);
            let (x, y) = match side {
                0 => (half_w - bw / 2.0 + out * bw, along * (half_h - reach).max(0.0)),
                1 => (-(half_w - bw / 2.0 + out * bw), along * (half_h - reach).max(0.0)),
                2 => (along * (half_w - reach).max(0.0), half_h - bh / 2.0 + out * bh),
                _ => (along * (half_w - reach).max(0.0), -(half_h - bh / 2.0 + out * bh)),
            };
            (x, y, d)
        } else {
            (
                u(&mut rng, -1.0, 1.0) * (half_w - reach).max(0.0) * 0.8,
                u(&mut rng, -1.0, 1.0) * (half_h - reach).max(0.0) * 0.8,
                d,
            )
        };
        // Board centre in the camera frame, then in the world.
        let centre = cam_pose.apply([ox, oy, d]);
        let local_c = [bw / 2.0, bh / 2.0, 0.0];
        let rc = [
            rot[0][0] * local_c[0] + rot[0][1] * local_c[1],
            rot[1][0] * local_c[0] + rot[1][1] * local_c[1],
            rot[2][0] * local_c[0] + rot[2][1] * local_c[1],
        ];
        let t = Transform { rotation: rot, translation_mm: [centre[0] - rc[0], centre[1] - rc[1], centre[2] - rc[2]] };
        let first = p * BOARD_HOLD_FRAMES;
        let last = (first + BOARD_HOLD_FRAMES).min(frames) - 1;
        for _ in first..=last {
            poses.push(t);
        }
        pose_json.push(json!({
            "pose": p, "frames": [first, last], "partial": partial, "tof_periphery": tof_edge,
            "world_from_board": t, "pol_from_board": cam_pose.inverse().compose(&t),
        }));
    }
    let mut geometry = Geometry::default();
    geometry.add(Transform::IDENTITY, vec![floor_box(0.0)]);
    geometry.add(
        Transform::IDENTITY,
        vec![BoxPrim::new(
            [dist_mm * 1.45 + 800.0, -4000.0, -50.0],
            [dist_mm * 1.45 + 1000.0, 4000.0, 2800.0],
            M_WALL,
            M_WALL,
            false,
        )],
    );
    let mut b =
        BoxPrim::new([-margin, -margin, 0.0], [bw + margin, bh + margin, thick], M_BOARD_SIDE, M_BOARD_SIDE, false);
    b.materials[4] = M_BOARD;
    let g = geometry.add(poses.first().copied().unwrap_or(Transform::IDENTITY), vec![b]);
    geometry.moving = Some((g, poses));
    let motion = Motion::stationary([0.0, 0.0, h], 0.0);
    let params = json!({
        "board": {
            "squares": [nx, ny], "square_mm": sq, "margin_mm": margin, "thickness_mm": thick,
            "inner_corners": [nx - 1, ny - 1],
            "hold_frames": BOARD_HOLD_FRAMES,
            "frame": "origin at the outer corner of square (0,0), x along the 13 squares, y along the 10, z into the board (the printed face is z = 0, facing -z); square (i,j) is dark when i+j is even; inner corner (i,j), i in 0..12, j in 0..9 (OpenCV order), at (10 (i+1), 10 (j+1), 0) mm",
        },
        "board_poses": pose_json,
    });
    Built { geometry, concave: vec![], motion, stairs: None, edges_world: vec![], params }
}

/// The full-resolution model of a polarization camera from its angle-image model.
pub(crate) fn full_res(sp: &CameraModel) -> CameraModel {
    sp.mosaic_from_angle_image()
}

impl SceneModel {
    /// Builds the scene, the walk and the clocks for `cfg` (deterministic in `cfg`).
    pub fn build(cfg: &SynthConfig) -> Result<SceneModel, SynthError> {
        cfg.validate()?;
        let mut rig = Rig::paper_default(cfg.right);
        if cfg.scene == Scene::Checkerboard {
            // Calibration targets see real lenses: the cameras' distortion is rendered.
            rig.pol_left.distortion = CHECKERBOARD_POL_DISTORTION;
            if let Some(r) = rig.pol_right.as_mut() {
                r.distortion = CHECKERBOARD_POL_DISTORTION;
            }
            rig.tof.distortion = CHECKERBOARD_TOF_DISTORTION;
        }
        let dist_m = cfg.distance_m.unwrap_or_else(|| default_distance(cfg.scene));
        let dist_mm = dist_m * 1000.0;
        let mut rng = stream(cfg.seed, Purpose::Scene, cfg.scene as u64, 0, 0);
        let mats = materials(&mut rng, cfg.scene);
        let built = match cfg.scene {
            Scene::Upstairs => build_upstairs(&mut rng, dist_mm),
            Scene::Downstairs => build_downstairs(&mut rng, dist_mm),
            Scene::Flat => build_flat(&mut rng),
            Scene::Wall => build_wall(&mut rng, dist_mm),
            Scene::Ramp => build_ramp(&mut rng, dist_mm),
            Scene::Curb => build_curb(&mut rng, dist_mm),
            Scene::Vplate => build_vplate(&mut rng, cfg.seed, dist_mm),
            Scene::Checkerboard => {
                build_checkerboard(cfg.seed, cfg.frames, dist_mm, &full_res(&rig.pol_left), &rig.pol_from_tof)
            }
        };
        let mut lrng = stream(cfg.seed, Purpose::Motion, 1, 0, 0);
        // Stairs and floors: a ceiling light behind-left of the walker; targets: a lamp beside the camera.
        let l = match cfg.scene {
            Scene::Vplate | Scene::Checkerboard => [-0.75, u(&mut lrng, -0.1, 0.1), 0.6],
            _ => [u(&mut lrng, -0.45, -0.25), u(&mut lrng, 0.15, 0.35), 0.88],
        };
        let ln = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
        let light_world = [l[0] / ln, l[1] / ln, l[2] / ln];
        let timing = make_timing(cfg);
        let tof_frames = timing.tof_frames(cfg.frames);
        let sensor = SensorModel::IMX250MZR;
        let tof_model = TofNoiseModel::DCAM550;
        let mut motion = built.motion;
        motion.away = cfg.walk_away;
        let params = json!({
            "synth": {
                "frames": cfg.frames, "seed": cfg.seed, "right": cfg.right, "pixel_format": cfg.pixel_format.name(),
                "distance_m": dist_m, "noise": cfg.noise, "dense_every": cfg.dense_every, "layout": cfg.layout.degrees(),
                "walk_away": cfg.walk_away,
            },
            "scene": built.params,
            "motion": motion,
            "timing": timing,
            "light_world": light_world,
            "lighting": { "ambient": AMBIENT, "diffuse": DIFFUSE, "env": ENV, "background": BACKGROUND },
            "materials": mats,
            "sensor_model": sensor,
            "tof_noise_model": tof_model,
            "conventions": {
                "aop": "radians in [0, pi), from image +u (right) towards +v (down); analyser 45 deg = top-left to bottom-right diagonal",
                "bbox_px": "full-resolution pixel-centre coordinates, [min_col - 0.5, min_row - 0.5, max_col + 0.5, max_row + 0.5] of pixels that see stair geometry",
            },
        });
        let truth = SceneTruth {
            scene: cfg.scene.name().to_string(),
            label: cfg.scene.label(),
            seed: cfg.seed,
            stairs: built.stairs,
            refractive_index: REFRACTIVE_INDEX,
            params,
        };
        Ok(SceneModel {
            cfg: cfg.clone(),
            rig,
            truth,
            sensor,
            tof_model,
            geometry: built.geometry,
            materials: mats,
            concave: built.concave,
            motion,
            timing,
            light_world,
            edges_world: built.edges_world,
            tof_frames,
        })
    }

    pub fn config(&self) -> &SynthConfig {
        &self.cfg
    }

    pub fn rig(&self) -> &Rig {
        &self.rig
    }

    /// The scene truth written into the dump's `scene` record.
    pub fn scene_truth(&self) -> &SceneTruth {
        &self.truth
    }

    pub fn sensor_model(&self) -> &SensorModel {
        &self.sensor
    }

    pub fn tof_model(&self) -> &TofNoiseModel {
        &self.tof_model
    }

    /// Width of the antialiasing filter of checker albedo, in each camera's
    /// pixels (pixel area plus lens blur); 0 = point sampling (other scenes).
    pub(crate) fn blur_px(&self) -> f32 {
        if self.cfg.scene == Scene::Checkerboard {
            1.5
        } else {
            0.0
        }
    }

    /// Polarization frames (= `cfg.frames`).
    pub fn pol_frames(&self) -> u32 {
        self.cfg.frames
    }

    /// TOF frames over the same time span.
    pub fn tof_frames(&self) -> u32 {
        self.tof_frames
    }

    /// Mid-exposure time of polarization frame `k`, s from the start.
    pub fn pol_time_s(&self, k: u32) -> f64 {
        self.timing.pol_time_s(k)
    }

    /// Mid-exposure time of TOF frame `j`, s from the start.
    pub fn tof_time_s(&self, j: u32) -> f64 {
        self.timing.tof_time_s(j)
    }

    /// The polarization frame whose scene state (board pose) holds at `t_s`.
    pub fn pol_frame_at(&self, t_s: f64) -> u32 {
        let k = (t_s * self.timing.pol_fps + 1e-9).floor().max(0.0) as u32;
        k.min(self.cfg.frames.saturating_sub(1))
    }

    /// Pose of the left polarization camera at `t_s`.
    pub fn world_from_pol_at(&self, t_s: f64) -> Transform {
        self.motion.world_from_pol(t_s)
    }

    /// Pose of the left polarization camera at frame `k` (as in `FrameTruth.world_from_pol`).
    pub fn world_from_pol(&self, k: u32) -> Transform {
        self.motion.world_from_pol(self.pol_time_s(k))
    }

    /// Pose of the right polarization camera at frame `k`, if the rig has one.
    pub fn world_from_right(&self, k: u32) -> Option<Transform> {
        let right_from_left = self.rig.right_from_left?;
        Some(self.world_from_pol(k).compose(&right_from_left.inverse()))
    }

    /// Pose of the TOF at TOF frame `j`: world_from_pol(t_j) ∘ pol_from_tof.
    pub fn world_from_tof(&self, j: u32) -> Transform {
        self.world_from_pol_at(self.tof_time_s(j)).compose(&self.rig.pol_from_tof)
    }

    /// The full-resolution (2448×2048) model of the left (or right) polarization camera.
    pub fn pol_camera(&self, right: bool) -> Option<CameraModel> {
        let sp = if right { self.rig.pol_right? } else { self.rig.pol_left };
        Some(full_res(&sp))
    }

    /// Metadata of polarization frame `k` of `stream` (PolLeft or PolRight).
    pub fn pol_meta(&self, stream: StreamId, k: u32) -> FrameMeta {
        let t = self.pol_time_s(k);
        let tm = &self.timing;
        let (offset, drift, jitter) = if stream == StreamId::PolRight {
            (tm.right_device_offset_ns, tm.right_drift_ppm, tm.right_jitter_ns.get(k as usize).copied().unwrap_or(0))
        } else {
            (tm.pol_device_offset_ns, tm.pol_drift_ppm, tm.pol_jitter_ns.get(k as usize).copied().unwrap_or(0))
        };
        let cam = full_res(&self.rig.pol_left);
        FrameMeta {
            stream,
            seq: k as u64,
            device_ts_ns: device_ts(offset, drift, t),
            host_rx_ns: tm.host_ns(t, tm.pol_latency_ns, jitter),
            width: cam.width,
            height: cam.height,
            pixel_format: self.cfg.pixel_format,
            layout: Some(self.cfg.layout),
            exposure_us: POL_EXPOSURE_US,
            gain_db: 0.0,
        }
    }

    /// Metadata of TOF frame `j` of `stream` (TofDepth or TofIr; both share the clock).
    pub fn tof_meta(&self, stream: StreamId, j: u32) -> FrameMeta {
        let t = self.tof_time_s(j);
        let tm = &self.timing;
        let jitter = tm.tof_jitter_ns.get(j as usize).copied().unwrap_or(0);
        FrameMeta {
            stream,
            seq: j as u64,
            device_ts_ns: device_ts(tm.tof_device_offset_ns, tm.tof_drift_ppm, t),
            host_rx_ns: tm.host_ns(t, tm.tof_latency_ns, jitter),
            width: self.rig.tof.width,
            height: self.rig.tof.height,
            pixel_format: if stream == StreamId::TofIr { PixelFormat::Mono16 } else { PixelFormat::Coord3dC16 },
            layout: None,
            exposure_us: TOF_EXPOSURE_US,
            gain_db: 0.0,
        }
    }
}

fn make_timing(cfg: &SynthConfig) -> Timing {
    let mut rng = stream(cfg.seed, Purpose::Timing, 0, 0, 0);
    let pol_fps = 30.0;
    let tof_fps = 15.0;
    let tof_phase_s = u(&mut rng, 0.005, 0.03);
    let mut t = Timing {
        pol_fps,
        tof_fps,
        tof_phase_s,
        host_base_ns: 1_000_000_000_000 + rng.gen_range(0..1_000_000_000u64),
        pol_device_offset_ns: 7_000_000_000_000 + rng.gen_range(0..1_000_000_000_000u64),
        right_device_offset_ns: 9_000_000_000_000 + rng.gen_range(0..1_000_000_000_000u64),
        tof_device_offset_ns: 40_000_000_000 + rng.gen_range(0..10_000_000_000u64),
        pol_drift_ppm: u(&mut rng, 10.0, 30.0),
        right_drift_ppm: u(&mut rng, -30.0, -10.0),
        tof_drift_ppm: u(&mut rng, -50.0, 50.0),
        // Mid-exposure to host: half the exposure, readout and USB transfer.
        pol_latency_ns: 2_000_000 + 15_000_000,
        tof_latency_ns: 38_000_000,
        pol_jitter_ns: Vec::new(),
        right_jitter_ns: Vec::new(),
        tof_jitter_ns: Vec::new(),
    };
    let n_tof = t.tof_frames(cfg.frames);
    t.pol_jitter_ns = (0..cfg.frames).map(|_| rng.gen_range(0..800_000u64)).collect();
    t.right_jitter_ns = (0..cfg.frames).map(|_| rng.gen_range(0..800_000u64)).collect();
    t.tof_jitter_ns = (0..n_tof).map(|_| rng.gen_range(0..2_000_000u64)).collect();
    t
}
