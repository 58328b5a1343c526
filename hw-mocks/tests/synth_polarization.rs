//! The polarization renderer against a straightforward superpixel Stokes decode.
//!
//! Decode of one 2×2 cell (angles from the layout): s0 = ½ΣI, s1 = I0 − I90,
//! s2 = I45 − I135, DoP = √(s1² + s2²)/s0, AoP = ½·atan2(s2, s1) mod π.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use stairsense_drivers::layout::Angle;
use stairsense_drivers::{MosaicLayout, PixelFormat};
use stairsense_hw_mocks::synth::{PolEye, PolRenderer, PolTruth, Scene, SceneModel, SensorModel, SynthConfig};

const PI: f64 = std::f64::consts::PI;

struct Decode {
    s0: f64,
    s1: f64,
    s2: f64,
}

impl Decode {
    fn from(i: [f64; 4]) -> Decode {
        Decode { s0: 0.5 * (i[0] + i[1] + i[2] + i[3]), s1: i[0] - i[2], s2: i[1] - i[3] }
    }
    fn pol(&self) -> f64 {
        self.s1.hypot(self.s2)
    }
    fn dop(&self) -> f64 {
        self.pol() / self.s0
    }
    fn aop(&self) -> f64 {
        (0.5 * self.s2.atan2(self.s1)).rem_euclid(PI)
    }
}

/// Angular distance modulo π.
fn aop_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(PI);
    d.min(PI - d)
}

fn unpack(format: PixelFormat, raw: &[u8], i: usize) -> f64 {
    match format {
        PixelFormat::Mono8 => raw[i] as f64,
        _ => u16::from_le_bytes([raw[2 * i], raw[2 * i + 1]]) as f64,
    }
}

struct Frame {
    model: SceneModel,
    raw: Vec<u8>,
    truth: PolTruth,
    format: PixelFormat,
    layout: MosaicLayout,
    w: usize,
    h: usize,
}

fn render(scene: Scene, seed: u64, format: PixelFormat, noise: bool, layout: MosaicLayout, frame: u32) -> Frame {
    let cfg = SynthConfig { scene, seed, pixel_format: format, noise, layout, frames: 4, ..SynthConfig::default() };
    let model = SceneModel::build(&cfg).unwrap();
    let pol = PolRenderer::new(&model, PolEye::Left).unwrap();
    let mut raw = vec![0u8; pol.raw_len()];
    let mut truth = PolTruth::new(pol.width(), pol.height());
    pol.render(frame, &mut raw, Some(&mut truth), None).unwrap();
    let (w, h) = (pol.width() as usize, pol.height() as usize);
    Frame { model, raw, truth, format, layout, w, h }
}

impl Frame {
    /// (raw values by angle, truth intensities of each pixel's own angle, pixel index of angle) for cell (ci, cj).
    fn cell(&self, ci: usize, cj: usize) -> ([f64; 4], [f64; 4], [usize; 4]) {
        let mut q = [0.0; 4];
        let mut t = [0.0; 4];
        let mut at = [0; 4];
        for dr in 0..2 {
            for dc in 0..2 {
                let (r, c) = (2 * ci + dr, 2 * cj + dc);
                let a = self.layout.angle_at(r, c).index();
                let i = r * self.w + c;
                q[a] = unpack(self.format, &self.raw, i);
                t[a] = self.truth.intensity[a][i] as f64;
                at[a] = i;
            }
        }
        (q, t, at)
    }
}

/// Noise off: the decode equals the truth up to quantisation.
///
/// Bound: every raw value is round(I) of its own pixel's truth I, so it differs
/// from the truth of a reference pixel p* (the cell's I0 pixel) by at most
/// ε = 0.5 DN + δ, δ the largest difference between the truth at the four
/// pixels and at p* (0 for a perfectly uniform cell; we keep cells with δ ≤ 0.25).
/// Then |Δs1|, |Δs2|, |Δs0| ≤ 2ε, |Δ√(s1²+s2²)| ≤ 2√2·ε, so
/// |ΔDoP| ≤ (2√2 + 2·DoP)·ε / (s0 − 2ε) and |ΔAoP| ≤ ½·asin(2√2·ε / |s|).
fn check_noise_free(scene: Scene, seed: u64, format: PixelFormat, layout: MosaicLayout) -> (usize, usize) {
    let f = render(scene, seed, format, false, layout, 1);
    let sensor = SensorModel::IMX250MZR;
    let c = sensor.contrast();
    let (mut dop_cells, mut aop_cells) = (0, 0);
    let mut worst = (0.0f64, 0.0f64);
    for ci in 0..f.h / 2 {
        for cj in 0..f.w / 2 {
            let (q, t, at) = f.cell(ci, cj);
            let p = at[Angle::A0.index()];
            let ref_i: [f64; 4] = std::array::from_fn(|a| f.truth.intensity[a][p] as f64);
            let delta = (0..4).map(|a| (t[a] - ref_i[a]).abs()).fold(0.0, f64::max);
            let max_dn = sensor.max_dn(format) as f64;
            if delta > 0.25 || ref_i.iter().any(|&v| v > max_dn - 1.0) {
                continue;
            }
            // The truth planes agree with each other at p*.
            let ideal = Decode::from(ref_i);
            let dop_obs = f.truth.dop[p] as f64 * c;
            assert!(
                (ideal.dop() - dop_obs).abs() < 2e-5 + 1e-4 * dop_obs,
                "truth planes disagree: {} vs {dop_obs}",
                ideal.dop()
            );
            assert!((ideal.s0 - f.truth.s0[p] as f64).abs() < 1e-3 * ideal.s0.max(1.0));
            let dec = Decode::from(q);
            let eps = 0.5 + delta;
            let dop_bound = ((8f64.sqrt() + 2.0 * dop_obs) * eps / (ideal.s0 - 2.0 * eps)) * 1.0001 + 1e-7;
            let dop_err = (dec.dop() - dop_obs).abs();
            assert!(
                dop_err <= dop_bound,
                "{scene} {format} cell ({ci},{cj}): DoP {} vs truth {dop_obs}, bound {dop_bound}",
                dec.dop()
            );
            worst.0 = worst.0.max(dop_err / dop_bound);
            dop_cells += 1;
            let pol = ideal.pol();
            if pol > 8.0 * 8f64.sqrt() * eps {
                let aop_bound = 0.5 * (8f64.sqrt() * eps / pol).asin() * 1.0001 + 1e-6;
                let err = aop_diff(dec.aop(), f.truth.aop[p] as f64);
                assert!(
                    err <= aop_bound,
                    "{scene} {format} cell ({ci},{cj}): AoP {} vs truth {}, bound {aop_bound}",
                    dec.aop(),
                    f.truth.aop[p]
                );
                worst.1 = worst.1.max(err / aop_bound);
                aop_cells += 1;
            }
        }
    }
    println!(
        "{scene} {format}: {dop_cells} uniform cells, {aop_cells} with AoP; worst error/bound DoP {:.2}, AoP {:.2}",
        worst.0, worst.1
    );
    (dop_cells, aop_cells)
}

#[test]
fn noise_free_decode_matches_truth_within_quantisation() {
    // Low-texture risers and walls give uniform cells; the wall scene has the
    // floor too, the upstairs scene grazing side walls.
    let (d, a) = check_noise_free(Scene::Wall, 11, PixelFormat::Mono12, MosaicLayout::IMX250MZR);
    assert!(d > 100_000 && a > 10_000, "too few uniform cells: {d} / {a}");
    let (d, a) = check_noise_free(Scene::Upstairs, 4, PixelFormat::Mono8, MosaicLayout::IMX250MZR_ROT180);
    assert!(d > 100_000 && a > 1_000, "too few uniform cells: {d} / {a}");
}

/// The DoP of the diffuse model at known geometry: V-plate faces at zenith 90° − V/2.
#[test]
fn vplate_dop_follows_fresnel() {
    for seed in [0u64, 1, 2] {
        let f = render(Scene::Vplate, seed, PixelFormat::Mono12, false, MosaicLayout::IMX250MZR, 0);
        let v_deg = f.model.scene_truth().params["scene"]["v_angle_deg"].as_f64().unwrap();
        // The image centre column left and right of the apex, near the horizon row.
        let cam = f.model.pol_camera(false).unwrap();
        let row = cam.cy.round() as usize;
        for col in [cam.cx as usize - 300, cam.cx as usize + 300] {
            let i = row * f.w + col;
            // Zenith from the true view ray and the plate normal (horizontal, at V/2 from the axis).
            let ray = cam.ray(col as f64, row as f64);
            let len = (ray[0] * ray[0] + ray[1] * ray[1] + 1.0).sqrt();
            let beta = (v_deg / 2.0).to_radians();
            let side = if col as f64 > cam.cx { -1.0 } else { 1.0 };
            // Camera frame: x right = world −y, z forward = world x; inner normal (−sinβ, −side·cosβ) in world (x, y).
            let n_cam = [side * beta.cos(), 0.0, -beta.sin()];
            let cos_z = -(n_cam[0] * ray[0] + n_cam[2] * ray[2]) / len;
            let want = stairsense_hw_mocks::synth::polar::diffuse_dop_cos(1.5, cos_z);
            let got = f.truth.dop[i] as f64;
            assert!((got - want).abs() < 1e-4, "V {v_deg}: DoP {got} at col {col}, Fresnel {want}");
        }
    }
}

/// Noise on: the DoP/AoP errors follow the sensor noise model.
///
/// Per pixel, σ_I² = (μ_e + r²)/K² + 1/12 DN² (shot + read + quantisation).
/// Linearising the decode around the noise-free values (unit vector (c, s) of
/// (s1, s2), ρ the observed DoP):
/// var(DoP) = [c²(σ0² + σ90²) + s²(σ45² + σ135²) + ρ²·¼Σσ² − ρ·(c(σ0² − σ90²) + s(σ45² − σ135²))] / s0²,
/// var(AoP) = ¼·[s²(σ0² + σ90²) + c²(σ45² + σ135²)] / |s|².
/// For an unpolarized-looking pixel this is FIELD-NOTES' σ_DoP ≈ σ_I/(√2·I_un)
/// with I_un = s0/2. Cells with |s| > 8σ only, where the linearisation holds.
#[test]
fn noise_statistics_match_the_model() {
    let sensor = SensorModel::IMX250MZR;
    let format = PixelFormat::Mono12;
    let k = sensor.e_per_dn(format);
    // A 30° V-plate (seed 0): plate faces at zenith 75°, DoP ≈ 0.2 over most of the image.
    let noisy = render(Scene::Vplate, 0, format, true, MosaicLayout::IMX250MZR, 2);
    let clean = render(Scene::Vplate, 0, format, false, MosaicLayout::IMX250MZR, 2);
    assert_eq!(noisy.truth.dop, clean.truth.dop, "truth must not depend on noise");
    let var_i = |mean_dn: f64| {
        let s = sensor.sigma_dn(mean_dn, format);
        s * s + 1.0 / 12.0
    };
    assert!((sensor.sigma_dn(1000.0, format) - ((1000.0 * k + 6.25f64).sqrt() / k)).abs() < 1e-9);
    let (mut zd, mut za) = (Vec::new(), Vec::new());
    // Simple-formula check, binned by I_un: (sum err², sum predicted², n).
    let mut bins = [(0.0f64, 0.0f64, 0usize); 8];
    for ci in 0..noisy.h / 2 {
        for cj in 0..noisy.w / 2 {
            let (q, t, _) = noisy.cell(ci, cj);
            let max_dn = sensor.max_dn(format) as f64;
            if t.iter().any(|&v| v > max_dn - 200.0 || v < 50.0) {
                continue;
            }
            let ideal = Decode::from(t);
            let var: [f64; 4] = std::array::from_fn(|a| var_i(t[a]));
            let pol = ideal.pol();
            let sig_pol = ((var[0] + var[2]).max(var[1] + var[3])).sqrt();
            if pol < 8.0 * sig_pol {
                continue;
            }
            let (c, s) = (ideal.s1 / pol, ideal.s2 / pol);
            let rho = ideal.dop();
            let vd =
                (c * c * (var[0] + var[2]) + s * s * (var[1] + var[3]) + rho * rho * 0.25 * var.iter().sum::<f64>()
                    - rho * (c * (var[0] - var[2]) + s * (var[1] - var[3])))
                    / (ideal.s0 * ideal.s0);
            let va = 0.25 * (s * s * (var[0] + var[2]) + c * c * (var[1] + var[3])) / (pol * pol);
            let dec = Decode::from(q);
            let ed = dec.dop() - rho;
            let mut ea = dec.aop() - ideal.aop();
            if ea > PI / 2.0 {
                ea -= PI;
            } else if ea < -PI / 2.0 {
                ea += PI;
            }
            zd.push(ed / vd.sqrt());
            za.push(ea / va.sqrt());
            let i_un = ideal.s0 / 2.0;
            let simple = var_i(i_un).sqrt() / (2f64.sqrt() * i_un);
            let b = ((i_un / 4096.0) * 16.0) as usize;
            if b < bins.len() {
                bins[b].0 += ed * ed;
                bins[b].1 += simple * simple;
                bins[b].2 += 1;
            }
        }
    }
    let stats = |z: &[f64]| {
        let n = z.len() as f64;
        let m = z.iter().sum::<f64>() / n;
        let v = z.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0);
        (m, v.sqrt())
    };
    assert!(zd.len() > 200_000, "only {} cells qualified", zd.len());
    let (md, sd) = stats(&zd);
    let (ma, sa) = stats(&za);
    println!("{} cells: DoP z mean {md:.3} std {sd:.3}; AoP z mean {ma:.3} std {sa:.3}", zd.len());
    assert!(md.abs() < 0.1 && (0.9..1.1).contains(&sd), "DoP error z-scores: mean {md}, std {sd}");
    assert!(ma.abs() < 0.1 && (0.9..1.1).contains(&sa), "AoP error z-scores: mean {ma}, std {sa}");
    let mut checked = 0;
    for (b, (se, sp, n)) in bins.iter().enumerate() {
        if *n < 5_000 {
            continue;
        }
        let ratio = (se / *n as f64).sqrt() / (sp / *n as f64).sqrt();
        println!("I_un bin {b}: {n} cells, measured σ_DoP / (σ_I/(√2·I_un)) = {ratio:.3}");
        assert!((0.8..1.2).contains(&ratio), "bin {b}: σ_DoP ratio {ratio}");
        checked += 1;
    }
    assert!(checked >= 2, "too few intensity bins populated");
    // And the noisy frame really is noisy: not a copy of the noise-free one.
    let differ = noisy.raw.chunks(2).zip(clean.raw.chunks(2)).filter(|(a, b)| a != b).count();
    assert!(differ > noisy.w * noisy.h / 2);
}
