//! Renders synthetic stereo pairs (hw-mocks synth: both polarization cameras
//! with shot/read noise, dense truth in the left camera), runs the Rust
//! matcher on a 600×500 ROI (timed, in a 2-thread pool), and writes the
//! rectified pair, both disparities, the truth and a JSON summary for
//! `scripts/stereo_compare.py` (which runs OpenCV's StereoSGBM on the same
//! rectified pair).
//!
//! `cargo run --release -p stairsense-recon --example stereo_pairs -- <scene> <seed> <out_dir> [reps]`

use std::io::Write;
use std::path::Path;
use std::time::Instant;

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, Vector3};
use stairsense_drivers::dump::truth::DenseTruth;
use stairsense_drivers::CameraModel;
use stairsense_hw_mocks::synth::{PolEye, PolRenderer, Scene, SceneModel, SynthConfig};
use stairsense_recon::stereo::{Pinhole, Rectification, Roi, StereoDepth, StereoMatcher, StereoParams};

type Res<T> = Result<T, Box<dyn std::error::Error + Send + Sync>>;

fn pinhole(c: &CameraModel) -> Pinhole {
    Pinhole { width: c.width, height: c.height, fx: c.fx, fy: c.fy, cx: c.cx, cy: c.cy, distortion: c.distortion }
}

fn write_npy<T: Copy>(
    path: &Path,
    descr: &str,
    h: usize,
    w: usize,
    data: &[T],
    bytes: impl Fn(T) -> Vec<u8>,
) -> Res<()> {
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': ({h}, {w}), }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + data.len() * 4);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for &v in data {
        out.extend(bytes(v));
    }
    std::fs::File::create(path)?.write_all(&out)?;
    Ok(())
}

fn f32s(path: &Path, h: usize, w: usize, data: &[f32]) -> Res<()> {
    write_npy(path, "<f4", h, w, data, |v| v.to_le_bytes().to_vec())
}

/// S0 of each 2×2 superpixel of a Mono8 mosaic (the angle-image grid).
fn intensity(raw: &[u8], w: usize, h: usize) -> Vec<f32> {
    let (sw, sh) = (w / 2, h / 2);
    let mut out = vec![0.0; sw * sh];
    for y in 0..sh {
        for x in 0..sw {
            let (a, b) = ((2 * y) * w + 2 * x, (2 * y + 1) * w + 2 * x);
            out[y * sw + x] = 0.5 * (raw[a] as f32 + raw[a + 1] as f32 + raw[b] as f32 + raw[b + 1] as f32);
        }
    }
    out
}

/// This process's user + system CPU time, ms (/proc/self/stat, clock ticks of 10 ms).
fn cpu_ms() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<f64> = after.split_whitespace().map(|x| x.parse().unwrap_or(0.0)).collect();
    if f.len() > 13 {
        (f[11] + f[12]) * 10.0
    } else {
        f64::NAN
    }
}

fn main() -> Res<()> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 4 {
        return Err("usage: stereo_pairs <scene> <seed> <out_dir> [reps]".into());
    }
    let scene: Scene = args[1].parse()?;
    let seed: u64 = args[2].parse()?;
    let out = Path::new(&args[3]);
    let reps: usize = args.get(4).map(|s| s.parse()).transpose()?.unwrap_or(30);
    std::fs::create_dir_all(out)?;
    let cfg = SynthConfig { scene, frames: 1, seed, right: true, dense_every: 1, ..SynthConfig::default() };
    let model = SceneModel::build(&cfg)?;
    let (left_r, right_r) = (PolRenderer::new(&model, PolEye::Left)?, PolRenderer::new(&model, PolEye::Right)?);
    let (mw, mh) = (left_r.width() as usize, left_r.height() as usize);
    let mut raw_l = vec![0u8; left_r.raw_len()];
    let mut raw_r = vec![0u8; right_r.raw_len()];
    let mut dense = DenseTruth { frame: 0, width: 0, height: 0, depth_mm: Vec::new(), normals: Vec::new() };
    let stats = left_r.render(0, &mut raw_l, None, Some(&mut dense))?;
    right_r.render(0, &mut raw_r, None, None)?;
    let (il, ir) = (intensity(&raw_l, mw, mh), intensity(&raw_r, mw, mh));

    let rig = model.rig();
    let rl = rig.right_from_left.ok_or("no right camera")?;
    let rot = Rotation3::from_matrix_unchecked(Matrix3::from_fn(|i, j| rl.rotation[i][j]));
    let t = rl.translation_mm;
    let iso = Isometry3::from_parts(Translation3::new(t[0], t[1], t[2]), rot.into());
    let left_cam = pinhole(&rig.pol_left);
    let right_cam = pinhole(&rig.pol_right.ok_or("no right camera")?);
    let downscale: u32 = std::env::var("STEREO_DOWNSCALE").ok().and_then(|v| v.parse().ok()).unwrap_or(2);
    let rect = Rectification::new(&left_cam, &right_cam, &iso, downscale)?;
    // The depth band a TOF prior would give for the scene.
    let (near_mm, far_mm) = match scene {
        Scene::Vplate => (300.0, 1500.0),
        _ => (800.0, 6000.0),
    };

    // ROI: 600×500 around the stair / target (angle-image pixels).
    let (aw, ah) = (left_cam.width, left_cam.height);
    let (rw, rh) = (600u32, 500u32);
    let (cx, cy) = match stats.stair_bbox_px {
        Some([x0, y0, x1, y1]) => ((x0 + x1) / 4.0, (y0 + y1) / 4.0),
        None => (aw as f64 / 2.0, ah as f64 / 2.0),
    };
    let rx = (cx - rw as f64 / 2.0).clamp(0.0, (aw - rw) as f64) as u32;
    let ry = (cy - rh as f64 / 2.0).clamp(0.0, (ah - rh) as f64) as u32;
    let roi = Roi { x: rx, y: ry, width: rw, height: rh };
    // STEREO_TOF=<margin>: the range a TOF prior would give for this ROI
    // instead (the truth's 2nd..98th depth percentiles in the ROI, ± margin).
    let tof_margin: Option<f64> = std::env::var("STEREO_TOF").ok().map(|v| v.parse()).transpose()?;
    let (range, tof_band_mm) = match tof_margin {
        Some(margin) => {
            let mut zs: Vec<f32> = (roi.y..roi.y + roi.height)
                .flat_map(|v| (roi.x..roi.x + roi.width).map(move |u| (u, v)))
                .map(|(u, v)| dense.depth_mm[(2 * v as usize) * mw + 2 * u as usize])
                .filter(|&z| z > 0.0)
                .collect();
            zs.sort_by(|a, b| a.total_cmp(b));
            let q = |f: f64| zs.get(((zs.len() as f64 - 1.0) * f) as usize).copied().unwrap_or(1000.0) as f64;
            let (lo, hi) = (q(0.02), q(0.98));
            (rect.tof_disparity_range(lo, hi, margin)?, Some((lo, hi)))
        }
        None => (rect.disparity_range(near_mm, far_mm)?, None),
    };

    // Overrides for experiments (the comparison runs the defaults).
    let mut params = StereoParams::default();
    if std::env::var("STEREO_PATHS").as_deref() == Ok("4") {
        params.paths = stairsense_recon::stereo::SgmPaths::Four;
    }
    if let Ok(v) = std::env::var("STEREO_UNIQ") {
        params.uniqueness_percent = v.parse()?;
    }
    if let Ok(v) = std::env::var("STEREO_NORMALS") {
        params.normals_radius_px = v.parse()?;
    }
    if let Ok(v) = std::env::var("STEREO_SUBPIX_R") {
        params.subpixel_radius_px = v.parse()?;
    }
    if let Ok(v) = std::env::var("STEREO_LR") {
        params.lr_max_diff_px = v.parse()?;
    }
    if let Ok(v) = std::env::var("STEREO_MINREG") {
        params.min_region_px = v.parse()?;
    }
    if let Ok(v) = std::env::var("STEREO_PRE") {
        params.prefilter_radius_px = v.parse()?;
    }
    if let Ok(v) = std::env::var("STEREO_P2") {
        params.p2 = v.parse()?;
    }
    let mut m = StereoMatcher::new(rect, params, rw, rh, range.count() as u32)?;
    let mut depth = StereoDepth::new(rw, rh);
    let threads: usize = std::env::var("STEREO_THREADS").ok().and_then(|v| v.parse().ok()).unwrap_or(2);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
    let (st, times, cpu_ms_per_frame, stages) = pool.install(|| -> Res<_> {
        let mut st = m.compute_into(&il, &ir, roi, range, &mut depth)?;
        let mut times = Vec::with_capacity(reps);
        let mut stages = Vec::with_capacity(reps);
        let cpu0 = cpu_ms();
        for _ in 0..reps {
            let t0 = Instant::now();
            st = m.compute_into(&il, &ir, roi, range, &mut depth)?;
            times.push(t0.elapsed().as_secs_f64() * 1e3);
            stages.push(st.stage_us);
        }
        let cpu = (cpu_ms() - cpu0) / reps as f64;
        Ok((st, times, cpu, stages))
    })?;
    // Per-stage medians over the reps (the shared VM is noisy: one rep is not a measurement).
    let stage_us_median: Vec<u32> = (0..6)
        .map(|k| {
            let mut v: Vec<u32> = stages.iter().map(|s| s[k]).collect();
            v.sort_unstable();
            v[v.len() / 2]
        })
        .collect();
    let stage_us_min: Vec<u32> = (0..6).map(|k| stages.iter().map(|s| s[k]).min().unwrap_or(0)).collect();
    let mut sorted = times.clone();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let median_ms = sorted[sorted.len() / 2];
    let min_ms = sorted[0];

    let rect = m.rectification();
    let c = rect.rectified();
    let (cw, ch) = (c.width as usize, c.height as usize);
    let (mut rl_img, mut rr_img, mut valid) = (vec![0.0; cw * ch], vec![0.0; cw * ch], vec![0u8; cw * ch]);
    rect.remap_full_left(&il, &mut rl_img, &mut valid)?;
    rect.remap_full_right(&ir, &mut rr_img, &mut valid)?;
    f32s(&out.join("rect_left.npy"), ch, cw, &rl_img)?;
    f32s(&out.join("rect_right.npy"), ch, cw, &rr_img)?;
    let rd = m.rect_disparity().ok_or("no disparity")?;
    let mut disp_full = vec![f32::NAN; cw * ch];
    for j in 0..rd.height {
        for i in 0..rd.width {
            let (x, y) = (rd.x0 as usize + i, rd.y0 as usize + j);
            disp_full[y * cw + x] = rd.data[j * rd.width + i];
        }
    }
    f32s(&out.join("rust_disp.npy"), ch, cw, &disp_full)?;

    // Truth on the matching grid: the dense truth's nearest mosaic pixel.
    let s = rect.downscale() as f64;
    let half = 0.5 * (s - 1.0);
    let r_rect = rect.rect_from_left();
    let fb = c.f_px * rect.baseline_mm();
    let mut true_disp = vec![f32::NAN; cw * ch];
    let mut roi_mask = vec![0.0f32; cw * ch];
    for y in 0..ch {
        for x in 0..cw {
            let Some([u, v]) = rect.left_from_rect_px(x as f64 * s + half, y as f64 * s + half) else { continue };
            if u >= roi.x as f64
                && v >= roi.y as f64
                && u < (roi.x + roi.width) as f64 - 1.0
                && v < (roi.y + roi.height) as f64 - 1.0
            {
                roi_mask[y * cw + x] = 1.0;
            }
            let (mu, mv) = ((2.0 * u + 0.5).round(), (2.0 * v + 0.5).round());
            if mu < 0.0 || mv < 0.0 || mu >= mw as f64 || mv >= mh as f64 {
                continue;
            }
            let z = dense.depth_mm[mv as usize * mw + mu as usize] as f64;
            if z <= 0.0 {
                continue;
            }
            let p: Vector3<f64> = left_cam.ray(u, v) * z;
            true_disp[y * cw + x] = (fb / (r_rect * p).z) as f32;
        }
    }
    f32s(&out.join("true_disp.npy"), ch, cw, &true_disp)?;
    f32s(&out.join("roi_mask.npy"), ch, cw, &roi_mask)?;

    // Depth in the left original grid, and the truth there (2×2 mosaic mean, NaN across edges).
    let mut true_depth = vec![f32::NAN; roi.len()];
    for j in 0..rh as usize {
        for i in 0..rw as usize {
            let (u, v) = (roi.x as usize + i, roi.y as usize + j);
            let q = [
                (2 * v) * mw + 2 * u,
                (2 * v) * mw + 2 * u + 1,
                (2 * v + 1) * mw + 2 * u,
                (2 * v + 1) * mw + 2 * u + 1,
            ];
            let zs = q.map(|k| dense.depth_mm[k]);
            let (lo, hi) = zs.iter().fold((f32::INFINITY, 0.0f32), |a, &z| (a.0.min(z), a.1.max(z)));
            if lo > 0.0 && hi - lo < 0.01 * lo {
                true_depth[j * rw as usize + i] = zs.iter().sum::<f32>() / 4.0;
            }
        }
    }
    let rust_depth: Vec<f32> =
        depth.depth_mm().iter().zip(depth.valid()).map(|(&z, &v)| if v != 0 { z } else { f32::NAN }).collect();
    f32s(&out.join("rust_depth_left.npy"), rh as usize, rw as usize, &rust_depth)?;
    f32s(&out.join("true_depth_left.npy"), rh as usize, rw as usize, &true_depth)?;

    let meta = serde_json::json!({
        "scene": args[1], "seed": seed, "roi": [roi.x, roi.y, roi.width, roi.height],
        "near_mm": near_mm, "far_mm": far_mm, "tof_margin": tof_margin, "tof_band_mm": tof_band_mm, "min_disp": range.min_px, "max_disp": range.max_px,
        "f_px": c.f_px, "baseline_mm": rect.baseline_mm(), "downscale": rect.downscale(),
        "window": [rd.x0, rd.y0, rd.width, rd.height],
        "rust_ms_median": median_ms, "rust_cpu_ms_per_frame": cpu_ms_per_frame, "rust_ms_min": min_ms, "reps": reps, "threads": threads,
        "coverage_left_grid": st.coverage, "stage_us_last": st.stage_us, "stage_us_median": stage_us_median, "stage_us_min": stage_us_min,
        "params": format!("{params:?}"),
    });
    std::fs::write(out.join("meta.json"), serde_json::to_string_pretty(&meta)?)?;
    println!("{}", serde_json::to_string(&meta)?);
    Ok(())
}
