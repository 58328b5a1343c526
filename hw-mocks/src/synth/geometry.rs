//! Analytic scene geometry: a union of solid boxes, each axis-aligned in the
//! local frame of its group (a stair flight, a ramp, a plate, the board).
//!
//! The first surface a ray from outside meets on a union of solids is the
//! smallest entry distance over the solids, so ray casting is a slab test per
//! box. Per frame the boxes are moved into the camera frame, and each row band
//! of the image tests only the boxes whose projected bounding rectangle
//! overlaps its tile, which keeps the per-pixel cost at a handful of slab tests.

use stairsense_drivers::{CameraModel, Transform};

/// A solid box in its group's local frame, mm.
#[derive(Debug, Clone)]
pub(crate) struct BoxPrim {
    pub min: [f64; 3],
    pub max: [f64; 3],
    /// Material per face: −x, +x, −y, +y, −z, +z.
    pub materials: [u16; 6],
    /// Part of the stairs (for the truth bounding box).
    pub stair: bool,
}

impl BoxPrim {
    pub fn new(min: [f64; 3], max: [f64; 3], side: u16, top: u16, stair: bool) -> BoxPrim {
        BoxPrim { min, max, materials: [side, side, side, side, side, top], stair }
    }
}

#[derive(Debug, Clone)]
pub(crate) struct Group {
    pub world_from_local: Transform,
    pub boxes: Vec<BoxPrim>,
}

/// The scene: static groups, plus (for the checkerboard) one group whose pose
/// changes with the polarization frame index.
#[derive(Debug, Clone, Default)]
pub(crate) struct Geometry {
    pub groups: Vec<Group>,
    /// (group index, pose per polarization frame).
    pub moving: Option<(usize, Vec<Transform>)>,
}

impl Geometry {
    pub fn add(&mut self, world_from_local: Transform, boxes: Vec<BoxPrim>) -> usize {
        self.groups.push(Group { world_from_local, boxes });
        self.groups.len() - 1
    }

    fn group_pose(&self, g: usize, pol_frame: u32) -> Transform {
        if let Some((mg, poses)) = &self.moving {
            if *mg == g && !poses.is_empty() {
                let i = (pol_frame as usize).min(poses.len() - 1);
                return poses[i];
            }
        }
        self.groups[g].world_from_local
    }
}

/// A concave corner line (for TOF multipath), world mm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ConcaveEdge {
    pub a: [f64; 3],
    pub b: [f64; 3],
    /// Opening angle of the corner, radians (π/2 for a riser foot).
    pub opening_rad: f64,
}

#[derive(Debug, Clone, Copy)]
pub(crate) struct CamGroup {
    /// local_from_cam rotation, row-major.
    rt: [[f32; 3]; 3],
    /// Camera-frame unit normals of the faces −x, +x, −y, +y, −z, +z.
    normals: [[f32; 3]; 6],
    /// Camera centre in the local frame.
    origin: [f32; 3],
}

#[derive(Debug, Clone, Copy)]
pub(crate) struct CamBox {
    /// min − camera origin, in the local frame.
    rel_min: [f32; 3],
    rel_max: [f32; 3],
    group: u16,
    /// Conservative bounding rectangle in pixels: u_min, v_min, u_max, v_max.
    pub rect: [f32; 4],
}

/// A ray hit, in the camera frame.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Hit {
    /// Ray parameter for a direction with z = 1: the z depth, mm.
    pub t: f32,
    pub normal: [f32; 3],
    /// Surface coordinates for texturing (the two local coordinates in the face).
    pub uv: [f32; 2],
    pub material: u16,
    pub stair: bool,
}

/// The nearest entry of a ray into a box.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Entry {
    pub t: f32,
    pub prim: u16,
    /// Entry face: −x, +x, −y, +y, −z, +z.
    pub face: u8,
    /// The ray direction in the box's group frame.
    pub dl: [f32; 3],
}

/// The scene in one camera's frame, for one frame.
pub(crate) struct CamScene {
    groups: Vec<CamGroup>,
    boxes: Vec<CamBox>,
    materials: Vec<[u16; 6]>,
    stair: Vec<bool>,
}

pub(crate) const NEAR_MM: f32 = 1.0;

/// min/max as single `minss`/`maxss` (f32::min's NaN handling costs four
/// instructions). A NaN (0·∞ when the camera lies exactly on a slab plane)
/// yields the other operand or itself; either way at most that box is missed.
#[inline(always)]
fn fmin(a: f32, b: f32) -> f32 {
    if a < b {
        a
    } else {
        b
    }
}

#[inline(always)]
fn fmax(a: f32, b: f32) -> f32 {
    if a > b {
        a
    } else {
        b
    }
}

#[inline]
fn mat_vec(m: &[[f32; 3]; 3], v: [f32; 3]) -> [f32; 3] {
    [
        m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
        m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
        m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
    ]
}

impl CamScene {
    /// The geometry at polarization frame `pol_frame`, seen from `world_from_cam` through `cam`.
    pub fn new(geom: &Geometry, pol_frame: u32, world_from_cam: &Transform, cam: &CameraModel) -> CamScene {
        let cam_from_world = world_from_cam.inverse();
        let mut groups = Vec::with_capacity(geom.groups.len());
        let mut boxes = Vec::new();
        let mut materials = Vec::new();
        let mut stair = Vec::new();
        let full = [f32::NEG_INFINITY, f32::NEG_INFINITY, f32::INFINITY, f32::INFINITY];
        for (gi, g) in geom.groups.iter().enumerate() {
            let world_from_local = geom.group_pose(gi, pol_frame);
            let cam_from_local = cam_from_world.compose(&world_from_local);
            let local_from_cam = cam_from_local.inverse();
            let r = &local_from_cam.rotation;
            let rt = [
                [r[0][0] as f32, r[0][1] as f32, r[0][2] as f32],
                [r[1][0] as f32, r[1][1] as f32, r[1][2] as f32],
                [r[2][0] as f32, r[2][1] as f32, r[2][2] as f32],
            ];
            let o = local_from_cam.translation_mm;
            let mut normals = [[0f32; 3]; 6];
            for (k, nrm) in normals.iter_mut().enumerate() {
                let mut axis = [0.0; 3];
                axis[k / 2] = if k % 2 == 0 { -1.0 } else { 1.0 };
                let n = cam_from_local.rotate(axis);
                *nrm = [n[0] as f32, n[1] as f32, n[2] as f32];
            }
            groups.push(CamGroup { rt, normals, origin: [o[0] as f32, o[1] as f32, o[2] as f32] });
            for b in &g.boxes {
                // Bounding rectangle of the projected corners; everything when a
                // corner is behind the camera; skip boxes wholly behind it.
                let mut rect = [f32::INFINITY, f32::INFINITY, f32::NEG_INFINITY, f32::NEG_INFINITY];
                let mut behind = 0;
                for c in 0..8 {
                    let p = [
                        if c & 1 == 0 { b.min[0] } else { b.max[0] },
                        if c & 2 == 0 { b.min[1] } else { b.max[1] },
                        if c & 4 == 0 { b.min[2] } else { b.max[2] },
                    ];
                    let q = cam_from_local.apply(p);
                    if q[2] <= NEAR_MM as f64 {
                        behind += 1;
                        continue;
                    }
                    let u = (cam.fx * q[0] / q[2] + cam.cx) as f32;
                    let v = (cam.fy * q[1] / q[2] + cam.cy) as f32;
                    rect = [rect[0].min(u), rect[1].min(v), rect[2].max(u), rect[3].max(v)];
                }
                if behind == 8 {
                    continue;
                }
                if behind > 0 {
                    rect = full;
                }
                boxes.push(CamBox {
                    rel_min: [(b.min[0] - o[0]) as f32, (b.min[1] - o[1]) as f32, (b.min[2] - o[2]) as f32],
                    rel_max: [(b.max[0] - o[0]) as f32, (b.max[1] - o[1]) as f32, (b.max[2] - o[2]) as f32],
                    group: gi as u16,
                    rect,
                });
                materials.push(b.materials);
                stair.push(b.stair);
            }
        }
        CamScene { groups, boxes, materials, stair }
    }

    /// Indices of the boxes whose rectangle overlaps pixel centres [u0, u1] × [v0, v1]
    /// (grouped by group, as the boxes are stored).
    pub fn candidates(&self, u0: f32, v0: f32, u1: f32, v1: f32, out: &mut Vec<u16>) {
        out.clear();
        for (i, b) in self.boxes.iter().enumerate() {
            let r = b.rect;
            if r[2] >= u0 - 1.0 && r[0] <= u1 + 1.0 && r[3] >= v0 - 1.0 && r[1] <= v1 + 1.0 {
                out.push(i as u16);
            }
        }
    }

    /// All boxes, for rays that are not on the pixel grid.
    pub fn all(&self, out: &mut Vec<u16>) {
        out.clear();
        out.extend(0..self.boxes.len() as u16);
    }

    /// Nearest entry of ray `d` (camera frame, d.z = 1 for z-depth t) among `cands`.
    #[inline]
    pub fn intersect(&self, d: [f32; 3], cands: &[u16]) -> Option<Entry> {
        let mut best = Entry { t: f32::INFINITY, prim: u16::MAX, face: 0, dl: [0.0; 3] };
        let mut cur = u16::MAX;
        let mut dl = [0f32; 3];
        let mut inv = [0f32; 3];
        for &bi in cands {
            let b = &self.boxes[bi as usize];
            if b.group != cur {
                cur = b.group;
                dl = mat_vec(&self.groups[cur as usize].rt, d);
                inv = [1.0 / dl[0], 1.0 / dl[1], 1.0 / dl[2]];
            }
            let tx0 = b.rel_min[0] * inv[0];
            let tx1 = b.rel_max[0] * inv[0];
            let ty0 = b.rel_min[1] * inv[1];
            let ty1 = b.rel_max[1] * inv[1];
            let tz0 = b.rel_min[2] * inv[2];
            let tz1 = b.rel_max[2] * inv[2];
            let (nx, ny, nz) = (fmin(tx0, tx1), fmin(ty0, ty1), fmin(tz0, tz1));
            let tn = fmax(fmax(nx, ny), nz);
            let tf = fmin(fmin(fmax(tx0, tx1), fmax(ty0, ty1)), fmax(tz0, tz1));
            if tn <= tf && tn > NEAR_MM && tn < best.t {
                // The entry face is the slab whose near plane was crossed last.
                let axis = if tn == nx {
                    0
                } else if tn == ny {
                    1
                } else {
                    2
                };
                best = Entry { t: tn, prim: bi, face: (axis * 2 + u8::from(dl[axis as usize] < 0.0)), dl };
            }
        }
        (best.prim != u16::MAX).then_some(best)
    }

    /// The surface at an entry point found by [`Self::intersect`].
    #[inline]
    pub fn hit_info(&self, e: &Entry) -> Hit {
        let bi = e.prim as usize;
        let g = &self.groups[self.boxes[bi].group as usize];
        let t = e.t;
        let dl = e.dl;
        let p = [g.origin[0] + t * dl[0], g.origin[1] + t * dl[1], g.origin[2] + t * dl[2]];
        let face = e.face as usize;
        let uv = match face / 2 {
            0 => [p[1], p[2]],
            1 => [p[0], p[2]],
            _ => [p[0], p[1]],
        };
        Hit { t, normal: g.normals[face], uv, material: self.materials[bi][face], stair: self.stair[bi] }
    }

    /// Camera-frame directions of the face's surface coordinates (u, v) at an
    /// entry: the rows of local_from_cam that [`Self::hit_info`] reads uv from.
    #[inline]
    pub fn uv_axes(&self, e: &Entry) -> [[f32; 3]; 2] {
        let g = &self.groups[self.boxes[e.prim as usize].group as usize];
        match e.face / 2 {
            0 => [g.rt[1], g.rt[2]],
            1 => [g.rt[0], g.rt[2]],
            _ => [g.rt[0], g.rt[1]],
        }
    }

    /// Half-widths (u, v) of a pixel's footprint on the surface hit by ray `d`
    /// (z = 1) at depth `t`: the pixel steps (1/fx, 0, 0) and (0, 1/fy, 0)
    /// moved onto the surface plane, times `blur_px / 2` (pixel area plus optics).
    #[inline]
    pub fn footprint(&self, e: &Entry, d: [f32; 3], normal: [f32; 3], inv_f: [f32; 2], blur_px: f32) -> [f32; 2] {
        let [au, av] = self.uv_axes(e);
        let nd = normal[0] * d[0] + normal[1] * d[1] + normal[2] * d[2];
        if nd.abs() < 1e-6 {
            return [0.0; 2];
        }
        let mut w = [0f32; 2];
        for step in [[inv_f[0], 0.0], [0.0, inv_f[1]]] {
            let ns = (normal[0] * step[0] + normal[1] * step[1]) / nd;
            let dp = [e.t * (step[0] - d[0] * ns), e.t * (step[1] - d[1] * ns), e.t * (-d[2] * ns)];
            w[0] += (au[0] * dp[0] + au[1] * dp[1] + au[2] * dp[2]).abs();
            w[1] += (av[0] * dp[0] + av[1] * dp[1] + av[2] * dp[2]).abs();
        }
        [0.5 * blur_px * w[0], 0.5 * blur_px * w[1]]
    }

    /// Casts an arbitrary ray (any d with d.z > 0) against every box.
    pub fn cast(&self, d: [f32; 3], scratch: &mut Vec<u16>) -> Option<Hit> {
        self.all(scratch);
        let e = self.intersect(d, scratch)?;
        Some(self.hit_info(&e))
    }
}

/// Distance from `p` to segment a–b.
pub(crate) fn dist_to_segment(p: [f32; 3], a: [f32; 3], b: [f32; 3]) -> f32 {
    let ab = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let ap = [p[0] - a[0], p[1] - a[1], p[2] - a[2]];
    let l2 = ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2];
    let s = if l2 > 0.0 { ((ap[0] * ab[0] + ap[1] * ab[1] + ap[2] * ab[2]) / l2).clamp(0.0, 1.0) } else { 0.0 };
    let q = [ap[0] - s * ab[0], ap[1] - s * ab[1], ap[2] - s * ab[2]];
    (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt()
}
