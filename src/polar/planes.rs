//! Preallocated output planes, reused frame after frame.

use serde::{Deserialize, Serialize};

/// Mask bit: some raw sample this pixel used reached the saturation threshold.
pub const MASK_SATURATED: u8 = 1;
/// Mask bit: intensity below the under-exposure threshold (DoP/AoP are noise).
pub const MASK_DARK: u8 = 2;
/// Mask bit: DoP above the diffuse model's maximum for the configured n.
pub const MASK_SPECULAR: u8 = 4;

/// Thresholds of the validity mask, in raw code values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Validity {
    /// A pixel is saturated when any raw sample it used is ≥ this.
    pub saturated: f32,
    /// A pixel is under-exposed when its intensity (s0/2) is < this.
    pub dark: f32,
}

impl Validity {
    /// Defaults from the bit depth: saturated at max − max/256 (254 of 255,
    /// 4080 of 4095: one 8-bit step below full scale, so a clipped highlight
    /// that the sensor's nonlinearity leaves one code short still counts);
    /// dark below max/64 (4 of 255, 64 of 4095), where shot and read noise
    /// make DoP noise exceed ~0.1 (FIELD-NOTES §3: σ_DoP ≈ σ_I/(√2·I)).
    pub fn for_bits(bits: u32) -> Self {
        let max = ((1u64 << bits.min(16)) - 1) as f32;
        Validity { saturated: max - (max / 256.0).floor(), dark: max / 64.0 }
    }
}

/// Per-pixel products of a frame at one resolution.
#[derive(Debug, Clone, PartialEq)]
pub struct Products {
    pub width: usize,
    pub height: usize,
    /// s0/2: the mean of the four analyser images, in raw code units (so it
    /// keeps the sensor's scale: 0..255 for Mono8). polanalyser's
    /// `cvtStokesToIntensity` returns s0 itself, twice this.
    pub intensity: Vec<f32>,
    /// Degree of linear polarization, clamped to [0, 1]; 0 where s0 ≤ 0.
    pub dop: Vec<f32>,
    /// Angle of linear polarization in [0, π), radians.
    pub aop: Vec<f32>,
    /// `MASK_*` bits; 0 = valid.
    pub mask: Vec<u8>,
}

impl Products {
    pub fn new(width: usize, height: usize) -> Self {
        let n = width * height;
        Products { width, height, intensity: vec![0.0; n], dop: vec![0.0; n], aop: vec![0.0; n], mask: vec![0; n] }
    }
    /// Bytes the planes occupy (written once per frame).
    pub fn bytes(&self) -> usize {
        self.width * self.height * (3 * 4 + 1)
    }
}

/// The four analyser images [I0, I45, I90, I135] at one resolution.
#[derive(Debug, Clone, PartialEq)]
pub struct AnglePlanes {
    pub width: usize,
    pub height: usize,
    pub planes: [Vec<f32>; 4],
}

impl AnglePlanes {
    pub fn new(width: usize, height: usize) -> Self {
        let n = width * height;
        AnglePlanes { width, height, planes: std::array::from_fn(|_| vec![0.0; n]) }
    }
    pub fn bytes(&self) -> usize {
        self.width * self.height * 16
    }
    pub fn as_slices(&self) -> [&[f32]; 4] {
        let [a, b, c, d] = &self.planes;
        [a, b, c, d]
    }
}
