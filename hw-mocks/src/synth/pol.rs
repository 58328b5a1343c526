//! The polarization camera renderer: one ray per full-resolution mosaic pixel.

use rand::Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;
use stairsense_drivers::dump::DenseTruth;
use stairsense_drivers::layout::Angle;
use stairsense_drivers::{CameraModel, PixelFormat, StreamId, Transform};

use super::geometry::CamScene;
use super::material::Material;
use super::polar::{diffuse_dop_f32, specular_f32};
use super::rng::{stream, Purpose};
use super::scene::{AMBIENT, BACKGROUND, DIFFUSE, ENV};
use super::{SceneModel, SynthError};

/// Rows per band: the unit of parallel work and of noise streams.
pub(crate) const BAND_ROWS: usize = 16;
/// Columns per culling tile.
const TILE_COLS: usize = 32;

/// Which polarization camera.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PolEye {
    Left,
    Right,
}

impl PolEye {
    pub const fn stream(self) -> StreamId {
        match self {
            PolEye::Left => StreamId::PolLeft,
            PolEye::Right => StreamId::PolRight,
        }
    }
}

/// Noise-free full-resolution truth of one polarization frame, row-major,
/// `width × height` values per plane (pixel (col, row) at `row·width + col`).
///
/// - `intensity[a.index()]` (see `stairsense_drivers::layout::Angle::index`:
///   0 → I0, 1 → I45, 2 → I90, 3 → I135): the expected value of a pixel behind
///   an analyser at that angle, in DN of the configured pixel format (0..255 or
///   0..4095), as f32, *before* noise, clipping and rounding, with the
///   polarizer's finite extinction ratio included. The raw mosaic pixel at
///   (col, row) is the rounded, clipped, noisy value of
///   `intensity[layout.angle_at(row, col).index()]`. Every pixel has all four,
///   so this is the ideal demosaicing result.
/// - `dop`: the scene's physical degree of linear polarization (Fresnel,
///   diffuse + glossy), without the polarizer. A perfect Stokes decode of
///   `intensity` gives `dop · SensorModel::contrast()` (= dop · 299/301).
/// - `aop`: the angle of polarization in [0, π), from image +u towards +v.
/// - `s0`: total radiance s0 in DN (= I0 + I90 = I45 + I135).
#[derive(Debug, Clone, PartialEq)]
pub struct PolTruth {
    pub width: u32,
    pub height: u32,
    pub intensity: [Vec<f32>; 4],
    pub dop: Vec<f32>,
    pub aop: Vec<f32>,
    pub s0: Vec<f32>,
}

impl PolTruth {
    pub fn new(width: u32, height: u32) -> PolTruth {
        let n = width as usize * height as usize;
        PolTruth {
            width,
            height,
            intensity: [vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]],
            dop: vec![0.0; n],
            aop: vec![0.0; n],
            s0: vec![0.0; n],
        }
    }

    /// The noise-free intensity at (col, row) behind analyser `angle`.
    pub fn intensity_at(&self, angle: Angle, row: usize, col: usize) -> f32 {
        self.intensity[angle.index()][row * self.width as usize + col]
    }
}

/// What a frame render found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolFrameStats {
    pub world_from_cam: Transform,
    /// Bounding box of pixels that see stair geometry, pixel-centre coordinates
    /// [min_col − 0.5, min_row − 0.5, max_col + 0.5, max_row + 0.5].
    pub stair_bbox_px: Option<[f64; 4]>,
    pub stair_pixels: u64,
    /// Pixels whose noisy value clipped at full scale.
    pub saturated_pixels: u64,
}

/// Renders the polarization mosaic of one camera of a [`SceneModel`].
pub struct PolRenderer<'m> {
    model: &'m SceneModel,
    eye: PolEye,
    cam: CameraModel,
    /// Undistorted normalised ray per pixel, when the lens has distortion.
    rays: Option<Vec<[f32; 2]>>,
}

struct BandOut<'a> {
    band: usize,
    raw: &'a mut [u8],
    truth: Option<TruthBand<'a>>,
    depth: Option<&'a mut [f32]>,
    normals: Option<&'a mut [f32]>,
}

struct TruthBand<'a> {
    i: [&'a mut [f32]; 4],
    dop: &'a mut [f32],
    aop: &'a mut [f32],
    s0: &'a mut [f32],
}

#[derive(Clone, Copy)]
struct BandStats {
    bbox: [usize; 4],
    stair: u64,
    saturated: u64,
}

struct Ctx<'a> {
    scene: CamScene,
    mats: &'a [Material],
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    light: [f32; 3],
    /// Electrons per unit s0 for one analyser pixel (exposure_scale / 2).
    ke: f32,
    inv_k: f32,
    read2: f32,
    max_dn: f32,
    contrast: f32,
    noise: bool,
    format: PixelFormat,
    /// (cos 2α, sin 2α) of the analyser at cell (row & 1, col & 1).
    cells: [[f32; 2]; 4],
    width: usize,
    seed: u64,
    stream: u64,
    frame: u64,
    /// Undistorted normalised ray (x, y) per pixel, when the lens has distortion.
    rays: Option<&'a [[f32; 2]]>,
    /// Filter width of the antialiased checker, pixels (pixel area and optics).
    blur_px: f32,
}

/// Scene Stokes at one pixel (radiance units).
#[derive(Clone, Copy)]
struct Sample {
    s0: f32,
    s1: f32,
    s2: f32,
    t: f32,
    normal: [f32; 3],
    stair: bool,
}

const ANGLE_CS: [[f32; 2]; 4] = [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]];

impl Ctx<'_> {
    #[inline]
    fn shade(&self, d: [f32; 3], cands: &[u16]) -> Sample {
        let Some(e) = self.scene.intersect(d, cands) else {
            return Sample { s0: BACKGROUND, s1: 0.0, s2: 0.0, t: 0.0, normal: [0.0; 3], stair: false };
        };
        let h = self.scene.hit_info(&e);
        let t = h.t;
        let m = &self.mats[h.material as usize];
        let n = h.normal;
        let inv_len = 1.0 / (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let v = [-d[0] * inv_len, -d[1] * inv_len, -d[2] * inv_len];
        let cos_z = (n[0] * v[0] + n[1] * v[1] + n[2] * v[2]).clamp(0.0, 1.0);
        let albedo = if self.blur_px > 0.0 {
            let [wu, wv] = self.scene.footprint(&e, d, n, [1.0 / self.fx, 1.0 / self.fy], self.blur_px);
            m.albedo_filtered(h.uv[0], h.uv[1], wu, wv)
        } else {
            m.albedo_at(h.uv[0], h.uv[1])
        };
        let ndl = (n[0] * self.light[0] + n[1] * self.light[1] + n[2] * self.light[2]).max(0.0);
        let ld = albedo * (AMBIENT + DIFFUSE * ndl);
        let rho_d = diffuse_dop_f32(m.n, cos_z);
        // Diffuse light is polarized in the plane of incidence: along the
        // normal's component perpendicular to the ray, projected on the sensor.
        let ex = n[0] - cos_z * v[0];
        let ey = n[1] - cos_z * v[1];
        let e2 = ex * ex + ey * ey;
        let (c2, s2) = if e2 > 1e-12 { ((ex * ex - ey * ey) / e2, 2.0 * ex * ey / e2) } else { (1.0, 0.0) };
        let gloss = m.gloss_at(h.uv[0], h.uv[1]);
        let (ls, rho_s) = if gloss > 0.0 {
            let (r, p) = specular_f32(m.n, cos_z);
            (gloss * ENV * r, p)
        } else {
            (0.0, 0.0)
        };
        // Specular polarization is perpendicular to the plane of incidence (AoP + 90°).
        let p = ld * rho_d - ls * rho_s;
        Sample { s0: ld + ls, s1: p * c2, s2: p * s2, t, normal: n, stair: h.stair }
    }

    fn render_band(&self, out: BandOut<'_>) -> BandStats {
        let w = self.width;
        let row0 = out.band * BAND_ROWS;
        let rows = out.raw.len() / self.format.row_bytes(w as u32) as usize;
        let mut mu = vec![0f32; rows * w];
        let mut cands = Vec::with_capacity(64);
        let mut stats = BandStats { bbox: [usize::MAX, usize::MAX, 0, 0], stair: 0, saturated: 0 };
        let BandOut { raw, mut truth, mut depth, mut normals, .. } = out;
        let mut tc0 = 0;
        while tc0 < w {
            let tc1 = (tc0 + TILE_COLS).min(w);
            if self.rays.is_some() {
                // The culling rectangles are pinhole projections: with a lens, test everything.
                self.scene.all(&mut cands);
            } else {
                self.scene.candidates(tc0 as f32, row0 as f32, (tc1 - 1) as f32, (row0 + rows - 1) as f32, &mut cands);
            }
            for r in 0..rows {
                let row = row0 + r;
                let dy = (row as f32 - self.cy) / self.fy;
                let cell_row = (row & 1) << 1;
                for col in tc0..tc1 {
                    let dx = (col as f32 - self.cx) / self.fx;
                    let d = match self.rays {
                        Some(rays) => {
                            let [x, y] = rays[row * w + col];
                            [x, y, 1.0]
                        }
                        None => [dx, dy, 1.0],
                    };
                    let s = self.shade(d, &cands);
                    let i = r * w + col;
                    let [ca, sa] = self.cells[cell_row | (col & 1)];
                    mu[i] = self.ke * (s.s0 + self.contrast * (s.s1 * ca + s.s2 * sa));
                    if s.stair {
                        stats.stair += 1;
                        stats.bbox = [
                            stats.bbox[0].min(col),
                            stats.bbox[1].min(row),
                            stats.bbox[2].max(col),
                            stats.bbox[3].max(row),
                        ];
                    }
                    if let Some(tb) = truth.as_mut() {
                        let scale = self.ke * self.inv_k;
                        for (k, cs) in ANGLE_CS.iter().enumerate() {
                            tb.i[k][i] = scale * (s.s0 + self.contrast * (s.s1 * cs[0] + s.s2 * cs[1]));
                        }
                        let pol = (s.s1 * s.s1 + s.s2 * s.s2).sqrt();
                        tb.dop[i] = if s.s0 > 0.0 { pol / s.s0 } else { 0.0 };
                        let mut a = 0.5 * s.s2.atan2(s.s1);
                        if a < 0.0 {
                            a += std::f32::consts::PI;
                        }
                        if a >= std::f32::consts::PI {
                            a -= std::f32::consts::PI;
                        }
                        tb.aop[i] = a;
                        tb.s0[i] = 2.0 * scale * s.s0;
                    }
                    if let Some(dp) = depth.as_mut() {
                        dp[i] = s.t;
                    }
                    if let Some(nm) = normals.as_mut() {
                        nm[3 * i..3 * i + 3].copy_from_slice(&s.normal);
                    }
                }
            }
            tc0 = tc1;
        }
        // Sensor: shot + read noise, quantisation, packing; row-major so the
        // noise stream does not depend on the tiling.
        let mut rng =
            self.noise.then(|| stream(self.seed, Purpose::PolNoise, self.stream, self.frame, out_band_key(row0)));
        let row_bytes = self.format.row_bytes(w as u32) as usize;
        let mut dn = vec![0u16; w];
        for r in 0..rows {
            for (col, v) in dn.iter_mut().enumerate() {
                let m = mu[r * w + col];
                let e = match rng.as_mut() {
                    Some(g) => {
                        let z: f32 = g.sample(StandardNormal);
                        m + (m.max(0.0) + self.read2).sqrt() * z
                    }
                    None => m,
                };
                // Round half up without a libm call; negative values clamp to 0.
                let q = (e * self.inv_k + 0.5).clamp(0.0, self.max_dn + 0.5) as u16;
                if q as f32 >= self.max_dn {
                    stats.saturated += 1;
                }
                *v = q;
            }
            pack_row(self.format, &dn, &mut raw[r * row_bytes..(r + 1) * row_bytes]);
        }
        stats
    }
}

/// The undistorted normalised ray of every pixel (once per renderer: the
/// fixed-point inversion is too slow per frame); `None` without distortion.
pub(crate) fn undistorted_rays(cam: &CameraModel) -> Option<Vec<[f32; 2]>> {
    if cam.distortion == [0.0; 5] {
        return None;
    }
    let (w, h) = (cam.width as usize, cam.height as usize);
    let mut rays = vec![[0f32; 2]; w * h];
    rays.par_chunks_mut(w).enumerate().for_each(|(row, out)| {
        let y = (row as f64 - cam.cy) / cam.fy;
        for (col, r) in out.iter_mut().enumerate() {
            let [xu, yu] = cam.undistort((col as f64 - cam.cx) / cam.fx, y);
            *r = [xu as f32, yu as f32];
        }
    });
    Some(rays)
}

fn out_band_key(row0: usize) -> u64 {
    (row0 / BAND_ROWS) as u64
}

/// Packs one row of DNs: Mono8 bytes, Mono12 u16 LE, Mono12p LSB-first
/// (byte0 = p0[7:0], byte1 = p0[11:8] | p1[3:0] << 4, byte2 = p1[11:4]).
pub(crate) fn pack_row(format: PixelFormat, dn: &[u16], out: &mut [u8]) {
    match format {
        PixelFormat::Mono8 => {
            for (o, &v) in out.iter_mut().zip(dn) {
                *o = v as u8;
            }
        }
        PixelFormat::Mono12p => {
            for (o, p) in out.chunks_exact_mut(3).zip(dn.chunks_exact(2)) {
                o[0] = (p[0] & 0xFF) as u8;
                o[1] = ((p[0] >> 8) & 0x0F) as u8 | (((p[1] & 0x0F) as u8) << 4);
                o[2] = (p[1] >> 4) as u8;
            }
        }
        _ => {
            for (o, &v) in out.chunks_exact_mut(2).zip(dn) {
                o.copy_from_slice(&v.to_le_bytes());
            }
        }
    }
}

fn split(buf: Option<&mut [f32]>, chunk: usize, n: usize) -> Vec<Option<&mut [f32]>> {
    match buf {
        Some(b) => b.chunks_mut(chunk).map(Some).collect(),
        None => (0..n).map(|_| None).collect(),
    }
}

fn check_len(name: &'static str, got: usize, expected: usize) -> Result<(), SynthError> {
    if got != expected {
        return Err(SynthError::BufferSize { name, expected, got });
    }
    Ok(())
}

impl<'m> PolRenderer<'m> {
    /// A renderer for the left or right camera (the right one needs `cfg.right`).
    pub fn new(model: &'m SceneModel, eye: PolEye) -> Result<PolRenderer<'m>, SynthError> {
        let cam = model.pol_camera(eye == PolEye::Right).ok_or(SynthError::BadParameter {
            name: "eye",
            value: "right".into(),
            allowed: "left, or right when the config has right = true".into(),
        })?;
        Ok(PolRenderer { model, eye, cam, rays: undistorted_rays(&cam) })
    }

    /// The full-resolution camera model it renders through.
    pub fn camera(&self) -> &CameraModel {
        &self.cam
    }

    pub fn width(&self) -> u32 {
        self.cam.width
    }

    pub fn height(&self) -> u32 {
        self.cam.height
    }

    /// Payload size of one raw frame in the configured format.
    pub fn raw_len(&self) -> usize {
        self.model.config().pixel_format.row_bytes(self.cam.width) as usize * self.cam.height as usize
    }

    pub fn stream(&self) -> StreamId {
        self.eye.stream()
    }

    /// Pose of this camera at polarization frame `frame`.
    pub fn world_from_cam(&self, frame: u32) -> Transform {
        match self.eye {
            PolEye::Left => self.model.world_from_pol(frame),
            PolEye::Right => self.model.world_from_right(frame).unwrap_or_else(|| self.model.world_from_pol(frame)),
        }
    }

    /// Renders frame `frame` into `raw` (exactly [`Self::raw_len`] bytes, the
    /// configured pixel format), and, when given, the noise-free truth and the
    /// dense depth/normal truth (`DenseTruth` with `width × height` depth and
    /// `3 × width × height` normal values; its `frame` is set).
    pub fn render(
        &self,
        frame: u32,
        raw: &mut [u8],
        truth: Option<&mut PolTruth>,
        dense: Option<&mut DenseTruth>,
    ) -> Result<PolFrameStats, SynthError> {
        let model = self.model;
        let cfg = model.config();
        let (w, h) = (self.cam.width as usize, self.cam.height as usize);
        let n = w * h;
        let format = cfg.pixel_format;
        check_len("raw", raw.len(), self.raw_len())?;
        let pose = self.world_from_cam(frame);
        let scene = CamScene::new(&model.geometry, frame, &pose, &self.cam);
        let l = pose.inverse().rotate(model.light_world);
        let sensor = model.sensor_model();
        let k = sensor.e_per_dn(format);
        let mut cells = [[0f32; 2]; 4];
        for (i, c) in cells.iter_mut().enumerate() {
            *c = ANGLE_CS[cfg.layout.angle_at(i >> 1, i & 1).index()];
        }
        let ctx = Ctx {
            scene,
            mats: &model.materials,
            fx: self.cam.fx as f32,
            fy: self.cam.fy as f32,
            cx: self.cam.cx as f32,
            cy: self.cam.cy as f32,
            light: [l[0] as f32, l[1] as f32, l[2] as f32],
            ke: (sensor.exposure_scale_e / 2.0) as f32,
            inv_k: (1.0 / k) as f32,
            read2: (sensor.read_noise_e * sensor.read_noise_e) as f32,
            max_dn: sensor.max_dn(format) as f32,
            contrast: sensor.contrast() as f32,
            noise: cfg.noise,
            format,
            cells,
            width: w,
            seed: cfg.seed,
            stream: self.eye.stream().index() as u64,
            frame: frame as u64,
            rays: self.rays.as_deref(),
            blur_px: model.blur_px(),
        };
        let bands = h.div_ceil(BAND_ROWS);
        let chunk = BAND_ROWS * w;
        let (t_i, t_dop, t_aop, t_s0) = match truth {
            Some(t) => {
                check_len("truth", t.dop.len(), n)?;
                for p in &t.intensity {
                    check_len("truth.intensity", p.len(), n)?;
                }
                check_len("truth.aop", t.aop.len(), n)?;
                check_len("truth.s0", t.s0.len(), n)?;
                t.width = w as u32;
                t.height = h as u32;
                let [a, b, c, d] = &mut t.intensity;
                (
                    [Some(&mut a[..]), Some(&mut b[..]), Some(&mut c[..]), Some(&mut d[..])],
                    Some(&mut t.dop[..]),
                    Some(&mut t.aop[..]),
                    Some(&mut t.s0[..]),
                )
            }
            None => ([None, None, None, None], None, None, None),
        };
        let (d_depth, d_norm) = match dense {
            Some(d) => {
                d.depth_mm.resize(n, 0.0);
                d.normals.resize(3 * n, 0.0);
                d.frame = frame as u64;
                d.width = w as u32;
                d.height = h as u32;
                (Some(&mut d.depth_mm[..]), Some(&mut d.normals[..]))
            }
            None => (None, None),
        };
        let [i0, i1, i2, i3] = t_i;
        let mut it_i0 = split(i0, chunk, bands).into_iter();
        let mut it_i1 = split(i1, chunk, bands).into_iter();
        let mut it_i2 = split(i2, chunk, bands).into_iter();
        let mut it_i3 = split(i3, chunk, bands).into_iter();
        let mut it_dop = split(t_dop, chunk, bands).into_iter();
        let mut it_aop = split(t_aop, chunk, bands).into_iter();
        let mut it_s0 = split(t_s0, chunk, bands).into_iter();
        let mut it_depth = split(d_depth, chunk, bands).into_iter();
        let mut it_norm = split(d_norm, 3 * chunk, bands).into_iter();
        let row_bytes = format.row_bytes(w as u32) as usize;
        let mut outs = Vec::with_capacity(bands);
        for (band, raw_chunk) in raw.chunks_mut(row_bytes * BAND_ROWS).enumerate() {
            let tb = match (
                it_i0.next().flatten(),
                it_i1.next().flatten(),
                it_i2.next().flatten(),
                it_i3.next().flatten(),
                it_dop.next().flatten(),
                it_aop.next().flatten(),
                it_s0.next().flatten(),
            ) {
                (Some(a), Some(b), Some(c), Some(d), Some(dop), Some(aop), Some(s0)) => {
                    Some(TruthBand { i: [a, b, c, d], dop, aop, s0 })
                }
                _ => None,
            };
            outs.push(BandOut {
                band,
                raw: raw_chunk,
                truth: tb,
                depth: it_depth.next().flatten(),
                normals: it_norm.next().flatten(),
            });
        }
        let stats: Vec<BandStats> = outs.into_par_iter().map(|o| ctx.render_band(o)).collect();
        let mut bbox = [usize::MAX, usize::MAX, 0, 0];
        let (mut stair, mut saturated) = (0, 0);
        for s in &stats {
            stair += s.stair;
            saturated += s.saturated;
            if s.stair > 0 {
                bbox = [bbox[0].min(s.bbox[0]), bbox[1].min(s.bbox[1]), bbox[2].max(s.bbox[2]), bbox[3].max(s.bbox[3])];
            }
        }
        let stair_bbox_px = (stair > 0)
            .then(|| [bbox[0] as f64 - 0.5, bbox[1] as f64 - 0.5, bbox[2] as f64 + 0.5, bbox[3] as f64 + 0.5]);
        Ok(PolFrameStats { world_from_cam: pose, stair_bbox_px, stair_pixels: stair, saturated_pixels: saturated })
    }

    /// The step front edges visible in frame `frame`, projected into the
    /// full-resolution image (pixel-centre coordinates). Each edge is sampled
    /// at 128 points; every run of consecutive visible samples (in front of
    /// the camera, inside the image, and not occluded by other geometry)
    /// becomes one segment.
    pub fn visible_edges(&self, frame: u32) -> Vec<[[f64; 2]; 2]> {
        let model = self.model;
        let pose = self.world_from_cam(frame);
        let scene = CamScene::new(&model.geometry, frame, &pose, &self.cam);
        let cam_from_world = pose.inverse();
        let mut out = Vec::new();
        let mut scratch = Vec::new();
        const SAMPLES: usize = 128;
        let (w, h) = (self.cam.width as f64, self.cam.height as f64);
        for edge in &model.edges_world {
            let a = cam_from_world.apply(edge[0]);
            let b = cam_from_world.apply(edge[1]);
            let mut run: Option<([f64; 2], [f64; 2])> = None;
            for s in 0..=SAMPLES {
                let f = s as f64 / SAMPLES as f64;
                let p = [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2])];
                let px = self.cam.project(p).filter(|_| p[2] > 10.0);
                let visible = px.is_some_and(|[u, v]| {
                    if !(u >= -0.5 && v >= -0.5 && u <= w - 0.5 && v <= h - 0.5) {
                        return false;
                    }
                    let d = [(p[0] / p[2]) as f32, (p[1] / p[2]) as f32, 1.0];
                    match scene.cast(d, &mut scratch) {
                        Some(hit) => hit.t as f64 >= p[2] - (2.0 + 0.002 * p[2]),
                        None => true,
                    }
                });
                match (visible, px, &mut run) {
                    (true, Some(q), Some((_, end))) => *end = q,
                    (true, Some(q), None) => run = Some((q, q)),
                    _ => {
                        if let Some((s0, s1)) = run.take() {
                            if s0 != s1 {
                                out.push([s0, s1]);
                            }
                        }
                    }
                }
            }
            if let Some((s0, s1)) = run.take() {
                if s0 != s1 {
                    out.push([s0, s1]);
                }
            }
        }
        out
    }
}
