//! TOF depth error statistics against the documented `TofNoiseModel`.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

use stairsense_hw_mocks::synth::{tof_flags, Scene, SceneModel, SynthConfig, TofNoiseModel, TofRenderer, TofTruth};

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Distance from p to the infinite line through a with direction u (unit).
fn dist_line(p: [f64; 3], a: [f64; 3], u: [f64; 3]) -> f64 {
    let d = [p[0] - a[0], p[1] - a[1], p[2] - a[2]];
    let t = dot(d, u);
    let q = [d[0] - t * u[0], d[1] - t * u[1], d[2] - t * u[2]];
    dot(q, q).sqrt()
}

#[derive(Default, Clone, Copy)]
struct Acc {
    n: f64,
    sum: f64,
    sum2: f64,
    err_sum2: f64,
    sigma_sum2: f64,
}

#[test]
fn wall_depth_errors_match_noise_model() {
    let m = TofNoiseModel::DCAM550;
    // The model's closed form: σ = 1 mm + 1.5 mm · d² / (a cos θ) at normal incidence.
    let a = m.amplitude(0.5, 1.0, 2000.0);
    assert!((m.sigma_mm(a) - (1.0 + 1.5 * 4.0 / 0.5)).abs() < 1e-9);
    let mut bins = [Acc::default(); 5];
    let edges_m = [0.5, 1.5, 2.5, 3.5, 4.5, 5.0];
    let mut corner = (0.0f64, 0.0f64, 0usize);
    let mut checked_geometry = 0usize;
    for seed in [21u64, 22] {
        let cfg = SynthConfig { scene: Scene::Wall, seed, frames: 30, ..SynthConfig::default() };
        let model = SceneModel::build(&cfg).unwrap();
        let p = &model.scene_truth().params["scene"]["wall_plane_world"];
        let wn: Vec<f64> = p["normal"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        let wp: Vec<f64> = p["point"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        let (wn, wp) = ([wn[0], wn[1], wn[2]], [wp[0], wp[1], wp[2]]);
        // The wall-floor corner line: on the floor (z = 0), in the wall plane.
        let line_u = [-wn[1], wn[0], 0.0];
        let line_len = dot(line_u, line_u).sqrt();
        let line_u = [line_u[0] / line_len, line_u[1] / line_len, 0.0];
        let line_a = [wp[0], wp[1], 0.0];
        let tof = TofRenderer::new(&model);
        let cam = *tof.camera();
        let n = tof.pixels();
        let (mut depth, mut ir) = (vec![0u16; n], vec![0u16; n]);
        let mut truth = TofTruth::new(cam.width, cam.height);
        for j in [0u32, 7, 14] {
            let pose = tof.render(j, &mut depth, &mut ir, Some(&mut truth)).unwrap();
            assert_eq!(pose, model.world_from_tof(j));
            for row in 0..cam.height as usize {
                for col in 0..cam.width as usize {
                    let i = row * cam.width as usize + col;
                    let f = truth.flags[i];
                    let z = truth.depth_mm[i] as f64;
                    if f & tof_flags::HIT == 0 {
                        assert_eq!(depth[i], 0);
                        continue;
                    }
                    let ray = cam.ray(col as f64, row as f64);
                    let pw = pose.apply([ray[0] * z, ray[1] * z, z]);
                    let range = z * dot(ray, ray).sqrt();
                    // True depth is geometry: the point lies on the floor or the wall.
                    let on_floor = pw[2].abs() < 0.5;
                    let on_wall = dot([pw[0] - wp[0], pw[1] - wp[1], pw[2] - wp[2]], wn).abs() < 0.5;
                    assert!(on_floor || on_wall, "pixel ({col},{row}) true depth {z} is on no surface: {pw:?}");
                    checked_geometry += 1;
                    let amp = truth.amplitude[i] as f64;
                    if !m.valid(amp, range) {
                        assert_eq!(depth[i], 0, "weak/out-of-range return must read 0");
                        continue;
                    }
                    assert!(depth[i] > 0);
                    if f & (tof_flags::EDGE | tof_flags::FLYING) != 0 {
                        continue;
                    }
                    let err = depth[i] as f64 - z;
                    let dc = dist_line(pw, line_a, line_u);
                    if dc < 40.0 {
                        corner.0 += err;
                        corner.1 += m.multipath_mm(dc, std::f64::consts::FRAC_PI_2);
                        corner.2 += 1;
                    }
                    if dc < 300.0 {
                        continue; // multipath bias there is not noise
                    }
                    let sigma = (m.sigma_mm(amp).powi(2) + 1.0 / 12.0).sqrt();
                    let Some(b) = edges_m.windows(2).position(|w| z >= w[0] * 1000.0 && z < w[1] * 1000.0) else {
                        continue;
                    };
                    let acc = &mut bins[b];
                    let zs = err / sigma;
                    acc.n += 1.0;
                    acc.sum += zs;
                    acc.sum2 += zs * zs;
                    acc.err_sum2 += err * err;
                    acc.sigma_sum2 += sigma * sigma;
                }
            }
        }
    }
    assert!(checked_geometry > 500_000);
    let mut prev_sigma = 0.0;
    let mut populated = 0;
    for (b, acc) in bins.iter().enumerate() {
        if acc.n < 3000.0 {
            continue;
        }
        populated += 1;
        let mean = acc.sum / acc.n;
        let std = (acc.sum2 / acc.n - mean * mean).sqrt();
        let rms_err = (acc.err_sum2 / acc.n).sqrt();
        let rms_sigma = (acc.sigma_sum2 / acc.n).sqrt();
        println!(
            "{}–{} m: {} px, z-score mean {mean:.3} std {std:.3}; rms error {rms_err:.2} mm vs model {rms_sigma:.2} mm",
            edges_m[b],
            edges_m[b + 1],
            acc.n
        );
        assert!(mean.abs() < 0.05, "bin {b}: mean error {mean} σ");
        assert!((0.93..1.07).contains(&std), "bin {b}: error std {std} σ");
        assert!((rms_err / rms_sigma - 1.0).abs() < 0.1, "bin {b}: rms error {rms_err} vs model {rms_sigma}");
        assert!(rms_sigma > prev_sigma, "σ must grow with distance");
        prev_sigma = rms_sigma;
    }
    assert!(populated >= 3, "only {populated} distance bins populated");
    // Multipath: a positive bias near the concave corner, as large as the model says.
    assert!(corner.2 > 500, "too few corner pixels: {}", corner.2);
    let (measured, model_bias) = (corner.0 / corner.2 as f64, corner.1 / corner.2 as f64);
    println!("corner: {} px, mean bias {measured:.2} mm, model {model_bias:.2} mm", corner.2);
    assert!(
        model_bias > 2.0 && (measured - model_bias).abs() < 0.15 * model_bias + 0.5,
        "corner bias {measured} vs {model_bias}"
    );
}

#[test]
fn flying_pixels_sit_between_the_surfaces() {
    let cfg = SynthConfig { scene: Scene::Upstairs, seed: 5, noise: false, ..SynthConfig::default() };
    let model = SceneModel::build(&cfg).unwrap();
    let tof = TofRenderer::new(&model);
    let n = tof.pixels();
    let (mut depth, mut ir) = (vec![0u16; n], vec![0u16; n]);
    let mut truth = TofTruth::new(tof.camera().width, tof.camera().height);
    tof.render(3, &mut depth, &mut ir, Some(&mut truth)).unwrap();
    let w = tof.camera().width as usize;
    let (mut flying, mut edge, mut ok) = (0, 0, 0);
    for i in 0..n {
        let f = truth.flags[i];
        if f & tof_flags::EDGE != 0 {
            edge += 1;
        }
        if f & tof_flags::FLYING == 0 || f & tof_flags::DROPPED != 0 {
            continue;
        }
        flying += 1;
        let z = truth.depth_mm[i] as f64;
        let meas = depth[i] as f64 - truth.multipath_mm[i] as f64;
        let neigh = [i.wrapping_sub(1), i + 1, i.wrapping_sub(w), i + w];
        let between = neigh.iter().filter(|&&j| j < n).any(|&j| {
            let zn = truth.depth_mm[j] as f64;
            zn > 0.0 && meas >= z.min(zn) - 1.0 && meas <= z.max(zn) + 1.0 && (zn - z).abs() > 40.0
        });
        if between && (meas - z).abs() > 1.0 {
            ok += 1;
        }
    }
    assert!(flying > 100, "no flying pixels at the step edges ({flying}, {edge} edge pixels)");
    assert!(ok as f64 > 0.95 * flying as f64, "{ok} of {flying} flying pixels lie between their surfaces");
    assert!((flying as f64) < 0.7 * edge as f64 && (flying as f64) > 0.3 * edge as f64);
}
