//! Keyed random streams: every draw in synth comes from a ChaCha8 stream whose
//! key is derived from (seed, purpose, stream, frame, band), so results do not
//! depend on thread scheduling.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// What a random stream is used for (part of its key).
#[derive(Debug, Clone, Copy)]
#[repr(u64)]
pub(crate) enum Purpose {
    Scene = 1,
    Motion = 2,
    Timing = 3,
    PolNoise = 4,
    TofNoise = 5,
    Board = 6,
}

#[inline]
fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A ChaCha8 stream for `(seed, purpose, a, b, c)`.
pub(crate) fn stream(seed: u64, purpose: Purpose, a: u64, b: u64, c: u64) -> ChaCha8Rng {
    let mut key = [0u8; 32];
    let mut h = splitmix(seed ^ 0x5354_4149_5253_454E);
    for (i, part) in [purpose as u64, a, b, c].into_iter().enumerate() {
        h = splitmix(h ^ part.wrapping_mul(0xA24B_AED4_963E_E407).wrapping_add(i as u64));
        key[i * 8..i * 8 + 8].copy_from_slice(&h.to_le_bytes());
    }
    ChaCha8Rng::from_seed(key)
}
