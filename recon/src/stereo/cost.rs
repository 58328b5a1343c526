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
    out[..w * h]
        .par_chunks_mut(w)
        .zip(out_valid[..w * h].par_chunks_mut(w))
        .enumerate()
        .for_each(|(y, (orow, vrow))| census_row(img, valid, iw, w, y, r, orow, vrow));
}

#[allow(clippy::too_many_arguments)]
fn census_row(img: &[f32], valid: &[u8], iw: usize, w: usize, y: usize, r: usize, orow: &mut [u64], vrow: &mut [u8]) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above).
        return unsafe { census_row_avx2(img, valid, iw, w, y, r, orow, vrow) };
    }
    census_row_body(img, valid, iw, w, y, r, orow, vrow);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn census_row_avx2(
    img: &[f32],
    valid: &[u8],
    iw: usize,
    w: usize,
    y: usize,
    r: usize,
    orow: &mut [u64],
    vrow: &mut [u8],
) {
    census_row_body(img, valid, iw, w, y, r, orow, vrow);
}

/// One output row, offset by offset across the row so that the compare and
/// shift run on whole vectors of pixels.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn census_row_body(
    img: &[f32],
    valid: &[u8],
    iw: usize,
    w: usize,
    y: usize,
    r: usize,
    orow: &mut [u64],
    vrow: &mut [u8],
) {
    let orow = &mut orow[..w];
    orow.fill(0);
    let c0 = (y + r) * iw + r;
    let centre = &img[c0..c0 + w];
    for dy in 0..=2 * r {
        for dx in 0..=2 * r {
            if dy == r && dx == r {
                continue;
            }
            let o = (y + dy) * iw + dx;
            let nb = &img[o..o + w];
            for x in 0..w {
                orow[x] = (orow[x] << 1) | (nb[x] < centre[x]) as u64;
            }
        }
    }
    let (tl, bl) = (y * iw, (y + 2 * r) * iw);
    for (x, v) in vrow[..w].iter_mut().enumerate() {
        *v = valid[c0 + x] & valid[tl + x] & valid[tl + x + 2 * r] & valid[bl + x] & valid[bl + x + 2 * r];
    }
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
    stride: usize,
    max_bits: u8,
    out: &mut [u8],
) {
    out[..w * h * stride].par_chunks_mut(w * stride).enumerate().for_each(|(y, orow)| {
        let (l, lv) = (&left[y * w..(y + 1) * w], &left_valid[y * w..(y + 1) * w]);
        let (r, rv) = (&right[y * wr..(y + 1) * wr], &right_valid[y * wr..(y + 1) * wr]);
        cost_row(l, lv, r, rv, d, stride, max_bits, orow);
    });
}

#[allow(clippy::too_many_arguments)]
fn cost_row(l: &[u64], lv: &[u8], r: &[u64], rv: &[u8], d: usize, stride: usize, max_bits: u8, orow: &mut [u8]) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("popcnt") {
        // SAFETY: the CPU has POPCNT (checked just above).
        return unsafe { cost_row_popcnt(l, lv, r, rv, d, stride, max_bits, orow) };
    }
    cost_row_body(l, lv, r, rv, d, stride, max_bits, orow);
}

/// The x86-64 baseline has no POPCNT instruction: count_ones would be a
/// dozen bit tricks per cost.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "popcnt,avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn cost_row_popcnt(
    l: &[u64],
    lv: &[u8],
    r: &[u64],
    rv: &[u8],
    d: usize,
    stride: usize,
    max_bits: u8,
    orow: &mut [u8],
) {
    cost_row_body(l, lv, r, rv, d, stride, max_bits, orow);
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn cost_row_body(l: &[u64], lv: &[u8], r: &[u64], rv: &[u8], d: usize, stride: usize, max_bits: u8, orow: &mut [u8]) {
    for (i, px) in orow.chunks_exact_mut(stride).enumerate() {
        // Padding disparities cost the maximum: never a winner, a wall for the paths.
        px[d..].fill(max_bits);
        let px = &mut px[..d];
        if lv[i] == 0 {
            px.fill(max_bits / 2);
            continue;
        }
        let cl = l[i];
        // Right columns i + d − 1 − k for k = 0..d: a reversed contiguous run
        // (iterated, not indexed: no bounds checks, and the select is branch-free).
        let (rs, rvs) = (&r[i..i + d], &rv[i..i + d]);
        for ((c, &rc), &ok) in px.iter_mut().zip(rs.iter().rev()).zip(rvs.iter().rev()) {
            let bits = (cl ^ rc).count_ones() as u8;
            *c = if ok != 0 { bits } else { max_bits };
        }
    }
}
