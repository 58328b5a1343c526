//! Screened Poisson with a depth prior and per-edge weights:
//!   min Σ_e w_e (ℓ_j − ℓ_i − g_e)² + Σ_i λ_i (ℓ_i − ℓp_i)²
//! solved by conjugate gradients preconditioned with the DCT solve of the
//! unweighted system (−L_N + λ̄). Cut edges (w = 0, at depth jumps seen in
//! the prior) split the grid into pieces whose relative offset only the
//! prior fixes; CG moves such constants slowly, so each piece's offset is
//! corrected exactly (a coarse-space step) before and after the iterations.

use super::dct::{divergence_rhs, DctPoisson};
use rayon::prelude::*;

use super::GradientField;
use crate::{check_len, ReconError};

/// Iteration limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScreenedParams {
    pub max_iters: usize,
    /// Stop when ‖r‖ ≤ rel_tol·‖b‖.
    pub rel_tol: f32,
}

impl Default for ScreenedParams {
    fn default() -> Self {
        ScreenedParams { max_iters: 6, rel_tol: 1e-4 }
    }
}

/// What a solve did.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SolveStats {
    pub iterations: usize,
    pub rel_residual: f32,
    pub pieces: usize,
    /// Pixels of pieces that no prior pixel anchors: their depth is unknown
    /// (only their shape is), so they come out NaN.
    pub unanchored_px: usize,
}

/// Preallocated screened solver for one grid size.
#[derive(Debug)]
pub struct ScreenedPoisson {
    dct: DctPoisson,
    params: ScreenedParams,
    b: Vec<f32>,
    r: Vec<f32>,
    z: Vec<f32>,
    p: Vec<f32>,
    ap: Vec<f32>,
    pieces: Pieces,
    /// Per-piece sums of `correct_offsets`, one set per half of the image.
    num: [Vec<f64>; 2],
    den: [Vec<f64>; 2],
    /// Per-row partial sums of `apply`'s x·y.
    row_sums: Vec<f64>,
    /// Per-`RED_CHUNK` partial sums of r·r in the CG update.
    chunk_sums: Vec<f64>,
}

impl ScreenedPoisson {
    pub fn new(width: usize, height: usize, params: ScreenedParams) -> Result<Self, ReconError> {
        let n = width * height;
        Ok(ScreenedPoisson {
            dct: DctPoisson::new(width, height)?,
            params,
            b: vec![0.0; n],
            r: vec![0.0; n],
            z: vec![0.0; n],
            p: vec![0.0; n],
            ap: vec![0.0; n],
            pieces: Pieces { label: vec![0; n], parent: vec![0; n], run_piece: vec![0; n] },
            num: [vec![0.0; n], vec![0.0; n]],
            den: [vec![0.0; n], vec![0.0; n]],
            row_sums: vec![0.0; height],
            chunk_sums: vec![0.0; n.div_ceil(RED_CHUNK)],
        })
    }

    pub fn dct(&mut self) -> &mut DctPoisson {
        &mut self.dct
    }

    /// Solves for ℓ into `x` (its content is ignored: the initial guess is the
    /// preconditioner applied to the right side). `prior` is ℓp, `lambda` ≥ 0
    /// its per-pixel weight (0 = no prior there).
    pub fn solve_into(
        &mut self,
        g: &GradientField,
        prior: &[f32],
        lambda: &[f32],
        x: &mut [f32],
    ) -> Result<SolveStats, ReconError> {
        let (w, h) = (self.dct.width(), self.dct.height());
        let n = w * h;
        check_len("gradients", n, g.gx.len())?;
        check_len("prior", n, prior.len())?;
        check_len("lambda", n, lambda.len())?;
        check_len("x", n, x.len())?;
        divergence_rhs(g, Some(()), &mut self.b)?;
        // The initial guess integrates the same divergence (before the prior term).
        x.copy_from_slice(&self.b);
        let lsum = add_prior(&mut self.b, lambda, prior);
        // λ̄: keeps the preconditioner definite; the constant mode comes out as the prior's mean.
        let lbar = ((lsum / n as f64) as f32).max(1e-12);
        // Initial guess: the plain (unweighted) Neumann integration, each piece
        // shifted onto the prior; exact when gradients and prior agree.
        // The pieces (mostly serial union–find) are found while the DCT solve runs.
        let (dct, labels) = (&mut self.dct, &mut self.pieces);
        let (solved, pieces) = rayon::join(|| dct.solve_in_place(x, 0.0), || labels.label(g));
        solved?;
        self.correct_offsets(x, prior, lambda, pieces, false);
        let bnorm = dot(&self.b, &self.b).sqrt().max(1e-30);
        apply(g, lambda, x, &mut self.ap, &mut self.row_sums);
        self.r.par_iter_mut().zip(self.b.par_iter().zip(&self.ap)).for_each(|(r, (b, a))| *r = b - a);
        self.z.copy_from_slice(&self.r);
        self.dct.solve_in_place(&mut self.z, lbar)?;
        self.p.copy_from_slice(&self.z);
        let mut rz = dot(&self.r, &self.z);
        let mut stats = SolveStats {
            iterations: 0,
            rel_residual: (dot(&self.r, &self.r).sqrt() / bnorm) as f32,
            pieces,
            unanchored_px: 0,
        };
        for it in 0..self.params.max_iters {
            if stats.rel_residual <= self.params.rel_tol {
                break;
            }
            let pap = apply(g, lambda, &self.p, &mut self.ap, &mut self.row_sums);
            if pap <= 0.0 || !pap.is_finite() {
                break;
            }
            let alpha = (rz / pap) as f32;
            // x += αp, r −= α·Ap and z = r in one pass, with each chunk's r·r.
            x.par_chunks_mut(RED_CHUNK)
                .zip(self.p.par_chunks(RED_CHUNK))
                .zip(self.r.par_chunks_mut(RED_CHUNK))
                .zip(self.z.par_chunks_mut(RED_CHUNK))
                .zip(self.ap.par_chunks(RED_CHUNK))
                .zip(self.chunk_sums.par_iter_mut())
                .for_each(|(((((xc, pc), rc), zc), ac), cs)| {
                    for ((((xi, pi), ri), zi), ai) in
                        xc.iter_mut().zip(pc).zip(rc.iter_mut()).zip(zc.iter_mut()).zip(ac)
                    {
                        *xi += alpha * pi;
                        *ri -= alpha * ai;
                        *zi = *ri;
                    }
                    *cs = dot_serial(rc, rc);
                });
            stats.iterations = it + 1;
            // The last iteration, or a converged one, needs no new direction:
            // its preconditioner solve (the costliest step) is skipped.
            let rr: f64 = self.chunk_sums.iter().sum();
            stats.rel_residual = (rr.sqrt() / bnorm) as f32;
            if it + 1 == self.params.max_iters || stats.rel_residual <= self.params.rel_tol {
                break;
            }
            self.dct.solve_in_place(&mut self.z, lbar)?;
            let rz_new = dot(&self.r, &self.z);
            let beta = (rz_new / rz) as f32;
            rz = rz_new;
            self.p.par_iter_mut().zip(&self.z).for_each(|(pi, zi)| *pi = zi + beta * *pi);
        }
        stats.unanchored_px = self.correct_offsets(x, prior, lambda, pieces, true);
        Ok(stats)
    }

    /// Shifts each piece by the λ-weighted mean of (ℓp − x): the exact
    /// minimiser over per-piece constants. The sums run over the two halves
    /// of the image in parallel and are added in a fixed order. With
    /// `unanchored_nan`, pieces without a prior pixel become NaN; returns
    /// their pixel count (0 without it).
    fn correct_offsets(
        &mut self,
        x: &mut [f32],
        prior: &[f32],
        lambda: &[f32],
        pieces: usize,
        unanchored_nan: bool,
    ) -> usize {
        let n = x.len();
        let m = n / 2;
        let label = &self.pieces.label;
        let [na, nb] = &mut self.num;
        let [da, db] = &mut self.den;
        let xs: &[f32] = x;
        let half = |range: std::ops::Range<usize>, num: &mut [f64], den: &mut [f64]| {
            num[..pieces].fill(0.0);
            den[..pieces].fill(0.0);
            for i in range {
                let l = lambda[i];
                if l > 0.0 && prior[i].is_finite() {
                    let k = label[i] as usize;
                    num[k] += f64::from(l) * f64::from(prior[i] - xs[i]);
                    den[k] += f64::from(l);
                }
            }
        };
        rayon::join(|| half(0..m, na, da), || half(m..n, nb, db));
        for k in 0..pieces {
            na[k] += nb[k];
            da[k] += db[k];
        }
        let (num, den) = (&self.num[0], &self.den[0]);
        x.par_iter_mut()
            .zip(&self.pieces.label)
            .map(|(xi, k)| {
                let k = *k as usize;
                if den[k] > 0.0 {
                    *xi += (num[k] / den[k]) as f32;
                    0
                } else if unanchored_nan {
                    *xi = f32::NAN;
                    1
                } else {
                    0
                }
            })
            .sum()
    }
}

/// The pieces of the grid that cut edges separate (`label` each pixel's
/// piece), with the union–find scratch that finds them.
#[derive(Debug)]
struct Pieces {
    label: Vec<u32>,
    /// Union–find parents (over runs, indexed by a run's first pixel).
    parent: Vec<u32>,
    /// Piece number of each run, at its first pixel.
    run_piece: Vec<u32>,
}

impl Pieces {
    /// Connected pieces over edges of weight > 0; returns their number.
    /// Each row's runs (pixels joined by x edges) are found in parallel; runs
    /// are then joined over the y edges by union–find, one union per change
    /// of the run pair along a row (a set's root is its first pixel in raster
    /// order). Pieces are numbered by that first pixel: the order a flood
    /// fill seeded in raster order would give.
    fn label(&mut self, g: &GradientField) -> usize {
        let (w, h) = (g.width, g.height);
        // Each pixel's run: the index of the run's first pixel.
        self.label.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
            let mut start = (y * w) as u32;
            for (x, l) in row.iter_mut().enumerate() {
                let i = y * w + x;
                // A cut edge (weight 0, or NaN) starts a new run.
                if x > 0 && g.wx[i - 1].partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
                    start = i as u32;
                }
                *l = start;
            }
        });
        let (label, parent) = (&self.label, &mut self.parent);
        fn find(p: &mut [u32], mut i: u32) -> u32 {
            while p[i as usize] != i {
                let up = p[p[i as usize] as usize];
                p[i as usize] = up;
                i = up;
            }
            i
        }
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                if label[i] == i as u32 {
                    parent[i] = i as u32;
                }
            }
        }
        for y in 1..h {
            let mut last = (u32::MAX, u32::MAX);
            for x in 0..w {
                let i = y * w + x;
                if g.wy[i - w] > 0.0 {
                    let pair = (label[i], label[i - w]);
                    if pair != last {
                        last = pair;
                        let (ra, rb) = (find(parent, pair.0), find(parent, pair.1));
                        if ra != rb {
                            let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
                            parent[hi as usize] = lo;
                        }
                    }
                }
            }
        }
        // Number the sets in raster order of their roots (a root precedes its set's other runs).
        let mut next = 0u32;
        for (i, l) in label.iter().enumerate() {
            if *l != i as u32 {
                continue;
            }
            let r = find(parent, i as u32) as usize;
            self.run_piece[i] = if r == i {
                next += 1;
                next - 1
            } else {
                self.run_piece[r]
            };
        }
        let run_piece = &self.run_piece;
        self.label.par_iter_mut().for_each(|l| *l = run_piece[*l as usize]);
        next as usize
    }
}

/// y = (L_w + diag λ)·x, gathered per pixel in the order an edge scatter
/// would add the terms (up, left, own x, own y); rows in parallel. Returns
/// x·y (f64, per-row sums added in row order: independent of the threads).
fn apply(g: &GradientField, lambda: &[f32], x: &[f32], y: &mut [f32], row_sums: &mut [f64]) -> f64 {
    let (w, h) = (g.width, g.height);
    y[..w * h].par_chunks_mut(w).zip(row_sums[..h].par_iter_mut()).enumerate().for_each(|(yy, (row, rs))| {
        let (up, down) = (yy > 0, yy + 1 < h);
        let at = |xx: usize| -> f32 {
            let i = yy * w + xx;
            let mut v = lambda[i].max(0.0) * x[i];
            if up {
                v -= g.wy[i - w] * (x[i - w] - x[i]);
            }
            if xx > 0 {
                v -= g.wx[i - 1] * (x[i - 1] - x[i]);
            }
            if xx + 1 < w {
                v += g.wx[i] * (x[i] - x[i + 1]);
            }
            if down {
                v += g.wy[i] * (x[i] - x[i + w]);
            }
            v
        };
        if !(up && down) || w < 3 {
            for (xx, yi) in row.iter_mut().enumerate() {
                *yi = at(xx);
            }
        } else {
            // Interior row: the same terms in the same order, without the
            // border tests (the loop vectorises).
            let b = yy * w;
            let (xu, xc, xd) = (&x[b - w..b], &x[b..b + w], &x[b + w..b + 2 * w]);
            let (wu, wc, wxr, lam) = (&g.wy[b - w..b], &g.wy[b..b + w], &g.wx[b..b + w], &lambda[b..b + w]);
            row[0] = at(0);
            row[w - 1] = at(w - 1);
            for xx in 1..w - 1 {
                let c = xc[xx];
                let mut v = lam[xx].max(0.0) * c;
                v -= wu[xx] * (xu[xx] - c);
                v -= wxr[xx - 1] * (xc[xx - 1] - c);
                v += wxr[xx] * (c - xc[xx + 1]);
                v += wc[xx] * (c - xd[xx]);
                row[xx] = v;
            }
        }
        *rs = dot_serial(&x[yy * w..(yy + 1) * w], row);
    });
    row_sums[..h].iter().sum()
}

/// b += λ·prior where both are usable; returns Σλ (f64, in the fixed tree of `dot`).
fn add_prior(b: &mut [f32], lambda: &[f32], prior: &[f32]) -> f64 {
    let n = b.len().min(lambda.len()).min(prior.len());
    if n <= RED_CHUNK {
        let mut s = 0.0f64;
        for ((bi, l), p) in b[..n].iter_mut().zip(&lambda[..n]).zip(&prior[..n]) {
            let l = if l.is_finite() && p.is_finite() { l.max(0.0) } else { 0.0 };
            if l > 0.0 {
                *bi += l * p;
                s += f64::from(l);
            }
        }
        return s;
    }
    let m = n / 2;
    let (bl, br) = b[..n].split_at_mut(m);
    let (l, r) =
        rayon::join(|| add_prior(bl, &lambda[..m], &prior[..m]), || add_prior(br, &lambda[m..n], &prior[m..n]));
    l + r
}

/// Chunk of the parallel reductions (fixed, so the sums do not depend on the thread count).
const RED_CHUNK: usize = 16384;

/// Σ a·b in f64, halved recursively by index (a fixed tree: the result does
/// not depend on how rayon schedules the halves).
fn dot(a: &[f32], b: &[f32]) -> f64 {
    let n = a.len().min(b.len());
    if n <= RED_CHUNK {
        return dot_serial(&a[..n], &b[..n]);
    }
    let m = n / 2;
    let (l, r) = rayon::join(|| dot(&a[..m], &b[..m]), || dot(&a[m..n], &b[m..n]));
    l + r
}

/// Σ a·b in f64 over eight interleaved partial sums, added pairwise at the
/// end: a fixed order, but no chain of dependent additions (one sum of
/// products ran at the adder's latency and did not vectorise).
fn dot_serial(a: &[f32], b: &[f32]) -> f64 {
    const L: usize = 8;
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f64; L];
    for (ca, cb) in a.chunks_exact(L).zip(b.chunks_exact(L)) {
        for j in 0..L {
            acc[j] += f64::from(ca[j]) * f64::from(cb[j]);
        }
    }
    let tail = n - n % L;
    for (j, (x, y)) in a[tail..].iter().zip(&b[tail..]).enumerate() {
        acc[j] += f64::from(*x) * f64::from(*y);
    }
    ((acc[0] + acc[4]) + (acc[2] + acc[6])) + ((acc[1] + acc[5]) + (acc[3] + acc[7]))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A piece that no prior pixel reaches has no depth: NaN, and counted;
    /// the anchored piece beside it follows its prior.
    #[test]
    fn unanchored_pieces_come_out_nan() {
        let (w, h) = (24, 16);
        let n = w * h;
        let mut g = GradientField::new(w, h);
        for i in 0..n {
            // A slope of 0.01 per column, cut between columns 11 and 12.
            g.gx[i] = 0.01;
            g.wx[i] = if i % w == 11 || i % w == w - 1 { 0.0 } else { 1.0 };
            g.wy[i] = if i / w == h - 1 { 0.0 } else { 1.0 };
        }
        // The prior only on the left piece.
        let prior: Vec<f32> = (0..n).map(|i| 0.01 * (i % w) as f32).collect();
        let lambda: Vec<f32> = (0..n).map(|i| if i % w < 12 { 1e-3 } else { 0.0 }).collect();
        let mut s = ScreenedPoisson::new(w, h, ScreenedParams::default()).unwrap();
        let mut x = vec![0.0f32; n];
        let st = s.solve_into(&g, &prior, &lambda, &mut x).unwrap();
        assert_eq!(st.pieces, 2);
        assert_eq!(st.unanchored_px, (w - 12) * h);
        for (i, xi) in x.iter().enumerate() {
            if i % w < 12 {
                assert!(xi.is_finite(), "at {i}");
            } else {
                assert!(xi.is_nan(), "at {i}: {xi}");
            }
        }
    }

    /// (L_w + diag λ)·x against an edge-by-edge scatter, with its x·Ax.
    #[test]
    fn apply_matches_the_edge_scatter() {
        let (w, h) = (17, 13);
        let mut g = GradientField::new(w, h);
        let n = w * h;
        let f = |i: usize, k: usize| ((i * 2654435761 + k * 40503) % 1000) as f32 / 1000.0;
        for i in 0..n {
            g.wx[i] = if i % 7 == 0 { 0.0 } else { f(i, 1) };
            g.wy[i] = if i % 5 == 0 { 0.0 } else { f(i, 2) };
        }
        let lambda: Vec<f32> = (0..n).map(|i| if i % 3 == 0 { 0.0 } else { f(i, 3) }).collect();
        let x: Vec<f32> = (0..n).map(|i| f(i, 4) - 0.5).collect();
        let mut want = vec![0.0f32; n];
        for i in 0..n {
            want[i] += lambda[i] * x[i];
            let (xx, yy) = (i % w, i / w);
            if xx + 1 < w {
                let d = g.wx[i] * (x[i] - x[i + 1]);
                want[i] += d;
                want[i + 1] -= d;
            }
            if yy + 1 < h {
                let d = g.wy[i] * (x[i] - x[i + w]);
                want[i] += d;
                want[i + w] -= d;
            }
        }
        let mut y = vec![0.0f32; n];
        let mut rs = vec![0.0f64; h];
        let xax = apply(&g, &lambda, &x, &mut y, &mut rs);
        for i in 0..n {
            assert!((y[i] - want[i]).abs() < 1e-5, "at {i}: {} vs {}", y[i], want[i]);
        }
        let e: f64 = x.iter().zip(&want).map(|(a, b)| f64::from(*a) * f64::from(*b)).sum();
        assert!((xax - e).abs() < 1e-4, "{xax} vs {e}");
    }

    /// The eight-way sum against a plain f64 sum, on lengths with every tail.
    #[test]
    fn dot_serial_matches_the_plain_sum() {
        for n in [0usize, 1, 7, 8, 9, 600, 16385] {
            let a: Vec<f32> = (0..n).map(|i| ((i * 37 % 101) as f32 - 50.0) / 7.0).collect();
            let b: Vec<f32> = (0..n).map(|i| ((i * 53 % 89) as f32 - 44.0) / 3.0).collect();
            let want: f64 = a.iter().zip(&b).map(|(x, y)| f64::from(*x) * f64::from(*y)).sum();
            let got = dot_serial(&a, &b);
            assert!((got - want).abs() <= 1e-9 * want.abs().max(1.0), "n {n}: {got} vs {want}");
        }
    }

    /// Piece labels against a flood fill seeded in raster order, on cut
    /// patterns from none to most edges cut (snakes, islands, U shapes).
    #[test]
    fn pieces_match_a_raster_flood_fill() {
        let (w, h) = (23, 19);
        let mut sp = ScreenedPoisson::new(w, h, ScreenedParams::default()).unwrap();
        let mut g = GradientField::new(w, h);
        let mut state = 0x1234_5678_u64;
        for (t, cut_per_mille) in [0u64, 30, 300, 600, 950, 1000].into_iter().enumerate() {
            for i in 0..w * h {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                g.wx[i] = if (state >> 33) % 1000 < cut_per_mille { 0.0 } else { 1.0 };
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                g.wy[i] = if (state >> 33) % 1000 < cut_per_mille { 0.0 } else { 1.0 };
            }
            let pieces = sp.pieces.label(&g);
            let mut want = vec![u32::MAX; w * h];
            let mut next = 0u32;
            for s in 0..w * h {
                if want[s] != u32::MAX {
                    continue;
                }
                want[s] = next;
                let mut stack = vec![s];
                while let Some(i) = stack.pop() {
                    let (x, y) = (i % w, i / w);
                    let mut go = |j: usize, ok: bool| {
                        if ok && want[j] == u32::MAX {
                            want[j] = next;
                            stack.push(j);
                        }
                    };
                    if x + 1 < w {
                        go(i + 1, g.wx[i] > 0.0);
                    }
                    if x > 0 {
                        go(i - 1, g.wx[i - 1] > 0.0);
                    }
                    if y + 1 < h {
                        go(i + w, g.wy[i] > 0.0);
                    }
                    if y > 0 {
                        go(i - w, g.wy[i - w] > 0.0);
                    }
                }
                next += 1;
            }
            assert_eq!(pieces, next as usize, "pattern {t}");
            assert_eq!(sp.pieces.label, want, "pattern {t}");
        }
    }
}
