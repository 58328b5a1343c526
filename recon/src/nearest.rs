//! The nearest seed pixel within a radius, exact in the Euclidean metric:
//! a column pass (the nearest seed row above and below, bands of rows in
//! parallel) and a row pass (the lower envelope of parabolas of Felzenszwalb &
//! Huttenlocher, rows in parallel). Used to carry the stereo's azimuth
//! choices a few pixels into narrow stereo holes (`disambig`).

use rayon::prelude::*;

/// No seed within the radius.
pub const NONE: u32 = u32::MAX;

/// Preallocated nearest-seed transform for one grid size.
#[derive(Debug, Clone)]
pub struct NearestSeed {
    width: usize,
    height: usize,
    /// The nearest seed row in the same column within the radius, or -1.
    col_row: Vec<i32>,
    /// Per band of rows: the last seed row seen per column.
    last_row: Vec<i32>,
    /// Per band of rows: the envelope's parabola sites and boundaries.
    sites: Vec<u32>,
    bounds: Vec<f32>,
    bands: usize,
}

impl NearestSeed {
    pub fn new(width: usize, height: usize) -> Self {
        let bands = rayon::current_num_threads().clamp(1, 16);
        NearestSeed {
            width,
            height,
            col_row: vec![-1; width * height],
            last_row: vec![-1; width * bands],
            sites: vec![0; width * bands],
            bounds: vec![0.0; (width + 1) * bands],
            bands,
        }
    }

    /// `out[i]` = the index of a seed nearest to pixel i if it is within
    /// `radius` px, else `NONE`. With `query`, only the query pixels (≠ 0)
    /// are answered; the others read `NONE`. A query pixel's nearest seed is
    /// at most `radius` columns away, so each row's envelope spans only its
    /// query runs widened by the radius (the seeds are dense, the holes
    /// queried are few).
    pub fn compute(&mut self, seed: &[u8], radius: usize, query: Option<&[u8]>, out: &mut [u32]) {
        let (w, h) = (self.width, self.height);
        let n = w * h;
        if seed.len() < n || out.len() < n || query.is_some_and(|q| q.len() < n) {
            out.fill(NONE);
            return;
        }
        // Column pass, bands of rows in parallel: the nearest seed row in the
        // column below (or at), then above (or at), each looking only `radius`
        // rows past its band (farther seeds are out of reach anyway).
        let r2 = (radius * radius) as f32;
        let rows_per_band = h.div_ceil(self.bands).max(1);
        self.col_row[..n].par_chunks_mut(rows_per_band * w).zip(self.last_row.par_chunks_mut(w)).enumerate().for_each(
            |(band, (blk, last))| {
                let y0 = band * rows_per_band;
                let y1 = y0 + blk.len() / w;
                last.fill(-1);
                for y in (y0..(y1 + radius).min(h)).rev() {
                    let srow = &seed[y * w..(y + 1) * w];
                    for (l, sd) in last.iter_mut().zip(srow) {
                        if *sd != 0 {
                            *l = y as i32;
                        }
                    }
                    if y < y1 {
                        blk[(y - y0) * w..(y - y0 + 1) * w].copy_from_slice(last);
                    }
                }
                last.fill(-1);
                for y in y0.saturating_sub(radius)..y1 {
                    let srow = &seed[y * w..(y + 1) * w];
                    for (l, sd) in last.iter_mut().zip(srow) {
                        if *sd != 0 {
                            *l = y as i32;
                        }
                    }
                    if y < y0 {
                        continue;
                    }
                    let yi = y as i32;
                    for (d, u) in blk[(y - y0) * w..(y - y0 + 1) * w].iter_mut().zip(last.iter()) {
                        let best = match (*u >= 0, *d >= 0) {
                            (true, true) => {
                                if *d - yi < yi - *u {
                                    *d
                                } else {
                                    *u
                                }
                            }
                            (true, false) => *u,
                            (false, true) => *d,
                            _ => -1,
                        };
                        // Too far in its own column: it cannot be within the radius.
                        *d = if best >= 0 && ((best - yi) as f32).powi(2) <= r2 { best } else { -1 };
                    }
                }
            },
        );
        // Row pass: min over columns q of (x − q)² + dy(q)².
        let col_row = &self.col_row;
        out[..n]
            .par_chunks_mut(rows_per_band * w)
            .zip(self.sites.par_chunks_mut(w))
            .zip(self.bounds.par_chunks_mut(w + 1))
            .enumerate()
            .for_each(|(band, ((blk, v), z))| {
                for (k, orow) in blk.chunks_mut(w).enumerate() {
                    let y = band * rows_per_band + k;
                    let crow = &col_row[y * w..(y + 1) * w];
                    let Some(q) = query else {
                        envelope_row(crow, 0, w as u32, y, r2, v, z, orow);
                        continue;
                    };
                    orow.fill(NONE);
                    let qrow = &q[y * w..(y + 1) * w];
                    // The envelope over one span of query pixels a..=b, widened by the radius.
                    let mut span = |a: usize, b: usize| {
                        let (lo, hi) = (a.saturating_sub(radius), (b + radius + 1).min(w));
                        envelope_row(&crow[lo..hi], lo, w as u32, y, r2, v, z, &mut orow[lo..hi]);
                        // Only query pixels are answered.
                        for (o, qv) in orow[lo..hi].iter_mut().zip(&qrow[lo..hi]) {
                            if *qv == 0 {
                                *o = NONE;
                            }
                        }
                    };
                    // Query pixels join one span while their widened spans overlap.
                    let mut open: Option<(usize, usize)> = None;
                    for c in qrow.iter().enumerate().filter(|(_, qv)| **qv != 0).map(|(c, _)| c) {
                        open = match open {
                            Some((a, b)) if c <= b + 2 * radius + 1 => Some((a, c)),
                            Some((a, b)) => {
                                span(a, b);
                                Some((c, c))
                            }
                            None => Some((c, c)),
                        };
                    }
                    if let Some((a, b)) = open {
                        span(a, b);
                    }
                }
            });
    }
}

/// One row of the row pass over the columns x0..x0 + col_row.len() of a
/// grid `stride` wide; `v`, `z` are scratch of at least that length and one more.
#[allow(clippy::too_many_arguments)]
fn envelope_row(
    col_row: &[i32],
    x0: usize,
    stride: u32,
    y: usize,
    r2: f32,
    v: &mut [u32],
    z: &mut [f32],
    out: &mut [u32],
) {
    let w = col_row.len();
    let f = |q: usize| -> f32 {
        let r = col_row[q];
        ((r - y as i32) as f32).powi(2)
    };
    let mut k: isize = -1;
    for (q, r) in col_row.iter().enumerate().take(w) {
        if *r < 0 {
            continue;
        }
        let fq = f(q) + (q * q) as f32;
        loop {
            if k < 0 {
                k = 0;
                v[0] = q as u32;
                z[0] = f32::NEG_INFINITY;
                z[1] = f32::INFINITY;
                break;
            }
            let p = v[k as usize] as usize;
            let s = (fq - (f(p) + (p * p) as f32)) / (2.0 * (q as f32 - p as f32));
            if s <= z[k as usize] {
                k -= 1;
                continue;
            }
            k += 1;
            v[k as usize] = q as u32;
            z[k as usize] = s;
            z[k as usize + 1] = f32::INFINITY;
            break;
        }
    }
    if k < 0 {
        out.fill(NONE);
        return;
    }
    let mut j = 0usize;
    for (x, o) in out.iter_mut().enumerate() {
        while z[j + 1] < x as f32 {
            j += 1;
        }
        let q = v[j] as usize;
        let d2 = (x as f32 - q as f32).powi(2) + f(q);
        *o = if d2 <= r2 { col_row[q] as u32 * stride + (x0 + q) as u32 } else { NONE };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(seed: &[u8], w: usize, h: usize, r: usize) -> Vec<f32> {
        (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                let mut best = f32::INFINITY;
                for (j, s) in seed.iter().enumerate() {
                    if *s != 0 {
                        let (sx, sy) = ((j % w) as f32, (j / w) as f32);
                        best = best.min((x - sx).powi(2) + (y - sy).powi(2));
                    }
                }
                if best <= (r * r) as f32 {
                    best
                } else {
                    f32::INFINITY
                }
            })
            .collect()
    }

    #[test]
    fn matches_brute_force_distances() {
        let (w, h) = (37, 23);
        let mut state = 12345u64;
        for density in [2u64, 10, 60, 400] {
            let seed: Vec<u8> = (0..w * h)
                .map(|_| {
                    state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                    u8::from((state >> 33).is_multiple_of(density))
                })
                .collect();
            for r in [0usize, 1, 3, 7, 50] {
                let mut ns = NearestSeed::new(w, h);
                let mut out = vec![0u32; w * h];
                // Queries: scattered pixels on every third row, and blocks
                // (runs of several widths, like the stereo holes): the query
                // pixels get the same seed as the whole-grid answer.
                let scattered: Vec<u8> = (0..w * h).map(|i| u8::from((i / w) % 3 == 1 && i % 5 == 0)).collect();
                let blocks: Vec<u8> = (0..w * h).map(|i| u8::from(((i % w) / 6 + (i / w) / 4) % 3 == 0)).collect();
                ns.compute(&seed, r, None, &mut out);
                for query in [&scattered, &blocks] {
                    let mut out_q = vec![0u32; w * h];
                    ns.compute(&seed, r, Some(query), &mut out_q);
                    for i in 0..w * h {
                        let want_q = if query[i] != 0 { out[i] } else { NONE };
                        assert_eq!(out_q[i], want_q, "query: density {density} r {r} pixel {i}");
                    }
                }
                let want = brute(&seed, w, h, r);
                for i in 0..w * h {
                    if want[i].is_infinite() {
                        assert_eq!(out[i], NONE, "density {density} r {r} pixel {i}");
                    } else {
                        let j = out[i] as usize;
                        assert!(seed[j] != 0, "not a seed");
                        let d2 = ((i % w) as f32 - (j % w) as f32).powi(2) + ((i / w) as f32 - (j / w) as f32).powi(2);
                        assert_eq!(d2, want[i], "density {density} r {r} pixel {i}");
                    }
                }
            }
        }
    }

    #[test]
    fn no_seeds_gives_none() {
        let mut ns = NearestSeed::new(8, 5);
        let mut out = vec![0u32; 40];
        ns.compute(&[0u8; 40], 10, None, &mut out);
        assert!(out.iter().all(|v| *v == NONE));
    }
}
