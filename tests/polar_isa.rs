//! Every kernel clone (AVX-512, AVX2, portable) gives the same angle images
//! and products within the documented approximation errors. One test: the
//! ISA cap is process-wide.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use stairsense::polar::{limit_isa, simd_name, Isa, Method, PolarConfig, PolarPipeline, RawView};
use stairsense_drivers::{MosaicLayout, PixelFormat};

#[test]
fn all_isas_agree() {
    let (w, h) = (70usize, 20usize);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let data: Vec<u8> = (0..w * h).map(|_| rng.gen()).collect();
    let raw = RawView::new(&data, w as u32, h as u32, PixelFormat::Mono8, MosaicLayout::IMX250MZR).unwrap();
    let mut runs = Vec::new();
    for isa in [Isa::Avx512, Isa::Avx2, Isa::Base] {
        limit_isa(isa);
        let name = simd_name();
        let mut p = PolarPipeline::new(PolarConfig::all(w, h, 2)).unwrap();
        let mut r = Vec::new();
        for m in Method::ALL {
            let a = p.demosaic(&raw, m).unwrap().clone();
            r.push((a, p.last(m).unwrap().0.clone()));
        }
        runs.push((name, r));
    }
    limit_isa(Isa::Avx512);
    let (_, base) = &runs[2];
    for (name, r) in &runs[..2] {
        for (m, ((a, p), (ba, bp))) in r.iter().zip(base).enumerate() {
            // Superpixel and bilinear angle images are exact integers on every
            // ISA; Newton differs by float reassociation (FMA) only.
            let tol = if m == 2 { 1e-2 } else { 0.0 };
            for (x, y) in a.planes.iter().zip(&ba.planes) {
                assert!(x.iter().zip(y).all(|(u, v)| (u - v).abs() <= tol), "{name} method {m}");
            }
            assert!(p.mask == bp.mask, "{name} method {m} mask");
            for k in 0..p.dop.len() {
                assert!((p.dop[k] - bp.dop[k]).abs() < 2e-5, "{name} m{m} dop {k}");
                assert!((p.intensity[k] - bp.intensity[k]).abs() < 1e-2, "{name} m{m} int {k}");
                let d = (p.aop[k] - bp.aop[k]).abs();
                let d = d.min(std::f32::consts::PI - d);
                // AoP is only defined where there is polarization.
                if bp.dop[k] > 1e-3 {
                    assert!(d < 2e-3f32.max(1e-5 / bp.dop[k]), "{name} m{m} aop {k}: {d}");
                }
            }
        }
    }
    println!("ISAs compared: {:?}", runs.iter().map(|r| r.0).collect::<Vec<_>>());
}
