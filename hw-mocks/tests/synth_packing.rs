//! Mono12p is the same image as Mono12, packed; Mono8 is the 8-bit quantisation.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use stairsense_drivers::PixelFormat;
use stairsense_hw_mocks::synth::{PolEye, PolRenderer, Scene, SceneModel, SynthConfig};

fn render(fmt: PixelFormat, noise: bool) -> Vec<u8> {
    let cfg = SynthConfig {
        scene: Scene::Downstairs,
        seed: 8,
        pixel_format: fmt,
        noise,
        frames: 3,
        ..SynthConfig::default()
    };
    let model = SceneModel::build(&cfg).unwrap();
    let pol = PolRenderer::new(&model, PolEye::Left).unwrap();
    let mut raw = vec![0u8; pol.raw_len()];
    pol.render(2, &mut raw, None, None).unwrap();
    raw
}

/// GenICam Mono12p: LSB-first bit stream, 2 pixels in 3 bytes.
fn unpack_mono12p(b: &[u8]) -> Vec<u16> {
    let mut out = Vec::with_capacity(b.len() / 3 * 2);
    for c in b.chunks_exact(3) {
        out.push(c[0] as u16 | ((c[1] as u16 & 0x0F) << 8));
        out.push((c[1] as u16 >> 4) | ((c[2] as u16) << 4));
    }
    out
}

#[test]
fn mono12p_unpacks_to_mono12() {
    let m12 = render(PixelFormat::Mono12, true);
    let m12p = render(PixelFormat::Mono12p, true);
    assert_eq!(m12.len(), 2448 * 2048 * 2);
    assert_eq!(m12p.len(), 2448 * 2048 * 3 / 2);
    let a: Vec<u16> = m12.chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]])).collect();
    assert!(a.iter().all(|&v| v <= 4095), "Mono12 high bits must be zero");
    let b = unpack_mono12p(&m12p);
    assert_eq!(a.len(), b.len());
    let first_diff = a.iter().zip(&b).position(|(x, y)| x != y);
    assert_eq!(first_diff, None, "Mono12p differs from Mono12");
    // Not trivially constant.
    let distinct: std::collections::BTreeSet<u16> = a.iter().copied().collect();
    assert!(distinct.len() > 500);
}

#[test]
fn mono8_is_the_8_bit_quantisation() {
    let m12 = render(PixelFormat::Mono12, false);
    let m8 = render(PixelFormat::Mono8, false);
    let mut worst = 0.0f64;
    for (i, &v8) in m8.iter().enumerate() {
        let v12 = u16::from_le_bytes([m12[2 * i], m12[2 * i + 1]]) as f64;
        // Same electrons, 255 vs 4095 full scale: both within half a step of the truth.
        let d = (v8 as f64 - v12 * 255.0 / 4095.0).abs();
        worst = worst.max(d);
    }
    assert!(worst <= 0.5 + 0.5 * 255.0 / 4095.0 + 1e-3, "worst {worst}");
}
