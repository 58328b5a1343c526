//! Scalar Stokes API (reference and per-pixel use). It runs the same kernel
//! code as the frame chains, so tests of these functions test the kernels.

use super::kernel::{products, ISA_BASE};
use super::planes::Validity;

/// Linear Stokes (s0, s1, s2) from [I0, I45, I90, I135]:
/// s0 = ΣI/2, s1 = I0 − I90, s2 = I45 − I135 (FIELD-NOTES §3; the seed
/// paper's /4 would halve s0 and double DoP).
pub fn stokes(i: [f32; 4]) -> [f32; 3] {
    [(i[0] + i[1] + i[2] + i[3]) * 0.5, i[0] - i[2], i[1] - i[3]]
}

/// What an ideal linear analyser at 0/45/90/135° sees of (s0, s1, s2):
/// I(α) = (s0 + s1 cos 2α + s2 sin 2α)/2.
pub fn intensities(s: [f32; 3]) -> [f32; 4] {
    let [s0, s1, s2] = s;
    [(s0 + s1) * 0.5, (s0 + s2) * 0.5, (s0 - s1) * 0.5, (s0 - s2) * 0.5]
}

/// Per-pixel products of one pixel, as the chains compute them:
/// (intensity = s0/2, DoP ∈ [0, 1], AoP ∈ [0, π), mask bits) for
/// non-negative intensities. `peak` is the largest raw sample used (for the
/// saturation flag).
pub fn pixel_products(i: [f32; 4], peak: f32, v: &Validity) -> (f32, f32, f32, u8) {
    let a: [[f32; 1]; 4] = i.map(|x| [x]);
    let (int, dop, aop, mask) = products::<1, ISA_BASE>(&a, &[peak], v);
    (int[0], dop[0], aop[0], mask[0])
}
