//! Where a crease runs through a stereo hole.
//!
//! Across a symmetric crease (a V-plate's fold, two faces tilted the same
//! way out of the view) both faces have the same angle and degree of
//! polarization: a pixel's two candidates are the two faces' normals, and
//! only a reference tells which face it is on. In a stereo hole that
//! reference is the TOF, whose normals blur the crease over several of its
//! pixels and which multipath bends at a concave one: its crease can sit
//! many polarization pixels off. The hole's rims place it better. The
//! nearest stereo-decided pixel of each face, with its stereo depth and
//! normal, spans that face's plane; the faces meet where the planes cross,
//! so a pixel lies on the face whose plane is the nearer one at a concave
//! crease and the farther one at a convex crease. Which of the two it is,
//! the rims tell as well: each seed lies on its own, visible face, so the
//! other face's plane passes behind it at a concave crease and in front of
//! it at a convex one.
//!
//! A single rim pixel's stereo depth carries the matcher's error, which is
//! correlated over its window: one seed per face put the crease 2–3 px off.
//! So the seeds are pooled on a grid of `CELL_PX` cells: each face's plane
//! goes through the centroid of its seeds within `POOL_CELLS` cells of the
//! nearest cell that has any (several windows' worth of independent
//! errors), with their mean normal, and only where most of the window's
//! seeds chose that face (`POOL_PURITY`: scattered wrong choices on one
//! riser are not a second face). The nearest-cell search on that grid also
//! costs a sixteenth of a per-pixel one.

use rayon::prelude::*;

use crate::geom::{Pinhole, Roi};
use crate::nearest::{NearestSeed, NONE};

/// The stereo depth the rims' planes are anchored on, and where the ROI lies.
#[derive(Debug, Clone, Copy)]
pub struct RimDepth<'a> {
    /// Stereo depth (mm) per ROI pixel; read only at stereo-decided pixels.
    pub depth_mm: &'a [f32],
    /// The stereo depth's σ over z² (1/mm): σ_z = z²·σ_d/(fx·B).
    pub sigma_per_mm: f32,
    pub cam: Pinhole,
    pub roi: Roi,
}

/// A point of one face's plane, as its ray (x, y, 1) and depth, and the
/// plane's normal: the centroid and mean normal of the face's pooled rim
/// seeds.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Seed {
    pub ray: [f32; 3],
    pub z_mm: f32,
    pub normal: [f32; 3],
}

#[inline]
fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
fn unit(v: [f32; 3]) -> Option<[f32; 3]> {
    let l = dot(v, v).sqrt();
    (l > 1e-6).then(|| [v[0] / l, v[1] / l, v[2] / l])
}

/// The two faces' planes about a crease, one through each seed with its
/// normal, and which kind of crease they bound.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct CreasePlanes {
    /// Unit normals and m·p of each face's plane.
    m: [[f32; 3]; 2],
    d: [f32; 2],
    /// The other face's plane passes behind each seed (a valley), else in front (a ridge).
    concave: bool,
}

impl CreasePlanes {
    /// None when the seeds do not bound a crease between them (each plane
    /// on a different side of the other seed: a step or parallel faces) or
    /// a plane grazes the other seed's ray.
    pub(crate) fn new(seeds: [Seed; 2]) -> Option<Self> {
        let mut p = CreasePlanes { m: [[0.0; 3]; 2], d: [0.0; 2], concave: false };
        for (k, s) in seeds.iter().enumerate() {
            p.m[k] = unit(s.normal)?;
            p.d[k] = dot(p.m[k], [s.ray[0] * s.z_mm, s.ray[1] * s.z_mm, s.z_mm]);
        }
        let behind0 = p.depth(1, seeds[0].ray)? > seeds[0].z_mm;
        let behind1 = p.depth(0, seeds[1].ray)? > seeds[1].z_mm;
        (behind0 == behind1).then_some(CreasePlanes { concave: behind0, ..p })
    }

    /// Face `k`'s unit normal.
    pub(crate) fn normal(&self, k: usize) -> [f32; 3] {
        self.m[k]
    }

    /// Depth (mm) of face `k`'s plane along `ray` (x, y, 1); None where the
    /// ray grazes it (|cos| < 0.05).
    #[inline]
    fn depth(&self, k: usize, ray: [f32; 3]) -> Option<f32> {
        let mr = dot(self.m[k], ray);
        (mr * mr >= 0.0025 * dot(ray, ray)).then(|| self.d[k] / mr)
    }

    /// Which face a pixel on `ray` lies on, and how far apart (mm) the two
    /// planes are there (how sure the pick is): the nearer plane at a
    /// valley, the farther one at a ridge.
    #[inline]
    pub(crate) fn pick(&self, ray: [f32; 3]) -> Option<(usize, f32)> {
        let (z0, z1) = (self.depth(0, ray)?, self.depth(1, ray)?);
        if !(z0 > 0.0 && z1 > 0.0) {
            return None;
        }
        Some((usize::from((z0 <= z1) != self.concave), (z0 - z1).abs()))
    }
}

/// Side (px) of the cells the rims' seeds are pooled in.
pub(crate) const CELL_PX: usize = 4;
/// Half-width (cells) of the square a face's plane pools its seeds over:
/// 5×5 cells, 20 px, about twice the stereo matcher's window.
pub(crate) const POOL_CELLS: usize = 2;
/// Every this many rows and columns a pixel is pooled: the stereo error is
/// correlated over the matcher's window, so the others add little but reads.
const POOL_STEP: usize = 2;
/// The share of a pooled window's seeds that must be of its face.
pub(crate) const POOL_PURITY: f32 = 0.8;

/// Per cell and face: the seed count, the sums of z, z·x and z·y (mm, ROI
/// px) and of the unit normals.
type Sums = [f32; 7];

/// A hole cell's two face planes, and which face's seed cell lies nearer it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct CellCrease {
    pub planes: CreasePlanes,
    /// The two seeds' mean depth (mm), where the stereo σ of the tie test is taken.
    pub z_mm: f32,
    /// The face of the nearer seed cell (the tie's answer).
    pub nearer: usize,
}

/// The rims' seeds pooled per face on a coarse grid, and each hole cell's
/// two face planes from its nearest cells with seeds of each face
/// (preallocated for one ROI size).
#[derive(Debug, Clone)]
pub(crate) struct RimGrid {
    width: usize,
    cw: usize,
    ch: usize,
    sums: [Vec<Sums>; 2],
    pooled: [Vec<Sums>; 2],
    row_pass: Vec<Sums>,
    seed: [Vec<u8>; 2],
    query: Vec<u8>,
    nearest: NearestSeed,
    near: [Vec<u32>; 2],
    cells: Vec<Option<CellCrease>>,
    /// The rays' affine map from ROI pixels: ray x = x_roi·ray_x[0] + ray_x[1]
    /// (1/fx and (col0 − cx)/fx), the same for y.
    ray_x: [f32; 2],
    ray_y: [f32; 2],
}

impl RimGrid {
    pub(crate) fn new(width: usize, height: usize) -> Self {
        let (cw, ch) = (width.div_ceil(CELL_PX), height.div_ceil(CELL_PX));
        let n = cw * ch;
        RimGrid {
            width,
            cw,
            ch,
            sums: [vec![[0.0; 7]; n], vec![[0.0; 7]; n]],
            pooled: [vec![[0.0; 7]; n], vec![[0.0; 7]; n]],
            row_pass: vec![[0.0; 7]; n],
            seed: [vec![0; n], vec![0; n]],
            query: vec![0; n],
            nearest: NearestSeed::new(cw, ch),
            near: [vec![NONE; n], vec![NONE; n]],
            cells: vec![None; n],
            ray_x: [0.0; 2],
            ray_y: [0.0; 2],
        }
    }

    /// The ray (x, y, 1) through ROI pixel `i` (after `build`).
    #[inline]
    pub(crate) fn ray(&self, i: usize) -> [f32; 3] {
        let (x, y) = ((i % self.width) as f32, (i / self.width) as f32);
        [x * self.ray_x[0] + self.ray_x[1], y * self.ray_y[0] + self.ray_y[1], 1.0]
    }

    /// Pools the seeds (`seed_at(i)`: the face, 0 or 1, and the unit normal
    /// of a seed pixel) with their depth `rims.depth_mm`, and gives each
    /// cell with a hole pixel the planes of its nearest cells with seeds of
    /// each face within `radius_px`.
    pub(crate) fn build(
        &mut self,
        holes: &[u8],
        rims: &RimDepth<'_>,
        radius_px: usize,
        seed_at: impl Fn(usize) -> Option<(usize, [f32; 3])> + Sync,
    ) {
        let (w, cw, ch) = (self.width, self.cw, self.ch);
        let h = holes.len() / w.max(1);
        let (cam, roi) = (rims.cam, rims.roi);
        self.ray_x = [(1.0 / cam.fx) as f32, ((roi.col0 as f64 - cam.cx) / cam.fx) as f32];
        self.ray_y = [(1.0 / cam.fy) as f32, ((roi.row0 as f64 - cam.cy) / cam.fy) as f32];
        let depth = rims.depth_mm;
        let [s0, s1] = &mut self.sums;
        s0.par_chunks_mut(cw).zip(s1.par_chunks_mut(cw)).zip(self.query.par_chunks_mut(cw)).enumerate().for_each(
            |(cy, ((r0, r1), q))| {
                r0.fill([0.0; 7]);
                r1.fill([0.0; 7]);
                q.fill(0);
                for y in cy * CELL_PX..((cy + 1) * CELL_PX).min(h) {
                    let row = &holes[y * w..(y + 1) * w];
                    for (qc, hc) in q.iter_mut().zip(row.chunks(CELL_PX)) {
                        *qc |= hc.iter().fold(0, |a, b| a | b);
                    }
                    if y % POOL_STEP != 0 {
                        continue;
                    }
                    for x in (0..w).step_by(POOL_STEP) {
                        let i = y * w + x;
                        if let Some((k, n)) = seed_at(i) {
                            let z = depth[i];
                            let c = &mut if k == 0 { &mut *r0 } else { &mut *r1 }[x / CELL_PX];
                            let v = [1.0, z, z * x as f32, z * y as f32, n[0], n[1], n[2]];
                            for (a, b) in c.iter_mut().zip(v) {
                                *a += b;
                            }
                        }
                    }
                }
            },
        );
        for k in 0..2 {
            for (m, c) in self.seed[k].iter_mut().zip(&self.sums[k]) {
                *m = u8::from(c[0] > 0.0);
            }
            box_sum(&self.sums[k], &mut self.row_pass, &mut self.pooled[k], cw, ch, POOL_CELLS);
            self.nearest.compute(&self.seed[k], radius_px.div_ceil(CELL_PX), Some(&self.query), &mut self.near[k]);
        }
        let mut cells = std::mem::take(&mut self.cells);
        let this = &*self;
        cells.par_iter_mut().enumerate().for_each(|(c, out)| *out = this.cell_crease(c));
        self.cells = cells;
    }

    /// Hole cell `c`'s planes: each face's pooled seeds (centroid and mean
    /// normal) around its nearest cell with seeds of that face.
    fn cell_crease(&self, c: usize) -> Option<CellCrease> {
        if self.query[c] == 0 {
            return None;
        }
        let cw = self.cw;
        let mut seeds = [Seed { ray: [0.0; 3], z_mm: 0.0, normal: [0.0; 3] }; 2];
        let mut d2 = [0usize; 2];
        for (k, seed) in seeds.iter_mut().enumerate() {
            let j = self.near[k][c];
            if j == NONE {
                return None;
            }
            let j = j as usize;
            let s = self.pooled[k][j];
            // A face's own window: mostly its seeds (scattered wrong choices
            // on one face, which a noisy stereo normal let through, are not).
            let other = self.pooled[1 - k][j][0];
            if s[0] <= 0.0 || s[0] < POOL_PURITY * (s[0] + other) {
                return None;
            }
            let (x, y) = (s[2] / s[1], s[3] / s[1]);
            *seed = Seed {
                ray: [x * self.ray_x[0] + self.ray_x[1], y * self.ray_y[0] + self.ray_y[1], 1.0],
                z_mm: s[1] / s[0],
                normal: [s[4], s[5], s[6]],
            };
            let (dx, dy) = ((j % cw).abs_diff(c % cw), (j / cw).abs_diff(c / cw));
            d2[k] = dx * dx + dy * dy;
        }
        let planes = CreasePlanes::new(seeds)?;
        Some(CellCrease { planes, z_mm: 0.5 * (seeds[0].z_mm + seeds[1].z_mm), nearer: usize::from(d2[1] < d2[0]) })
    }

    /// ROI pixel `i`'s cell's planes (after `build`).
    #[inline]
    pub(crate) fn crease(&self, i: usize) -> Option<&CellCrease> {
        let (x, y) = (i % self.width, i / self.width);
        self.cells[(y / CELL_PX) * self.cw + x / CELL_PX].as_ref()
    }
}

/// `out` = the sums over the (2r + 1)² square around each cell (clipped at
/// the grid border); `row_pass` is scratch of the same size.
fn box_sum(src: &[Sums], row_pass: &mut [Sums], out: &mut [Sums], w: usize, h: usize, r: usize) {
    let add = |a: &mut Sums, b: &Sums| a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
    row_pass.par_chunks_mut(w).zip(src.par_chunks(w)).for_each(|(o, s)| {
        for (x, ox) in o.iter_mut().enumerate() {
            *ox = [0.0; 7];
            s[x.saturating_sub(r)..(x + r + 1).min(w)].iter().for_each(|v| add(ox, v));
        }
    });
    let rp = &*row_pass;
    out.par_chunks_mut(w).enumerate().for_each(|(y, o)| {
        o.fill([0.0; 7]);
        for yy in y.saturating_sub(r)..(y + r + 1).min(h) {
            o.iter_mut().zip(&rp[yy * w..(yy + 1) * w]).for_each(|(a, b)| add(a, b));
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A V about the vertical line x = x_c at depth z_c (mm), faces tilted
    /// by ±`tilt` from the view direction: depth and normal of the ray (x, y, 1).
    /// `concave`: the crease is the farthest line (a valley), else the nearest (a ridge).
    fn v_surface(x: f32, x_c: f32, z_c: f32, tilt: f32, concave: bool) -> (f32, [f32; 3]) {
        // Face left of the crease: z = z_c + s·(X − X_c) with X = x·z, s = ±tan(tilt).
        let s = tilt.tan() * if concave { 1.0 } else { -1.0 };
        let face = |side: f32| {
            // z = z_c + side·s·(x·z − x_c·z_c)  →  z (1 − side·s·x) = z_c (1 − side·s·x_c)
            let z = z_c * (1.0 - side * s * x_c) / (1.0 - side * s * x);
            let n = unit([side * s, 0.0, -1.0]).unwrap();
            (z, n)
        };
        let (l, r) = (face(1.0), face(-1.0));
        // The ray through the crease line is x = x_c: left of it the first face.
        if x <= x_c {
            l
        } else {
            r
        }
    }

    /// The face a pixel at x (y = 0) lies on, by the seeds' planes.
    fn pick(seeds: [Seed; 2], x: f32) -> Option<usize> {
        CreasePlanes::new(seeds).and_then(|p| p.pick([x, 0.0, 1.0])).map(|p| p.0)
    }

    fn seed(x: f32, x_c: f32, z_c: f32, tilt: f32, concave: bool) -> Seed {
        let (z, n) = v_surface(x, x_c, z_c, tilt, concave);
        Seed { ray: [x, 0.0, 1.0], z_mm: z, normal: n }
    }

    #[test]
    fn places_the_crease_between_the_rims() {
        for concave in [true, false] {
            for tilt_deg in [15.0f32, 30.0, 45.0, 60.0] {
                let tilt = tilt_deg.to_radians();
                let (x_c, z_c) = (0.01f32, 500.0f32);
                let seeds = [seed(-0.05, x_c, z_c, tilt, concave), seed(0.06, x_c, z_c, tilt, concave)];
                // Pixels on either side.
                for k in 0..40 {
                    let x = -0.04 + 0.0025 * k as f32;
                    if (x - x_c).abs() < 1e-4 {
                        continue;
                    }
                    let want = usize::from(x > x_c);
                    let got = pick(seeds, x);
                    assert_eq!(got, Some(want), "concave {concave} tilt {tilt_deg} x {x}");
                    // The faces' order does not matter.
                    let got = pick([seeds[1], seeds[0]], x);
                    assert_eq!(got, Some(1 - want), "swapped: concave {concave} tilt {tilt_deg} x {x}");
                }
            }
        }
    }

    #[test]
    fn a_depth_error_at_a_seed_moves_the_crease_by_its_share() {
        // 90° V at 0.5 m; 1 mm too far at the left seed moves the crease by 0.5 mm along X
        // (the faces' depths differ by 2 mm per mm there), i.e. by ≈ 0.001 in x.
        let tilt = 45.0f32.to_radians();
        let mut seeds = [seed(-0.05, 0.0, 500.0, tilt, true), seed(0.05, 0.0, 500.0, tilt, true)];
        seeds[0].z_mm += 1.0;
        assert_eq!(pick(seeds, -0.0025), Some(0));
        assert_eq!(pick(seeds, 0.0025), Some(1));
    }

    #[test]
    fn no_pick_without_a_crease_between_the_seeds() {
        // A step: two parallel fronto-parallel faces at 500 and 600 mm.
        let n = [0.0, 0.0, -1.0];
        let seeds = [
            Seed { ray: [-0.05, 0.0, 1.0], z_mm: 500.0, normal: n },
            Seed { ray: [0.05, 0.0, 1.0], z_mm: 600.0, normal: n },
        ];
        assert_eq!(CreasePlanes::new(seeds), None);
        // A grazing plane.
        let g = [1.0, 0.0, 0.0];
        let seeds = [Seed { normal: g, ..seeds[0] }, seeds[1]];
        assert_eq!(CreasePlanes::new(seeds), None);
    }

    /// A concave 90° V (crease at column 70) under an uneven hole (columns
    /// 62–95: its rims 8 and 25 px from the crease), stereo depth ±1 mm of
    /// per-pixel noise: the pooled rims put every hole pixel more than 1 px
    /// from the crease on its own face; with the left rim out of reach, or
    /// its seeds mixed with the other face's, a pixel gets no planes.
    #[test]
    fn the_grid_places_a_crease_under_an_uneven_hole() {
        // A ROI whose sides are not whole cells too.
        for (w, h) in [(120usize, 40usize), (123, 41)] {
            grid_case(w, h);
        }
    }

    fn grid_case(w: usize, h: usize) {
        let cam = Pinhole { width: w, height: h, fx: 1000.0, fy: 1000.0, cx: 60.0, cy: 20.0 };
        let roi = Roi { col0: 0, row0: 0, width: w, height: h };
        let (x_c, tilt) = (0.01f32, 45.0f32.to_radians());
        let noise = |i: usize| ((i.wrapping_mul(2_654_435_761) % 1000) as f32 / 500.0) - 1.0;
        let mut depth = vec![0.0f32; w * h];
        let mut normal = vec![[0.0f32; 3]; w * h];
        for i in 0..w * h {
            let (z, n) = v_surface((i % w) as f32 / 1000.0 - 0.06, x_c, 500.0, tilt, true);
            depth[i] = z + noise(i);
            normal[i] = n;
        }
        let hole = |i: usize| (62..=95).contains(&(i % w));
        let holes: Vec<u8> = (0..w * h).map(|i| u8::from(hole(i))).collect();
        let rims = RimDepth { depth_mm: &depth, sigma_per_mm: 0.0, cam, roi };
        let mut grid = RimGrid::new(w, h);
        grid.build(&holes, &rims, 64, |i| (!hole(i)).then(|| (usize::from(i % w >= 70), normal[i])));
        let mut placed = 0;
        for i in (0..w * h).filter(|i| hole(*i) && (i % w).abs_diff(70) > 1) {
            let cell = grid.crease(i).expect("planes for every hole cell");
            let face = cell.planes.pick(grid.ray(i)).map(|p| p.0);
            assert_eq!(face, Some(usize::from(i % w > 70)), "pixel ({}, {})", i % w, i / w);
            placed += 1;
        }
        assert!(placed > 1000);
        // The right rim's cells are the nearer ones for the hole's right part.
        let right = grid.crease(10 * w + 90).map(|c| c.nearer);
        assert_eq!(right, Some(1));
        // Wrong choices scattered over the left face (every third column
        // claims the other face): its windows are mixed, so no planes there.
        let mut mixed = RimGrid::new(w, h);
        mixed.build(&holes, &rims, 64, |i| {
            let k = usize::from(i % w >= 70 || (i % w).is_multiple_of(3));
            (!hole(i)).then(|| (k, normal[i]))
        });
        assert!(grid.crease(10 * w + 63).is_some() && mixed.crease(10 * w + 63).is_none());
        // Nothing of face 0 within reach: no planes.
        let mut far = RimGrid::new(w, h);
        far.build(&holes, &rims, 8, |i| (!hole(i)).then(|| (usize::from(i % w >= 70), normal[i])));
        assert!(far.crease(10 * w + 94).is_none());
    }
}
