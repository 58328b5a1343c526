//! The TOF renderer: 640×480 depth (mm, z along the TOF optical axis) and IR
//! amplitude, with the noise model of [`TofNoiseModel`](super::TofNoiseModel).

use rand::Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;
use stairsense_drivers::{CameraModel, Transform};

use super::geometry::{dist_to_segment, CamScene};
use super::rng::{stream, Purpose};
use super::{SceneModel, SynthError};

/// Per-pixel flags of [`TofTruth::flags`].
pub mod tof_flags {
    /// The centre ray hit a surface.
    pub const HIT: u8 = 1;
    /// A 4-neighbour lies across a depth jump (see `TofNoiseModel`).
    pub const EDGE: u8 = 2;
    /// The pixel was made a flying pixel (mixed depth).
    pub const FLYING: u8 = 4;
    /// The return was too weak or out of range: depth 0.
    pub const DROPPED: u8 = 8;
    /// Multipath bias above 0.5 mm.
    pub const MULTIPATH: u8 = 16;
}

/// Noise-free truth of one TOF frame, row-major 640×480.
#[derive(Debug, Clone, PartialEq)]
pub struct TofTruth {
    pub width: u32,
    pub height: u32,
    /// True z depth along the TOF optical axis, mm (0: no hit).
    pub depth_mm: Vec<f32>,
    /// Noise-free IR amplitude (DN).
    pub amplitude: Vec<f32>,
    /// Depth noise σ the model applied, mm.
    pub sigma_mm: Vec<f32>,
    /// Multipath bias the model added, mm.
    pub multipath_mm: Vec<f32>,
    /// Depth before noise (true, or mixed for flying pixels) plus bias, mm.
    pub expected_mm: Vec<f32>,
    pub flags: Vec<u8>,
}

impl TofTruth {
    pub fn new(width: u32, height: u32) -> TofTruth {
        let n = width as usize * height as usize;
        TofTruth {
            width,
            height,
            depth_mm: vec![0.0; n],
            amplitude: vec![0.0; n],
            sigma_mm: vec![0.0; n],
            multipath_mm: vec![0.0; n],
            expected_mm: vec![0.0; n],
            flags: vec![0; n],
        }
    }
}

/// Renders the TOF streams of a [`SceneModel`].
pub struct TofRenderer<'m> {
    model: &'m SceneModel,
    cam: CameraModel,
    /// Undistorted normalised ray per pixel, when the lens has distortion.
    rays: Option<Vec<[f32; 2]>>,
}

#[derive(Clone, Copy, Default)]
struct Px {
    z: f32,
    range: f32,
    amp: f32,
    bias: f32,
    prim: u16,
}

const TOF_BAND_ROWS: usize = 8;

/// One band of the truth planes: depth, amplitude, sigma, multipath, expected, flags.
type TruthChunk<'a> = (&'a mut [f32], &'a mut [f32], &'a mut [f32], &'a mut [f32], &'a mut [f32], &'a mut [u8]);

impl<'m> TofRenderer<'m> {
    pub fn new(model: &'m SceneModel) -> TofRenderer<'m> {
        let cam = model.rig().tof;
        TofRenderer { model, cam, rays: super::pol::undistorted_rays(&cam) }
    }

    pub fn camera(&self) -> &CameraModel {
        &self.cam
    }

    pub fn pixels(&self) -> usize {
        self.cam.width as usize * self.cam.height as usize
    }

    /// Renders TOF frame `j` into `depth` and `ir` (640×480 each, row-major)
    /// and, when given, its truth. Returns the TOF pose used.
    pub fn render(
        &self,
        j: u32,
        depth: &mut [u16],
        ir: &mut [u16],
        truth: Option<&mut TofTruth>,
    ) -> Result<Transform, SynthError> {
        let n = self.pixels();
        for (name, len) in [("depth", depth.len()), ("ir", ir.len())] {
            if len != n {
                return Err(SynthError::BufferSize { name, expected: n, got: len });
            }
        }
        let model = self.model;
        let nm = *model.tof_model();
        let t_s = model.tof_time_s(j);
        let pol_frame = model.pol_frame_at(t_s);
        let pose = model.world_from_tof(j);
        let scene = CamScene::new(&model.geometry, pol_frame, &pose, &self.cam);
        let cam_from_world = pose.inverse();
        let edges: Vec<([f32; 3], [f32; 3], f64)> = model
            .concave
            .iter()
            .map(|e| {
                let a = cam_from_world.apply(e.a);
                let b = cam_from_world.apply(e.b);
                ([a[0] as f32, a[1] as f32, a[2] as f32], [b[0] as f32, b[1] as f32, b[2] as f32], e.opening_rad)
            })
            .collect();
        let (w, h) = (self.cam.width as usize, self.cam.height as usize);
        let (fx, fy, cx, cy) = (self.cam.fx as f32, self.cam.fy as f32, self.cam.cx as f32, self.cam.cy as f32);
        let mats = &model.materials;
        let rays = self.rays.as_deref();
        let blur_px = model.blur_px();
        // Pass 1: centre rays.
        let mut px = vec![Px::default(); n];
        px.par_chunks_mut(w).enumerate().for_each(|(row, out)| {
            let mut cands = Vec::with_capacity(64);
            if rays.is_some() {
                // The culling rectangles are pinhole projections: with a lens, test everything.
                scene.all(&mut cands);
            } else {
                scene.candidates(0.0, row as f32, (w - 1) as f32, row as f32, &mut cands);
            }
            let dy = (row as f32 - cy) / fy;
            for (col, p) in out.iter_mut().enumerate() {
                let dx = (col as f32 - cx) / fx;
                let d = match rays {
                    Some(r) => {
                        let [x, y] = r[row * w + col];
                        [x, y, 1.0]
                    }
                    None => [dx, dy, 1.0],
                };
                let Some(e) = scene.intersect(d, &cands) else {
                    *p = Px { prim: u16::MAX, ..Px::default() };
                    continue;
                };
                let hit = scene.hit_info(&e);
                let (t, bi) = (e.t, e.prim);
                let len = (d[0] * d[0] + d[1] * d[1] + 1.0).sqrt();
                let range = t * len;
                let cos = (-(hit.normal[0] * d[0] + hit.normal[1] * d[1] + hit.normal[2]) / len).max(0.0);
                let albedo = if blur_px > 0.0 {
                    let [wu, wv] = scene.footprint(&e, d, hit.normal, [1.0 / fx, 1.0 / fy], blur_px);
                    mats[hit.material as usize].albedo_filtered(hit.uv[0], hit.uv[1], wu, wv)
                } else {
                    mats[hit.material as usize].albedo_at(hit.uv[0], hit.uv[1])
                };
                let amp = nm.amplitude(albedo as f64, cos as f64, range as f64) as f32;
                let q = [t * d[0], t * d[1], t];
                let mut bias = 0f64;
                for (a, b, opening) in &edges {
                    let dist = dist_to_segment(q, *a, *b) as f64;
                    bias = bias.max(nm.multipath_mm(dist, *opening));
                }
                *p = Px { z: t, range, amp, bias: bias as f32, prim: bi };
            }
        });
        // Pass 2: edges, flying pixels, noise, dropouts.
        let cfg = model.config();
        let noise = cfg.noise;
        let seed = cfg.seed;
        let mut truth = truth;
        if let Some(t) = truth.as_deref_mut() {
            *t = TofTruth::new(w as u32, h as u32);
        }
        let px = &px;
        let band = TOF_BAND_ROWS * w;
        let mut tchunks: Vec<Option<TruthChunk<'_>>> = match truth {
            Some(t) => t
                .depth_mm
                .chunks_mut(band)
                .zip(t.amplitude.chunks_mut(band))
                .zip(t.sigma_mm.chunks_mut(band))
                .zip(t.multipath_mm.chunks_mut(band))
                .zip(t.expected_mm.chunks_mut(band))
                .zip(t.flags.chunks_mut(band))
                .map(|(((((a, b), c), d), e), f)| Some((a, b, c, d, e, f)))
                .collect(),
            None => (0..h.div_ceil(TOF_BAND_ROWS)).map(|_| None).collect(),
        };
        depth.par_chunks_mut(band).zip(ir.par_chunks_mut(band)).zip(tchunks.par_iter_mut()).enumerate().for_each(
            |(bi, ((dch, ich), tch))| {
                let mut rng = stream(seed, Purpose::TofNoise, j as u64, bi as u64, 0);
                for (k, (dout, iout)) in dch.iter_mut().zip(ich.iter_mut()).enumerate() {
                    let idx = bi * band + k;
                    let (row, col) = (idx / w, idx % w);
                    let z_noise: f32 = rng.sample(StandardNormal);
                    let ir_noise: f32 = rng.sample(StandardNormal);
                    let u_fly: f32 = rng.gen();
                    let u_mix: f32 = rng.gen();
                    let p = px[idx];
                    let mut flags = 0u8;
                    if p.prim == u16::MAX {
                        *dout = 0;
                        *iout = 0;
                        if let Some(t) = tch.as_mut() {
                            t.5[k] = tof_flags::DROPPED;
                        }
                        continue;
                    }
                    flags |= tof_flags::HIT;
                    // Largest depth jump to a 4-neighbour on another surface.
                    let thr = (nm.flying_jump_min_mm as f32).max(nm.flying_jump_rel as f32 * p.z);
                    let mut jump_z = None;
                    let mut best = thr;
                    let mut check = |r: usize, c: usize| {
                        let q = px[r * w + c];
                        if q.prim != p.prim {
                            if q.prim == u16::MAX {
                                flags |= tof_flags::EDGE;
                            } else if (q.z - p.z).abs() > best {
                                best = (q.z - p.z).abs();
                                jump_z = Some(q.z);
                            }
                        }
                    };
                    if row > 0 {
                        check(row - 1, col);
                    }
                    if row + 1 < h {
                        check(row + 1, col);
                    }
                    if col > 0 {
                        check(row, col - 1);
                    }
                    if col + 1 < w {
                        check(row, col + 1);
                    }
                    let mut z = p.z;
                    if let Some(zn) = jump_z {
                        flags |= tof_flags::EDGE;
                        if (u_fly as f64) < nm.flying_prob {
                            let wgt = 0.1 + 0.8 * u_mix;
                            z = (1.0 - wgt) * p.z + wgt * zn;
                            flags |= tof_flags::FLYING;
                        }
                    }
                    if p.bias > 0.5 {
                        flags |= tof_flags::MULTIPATH;
                    }
                    let sigma = nm.sigma_mm(p.amp as f64) as f32;
                    let expected = z + p.bias;
                    let valid = nm.valid(p.amp as f64, p.range as f64);
                    if valid {
                        let v = if noise { expected + sigma * z_noise } else { expected };
                        *dout = v.round().clamp(1.0, 65535.0) as u16;
                    } else {
                        *dout = 0;
                        flags |= tof_flags::DROPPED;
                    }
                    let a = if noise { p.amp + nm.ir_noise as f32 * p.amp.max(0.0).sqrt() * ir_noise } else { p.amp };
                    *iout = a.round().clamp(0.0, 65535.0) as u16;
                    if let Some(t) = tch.as_mut() {
                        t.0[k] = p.z;
                        t.1[k] = p.amp;
                        t.2[k] = sigma;
                        t.3[k] = p.bias;
                        t.4[k] = expected;
                        t.5[k] = flags;
                    }
                }
            },
        );
        Ok(pose)
    }
}
