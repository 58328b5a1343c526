//! Azimuth disambiguation (seed paper eq. 19 and 20) against reference
//! normal fields whose direction is right but whose detail is poor: stereo
//! normals where the stereo map has data, TOF normals in its holes (found as
//! the paper does: Canny on the stereo depth map, dilated), or TOF alone with
//! one polarization camera.
//!
//! Eq. 19 picks Λ ∈ {−1, 1} minimising ‖N^P_xy − Λ·N^B_xy‖ in gradient form;
//! in the perspective frame of `normals` that is the candidate with the larger
//! dot product with the reference (the candidates differ only in the sign of
//! their tangential part). `radius` > 0 makes the decision per region: the
//! reference is averaged over the window first, so one noisy reference pixel
//! cannot flip a pixel whose neighbours agree. The stereo reference's noise
//! is correlated over its matching window, so whole small islands can still
//! flip: a last pass turns those back to the mean choice around them
//! (`island_deg`).

use rayon::prelude::*;

use crate::crease::{RimDepth, RimGrid};
use crate::geom::{Pinhole, Roi};
use crate::nearest::{NearestSeed, NONE};
use crate::normals::{box_filter3, box_filter3_rows, NormalCandidates};
use crate::{check_len, ReconError};

/// Where a pixel's normal came from.
pub const SRC_NONE: u8 = 0;
/// Polarization candidate chosen against stereo (eq. 19).
pub const SRC_POL_STEREO: u8 = 1;
/// Polarization candidate chosen against TOF (eq. 20, or TOF-only mode).
pub const SRC_POL_TOF: u8 = 2;
/// The stereo normal itself (no trustworthy polarization there).
pub const SRC_REF_STEREO: u8 = 3;
/// The TOF normal itself.
pub const SRC_REF_TOF: u8 = 4;
/// Polarization candidate chosen like the nearest stereo-decided pixel (a
/// narrow stereo hole: its rims place a crease better than the coarse TOF).
pub const SRC_POL_FILL: u8 = 5;
/// Polarization candidate on the face the hole's rims place it on, across a
/// crease in a stereo hole (`crease`).
pub const SRC_POL_CREASE: u8 = 6;

/// Whether a source's normal is a polarization candidate (not a reference normal).
#[inline(always)]
pub fn is_pol_source(s: u8) -> bool {
    matches!(s, SRC_POL_STEREO | SRC_POL_TOF | SRC_POL_FILL | SRC_POL_CREASE)
}

/// A reference normal field on the ROI grid (unit, facing the camera).
#[derive(Debug, Clone, Copy)]
pub struct RefField<'a> {
    pub normals: &'a [[f32; 3]],
    /// ≠ 0 where the normal is usable.
    pub valid: &'a [u8],
}

/// Settings of the disambiguation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DisambigParams {
    /// 0: per pixel; r: per region (reference averaged over (2r+1)²).
    pub radius: usize,
    /// |t̂·n_ref| below this (the margin relative to sinθ): the reference cannot
    /// tell the candidates apart; such pixels follow their confident neighbours.
    pub min_margin: f32,
    /// Weight of a pixel that takes the reference normal (no polarization);
    /// partly trusted pixels blend towards the reference and this weight.
    pub ref_weight: f32,
    /// Canny thresholds on the stereo depth gradient, relative (|∇z|/z per px).
    pub canny_low: f32,
    pub canny_high: f32,
    /// Dilation (px) of the Canny edges and the invalid stereo pixels into the hole region.
    pub hole_dilate_px: usize,
    /// Hole pixels within this distance (px) of a stereo-decided pixel take the
    /// candidate nearer that pixel's choice instead of the TOF's (0 = off): the
    /// TOF normals are coarse and, at concave creases, bent by multipath.
    pub hole_fill_px: usize,
    /// ... but only where that choice is within this angle (°) of the pixel's
    /// candidate: the same surface, not a riser next to a tread.
    pub fill_max_deg: f32,
    /// Hole pixels with stereo-decided pixels of each of their candidates'
    /// faces within this distance (px) take the face the rims' planes put
    /// them on, where those bound a crease (`crease`; 0 = off). On the
    /// V-plate tuning seeds it cuts the max error where a large hole covers
    /// the crease (1.3–1.8 → 0.66–0.86 mm at 90°) for 1.5–2 ms per 600×500
    /// frame on 2 cores (docs/PERFORMANCE.md).
    pub crease_px: usize,
    /// ... where the two planes are more than this many stereo σ (of one
    /// pixel) apart; nearer the crossing, where the planes' own error could
    /// swap them, the pixel takes the face of the nearer rim. The planes pool
    /// about five independent stereo errors each, so half a σ.
    pub crease_sigmas: f32,
    /// Confident pixels whose other candidate is within this angle (°) of
    /// the mean choice around them (the second pass's window) take it: the
    /// flipped-island cleanup (0 = off).
    pub island_deg: f32,
    /// Depth (mm) at which the stereo and TOF reference normals are equally
    /// noisy; where both exist the reference is their blend with weights
    /// 1 : (z/z₀)² (0 = stereo alone). A stereo normal's noise grows as z
    /// (its depth σ as z², over a stencil z/fx wide per pixel), the TOF's
    /// plane fits' stays about the same: at 2 m the stereo reference alone
    /// flipped a third of the risers' azimuths. 3 m: the stand-in's tuning
    /// staircase wanted 1.5–3 m, the real matcher's (daemon replay) ≥ 3 m
    /// (docs/PERFORMANCE.md).
    pub ref_equal_depth_mm: f32,
}

/// The largest `hole_fill_px` and `crease_px` (px): well beyond any ROI's
/// useful reach, and far from overflowing the transforms' squared radius.
pub const MAX_REACH_PX: usize = 4096;

impl Default for DisambigParams {
    fn default() -> Self {
        DisambigParams {
            radius: 3,
            min_margin: 0.05,
            ref_weight: 0.2,
            canny_low: 0.01,
            canny_high: 0.03,
            hole_dilate_px: 4,
            hole_fill_px: 12,
            fill_max_deg: 20.0,
            crease_px: 64,
            crease_sigmas: 0.5,
            island_deg: 35.0,
            ref_equal_depth_mm: 3000.0,
        }
    }
}

/// The chosen normals.
#[derive(Debug, Clone)]
pub struct Disambiguated {
    pub width: usize,
    pub height: usize,
    pub normals: Vec<[f32; 3]>,
    /// 0..1 confidence for the integrator.
    pub weight: Vec<f32>,
    pub source: Vec<u8>,
}

impl Disambiguated {
    pub fn new(width: usize, height: usize) -> Self {
        let n = width * height;
        Disambiguated { width, height, normals: vec![[0.0, 0.0, -1.0]; n], weight: vec![0.0; n], source: vec![0; n] }
    }
}

/// Counts per source.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DisambigStats {
    pub pol_stereo: usize,
    pub pol_tof: usize,
    pub ref_stereo: usize,
    pub ref_tof: usize,
    /// Hole pixels decided from their nearest stereo-decided neighbour.
    pub pol_fill: usize,
    /// Hole pixels placed by the rims' planes across a crease.
    pub pol_crease: usize,
    pub none: usize,
    /// Confident pixels turned by the flipped-island cleanup.
    pub island: usize,
}

/// Preallocated disambiguator for one ROI size.
#[derive(Debug, Clone)]
pub struct Disambiguator {
    width: usize,
    height: usize,
    params: DisambigParams,
    sa: Vec<[f32; 3]>,
    sb: Vec<[f32; 3]>,
    ta: Vec<[f32; 3]>,
    tb: Vec<[f32; 3]>,
    mag: Vec<f32>,
    /// The stereo depth with holes as 0 (what Canny reads).
    zc: Vec<f32>,
    /// Per-row sums and counts of the valid stereo depth.
    row_sums: Vec<(f64, u32)>,
    dir: Vec<u8>,
    edge: Vec<u8>,
    stack: Vec<u32>,
    holes: Vec<u8>,
    tmp: Vec<u8>,
    amb: Vec<u8>,
    nearest: NearestSeed,
    near: Vec<u32>,
    /// The crease pass's seeds, pooled per face (`crease::RimGrid`).
    rim_grid: RimGrid,
}

impl Disambiguator {
    pub fn new(width: usize, height: usize, params: DisambigParams) -> Result<Self, ReconError> {
        if width < crate::geom::ROI_MIN_SIDE || height < crate::geom::ROI_MIN_SIDE {
            return Err(ReconError::RoiTooSmall { width, height, min: crate::geom::ROI_MIN_SIDE });
        }
        if !(params.canny_high >= params.canny_low && params.canny_low >= 0.0) {
            return Err(ReconError::Parameter { name: "canny_high", value: f64::from(params.canny_high) });
        }
        // The nearest-seed transforms square their radius.
        for (name, px) in [("hole_fill_px", params.hole_fill_px), ("crease_px", params.crease_px)] {
            if px > MAX_REACH_PX {
                return Err(ReconError::Parameter { name, value: px as f64 });
            }
        }
        if !(params.crease_sigmas >= 0.0 && params.crease_sigmas.is_finite()) {
            return Err(ReconError::Parameter { name: "crease_sigmas", value: f64::from(params.crease_sigmas) });
        }
        if !(params.ref_equal_depth_mm >= 0.0 && params.ref_equal_depth_mm.is_finite()) {
            return Err(ReconError::Parameter {
                name: "ref_equal_depth_mm",
                value: f64::from(params.ref_equal_depth_mm),
            });
        }
        let n = width * height;
        Ok(Disambiguator {
            width,
            height,
            params,
            sa: vec![[0.0; 3]; n],
            sb: vec![[0.0; 3]; n],
            ta: vec![[0.0; 3]; n],
            tb: vec![[0.0; 3]; n],
            mag: vec![0.0; n],
            zc: vec![0.0; n],
            row_sums: vec![(0.0, 0); height],
            dir: vec![0; n],
            edge: vec![0; n],
            stack: Vec::with_capacity(n),
            holes: vec![0; n],
            tmp: vec![0; n],
            amb: vec![0; n],
            nearest: NearestSeed::new(width, height),
            near: vec![NONE; n],
            rim_grid: RimGrid::new(width, height),
        })
    }

    pub fn params(&self) -> &DisambigParams {
        &self.params
    }

    /// The stereo map's hole region (paper §III-C): Canny edges of the depth
    /// map (holes read as 0, so their rims are edges) plus the invalid
    /// pixels, dilated. Returns the mask (1 = hole).
    pub fn stereo_holes_into(&mut self, depth_mm: &[f32], valid: &[u8]) -> Result<&[u8], ReconError> {
        let (w, h) = (self.width, self.height);
        check_len("stereo.depth_mm", w * h, depth_mm.len())?;
        check_len("stereo.valid", w * h, valid.len())?;
        // Holes read as 0; the valid depths' sums per row (added in row order below).
        self.zc.par_chunks_mut(w).zip(self.row_sums.par_iter_mut()).enumerate().for_each(|(y, (zrow, rs))| {
            let (mut s, mut n) = (0.0f64, 0u32);
            for (x, zo) in zrow.iter_mut().enumerate() {
                let i = y * w + x;
                let z = depth_mm[i];
                *zo = if valid[i] != 0 && z.is_finite() {
                    s += f64::from(z);
                    n += 1;
                    z
                } else {
                    0.0
                };
            }
            *rs = (s, n);
        });
        // Reference scale for the relative thresholds: the median-ish level (mean of valid).
        let (s, n) = self.row_sums.iter().fold((0.0f64, 0u64), |(s, n), r| (s + r.0, n + u64::from(r.1)));
        let zref = if n > 0 { (s / n as f64) as f32 } else { 1.0 };
        let zc = &self.zc;
        self.mag.par_chunks_mut(w).zip(self.dir.par_chunks_mut(w)).enumerate().for_each(|(y, (mrow, drow))| {
            mrow.fill(0.0);
            if y == 0 || y + 1 >= h {
                return;
            }
            let (a, c, b) = (&zc[(y - 1) * w..y * w], &zc[y * w..(y + 1) * w], &zc[(y + 1) * w..(y + 2) * w]);
            sobel_row(a, c, b, 1.0 / (8.0 * zref), mrow, drow);
        });
        // Non-maximum suppression (rows in parallel), then hysteresis from
        // the strong pixels in raster order.
        let (lo, hi) = (self.params.canny_low, self.params.canny_high);
        let (mag, dir) = (&self.mag, &self.dir);
        self.edge.par_chunks_mut(w).enumerate().for_each(|(y, erow)| {
            erow.fill(0);
            if y == 0 || y + 1 >= h {
                return;
            }
            for (x, e) in erow.iter_mut().enumerate().take(w - 1).skip(1) {
                let i = y * w + x;
                let m = mag[i];
                if m < lo {
                    continue;
                }
                let (a, b) = match dir[i] {
                    0 => (i - 1, i + 1),
                    1 => (i - w - 1, i + w + 1),
                    2 => (i - w, i + w),
                    _ => (i - w + 1, i + w - 1),
                };
                if m >= mag[a] && m >= mag[b] {
                    *e = if m >= hi { 2 } else { 1 };
                }
            }
        });
        self.stack.clear();
        for (i, e) in self.edge.iter().enumerate() {
            if *e == 2 {
                self.stack.push(i as u32);
            }
        }
        while let Some(i) = self.stack.pop() {
            let i = i as usize;
            let (x, y) = (i % w, i / w);
            for dy in -1isize..=1 {
                for dx in -1isize..=1 {
                    let (xx, yy) = (x as isize + dx, y as isize + dy);
                    if xx < 0 || yy < 0 || xx >= w as isize || yy >= h as isize {
                        continue;
                    }
                    let j = yy as usize * w + xx as usize;
                    if self.edge[j] == 1 {
                        self.edge[j] = 2;
                        self.stack.push(j as u32);
                    }
                }
            }
        }
        let edge = &self.edge;
        self.tmp.par_iter_mut().enumerate().for_each(|(i, t)| {
            *t = u8::from(edge[i] == 2 || valid[i] == 0 || !depth_mm[i].is_finite());
        });
        dilate(&self.tmp, &mut self.holes, &mut self.edge, w, h, self.params.hole_dilate_px);
        Ok(&self.holes)
    }

    /// The last hole mask computed by `stereo_holes_into`.
    pub fn holes(&self) -> &[u8] {
        &self.holes
    }

    /// Chooses one candidate per pixel: against `stereo` outside `holes`
    /// (eq. 19), against `tof` inside them or where stereo is invalid (eq. 20),
    /// TOF alone when `stereo` is None. Pixels with weight-0 candidates take the
    /// reference normal with `ref_weight`.
    pub fn resolve_into(
        &mut self,
        cands: &NormalCandidates,
        stereo: Option<RefField<'_>>,
        holes: Option<&[u8]>,
        tof: Option<RefField<'_>>,
        rims: Option<RimDepth<'_>>,
        out: &mut Disambiguated,
    ) -> Result<DisambigStats, ReconError> {
        let (w, h) = (self.width, self.height);
        let n = w * h;
        check_len("candidates", n, cands.cand.len())?;
        check_len("candidates.weight", n, cands.weight.len())?;
        check_len("candidates.zenith_sin", n, cands.zenith_sin.len())?;
        check_len("out.normals", n, out.normals.len())?;
        check_len("out.weight", n, out.weight.len())?;
        check_len("out.source", n, out.source.len())?;
        if let Some(s) = stereo {
            check_len("stereo.normals", n, s.normals.len())?;
            check_len("stereo.valid", n, s.valid.len())?;
        }
        if let Some(t) = tof {
            check_len("tof.normals", n, t.normals.len())?;
            check_len("tof.valid", n, t.valid.len())?;
        }
        if let Some(hm) = holes {
            check_len("holes", n, hm.len())?;
        }
        if let Some(rd) = rims {
            check_len("rims.depth_mm", n, rd.depth_mm.len())?;
            if rd.roi.width != w || rd.roi.height != h {
                return Err(ReconError::Size { name: "rims.roi", expected: n, got: rd.roi.len() });
            }
        }
        out.width = w;
        out.height = h;
        let r = self.params.radius;
        // The two references' window means are independent: side by side,
        // each filter's pass barriers are filled with the other's work.
        let (tmp, sa, sb, ta, tb) = (&mut self.tmp, &mut self.sa, &mut self.sb, &mut self.ta, &mut self.tb);
        rayon::join(
            || {
                if let Some(s) = stereo {
                    // Hole pixels must not leak into the region averages outside the holes.
                    tmp.par_iter_mut().enumerate().for_each(|(i, t)| {
                        *t = u8::from(s.valid[i] != 0 && holes.is_none_or(|hm| hm[i] == 0));
                    });
                    smooth_ref(RefField { normals: s.normals, valid: tmp }, sa, sb, w, h, r);
                }
            },
            || {
                if let Some(t) = tof {
                    smooth_ref(t, ta, tb, w, h, r);
                }
            },
        );
        let p = self.params;
        let (sb, tb) = (&self.sb, &self.tb);
        let chunk = w * crate::normals::ROW_BAND;
        let mut st = out
            .normals
            .par_chunks_mut(chunk)
            .zip(out.weight.par_chunks_mut(chunk))
            .zip(out.source.par_chunks_mut(chunk))
            .zip(self.amb.par_chunks_mut(chunk))
            .enumerate()
            .map(|(band, (((on, ow), os), am))| {
                let refs = Refs { stereo, tof, holes, sb, tb, depth: rims.map(|r| r.depth_mm) };
                resolve_band(cands, refs, &p, band * chunk, on, ow, os, am)
            })
            .reduce(DisambigStats::default, |a, b| DisambigStats {
                pol_stereo: a.pol_stereo + b.pol_stereo,
                pol_tof: a.pol_tof + b.pol_tof,
                ref_stereo: a.ref_stereo + b.ref_stereo,
                ref_tof: a.ref_tof + b.ref_tof,
                pol_fill: 0,
                pol_crease: 0,
                none: a.none + b.none,
                island: 0,
            });
        if let (Some(hm), true, true, true) = (holes, stereo.is_some(), tof.is_some(), p.hole_fill_px > 0) {
            let filled = self.fill_holes(cands, hm, out);
            st.pol_tof -= filled;
            st.pol_fill = filled;
        }
        // Hole pixels without a reference stay out (across a steep crease
        // their mixed normals would join faces that the stereo anchors apart).
        if let (Some(hm), Some(rd), true, true) = (holes, rims, stereo.is_some(), p.crease_px > 0) {
            let [from_tof, from_fill] = self.place_creases(cands, hm, rd, out);
            st.pol_tof -= from_tof;
            st.pol_fill -= from_fill;
            st.pol_crease = from_tof + from_fill;
        }
        // Second pass: ambiguous pixels take the candidate closer to the mean
        // choice of the confident ones around them (radius 2r + 2); with
        // `island_deg`, confident ones whose other candidate is much nearer
        // that mean are turned too (`flip_island`).
        let amb = &self.amb;
        self.sa.par_chunks_mut(chunk).enumerate().for_each(|(band, sa)| {
            for (k, v) in sa.iter_mut().enumerate() {
                let i = band * chunk + k;
                *v = if amb[i] == AMB_NO && cands.weight[i] > 0.0 && out.source[i] != SRC_NONE {
                    out.normals[i]
                } else {
                    [0.0; 3]
                };
            }
        });
        let islands = p.island_deg > 0.0;
        // Without the island test only rows with an ambiguous pixel read the means.
        box_filter3_rows(&self.sa, &mut self.ta, w, h, 2 * r + 2, (!islands).then_some(&self.amb[..]));
        let island_cos = p.island_deg.to_radians().cos();
        let ta = &self.ta;
        st.island = out
            .normals
            .par_chunks_mut(chunk)
            .zip(out.source.par_chunks(chunk))
            .enumerate()
            .map(|(band, (on, os))| second_pass_band(cands, amb, ta, islands, island_cos, band * chunk, on, os))
            .sum();
        Ok(st)
    }
}

/// The references of the first pass (`resolve_band`).
#[derive(Clone, Copy)]
struct Refs<'a> {
    stereo: Option<RefField<'a>>,
    tof: Option<RefField<'a>>,
    holes: Option<&'a [u8]>,
    /// The stereo and TOF references' window means.
    sb: &'a [[f32; 3]],
    tb: &'a [[f32; 3]],
    /// The stereo depth (mm), for the blend of the two references.
    depth: Option<&'a [f32]>,
}

/// The first pass (eq. 19/20) over one band of pixels from `i0` on.
/// Compiled also for AVX2 and chosen at run time (the shipped build targets
/// baseline x86-64): the same operations in the same order, so the same bits.
#[multiversion::multiversion(targets("x86_64+avx+avx2+fma"))]
#[allow(clippy::too_many_arguments)]
fn resolve_band<'a>(
    cands: &NormalCandidates,
    refs: Refs<'a>,
    p: &DisambigParams,
    i0: usize,
    on: &mut [[f32; 3]],
    ow: &mut [f32],
    os: &mut [u8],
    am: &mut [u8],
) -> DisambigStats {
    let Refs { stereo, tof, holes, sb, tb, depth } = refs;
    let mut st = DisambigStats::default();
    // In blocks of LEAN_BLOCK pixels: the decisions (branchy), then the
    // leaning of the polarization choices on their references in a loop of
    // its own, which vectorises (`lean` on every pixel of the block, kept
    // where it applies: the same operations, so the same bits).
    let mut lean_rn = [[0.0f32; 3]; LEAN_BLOCK];
    let mut lean_wt = [0.0f32; LEAN_BLOCK];
    let mut leans = [false; LEAN_BLOCK];
    let n = on.len();
    for b0 in (0..n).step_by(LEAN_BLOCK) {
        let m = LEAN_BLOCK.min(n - b0);
        for kk in 0..m {
            let k = b0 + kk;
            leans[kk] = false;
            let i = i0 + k;
            let in_hole = holes.is_some_and(|hm| hm[i] != 0);
            let stereo_ok = stereo.is_some_and(|s| s.valid[i] != 0) && !in_hole;
            let tof_ok = tof.is_some_and(|t| t.valid[i] != 0);
            let (rn, raw, pol_src, ref_src) = if stereo_ok {
                let rn = match depth {
                    Some(d) if p.ref_equal_depth_mm > 0.0 && tof_ok && d[i].is_finite() => {
                        blend_refs(sb[i], tb[i], d[i] / p.ref_equal_depth_mm)
                    }
                    _ => sb[i],
                };
                (rn, stereo.map(|s| s.normals[i]), SRC_POL_STEREO, SRC_REF_STEREO)
            } else if tof_ok {
                (tb[i], tof.map(|t| t.normals[i]), SRC_POL_TOF, SRC_REF_TOF)
            } else {
                on[k] = cands.cand[i][0];
                ow[k] = 0.0;
                os[k] = SRC_NONE;
                am[k] = AMB_REF;
                st.none += 1;
                continue;
            };
            let cw = cands.weight[i];
            if cw <= 0.0 {
                on[k] = if p.radius > 0 { rn } else { raw.unwrap_or(rn) };
                ow[k] = p.ref_weight;
                os[k] = ref_src;
                am[k] = AMB_REF;
                if ref_src == SRC_REF_STEREO {
                    st.ref_stereo += 1;
                } else {
                    st.ref_tof += 1;
                }
                continue;
            }
            let (pol, da, db) = nearer(cands.cand[i], rn);
            let margin = 0.5 * (da - db).abs();
            // Ambiguous (the reference is nearly perpendicular to both
            // tangents, e.g. averaged across a crease): decided in a second
            // pass from the confident neighbours' choices.
            let ambiguous = margin < p.min_margin * cands.zenith_sin[i].min(1.0);
            am[k] = if ambiguous { AMB_YES } else { AMB_NO };
            let wt = cw;
            // Partly trusted pixels lean on the reference (low DoP, FIELD-NOTES §3), which also
            // keeps every edge weight ≥ ref_weight: the integrator's system stays well conditioned.
            on[k] = pol;
            (lean_rn[kk], lean_wt[kk], leans[kk]) = (rn, wt, true);
            ow[k] = wt + (1.0 - wt) * p.ref_weight;
            os[k] = pol_src;
            if pol_src == SRC_POL_STEREO {
                st.pol_stereo += 1;
            } else {
                st.pol_tof += 1;
            }
        }
        for (kk, o) in on[b0..b0 + m].iter_mut().enumerate() {
            let l = lean(*o, lean_rn[kk], lean_wt[kk]);
            *o = if leans[kk] { l } else { *o };
        }
    }
    st
}

/// The unit blend of the stereo and TOF window means, weighted 1 : q² (q = z/z₀).
#[inline(always)]
fn blend_refs(s: [f32; 3], t: [f32; 3], q: f32) -> [f32; 3] {
    let a = 1.0 / (1.0 + q * q);
    let v = [a * s[0] + (1.0 - a) * t[0], a * s[1] + (1.0 - a) * t[1], a * s[2] + (1.0 - a) * t[2]];
    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if l > 1e-9 {
        [v[0] / l, v[1] / l, v[2] / l]
    } else {
        s
    }
}

/// Pixels per block of `resolve_band`'s two loops (on the stack).
const LEAN_BLOCK: usize = 64;

/// The second pass over one band from `i0` on: ambiguous pixels, and with
/// `islands` the confident ones, against the mean choice `ta` around them;
/// returns the number of islands turned (dispatched as `resolve_band`).
#[multiversion::multiversion(targets("x86_64+avx+avx2+fma"))]
#[allow(clippy::too_many_arguments)]
fn second_pass_band(
    cands: &NormalCandidates,
    amb: &[u8],
    ta: &[[f32; 3]],
    islands: bool,
    island_cos: f32,
    i0: usize,
    on: &mut [[f32; 3]],
    os: &[u8],
) -> usize {
    let mut turned = 0usize;
    for k in 0..on.len() {
        let i = i0 + k;
        let cw = cands.weight[i];
        // Every confident pixel is a polarization choice (the others are AMB_REF).
        let test = amb[i] == AMB_YES || (islands && amb[i] == AMB_NO);
        if !test || os[k] == SRC_NONE || cw <= 0.0 {
            continue;
        }
        let m = ta[i];
        let l0 = (m[0] * m[0] + m[1] * m[1] + m[2] * m[2]).sqrt();
        if l0 < 1e-6 {
            continue;
        }
        let m = [m[0] / l0, m[1] / l0, m[2] / l0];
        if amb[i] == AMB_YES {
            let (pol, _, _) = nearer(cands.cand[i], m);
            on[k] = lean(pol, m, cw);
        } else if let Some(other) = flip_island(cands.cand[i], on[k], m, island_cos) {
            on[k] = lean(other, m, cw);
            turned += 1;
        }
    }
    turned
}

impl Disambiguator {
    /// Narrow holes: pixels decided against the TOF within `hole_fill_px` of
    /// a confident stereo-decided pixel take the candidate nearer that
    /// pixel's choice, when it is within `fill_max_deg` of it. Only pixels
    /// decided against the TOF are changed; returns their number.
    fn fill_holes(&mut self, cands: &NormalCandidates, holes: &[u8], out: &mut Disambiguated) -> usize {
        let (amb, sb) = (&self.amb, &self.sb);
        let (src, chosen) = (&out.source, &out.normals);
        let min_cos = self.params.fill_max_deg.to_radians().cos();
        // Seeds (`rim_seed`): `sb` is read at every pixel, only the stereo-decided ones count.
        self.tmp.par_iter_mut().enumerate().for_each(|(i, t)| {
            *t = u8::from(rim_seed(cands, src, amb, chosen, sb, min_cos, i));
        });
        // Only hole pixels are filled: rows without one are not answered.
        self.nearest.compute(&self.tmp, self.params.hole_fill_px, Some(holes), &mut self.near);
        // Which candidate each filled pixel takes (1 + index; 0 = kept), read
        // while the seeds' choices are still in `out` (seeds are never filled).
        let near = &self.near;
        self.tmp.par_iter_mut().enumerate().for_each(|(i, t)| {
            *t = 0;
            // The hole mask first: most pixels are not in a hole.
            if holes[i] == 0 {
                return;
            }
            let j = near[i];
            if j == NONE || cands.weight[i] <= 0.0 || src[i] != SRC_POL_TOF {
                return;
            }
            let (_, da, db) = nearer(cands.cand[i], chosen[j as usize]);
            if da.max(db) >= min_cos {
                *t = if da >= db { 1 } else { 2 };
            }
        });
        // Every pixel picked here was decided against the TOF.
        self.take_picks(cands, SRC_POL_FILL, out)[0]
    }

    /// Hole pixels across a crease take the candidate on the face the rims'
    /// planes put them on (`crease::RimGrid`): the seeds are the fill's
    /// (confident stereo decisions agreeing with their reference), split by
    /// the candidate they chose and pooled per face on a coarse grid; each
    /// hole pixel takes its cell's nearest pooled seeds of either kind within
    /// `crease_px`. Only pixels whose candidates each match one of the two
    /// faces' normals (within `fill_max_deg`: two faces, not a riser beside a
    /// tread) are placed. Returns how many were placed that the TOF, and the
    /// fill, had decided.
    fn place_creases(
        &mut self,
        cands: &NormalCandidates,
        holes: &[u8],
        rims: RimDepth<'_>,
        out: &mut Disambiguated,
    ) -> [usize; 2] {
        let (amb, sb) = (&self.amb, &self.sb);
        let (src, chosen) = (&out.source, &out.normals);
        let min_cos = self.params.fill_max_deg.to_radians().cos();
        self.rim_grid.build(holes, &rims, self.params.crease_px, |i| {
            if !(rim_seed(cands, src, amb, chosen, sb, min_cos, i)
                && rims.depth_mm[i].is_finite()
                && rims.depth_mm[i] > 0.0)
            {
                return None;
            }
            // Its face: the candidate it chose, the one nearer its (leaned) normal.
            let c = cands.cand[i];
            let k = usize::from(dot3(c[1], chosen[i]) > dot3(c[0], chosen[i]));
            Some((k, c[k]))
        });
        // Which candidate each placed pixel takes (1 + index; 0 = kept), read
        // while the seeds' choices are still in `out` (seeds are never placed).
        let (grid, sure) = (&self.rim_grid, self.params.crease_sigmas);
        self.tmp.par_iter_mut().enumerate().for_each(|(i, t)| {
            *t = 0;
            if holes[i] == 0 || cands.weight[i] <= 0.0 {
                return;
            }
            if src[i] != SRC_POL_TOF && src[i] != SRC_POL_FILL {
                return;
            }
            let Some(cell) = grid.crease(i) else { return };
            let c = cands.cand[i];
            // Two faces: each candidate is its own seeds' face, and the faces differ.
            let (n0, n1) = (cell.planes.normal(0), cell.planes.normal(1));
            if dot3(c[0], n0) < min_cos || dot3(c[1], n1) < min_cos || dot3(c[0], c[1]) >= min_cos {
                return;
            }
            if let Some((k, apart_mm)) = cell.planes.pick(grid.ray(i)) {
                let k = if apart_mm > sure * rims.sigma_per_mm * cell.z_mm * cell.z_mm { k } else { cell.nearer };
                *t = 1 + k as u8;
            }
        });
        self.take_picks(cands, SRC_POL_CREASE, out)
    }

    /// Pixels picked in `tmp` (1 + candidate index; 0 = kept) take that
    /// candidate, leaned on the TOF where partly trusted, as confident
    /// choices from `source`. Returns how many had been decided against the
    /// TOF, and how many by the fill.
    fn take_picks(&mut self, cands: &NormalCandidates, source: u8, out: &mut Disambiguated) -> [usize; 2] {
        let (p, pick, tb) = (self.params, &self.tmp, &self.tb);
        let chunk = self.width * crate::normals::ROW_BAND;
        out.normals
            .par_chunks_mut(chunk)
            .zip(out.weight.par_chunks_mut(chunk))
            .zip(out.source.par_chunks_mut(chunk))
            .zip(self.amb.par_chunks_mut(chunk))
            .enumerate()
            .map(|(band, (((on, ow), os), am))| {
                let mut taken = [0usize; 2];
                for k in 0..on.len() {
                    let i = band * chunk + k;
                    if pick[i] == 0 {
                        continue;
                    }
                    let wt = cands.weight[i];
                    taken[usize::from(os[k] == SRC_POL_FILL)] += 1;
                    on[k] = lean(cands.cand[i][usize::from(pick[i] - 1)], tb[i], wt);
                    ow[k] = wt + (1.0 - wt) * p.ref_weight;
                    os[k] = source;
                    am[k] = AMB_NO;
                }
                taken
            })
            .reduce(|| [0, 0], |a, b| [a[0] + b[0], a[1] + b[1]])
    }
}

/// A seed of the fill and the crease pass: a confident stereo decision whose
/// reference agrees with the choice (not the rims of depth jumps, where the
/// stereo normal bends). Without short cuts, so callers' loops vectorise.
#[inline(always)]
fn rim_seed(
    cands: &NormalCandidates,
    src: &[u8],
    amb: &[u8],
    chosen: &[[f32; 3]],
    sb: &[[f32; 3]],
    min_cos: f32,
    i: usize,
) -> bool {
    (src[i] == SRC_POL_STEREO) & (amb[i] == AMB_NO) & (cands.weight[i] > 0.0) & (dot3(chosen[i], sb[i]) >= min_cos)
}

#[inline(always)]
fn dot3(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// A confident pixel inside a small island of flipped choices (the stereo
/// reference's noise is correlated over its matching window, so over a few
/// pixels it can point nearer the wrong candidate): its other candidate,
/// when that lies within `min_cos` of the mean choice `m` around it and
/// nearer it than `chosen`. Across a crease `m` is a blend far from both
/// faces, so nothing turns there.
#[inline(always)]
fn flip_island(c: [[f32; 3]; 2], chosen: [f32; 3], m: [f32; 3], min_cos: f32) -> Option<[f32; 3]> {
    // The current choice is the candidate nearer the (leaned) normal.
    let cur = usize::from(dot3(c[1], chosen) > dot3(c[0], chosen));
    let other = c[1 - cur];
    let d_other = dot3(other, m);
    (d_other >= min_cos && d_other > dot3(c[cur], m)).then_some(other)
}

/// `amb` per pixel, written for every pixel each frame: a confident
/// polarization choice, an ambiguous one (decided by its neighbours), or no
/// choice (the reference normal taken, or none): neither a neighbour nor
/// decided again.
const AMB_NO: u8 = 0;
const AMB_YES: u8 = 1;
const AMB_REF: u8 = 2;

/// The candidate nearer the reference `r` (the first on a tie), and both dot products.
#[inline(always)]
fn nearer(c: [[f32; 3]; 2], r: [f32; 3]) -> ([f32; 3], f32, f32) {
    let (da, db) = (dot3(c[0], r), dot3(c[1], r));
    (if da >= db { c[0] } else { c[1] }, da, db)
}

/// `pol` leaned on the reference `rn` by 1 − wt, renormalised (`pol` if that vanishes).
#[inline(always)]
fn lean(pol: [f32; 3], rn: [f32; 3], wt: f32) -> [f32; 3] {
    let bl = [wt * pol[0] + (1.0 - wt) * rn[0], wt * pol[1] + (1.0 - wt) * rn[1], wt * pol[2] + (1.0 - wt) * rn[2]];
    let l = (bl[0] * bl[0] + bl[1] * bl[1] + bl[2] * bl[2]).sqrt();
    if l > 1e-6 {
        [bl[0] / l, bl[1] / l, bl[2] / l]
    } else {
        pol
    }
}

/// One row of the Canny's Sobel magnitude (relative to the depth scale, `inv`
/// = 1/(8 z_ref)) and its direction in four sectors, from the rows above
/// (`a`), at (`c`) and below (`b`). Dispatched as `renormalise_row`.
#[multiversion::multiversion(targets("x86_64+avx+avx2+fma"))]
fn sobel_row(a: &[f32], c: &[f32], b: &[f32], inv: f32, mrow: &mut [f32], drow: &mut [u8]) {
    let w = mrow.len();
    for x in 1..w - 1 {
        let gx = (a[x + 1] + 2.0 * c[x + 1] + b[x + 1]) - (a[x - 1] + 2.0 * c[x - 1] + b[x - 1]);
        let gy = (b[x - 1] + 2.0 * b[x] + b[x + 1]) - (a[x - 1] + 2.0 * a[x] + a[x + 1]);
        mrow[x] = (gx * gx + gy * gy).sqrt() * inv;
        // Gradient direction in four sectors without atan2 (tan 22.5° = 0.4142).
        let (ax, ay) = (gx.abs(), gy.abs());
        drow[x] = if ay <= 0.414_213_57 * ax {
            0
        } else if ax <= 0.414_213_57 * ay {
            2
        } else if (gx > 0.0) == (gy > 0.0) {
            1
        } else {
            3
        };
    }
}

/// Window-averaged reference normal (valid pixels only), renormalised.
fn smooth_ref(f: RefField<'_>, acc_in: &mut [[f32; 3]], acc_out: &mut [[f32; 3]], w: usize, h: usize, r: usize) {
    // Weighted by validity; the normal's own length carries the count.
    acc_in[..w * h].par_iter_mut().zip(f.valid).zip(f.normals).for_each(|((a, v), nm)| {
        *a = if *v != 0 { *nm } else { [0.0; 3] };
    });
    box_filter3(acc_in, acc_out, w, h, r);
    acc_out.par_chunks_mut(w.max(1)).for_each(renormalise_row);
}

/// Window sums to unit normals (none: facing the camera). Compiled also for
/// AVX2 and chosen at run time: the same operations, so the same bits.
#[multiversion::multiversion(targets("x86_64+avx+avx2+fma"))]
fn renormalise_row(row: &mut [[f32; 3]]) {
    for v in row {
        let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        *v = if l > 1e-9 { [v[0] / l, v[1] / l, v[2] / l] } else { [0.0, 0.0, -1.0] };
    }
}

/// Square dilation of a 0/1 mask by r (separable; rows in parallel): along
/// each row by a forward and a backward sweep, then across rows as the OR
/// of the 2r + 1 rows around (row-major, so it vectorises).
pub(crate) fn dilate(src: &[u8], dst: &mut [u8], tmp: &mut [u8], w: usize, h: usize, r: usize) {
    let n = w * h;
    tmp[..n].par_chunks_mut(w).zip(src[..n].par_chunks(w)).for_each(|(trow, srow)| {
        let mut last: isize = -(r as isize) - 1;
        // Forward then backward sweep: distance to the nearest set pixel along the row.
        for x in 0..w {
            if srow[x] != 0 {
                last = x as isize;
            }
            trow[x] = u8::from(x as isize - last <= r as isize);
        }
        let mut next: isize = (w + r + 1) as isize;
        for x in (0..w).rev() {
            if srow[x] != 0 {
                next = x as isize;
            }
            if next - x as isize <= r as isize {
                trow[x] = 1;
            }
        }
    });
    let tmp = &tmp[..n];
    dst[..n].par_chunks_mut(w).enumerate().for_each(|(y, drow)| {
        drow.fill(0);
        for yy in y.saturating_sub(r)..(y + r + 1).min(h) {
            for (d, t) in drow.iter_mut().zip(&tmp[yy * w..(yy + 1) * w]) {
                *d |= *t;
            }
        }
    });
}

/// Normals of a depth map on the ROI grid (the stereo reference): central
/// differences of the back-projected points over ±`radius` px, one-sided at
/// invalid neighbours or jumps > `jump_rel`·z.
#[allow(clippy::too_many_arguments)]
pub fn normals_from_depth_into(
    cam: &Pinhole,
    roi: &Roi,
    depth_mm: &[f32],
    valid: &[u8],
    radius: usize,
    jump_rel: f32,
    normals: &mut [[f32; 3]],
    normals_valid: &mut [u8],
) -> Result<(), ReconError> {
    let (w, h) = (roi.width, roi.height);
    for (name, len) in [("depth_mm", depth_mm.len()), ("valid", valid.len()), ("normals_valid", normals_valid.len())] {
        check_len(name, w * h, len)?;
    }
    check_len("normals", w * h, normals.len())?;
    let s = radius.max(1) as isize;
    let rays = RowRays {
        ax: (1.0 / cam.fx) as f32,
        bx: ((roi.col0 as f64 - cam.cx) / cam.fx) as f32,
        ay: (1.0 / cam.fy) as f32,
        by: ((roi.row0 as f64 - cam.cy) / cam.fy) as f32,
    };
    normals.par_chunks_mut(w).zip(normals_valid.par_chunks_mut(w)).enumerate().for_each(|(y, (nrow, vrow))| {
        normals_row(y, h, s, depth_mm, valid, rays, jump_rel, nrow, vrow);
    });
    Ok(())
}

/// The ray (col − cx)/fx, (row − cy)/fy as an affine map of the ROI
/// coordinates (f32: no lookups per pixel).
#[derive(Clone, Copy)]
struct RowRays {
    ax: f32,
    bx: f32,
    ay: f32,
    by: f32,
}

/// One row of `normals_from_depth_into`. Compiled also for AVX2 and chosen at
/// run time (the shipped build targets baseline x86-64): the same operations
/// in the same order, so the same bits, wider vectors.
#[multiversion::multiversion(targets("x86_64+avx+avx2+fma"))]
#[allow(clippy::too_many_arguments)]
fn normals_row(
    y: usize,
    h: usize,
    s: isize,
    depth_mm: &[f32],
    valid: &[u8],
    rays: RowRays,
    jump_rel: f32,
    nrow: &mut [[f32; 3]],
    vrow: &mut [u8],
) {
    let w = nrow.len();
    let RowRays { ax, bx, ay, by } = rays;
    // Each neighbour is read once, as its point or p0 (the same
    // differences as a match on both neighbours' Options, without them).
    let usable = |i: usize| {
        let z = depth_mm[i];
        valid[i] != 0 && z.is_finite() && z > 0.0
    };
    let yf = ay * y as f32 + by;
    let (yu, yd) = (y as isize - s, y as isize + s);
    let (up_row, down_row) = (yu >= 0, yd < h as isize);
    let (yuf, ydf) = (ay * yu as f32 + by, ay * yd as f32 + by);
    for x in 0..w {
        let i = y * w + x;
        vrow[x] = 0;
        nrow[x] = [0.0, 0.0, -1.0];
        if !usable(i) {
            continue;
        }
        let z0 = depth_mm[i];
        let x0f = ax * x as f32 + bx;
        let p0 = [x0f * z0, yf * z0, z0];
        let j = jump_rel * z0;
        // A neighbour's point, or p0 where it is unusable, out of the
        // window or across a jump (a one-sided difference then).
        let nb = |k: Option<usize>, dx: f32, dy: f32| -> ([f32; 3], bool) {
            match k {
                Some(k) if usable(k) && (depth_mm[k] - z0).abs() < j => {
                    let z = depth_mm[k];
                    ([dx * z, dy * z, z], true)
                }
                _ => (p0, false),
            }
        };
        let xs = |xx: isize| ax * xx as f32 + bx;
        let (xr, xl) = (x as isize + s, x as isize - s);
        let (a, oka) = nb((xr < w as isize).then(|| i + s as usize), xs(xr), yf);
        let (b, okb) = nb((xl >= 0).then(|| i - s as usize), xs(xl), yf);
        let (c, okc) = nb(down_row.then(|| i + s as usize * w), x0f, ydf);
        let (d, okd) = nb(up_row.then(|| i - s as usize * w), x0f, yuf);
        if !((oka || okb) && (okc || okd)) {
            continue;
        }
        let du = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
        let dv = [c[0] - d[0], c[1] - d[1], c[2] - d[2]];
        let n = crate::prior::cross(du, dv);
        let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        if l < 1e-12 {
            continue;
        }
        let sg = if n[0] * p0[0] + n[1] * p0[1] + n[2] * p0[2] > 0.0 { -1.0 } else { 1.0 };
        nrow[x] = [sg * n[0] / l, sg * n[1] / l, sg * n[2] / l];
        vrow[x] = 1;
    }
}
