//! TOF points → a depth/normal prior in the polarization camera's ROI grid.
//!
//! The TOF is ~4× coarser than the angle image (fx 456 vs 1846), so points
//! are z-buffered into cells of `cell_px`² ROI pixels (the nearest surface
//! wins; points within `zbuf_tol_mm` of it are averaged), holes are filled
//! from their neighbours, the cell inverse depth (affine in the pixel
//! coordinates on a plane) is fitted by local planes within surfaces, and
//! normals are taken from the back-projected cells. Depth jumps between
//! cells are kept as an edge mask: the integrator must not smear them.

use rayon::prelude::*;

use crate::geom::{Pinhole, RigidTransform, Roi};
use crate::{check_len, ReconError};

/// Settings of the prior.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PriorParams {
    /// Side of a splat cell in ROI pixels (≈ fx_pol / fx_tof).
    pub cell_px: usize,
    /// Points farther than the cell's nearest by more than this are occluded.
    pub zbuf_tol_mm: f32,
    /// Passes of neighbour filling of empty cells.
    pub fill_passes: usize,
    /// Radius (cells) of the within-surface smoothing of depth and of the normal stencil.
    pub smooth_cells: usize,
    /// A jump between cells larger than max(jump_min_mm, jump_rel·z) is a discontinuity.
    pub jump_min_mm: f32,
    pub jump_rel: f32,
}

impl PriorParams {
    /// The depth difference above which two neighbours are on different surfaces.
    #[inline]
    pub fn jump_mm(&self, z: f32) -> f32 {
        self.jump_min_mm.max(self.jump_rel * z)
    }
}

impl Default for PriorParams {
    fn default() -> Self {
        PriorParams {
            cell_px: 4,
            zbuf_tol_mm: 25.0,
            fill_passes: 6,
            smooth_cells: 2,
            jump_min_mm: 20.0,
            jump_rel: 0.025,
        }
    }
}

/// The prior on the ROI grid.
#[derive(Debug, Clone)]
pub struct DepthPrior {
    pub width: usize,
    pub height: usize,
    /// z (mm), NaN where unknown.
    pub depth_mm: Vec<f32>,
    /// Unit normals facing the camera; valid where `valid` ≠ 0.
    pub normals: Vec<[f32; 3]>,
    pub valid: Vec<u8>,
    /// 1 where the cell had measurements, less where it was filled.
    pub weight: Vec<f32>,
    /// 1 at depth discontinuities seen in the prior (dilated by one cell).
    pub edge: Vec<u8>,
}

impl DepthPrior {
    pub fn new(width: usize, height: usize) -> Self {
        let n = width * height;
        DepthPrior {
            width,
            height,
            depth_mm: vec![f32::NAN; n],
            normals: vec![[0.0, 0.0, -1.0]; n],
            valid: vec![0; n],
            weight: vec![0.0; n],
            edge: vec![0; n],
        }
    }
}

/// What a prior build saw.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PriorStats {
    pub points_in_roi: usize,
    pub cells_measured: usize,
    pub cells_filled: usize,
    pub cells_empty: usize,
}

/// Preallocated builder for one ROI.
#[derive(Debug, Clone)]
pub struct PriorBuilder {
    cam: Pinhole,
    roi: Roi,
    pol_from_tof: RigidTransform,
    params: PriorParams,
    cw: usize,
    ch: usize,
    zmin: Vec<f32>,
    sum: Vec<f32>,
    cnt: Vec<f32>,
    z: Vec<f32>,
    tmp: Vec<f32>,
    measured: Vec<u8>,
    cn: Vec<[f32; 3]>,
    cedge: Vec<u8>,
    /// 1/z per cell (f64 for the plane fits, f32 for the upsampling).
    inv: Vec<f64>,
    inv32: Vec<f32>,
    /// (cell, z) of the last frame's points inside the ROI.
    hits: Vec<(u32, f32)>,
    /// Per ROI column: the upsampling's cell columns x0, x1, weight tx and
    /// nearest cell column (they depend only on the column).
    cols: Vec<ColTap>,
}

#[derive(Debug, Clone, Copy)]
struct ColTap {
    x0: usize,
    x1: usize,
    tx: f32,
    near: usize,
}

impl PriorBuilder {
    pub fn new(cam: Pinhole, roi: Roi, pol_from_tof: RigidTransform, params: PriorParams) -> Result<Self, ReconError> {
        cam.validate()?;
        roi.check_in(&cam)?;
        if params.cell_px == 0 || params.cell_px > 64 {
            return Err(ReconError::Parameter { name: "cell_px", value: params.cell_px as f64 });
        }
        let k = params.cell_px;
        let (cw, ch) = (roi.width.div_ceil(k), roi.height.div_ceil(k));
        let n = cw * ch;
        Ok(PriorBuilder {
            cam,
            roi,
            pol_from_tof,
            params,
            cw,
            ch,
            zmin: vec![0.0; n],
            sum: vec![0.0; n],
            cnt: vec![0.0; n],
            z: vec![0.0; n],
            tmp: vec![0.0; n],
            measured: vec![0; n],
            cn: vec![[0.0; 3]; n],
            cedge: vec![0; n],
            inv: vec![0.0; n],
            inv32: vec![0.0; n],
            hits: Vec::with_capacity(640 * 480),
            cols: (0..roi.width)
                .map(|c| {
                    // Cell-centre coordinates; beyond the outer centres the weights extrapolate linearly.
                    let fx = (c as f32 + 0.5) / k as f32 - 0.5;
                    let x0 = (fx.floor().max(0.0) as usize).min(cw.saturating_sub(2));
                    let x1 = (x0 + 1).min(cw - 1);
                    let tx = if x1 > x0 { fx - x0 as f32 } else { 0.0 };
                    ColTap { x0, x1, tx, near: (c / k).min(cw - 1) }
                })
                .collect(),
        })
    }

    /// Moves the window to `roi` (the same size; checked by the caller).
    pub(crate) fn move_to(&mut self, roi: Roi) {
        self.roi = roi;
    }

    /// Builds the prior from TOF points in the TOF frame (mm; non-finite z = no point).
    pub fn build_into(&mut self, points_tof_mm: &[[f32; 3]], out: &mut DepthPrior) -> Result<PriorStats, ReconError> {
        let (w, h) = (self.roi.width, self.roi.height);
        check_len("prior.depth_mm", w * h, out.depth_mm.len())?;
        check_len("prior.normals", w * h, out.normals.len())?;
        check_len("prior.valid", w * h, out.valid.len())?;
        check_len("prior.weight", w * h, out.weight.len())?;
        check_len("prior.edge", w * h, out.edge.len())?;
        out.width = w;
        out.height = h;
        let (cw, ch) = (self.cw, self.ch);
        let mut stats = PriorStats::default();
        self.zmin.fill(f32::INFINITY);
        self.sum.fill(0.0);
        self.cnt.fill(0.0);
        // Project once, in parallel (the point → cell map is kept for the
        // z-buffer passes; the buffer only grows when a frame brings more
        // points than any before).
        let mut hits = std::mem::take(&mut self.hits);
        hits.clear();
        hits.resize(points_tof_mm.len(), (u32::MAX, 0.0));
        {
            let me = &*self;
            hits.par_chunks_mut(PROJECT_CHUNK).zip(points_tof_mm.par_chunks(PROJECT_CHUNK)).for_each(|(hc, pc)| {
                project_chunk(me, pc, hc);
            });
        }
        hits.retain(|(c, _)| *c != u32::MAX);
        stats.points_in_roi = hits.len();
        for &(c, z) in &hits {
            let c = c as usize;
            if z < self.zmin[c] {
                self.zmin[c] = z;
            }
        }
        let tol = self.params.zbuf_tol_mm;
        for &(c, z) in &hits {
            let c = c as usize;
            if z <= self.zmin[c] + tol {
                self.sum[c] += z;
                self.cnt[c] += 1.0;
            }
        }
        self.hits = hits;
        for c in 0..cw * ch {
            if self.cnt[c] > 0.0 {
                self.z[c] = self.sum[c] / self.cnt[c];
                self.measured[c] = 2;
                stats.cells_measured += 1;
            } else {
                self.z[c] = f32::NAN;
                self.measured[c] = 0;
            }
        }
        // Fill empty cells from filled neighbours, pass by pass (farthest
        // neighbour surface preferred: holes sit behind occluding edges).
        for _ in 0..self.params.fill_passes {
            let mut any = false;
            self.tmp.copy_from_slice(&self.z);
            for cy in 0..ch {
                for cx in 0..cw {
                    let c = cy * cw + cx;
                    if self.z[c].is_finite() {
                        continue;
                    }
                    let (mut zmax, mut s, mut n) = (f32::NEG_INFINITY, 0.0f32, 0.0f32);
                    for (dx, dy) in NB8 {
                        let (x, y) = (cx as isize + dx, cy as isize + dy);
                        if x < 0 || y < 0 || x >= cw as isize || y >= ch as isize {
                            continue;
                        }
                        let zn = self.z[y as usize * cw + x as usize];
                        if zn.is_finite() {
                            zmax = zmax.max(zn);
                        }
                    }
                    if !zmax.is_finite() {
                        continue;
                    }
                    let j = self.params.jump_mm(zmax);
                    for (dx, dy) in NB8 {
                        let (x, y) = (cx as isize + dx, cy as isize + dy);
                        if x < 0 || y < 0 || x >= cw as isize || y >= ch as isize {
                            continue;
                        }
                        let zn = self.z[y as usize * cw + x as usize];
                        if zn.is_finite() && zn >= zmax - j {
                            s += zn;
                            n += 1.0;
                        }
                    }
                    self.tmp[c] = s / n;
                    self.measured[c] = 1;
                    any = true;
                }
            }
            std::mem::swap(&mut self.z, &mut self.tmp);
            if !any {
                break;
            }
        }
        // Within-surface smoothing: a least-squares plane z = a + b·dx + c·dy
        // over the window's cells of the same surface, evaluated at the centre
        // (unbiased on slopes, also at the ROI border where a box mean is not).
        let r = self.params.smooth_cells as isize;
        self.tmp.copy_from_slice(&self.z);
        for (iv, z) in self.inv.iter_mut().zip(&self.tmp) {
            *iv = 1.0 / f64::from(*z);
        }
        let (tmp, inv, params) = (&self.tmp, &self.inv, self.params);
        // Cell rows in parallel (each cell reads only `tmp` and `inv`).
        self.z.par_chunks_mut(cw).enumerate().for_each(|(cy, zrow)| {
            for (cx, zo) in zrow.iter_mut().enumerate() {
                let c = cy * cw + cx;
                let z0 = tmp[c];
                if !z0.is_finite() {
                    continue;
                }
                let j = params.jump_mm(z0);
                let iz0 = inv[c];
                let mut m = [0.0f64; 9];
                for dy in -r..=r {
                    for dx in -r..=r {
                        let (x, y) = (cx as isize + dx, cy as isize + dy);
                        if x < 0 || y < 0 || x >= cw as isize || y >= ch as isize {
                            continue;
                        }
                        let q = y as usize * cw + x as usize;
                        let zn = tmp[q];
                        if zn.is_finite() && (zn - z0).abs() < j {
                            // Inverse depth is affine in the pixel coordinates on a plane.
                            let (u, v, z) = (dx as f64, dy as f64, inv[q] - iz0);
                            m[0] += 1.0;
                            m[1] += u;
                            m[2] += v;
                            m[3] += u * u;
                            m[4] += v * v;
                            m[5] += u * v;
                            m[6] += z;
                            m[7] += z * u;
                            m[8] += z * v;
                        }
                    }
                }
                *zo = (1.0 / (iz0 + plane_at_centre(&m))) as f32;
            }
        });
        // Edges and normals per cell.
        for cy in 0..ch {
            for cx in 0..cw {
                let c = cy * cw + cx;
                self.cedge[c] = 0;
                let z0 = self.z[c];
                if !z0.is_finite() {
                    stats.cells_empty += 1;
                    continue;
                }
                if self.measured[c] == 1 {
                    stats.cells_filled += 1;
                }
                let j = self.params.jump_mm(z0);
                for (dx, dy) in NB8 {
                    let (x, y) = (cx as isize + dx, cy as isize + dy);
                    if x < 0 || y < 0 || x >= cw as isize || y >= ch as isize {
                        continue;
                    }
                    let zn = self.z[y as usize * cw + x as usize];
                    if zn.is_finite() && (zn - z0).abs() > j {
                        self.cedge[c] = 1;
                    }
                }
            }
        }
        for cy in 0..ch {
            for cx in 0..cw {
                let c = cy * cw + cx;
                self.cn[c] = self.cell_normal(cx, cy).unwrap_or([0.0, 0.0, 0.0]);
            }
        }
        for (iv, z) in self.inv32.iter_mut().zip(&self.z) {
            *iv = 1.0 / z;
        }
        // Upsample to the ROI: bilinear between cell centres of one surface, nearest across jumps.
        let this = &*self;
        out.edge
            .par_chunks_mut(w)
            .zip(out.weight.par_chunks_mut(w))
            .zip(out.depth_mm.par_chunks_mut(w))
            .zip(out.valid.par_chunks_mut(w))
            .zip(out.normals.par_chunks_mut(w))
            .enumerate()
            .for_each(|(r, ((((edge, weight), depth), valid), normals))| {
                upsample_row(this, r, edge, weight, depth, valid, normals);
            });
        Ok(stats)
    }

    /// The cell a TOF point falls in and its depth in the polarization frame
    /// (always inlined: into `project_chunk`'s dispatched versions).
    #[inline(always)]
    fn cell_of(&self, p: &[f32; 3]) -> Option<(usize, f32)> {
        if !(p[0].is_finite() && p[1].is_finite() && p[2].is_finite()) {
            return None;
        }
        let q = self.pol_from_tof.apply([f64::from(p[0]), f64::from(p[1]), f64::from(p[2])]);
        let [u, v] = self.cam.project(q)?;
        let (u, v) = (u + 0.5 - self.roi.col0 as f64, v + 0.5 - self.roi.row0 as f64);
        if u < 0.0 || v < 0.0 || u >= self.roi.width as f64 || v >= self.roi.height as f64 {
            return None;
        }
        let k = self.params.cell_px;
        let (cx, cy) = (u as usize / k, v as usize / k);
        Some((cy * self.cw + cx, q[2] as f32))
    }

    /// Σ w/z, Σ w and Σ w·n over the four cells `idx` (bilinear weights
    /// `wts`) on the surface of the nearest cell's depth `zn`.
    #[inline(always)]
    fn tap_sums(&self, idx: [usize; 4], wts: [f32; 4], zn: f32) -> (f32, f32, [f32; 3]) {
        let j = self.params.jump_mm(zn);
        let (mut zs, mut ws) = (0.0f32, 0.0f32);
        let mut ns = [0.0f32; 3];
        for (q, wq) in idx.iter().zip(wts) {
            let zq = self.z[*q];
            if zq.is_finite() && (zq - zn).abs() < j {
                zs += wq * self.inv32[*q];
                ws += wq;
                let nq = self.cn[*q];
                ns = [ns[0] + wq * nq[0], ns[1] + wq * nq[1], ns[2] + wq * nq[2]];
            }
        }
        (zs, ws, ns)
    }

    /// One ROI row of the prior from the cells (always inlined: into
    /// `upsample_row`'s dispatched versions).
    #[inline(always)]
    fn upsample_row_of(
        &self,
        r: usize,
        edge: &mut [u8],
        weight: &mut [f32],
        depth: &mut [f32],
        valid: &mut [u8],
        normals: &mut [[f32; 3]],
    ) {
        let (cw, ch, k) = (self.cw, self.ch, self.params.cell_px);
        // Cell-centre coordinates; beyond the outer centres the weights extrapolate linearly.
        let fy = (r as f32 + 0.5) / k as f32 - 0.5;
        let y0 = (fy.floor().max(0.0) as usize).min(ch.saturating_sub(2));
        let y1 = (y0 + 1).min(ch - 1);
        let ty = if y1 > y0 { fy - y0 as f32 } else { 0.0 };
        let near_row = (r / k).min(ch - 1) * cw;
        // In blocks of UPSAMPLE_BLOCK pixels: the cells' taps (lookups and
        // branches), then the depths and normals from their sums in a loop
        // of its own, which vectorises (the same operations, so the same bits).
        let w = edge.len().min(self.cols.len());
        // The sums per pixel, one array each (Σ w/z, Σ w, Σ w·n, the nearest cell's z).
        let (mut zsb, mut wsb, mut znb) =
            ([0.0f32; UPSAMPLE_BLOCK], [0.0f32; UPSAMPLE_BLOCK], [0.0f32; UPSAMPLE_BLOCK]);
        let mut nsb = [[0.0f32; UPSAMPLE_BLOCK]; 3];
        for b0 in (0..w).step_by(UPSAMPLE_BLOCK) {
            let m = UPSAMPLE_BLOCK.min(w - b0);
            for (kk, ct) in self.cols[b0..b0 + m].iter().enumerate() {
                let c = b0 + kk;
                let ColTap { x0, x1, tx, near: nx } = *ct;
                let near = near_row + nx;
                let idx = [y0 * cw + x0, y0 * cw + x1, y1 * cw + x0, y1 * cw + x1];
                let wts = [(1.0 - tx) * (1.0 - ty), tx * (1.0 - ty), (1.0 - tx) * ty, tx * ty];
                let zn = self.z[near];
                edge[c] = self.cedge[near];
                weight[c] = match self.measured[near] {
                    2 => 1.0,
                    1 => 0.25,
                    _ => 0.0,
                };
                if !zn.is_finite() {
                    // Sums that give what no cell gives: NaN depth, invalid, facing the camera.
                    (zsb[kk], wsb[kk], znb[kk]) = (0.0, 0.0, f32::NAN);
                    (nsb[0][kk], nsb[1][kk], nsb[2][kk]) = (0.0, 0.0, 0.0);
                    continue;
                }
                let (zs, ws, ns) = self.tap_sums(idx, wts, zn);
                (zsb[kk], wsb[kk], znb[kk]) = (zs, ws, zn);
                (nsb[0][kk], nsb[1][kk], nsb[2][kk]) = (ns[0], ns[1], ns[2]);
            }
            let (depth, valid, normals) = (&mut depth[b0..b0 + m], &mut valid[b0..b0 + m], &mut normals[b0..b0 + m]);
            for kk in 0..m {
                let (zs, ws, zn) = (zsb[kk], wsb[kk], znb[kk]);
                let (n0, n1, n2) = (nsb[0][kk], nsb[1][kk], nsb[2][kk]);
                // All four corners on the surface: the (extrapolating) bilinear value; else renormalised.
                let d = if (ws - 1.0).abs() < 1e-4 && zs > 0.0 {
                    1.0 / zs
                } else if ws > 0.0 && zs > 0.0 {
                    ws / zs
                } else {
                    zn
                };
                let l = (n0 * n0 + n1 * n1 + n2 * n2).sqrt();
                let ok = l > 1e-6;
                let nv = if ok { [n0 / l, n1 / l, n2 / l] } else { [0.0, 0.0, -1.0] };
                depth[kk] = d;
                normals[kk] = nv;
                valid[kk] = u8::from(ok);
            }
        }
    }

    /// Back-projected point of a cell centre.
    fn cell_point(&self, cx: usize, cy: usize) -> Option<[f32; 3]> {
        let z = self.z.get(cy * self.cw + cx).copied()?;
        if !z.is_finite() {
            return None;
        }
        let k = self.params.cell_px as f64;
        let u = self.roi.col0 as f64 + (cx as f64 + 0.5) * k - 0.5;
        let v = self.roi.row0 as f64 + (cy as f64 + 0.5) * k - 0.5;
        let d = self.cam.ray(u, v);
        Some([d[0] as f32 * z, d[1] as f32 * z, z])
    }

    /// Normal from central differences over ±smooth_cells within one surface (one-sided at jumps).
    fn cell_normal(&self, cx: usize, cy: usize) -> Option<[f32; 3]> {
        let p0 = self.cell_point(cx, cy)?;
        let j = self.params.jump_mm(p0[2]);
        let s = self.params.smooth_cells.max(1);
        let pick = |x: isize, y: isize| -> Option<[f32; 3]> {
            if x < 0 || y < 0 || x >= self.cw as isize || y >= self.ch as isize {
                return None;
            }
            let p = self.cell_point(x as usize, y as usize)?;
            ((p[2] - p0[2]).abs() < j).then_some(p)
        };
        let diff = |a: Option<[f32; 3]>, b: Option<[f32; 3]>| -> Option<[f32; 3]> {
            match (a, b) {
                (Some(a), Some(b)) => Some(sub(a, b)),
                (Some(a), None) => Some(sub(a, p0)),
                (None, Some(b)) => Some(sub(p0, b)),
                _ => None,
            }
        };
        let (x, y) = (cx as isize, cy as isize);
        let si = s as isize;
        let du = diff(pick(x + si, y), pick(x - si, y))?;
        let dv = diff(pick(x, y + si), pick(x, y - si))?;
        let n = cross(du, dv);
        let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        if l < 1e-9 {
            return None;
        }
        // Face the camera: n·p < 0.
        let sgn = if n[0] * p0[0] + n[1] * p0[1] + n[2] * p0[2] > 0.0 { -1.0 } else { 1.0 };
        Some([sgn * n[0] / l, sgn * n[1] / l, sgn * n[2] / l])
    }
}

/// Pixels per block of `upsample_row_of`'s two loops (on the stack).
const UPSAMPLE_BLOCK: usize = 64;

/// TOF points per parallel task of the projection.
const PROJECT_CHUNK: usize = 4096;

/// Each point's cell and depth (`(u32::MAX, 0)` outside the ROI), dispatched
/// as `upsample_row`.
#[multiversion::multiversion(targets("x86_64+avx+avx2+fma"))]
fn project_chunk(this: &PriorBuilder, points: &[[f32; 3]], hits: &mut [(u32, f32)]) {
    for (hit, p) in hits.iter_mut().zip(points) {
        if let Some((c, z)) = this.cell_of(p) {
            *hit = (c as u32, z);
        }
    }
}

/// `PriorBuilder::upsample_row_of`, compiled also for AVX2 and chosen at run
/// time (the shipped build targets baseline x86-64): the same operations in
/// the same order, so the same bits.
#[multiversion::multiversion(targets("x86_64+avx+avx2+fma"))]
fn upsample_row(
    this: &PriorBuilder,
    r: usize,
    edge: &mut [u8],
    weight: &mut [f32],
    depth: &mut [f32],
    valid: &mut [u8],
    normals: &mut [[f32; 3]],
) {
    this.upsample_row_of(r, edge, weight, depth, valid, normals);
}

/// Value at (0, 0) of the least-squares plane from accumulated moments
/// [n, Σu, Σv, Σu², Σv², Σuv, Σz, Σzu, Σzv]; the mean when singular.
fn plane_at_centre(m: &[f64; 9]) -> f64 {
    let a = [[m[0], m[1], m[2]], [m[1], m[3], m[5]], [m[2], m[5], m[4]]];
    let b = [m[6], m[7], m[8]];
    let det = |a: &[[f64; 3]; 3]| {
        a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1]) - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
            + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
    };
    let d = det(&a);
    if d.abs() < 1e-6 * m[0].max(1.0).powi(3) {
        return if m[0] > 0.0 { m[6] / m[0] } else { 0.0 };
    }
    let mut a0 = a;
    for (row, bv) in a0.iter_mut().zip(b) {
        row[0] = bv;
    }
    det(&a0) / d
}

const NB8: [(isize, isize); 8] = [(-1, -1), (0, -1), (1, -1), (-1, 0), (1, 0), (-1, 1), (0, 1), (1, 1)];

#[inline]
fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline]
pub(crate) fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The blocked upsampling against the per-pixel definition (the taps' sums
    /// from `tap_sums`, which is not what changed), bit for bit,
    /// with cells without depth, cells across a jump and cells without a
    /// normal, on a row longer than one block.
    #[test]
    fn blocked_upsampling_matches_the_per_pixel_definition() {
        let cam = Pinhole { width: 200, height: 40, fx: 180.0, fy: 181.0, cx: 99.5, cy: 19.5 };
        let roi = Roi { col0: 5, row0: 3, width: 150, height: 21 };
        let id =
            RigidTransform { rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], translation_mm: [0.0; 3] };
        let mut b = PriorBuilder::new(cam, roi, id, PriorParams::default()).unwrap();
        for (c, z) in b.z.iter_mut().enumerate() {
            *z = match c % 13 {
                3 => f32::NAN,
                7 => 2400.0 + c as f32,
                _ => 1500.0 + 0.37 * c as f32 + (c as f32 * 0.9).sin(),
            };
            b.measured[c] = (c % 3) as u8;
            b.cedge[c] = u8::from(c % 5 == 1);
            b.cn[c] = if c % 11 == 2 { [0.0; 3] } else { [(c as f32).sin() * 0.3, 0.2, -0.93] };
            b.inv32[c] = 1.0 / *z;
        }
        for r in 0..roi.height {
            let w = roi.width;
            let (mut e, mut wt, mut d, mut v, mut n) =
                (vec![9u8; w], vec![9.0f32; w], vec![9.0f32; w], vec![9u8; w], vec![[9.0f32; 3]; w]);
            b.upsample_row_of(r, &mut e, &mut wt, &mut d, &mut v, &mut n);
            let (cw, ch, k) = (b.cw, b.ch, b.params.cell_px);
            let fy = (r as f32 + 0.5) / k as f32 - 0.5;
            let y0 = (fy.floor().max(0.0) as usize).min(ch.saturating_sub(2));
            let y1 = (y0 + 1).min(ch - 1);
            let ty = if y1 > y0 { fy - y0 as f32 } else { 0.0 };
            let near_row = (r / k).min(ch - 1) * cw;
            for (c, ct) in b.cols.iter().enumerate() {
                let near = near_row + ct.near;
                let zn = b.z[near];
                assert_eq!(e[c], b.cedge[near]);
                assert_eq!(wt[c], [0.0, 0.25, 1.0][b.measured[near] as usize]);
                if !zn.is_finite() {
                    assert!(d[c].is_nan() && v[c] == 0 && n[c] == [0.0, 0.0, -1.0], "row {r} col {c}");
                    continue;
                }
                let idx = [y0 * cw + ct.x0, y0 * cw + ct.x1, y1 * cw + ct.x0, y1 * cw + ct.x1];
                let tx = ct.tx;
                let wts = [(1.0 - tx) * (1.0 - ty), tx * (1.0 - ty), (1.0 - tx) * ty, tx * ty];
                let (zs, ws, ns) = b.tap_sums(idx, wts, zn);
                let want = if (ws - 1.0).abs() < 1e-4 && zs > 0.0 {
                    1.0 / zs
                } else if ws > 0.0 && zs > 0.0 {
                    ws / zs
                } else {
                    zn
                };
                assert_eq!(d[c].to_bits(), want.to_bits(), "row {r} col {c}");
                let l = (ns[0] * ns[0] + ns[1] * ns[1] + ns[2] * ns[2]).sqrt();
                let (wn, wv) = if l > 1e-6 { ([ns[0] / l, ns[1] / l, ns[2] / l], 1) } else { ([0.0, 0.0, -1.0], 0) };
                assert_eq!((n[c], v[c]), (wn, wv), "row {r} col {c}");
            }
        }
    }
}
