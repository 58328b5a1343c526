//! The frame chains against straightforward reference implementations.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use stairsense::polar::measure::{measure_demosaic, mosaic_from_truth};
use stairsense::polar::unpack::{pack_mono12p, pack_mono12packed};
use stairsense::polar::{Method, PolarConfig, PolarError, PolarPipeline, RawView, Rounding};
use stairsense_drivers::{MosaicLayout, PixelFormat};

fn random_px(w: usize, h: usize, bits: u32, seed: u64) -> Vec<u16> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..w * h).map(|_| rng.gen_range(0..(1u32 << bits)) as u16).collect()
}

/// OpenCV's Bayer bilinear rule applied per angle (see bilinear.rs).
fn ref_bilinear(px: &[u16], w: usize, h: usize, l: MosaicLayout, opencv: bool) -> [Vec<f32>; 4] {
    let r = |y: usize, x: usize| f64::from(px[y * w + x]);
    let mut out: [Vec<f32>; 4] = std::array::from_fn(|_| vec![0.0; w * h]);
    for y in 0..h {
        for x in 0..w {
            let (yc, xc) = (y.clamp(1, h - 2), x.clamp(1, w - 2));
            for a in stairsense_drivers::layout::Angle::ALL {
                let v = if l.angle_at(yc, xc) == a {
                    r(yc, xc)
                } else if l.angle_at(yc, xc + 1) == a {
                    let s = r(yc, xc - 1) + r(yc, xc + 1);
                    if opencv {
                        ((s + 1.0) / 2.0).floor()
                    } else {
                        s / 2.0
                    }
                } else if l.angle_at(yc + 1, xc) == a {
                    let s = r(yc - 1, xc) + r(yc + 1, xc);
                    if opencv {
                        ((s + 1.0) / 2.0).floor()
                    } else {
                        s / 2.0
                    }
                } else {
                    let s = r(yc - 1, xc - 1) + r(yc - 1, xc + 1) + r(yc + 1, xc - 1) + r(yc + 1, xc + 1);
                    if opencv {
                        ((s + 2.0) / 4.0).floor()
                    } else {
                        s / 4.0
                    }
                };
                out[a.index()][y * w + x] = v as f32;
            }
        }
    }
    out
}

fn ref_superpixel(px: &[u16], w: usize, h: usize, l: MosaicLayout) -> [Vec<f32>; 4] {
    let (ow, oh) = (w / 2, h / 2);
    let mut out: [Vec<f32>; 4] = std::array::from_fn(|_| vec![0.0; ow * oh]);
    for y in 0..h {
        for x in 0..w {
            out[l.angle_at(y, x).index()][(y / 2) * ow + x / 2] = f32::from(px[y * w + x]);
        }
    }
    out
}

fn encode(px: &[u16], f: PixelFormat) -> Vec<u8> {
    match f {
        PixelFormat::Mono8 => px.iter().map(|&p| p as u8).collect(),
        PixelFormat::Mono12Packed => pack_mono12packed(px),
        PixelFormat::Mono12p => pack_mono12p(px),
        _ => px.iter().flat_map(|p| p.to_le_bytes()).collect(),
    }
}

fn aop_diff(a: f32, b: f32) -> f32 {
    let d = (a - b).abs() % std::f32::consts::PI;
    d.min(std::f32::consts::PI - d)
}

/// Checks products against f64 Stokes of the reference angle images.
#[allow(clippy::needless_range_loop)]
fn check_products(p: &stairsense::polar::Products, ang: &[Vec<f32>; 4]) {
    for k in 0..p.width * p.height {
        let i: [f64; 4] = std::array::from_fn(|a| f64::from(ang[a][k]));
        let s0 = (i[0] + i[1] + i[2] + i[3]) / 2.0;
        let (s1, s2) = (i[0] - i[2], i[1] - i[3]);
        let hyp = (s1 * s1 + s2 * s2).sqrt();
        assert!((f64::from(p.intensity[k]) - s0 / 2.0).abs() < 1e-3, "intensity at {k}");
        let dop = if s0 > 0.0 { (hyp / s0).min(1.0) } else { 0.0 };
        assert!((f64::from(p.dop[k]) - dop).abs() < 2e-6, "dop at {k}: {} vs {dop}", p.dop[k]);
        assert!((0.0..std::f32::consts::PI).contains(&p.aop[k]));
        if hyp > 1e-3 {
            let aop = (0.5 * s2.atan2(s1)).rem_euclid(std::f64::consts::PI) as f32;
            assert!(aop_diff(p.aop[k], aop) < 5e-6, "aop at {k}: {} vs {aop}", p.aop[k]);
        }
    }
}

#[test]
#[allow(clippy::needless_range_loop)]
fn bilinear_and_superpixel_match_reference_for_all_layouts_sizes_threads() {
    let sizes = [(4usize, 4usize), (6, 4), (38, 6), (130, 10), (64, 18)];
    for (si, &(w, h)) in sizes.iter().enumerate() {
        for (li, l) in MosaicLayout::all().into_iter().enumerate() {
            let px = random_px(w, h, 8, (si * 16 + li) as u64);
            let data = encode(&px, PixelFormat::Mono8);
            let raw = RawView::new(&data, w as u32, h as u32, PixelFormat::Mono8, l).unwrap();
            for round in [Rounding::OpenCv, Rounding::Exact] {
                let want = ref_bilinear(&px, w, h, l, round == Rounding::OpenCv);
                let mut outs = Vec::new();
                for threads in [1, 3] {
                    let mut cfg = PolarConfig::all(w, h, threads);
                    cfg.rounding = round;
                    let mut p = PolarPipeline::new(cfg).unwrap();
                    let got = p.demosaic(&raw, Method::Bilinear).unwrap().clone();
                    for a in 0..4 {
                        assert!(got.planes[a] == want[a], "{w}x{h} layout {l} angle {a} {round:?}");
                    }
                    let (prod, _) = p.last(Method::Bilinear).unwrap();
                    check_products(prod, &want);
                    outs.push(prod.clone());
                    let sp = p.demosaic(&raw, Method::Superpixel).unwrap().clone();
                    let want_sp = ref_superpixel(&px, w, h, l);
                    for a in 0..4 {
                        assert!(sp.planes[a] == want_sp[a], "superpixel {w}x{h} layout {l} angle {a}");
                    }
                    check_products(p.last(Method::Superpixel).unwrap().0, &want_sp);
                }
                assert!(outs[0] == outs[1], "1 vs 3 threads differ");
            }
        }
    }
}

#[test]
fn all_formats_give_identical_results() {
    let (w, h) = (40, 12);
    let px = random_px(w, h, 12, 7);
    let mut results = Vec::new();
    for f in [PixelFormat::Mono12, PixelFormat::Mono12p, PixelFormat::Mono12Packed, PixelFormat::Mono16] {
        let data = encode(&px, f);
        let raw = RawView::new(&data, w as u32, h as u32, f, MosaicLayout::IMX250MZR).unwrap();
        let mut cfg = PolarConfig::all(w, h, 2);
        // Same thresholds for all, so the masks compare too.
        cfg.validity = Some(stairsense::polar::Validity::for_bits(12));
        let mut p = PolarPipeline::new(cfg).unwrap();
        let mut r = Vec::new();
        for m in Method::ALL {
            r.push(p.process(&raw, m).unwrap().clone());
        }
        results.push(r);
    }
    // Mono12, Mono12p, Mono12Packed: identical everywhere. Mono16 has another
    // full scale (Newton's ε and clamp follow it), so only the exact chains compare.
    for (i, r) in results.iter().enumerate().skip(1) {
        let n = if i == 3 { 2 } else { 3 };
        for m in 0..n {
            assert!(r[m] == results[0][m], "format {i} method {m} differs");
        }
    }
    let want = ref_bilinear(&px, w, h, MosaicLayout::IMX250MZR, true);
    check_products(&results[0][1], &want);
}

#[test]
fn mask_flags_saturated_and_dark() {
    let (w, h) = (8, 8);
    let mut px = vec![100u16; w * h];
    px[3 * w + 3] = 255;
    for v in px.iter_mut().take(2 * w) {
        *v = 1;
    }
    let data = encode(&px, PixelFormat::Mono8);
    let raw = RawView::new(&data, w as u32, h as u32, PixelFormat::Mono8, MosaicLayout::IMX250MZR).unwrap();
    let mut p = PolarPipeline::new(PolarConfig::all(w, h, 1)).unwrap();
    let m = p.process(&raw, Method::Bilinear).unwrap().mask.clone();
    // The 3x3 neighbourhood of (3,3) saw the saturated sample.
    for y in 2..=4 {
        for x in 2..=4 {
            assert_ne!(m[y * w + x] & stairsense::polar::MASK_SATURATED, 0, "({y},{x})");
        }
    }
    assert_eq!(m[6 * w + 6], 0);
    let sp = p.process(&raw, Method::Superpixel).unwrap().mask.clone();
    assert_ne!(sp[0] & stairsense::polar::MASK_DARK, 0);
    assert_ne!(sp[4 + 1] & stairsense::polar::MASK_SATURATED, 0);
}

#[test]
fn pipeline_errors_are_typed() {
    let data = vec![0u8; 16 * 8];
    let raw = RawView::new(&data, 16, 8, PixelFormat::Mono8, MosaicLayout::IMX250MZR).unwrap();
    let mut p = PolarPipeline::new(PolarConfig::all(8, 8, 1)).unwrap();
    assert!(matches!(p.process(&raw, Method::Bilinear), Err(PolarError::SizeMismatch { .. })));
    let mut cfg = PolarConfig::all(16, 8, 1);
    cfg.newton = false;
    cfg.keep_angles = false;
    let mut p = PolarPipeline::new(cfg).unwrap();
    assert!(matches!(p.process(&raw, Method::Newton), Err(PolarError::NotConfigured(_))));
    assert!(matches!(p.demosaic(&raw, Method::Bilinear), Err(PolarError::NotConfigured(_))));
    assert!(p.process(&raw, Method::Bilinear).is_ok());
    assert!(matches!(PolarPipeline::new(PolarConfig::all(7, 8, 1)), Err(PolarError::BadDimensions { .. })));
    assert!(matches!(PolarPipeline::new(PolarConfig::all(8, 8, 0)), Err(PolarError::NoThreads)));
}

/// A procedural polarized scene: shaded smooth background, a disk with
/// strong polarization and sharp edges, AoP varying across the frame.
fn procedural_truth(w: usize, h: usize, peak: f32) -> [Vec<f32>; 4] {
    let mut t: [Vec<f32>; 4] = std::array::from_fn(|_| vec![0.0; w * h]);
    for y in 0..h {
        for x in 0..w {
            let (fx, fy) = (x as f32, y as f32);
            let inside = (fx - w as f32 * 0.5).hypot(fy - h as f32 * 0.5) < w.min(h) as f32 * 0.3;
            let s0 = peak * (0.45 + 0.25 * (fx / 9.0).sin() * (fy / 13.0).cos() + if inside { 0.2 } else { 0.0 });
            let dop = if inside { 0.3 } else { 0.05 + 0.05 * (fx / 31.0).sin() };
            let aop = (fx * 0.01 + fy * 0.02) % std::f32::consts::PI;
            let (s1, s2) = (s0 * dop * (2.0 * aop).cos(), s0 * dop * (2.0 * aop).sin());
            let i = stairsense::polar::stokes::intensities([s0, s1, s2]);
            for a in 0..4 {
                t[a][y * w + x] = i[a];
            }
        }
    }
    t
}

#[test]
fn newton_beats_bilinear_on_procedural_scene() {
    let (w, h) = (160, 120);
    let truth = procedural_truth(w, h, 4000.0);
    let tr: [&[f32]; 4] = std::array::from_fn(|a| truth[a].as_slice());
    let raw = mosaic_from_truth(&tr, w, h, MosaicLayout::IMX250MZR, PixelFormat::Mono12).unwrap();
    let view = raw.view().unwrap();
    let q: Vec<_> = Method::ALL.iter().map(|&m| measure_demosaic(&tr, &view, m, 4).unwrap()).collect();
    for (m, q) in Method::ALL.iter().zip(&q) {
        println!(
            "{m:?}: PSNR {:.2} dB, DoP RMSE {:.4}, AoP MAE {:.2} deg, false DoP {:.4}",
            q.psnr_mean_db, q.dop_rmse, q.aop_mae_deg, q.false_dop_mean
        );
    }
    let (sp, bil, nt) = (&q[0], &q[1], &q[2]);
    assert!(bil.psnr_mean_db > sp.psnr_mean_db);
    assert!(nt.psnr_mean_db > bil.psnr_mean_db, "newton {} vs bilinear {}", nt.psnr_mean_db, bil.psnr_mean_db);
    assert!(nt.dop_rmse < bil.dop_rmse);
}

#[test]
fn newton_is_exact_on_flat_frames() {
    let (w, h) = (36, 10);
    let data = vec![77u8; w * h];
    let raw = RawView::new(&data, w as u32, h as u32, PixelFormat::Mono8, MosaicLayout::IMX250MZR).unwrap();
    let mut p = PolarPipeline::new(PolarConfig::all(w, h, 2)).unwrap();
    let a = p.demosaic(&raw, Method::Newton).unwrap();
    for pl in &a.planes {
        assert!(pl.iter().all(|&v| (v - 77.0).abs() < 1e-4));
    }
    let (pr, _) = p.last(Method::Newton).unwrap();
    assert!(pr.dop.iter().all(|&d| d < 1e-5));
}
