//! Census transform and the Hamming cost volume. Census compares ranks, not
//! values, so it survives the two cameras' gain and polarization-dependent
//! brightness differences; costs are u8 (≤ 48 bits), laid out
//! `[row][column][disparity]` so that the SGM inner loops run over
//! contiguous disparities.

use rayon::prelude::*;

/// Census of the `w × h` interior of a `(w + 2r) × (h + 2r)` image: bit set
/// where the neighbour is darker than the centre. `out_valid` is 1 where the
/// centre and the window's corners had a source pixel.
pub(crate) fn census(img: &[f32], valid: &[u8], w: usize, h: usize, r: usize, out: &mut [u64], out_valid: &mut [u8]) {
    let iw = w + 2 * r;
    out[..w * h].par_chunks_mut(w).zip(out_valid[..w * h].par_chunks_mut(w)).enumerate().for_each(
        |(y, (orow, vrow))| {
            for x in 0..w {
                let c = (y + r) * iw + x + r;
                let centre = img[c];
                let mut bits = 0u64;
                for dy in 0..=2 * r {
                    let row = &img[(y + dy) * iw + x..(y + dy) * iw + x + 2 * r + 1];
                    for (dx, &p) in row.iter().enumerate() {
                        if dy == r && dx == r {
                            continue;
                        }
                        bits = (bits << 1) | (p < centre) as u64;
                    }
                }
                orow[x] = bits;
                let tl = y * iw + x;
                let br = (y + 2 * r) * iw + x + 2 * r;
                vrow[x] = valid[c] & valid[tl] & valid[tl + 2 * r] & valid[br - 2 * r] & valid[br];
            }
        },
    );
}

/// Cost of left column `i` at disparity index `k`: Hamming distance to the
/// right window's column `i + d − 1 − k` (the right window starts at the
/// largest disparity). A right pixel without source costs the maximum; a
/// left pixel without source gets a flat cost so that it does not steer its
/// neighbours' paths.
#[allow(clippy::too_many_arguments)]
pub(crate) fn cost_volume(
    left: &[u64],
    left_valid: &[u8],
    right: &[u64],
    right_valid: &[u8],
    w: usize,
    wr: usize,
    h: usize,
    d: usize,
    max_bits: u8,
    out: &mut [u8],
) {
    out[..w * h * d].par_chunks_mut(w * d).enumerate().for_each(|(y, orow)| {
        let (l, lv) = (&left[y * w..(y + 1) * w], &left_valid[y * w..(y + 1) * w]);
        let (r, rv) = (&right[y * wr..(y + 1) * wr], &right_valid[y * wr..(y + 1) * wr]);
        for (i, px) in orow.chunks_exact_mut(d).enumerate() {
            if lv[i] == 0 {
                px.fill(max_bits / 2);
                continue;
            }
            let cl = l[i];
            let base = i + d - 1;
            for (k, c) in px.iter_mut().enumerate() {
                let j = base - k;
                *c = if rv[j] != 0 { (cl ^ r[j]).count_ones() as u8 } else { max_bits };
            }
        }
    });
}
