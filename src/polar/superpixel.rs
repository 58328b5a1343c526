//! Superpixel "demosaic": each 2×2 cell becomes one output pixel holding its
//! four measured angles, no interpolation (1224×1024 from 2448×2048). The
//! four samples are not co-sited, so edges get false polarization, but it is
//! the cheapest chain and what the seed paper's 1224×1024 intrinsics assume.

use super::kernel::{arr, max4, simd_dispatch, Band, Px, RowOut, LANES};
use super::planes::Validity;

simd_dispatch! {
    /// Fills `band` (output rows `band.y0..`, width `w/2`) from the full mosaic.
    /// `cells[a]` is the superpixel cell (row-major 0..4) holding angle index a.
    fn superpixel_band<P: Px>(src: &[P], w: usize, cells: [usize; 4], v: &Validity, band: &mut Band<'_>) => band_generic
}

#[inline(always)]
fn band_generic<P: Px, const ISA: u8>(src: &[P], w: usize, cells: [usize; 4], v: &Validity, band: &mut Band<'_>) {
    let ow = w / 2;
    for r in 0..band.rows(ow) {
        let y = band.y0 + r;
        let (Some(r0), Some(r1)) = (src.get(2 * y * w..(2 * y + 1) * w), src.get((2 * y + 1) * w..(2 * y + 2) * w))
        else {
            return;
        };
        let mut out = band.row(r, ow);
        row::<P, ISA>(r0, r1, ow, cells, v, &mut out);
    }
}

#[inline(always)]
fn row<P: Px, const ISA: u8>(r0: &[P], r1: &[P], ow: usize, cells: [usize; 4], v: &Validity, out: &mut RowOut<'_>) {
    let mut x = 0;
    while x + LANES <= ow {
        chunk::<P, LANES, ISA>(r0, r1, x, cells, v, out);
        x += LANES;
    }
    // One overlapping full chunk instead of a scalar tail (same results).
    if x < ow && ow >= LANES {
        chunk::<P, LANES, ISA>(r0, r1, ow - LANES, cells, v, out);
        x = ow;
    }
    while x < ow {
        chunk::<P, 1, ISA>(r0, r1, x, cells, v, out);
        x += 1;
    }
}

#[inline(always)]
fn chunk<P: Px, const N: usize, const ISA: u8>(
    r0: &[P],
    r1: &[P],
    x: usize,
    cells: [usize; 4],
    v: &Validity,
    out: &mut RowOut<'_>,
) {
    let a = &r0[2 * x..2 * x + 2 * N];
    let b = &r1[2 * x..2 * x + 2 * N];
    let c: [[f32; N]; 4] = [
        arr!(N, |j| a[2 * j].f()),
        arr!(N, |j| a[2 * j + 1].f()),
        arr!(N, |j| b[2 * j].f()),
        arr!(N, |j| b[2 * j + 1].f()),
    ];
    let i = [c[cells[0] & 3], c[cells[1] & 3], c[cells[2] & 3], c[cells[3] & 3]];
    let peak = max4(&c[0], &c[1], &c[2], &c[3]);
    out.put::<N, ISA>(x, &i, &peak, v);
}
