//! Matching accuracy on analytic scenes: textured planes, a V-plate, an
//! occluding board; ROI restriction; sub-pixel bounds.

mod stereo_common;

use nalgebra::Isometry3;
use stairsense_recon::stereo::{Pinhole, Rectification, Roi, StereoDepth, StereoMatcher, StereoParams, StereoStats};
use stereo_common::*;

type Rig = (Pinhole, Pinhole, Isometry3<f64>);

struct Run {
    stats: StereoStats,
    depth: StereoDepth,
    /// |d − d_true| on the matching grid, valid pixels inside the ROI's window.
    disp_err: Vec<f64>,
    /// Signed relative depth error at valid ROI pixels.
    depth_rel: Vec<f64>,
    matcher: StereoMatcher,
}

fn run(scene: &Scene, rig: &Rig, roi: Roi, near_far: (f64, f64), params: StereoParams, downscale: u32) -> Run {
    let (l, r) = render_pair(scene, rig, 0.01);
    run_on(scene, rig, &l, &r, roi, near_far, params, downscale)
}

#[allow(clippy::too_many_arguments)]
fn run_on(
    scene: &Scene,
    rig: &Rig,
    l: &[f32],
    r: &[f32],
    roi: Roi,
    near_far: (f64, f64),
    params: StereoParams,
    downscale: u32,
) -> Run {
    let rect = Rectification::new(&rig.0, &rig.1, &rig.2, downscale).unwrap();
    let range = rect.disparity_range(near_far.0, near_far.1).unwrap();
    let mut m = StereoMatcher::new(rect, params, roi.width, roi.height, range.count() as u32).unwrap();
    let mut depth = StereoDepth::new(roi.width, roi.height);
    let stats = m.compute_into(l, r, roi, range, &mut depth).unwrap();
    let rect = m.rectification();
    let rd = m.rect_disparity().unwrap();
    let mut disp_err = Vec::new();
    // Only the window part that lies inside the ROI's rectified image.
    let s = downscale as f64;
    let half = 0.5 * (s - 1.0);
    for j in 0..rd.height {
        for i in 0..rd.width {
            let d = rd.data[j * rd.width + i];
            if d.is_nan() {
                continue;
            }
            let (x, y) = ((rd.x0 + i as i32) as f64, (rd.y0 + j as i32) as f64);
            let Some(p) = rect.left_from_rect_px(x * s + half, y * s + half) else { continue };
            let inside = p[0] >= roi.x as f64
                && p[1] >= roi.y as f64
                && p[0] < (roi.x + roi.width) as f64
                && p[1] < (roi.y + roi.height) as f64;
            if let (true, Some(t)) = (inside, scene.rect_disparity(rect, x, y)) {
                disp_err.push(d as f64 - t);
            }
        }
    }
    let mut depth_rel = Vec::new();
    for j in 0..roi.height as usize {
        for i in 0..roi.width as usize {
            let k = j * roi.width as usize + i;
            if depth.valid()[k] == 0 {
                continue;
            }
            let t = scene.depth_left(&rig.0, (roi.x as usize + i) as f64, (roi.y as usize + j) as f64).unwrap();
            depth_rel.push(depth.depth_mm()[k] as f64 / t - 1.0);
        }
    }
    Run { stats, depth, disp_err, depth_rel, matcher: m }
}

fn summary(name: &str, r: &Run) -> (f64, f64, f64) {
    let mut a: Vec<f64> = r.disp_err.iter().map(|e| e.abs()).collect();
    let bad = a.iter().filter(|&&e| e > 0.5).count() as f64 / a.len().max(1) as f64;
    let med = quantile(&mut a, 0.5);
    let p95 = quantile(&mut a, 0.95);
    let mut rel: Vec<f64> = r.depth_rel.iter().map(|e| e.abs()).collect();
    let rel_med = quantile(&mut rel, 0.5);
    println!(
        "{name}: coverage {:.3} (window {:.3}, before filter {:.3}), |dd| median {med:.3} p95 {p95:.3} (matching px), bad>0.5 {bad:.4}, |dz/z| median {rel_med:.5}",
        r.stats.coverage, r.stats.window_valid, r.stats.window_valid_before_filter
    );
    (med, p95, bad)
}

const ROI: Roi = Roi { x: 350, y: 300, width: 500, height: 400 };

#[test]
fn fronto_parallel_plane_is_sub_pixel() {
    let r = run(&Scene::fronto(800.0), &skewed_rig(), ROI, (500.0, 2000.0), StereoParams::default(), 2);
    let (med, p95, bad) = summary("fronto 800", &r);
    assert!(r.stats.coverage > 0.95, "coverage {}", r.stats.coverage);
    assert!(med < 0.07 && p95 < 0.25 && bad < 0.005, "median {med} p95 {p95} bad {bad}");
    let mean: f64 = r.disp_err.iter().sum::<f64>() / r.disp_err.len() as f64;
    assert!(mean.abs() < 0.05, "bias {mean}");
}

#[test]
fn tilted_plane_is_sub_pixel() {
    let r = run(&Scene::tilted(), &skewed_rig(), ROI, (400.0, 2000.0), StereoParams::default(), 2);
    let (med, p95, bad) = summary("tilted", &r);
    assert!(r.stats.coverage > 0.95, "coverage {}", r.stats.coverage);
    assert!(med < 0.08 && p95 < 0.3 && bad < 0.005, "median {med} p95 {p95} bad {bad}");
}

#[test]
fn full_resolution_matching_is_sub_pixel_too() {
    let roi = Roi { x: 450, y: 400, width: 300, height: 200 };
    let r = run(&Scene::fronto(1000.0), &skewed_rig(), roi, (800.0, 1400.0), StereoParams::default(), 1);
    let (med, p95, bad) = summary("fronto 1000 full res", &r);
    assert!(r.stats.coverage > 0.95, "coverage {}", r.stats.coverage);
    // Full-resolution pixels: no box prefilter averages the noise down here.
    assert!(med < 0.15 && p95 < 0.5 && bad < 0.05, "median {med} p95 {p95} bad {bad}");
}

#[test]
fn vplate_depth_and_normals() {
    let rig = skewed_rig();
    let r = run(&Scene::vplate(), &rig, ROI, (400.0, 1500.0), StereoParams::default(), 2);
    let (med, p95, bad) = summary("vplate", &r);
    assert!(r.stats.coverage > 0.9, "coverage {}", r.stats.coverage);
    assert!(med < 0.09 && p95 < 0.3 && bad < 0.005, "median {med} p95 {p95} bad {bad}");
    // Normals away from the apex: the faces' normals are (∓1, 0, −1)/√2 facing the camera.
    let normals = r.depth.normals();
    assert_eq!(normals.len(), ROI.len());
    let mut ang = Vec::new();
    for j in 0..ROI.height as usize {
        for i in 0..ROI.width as usize {
            let (u, v) = ((ROI.x as usize + i) as f64, (ROI.y as usize + j) as f64);
            let ray = rig.0.ray(u, v);
            let x_at = ray.x * scene_depth(&rig.0, u, v);
            if x_at.abs() < 25.0 {
                continue;
            }
            let n = normals[j * ROI.width as usize + i];
            if n == [0.0; 3] {
                continue;
            }
            let t = if x_at > 0.0 { [1.0, 0.0, -1.0] } else { [-1.0, 0.0, -1.0] };
            let dot = (n[0] as f64 * t[0] + n[1] as f64 * t[1] + n[2] as f64 * t[2]) / 2f64.sqrt();
            ang.push(dot.clamp(-1.0, 1.0).acos().to_degrees());
        }
    }
    let n = ang.len();
    let med_deg = quantile(&mut ang, 0.5);
    let p90_deg = quantile(&mut ang, 0.9);
    println!("vplate normals: {n} px, angle error median {med_deg:.2}° p90 {p90_deg:.2}°");
    assert!(n > ROI.len() / 2);
    assert!(med_deg < 3.0 && p90_deg < 8.0, "median {med_deg}° p90 {p90_deg}°");
}

fn scene_depth(cam: &Pinhole, u: f64, v: f64) -> f64 {
    Scene::vplate().depth_left(cam, u, v).unwrap()
}

#[test]
fn occlusions_become_holes() {
    // Board at 500 mm, wall at 1000 mm: the wall just left of the board (in
    // the left image) is hidden from the right camera.
    let rig = parallel_rig();
    let roi = Roi { x: 300, y: 350, width: 600, height: 300 };
    let scene = Scene::occluder();
    let r = run(&scene, &rig, roi, (400.0, 1500.0), StereoParams::default(), 2);
    summary("occluder", &r);
    let cam = rig.0;
    let fb = cam.fx * 50.0;
    let board_left_u = cam.cx - 60.0 * cam.fx / 500.0;
    let band = fb / 500.0 - fb / 1000.0; // occluded band width, px
    let (mut occ, mut occ_holes, mut vis, mut vis_holes) = (0, 0, 0, 0);
    for j in 0..roi.height as usize {
        for i in 0..roi.width as usize {
            let u = (roi.x as usize + i) as f64;
            let hole = r.depth.valid()[j * roi.width as usize + i] == 0;
            if u > board_left_u - band + 4.0 && u < board_left_u - 4.0 {
                occ += 1;
                occ_holes += hole as usize;
            } else if (u < board_left_u - band - 8.0 || u > board_left_u + 8.0)
                && (u - (cam.cx + 60.0 * cam.fx / 500.0)).abs() > 8.0
            {
                vis += 1;
                vis_holes += hole as usize;
            }
        }
    }
    let occ_frac = occ_holes as f64 / occ as f64;
    let vis_frac = vis_holes as f64 / vis as f64;
    println!("occluded band {band:.1} px: holes {occ_frac:.3}; visible: holes {vis_frac:.3}");
    assert!(occ_frac > 0.8, "occluded band only {occ_frac} holes");
    assert!(vis_frac < 0.08, "visible areas {vis_frac} holes");
    // Where there is depth, it is the right one (no wrong matches into the band).
    let mut rel: Vec<f64> = r.depth_rel.iter().map(|e| e.abs()).collect();
    assert!(quantile(&mut rel, 0.99) < 0.02);
}

#[test]
fn roi_restriction_agrees_with_the_full_frame() {
    let rig = skewed_rig();
    let scene = Scene::vplate();
    let (l, r) = render_pair(&scene, &rig, 0.01);
    let small = Roi { x: 500, y: 400, width: 240, height: 200 };
    let big = Roi { x: 0, y: 0, width: W, height: H };
    let p = StereoParams::default();
    let a = run_on(&scene, &rig, &l, &r, small, (400.0, 1500.0), p, 2);
    let b = run_on(&scene, &rig, &l, &r, big, (400.0, 1500.0), p, 2);
    let (mut both, mut same_mask, mut close, mut n, mut exact) = (0, 0, 0, 0, 0);
    let mut worst = 0.0f32;
    for j in 0..small.height as usize {
        for i in 0..small.width as usize {
            let ka = j * small.width as usize + i;
            let kb = (j + (small.y - big.y) as usize) * big.width as usize + i + (small.x - big.x) as usize;
            let (va, vb) = (a.depth.valid()[ka] != 0, b.depth.valid()[kb] != 0);
            n += 1;
            same_mask += (va == vb) as usize;
            if va && vb {
                both += 1;
                let (da, db) = (a.depth.depth_mm()[ka], b.depth.depth_mm()[kb]);
                close += ((da - db).abs() <= 0.001 * db) as usize;
                exact += (da == db) as usize;
                worst = worst.max((da - db).abs() / db);
            }
        }
    }
    let (mask_frac, close_frac) = (same_mask as f64 / n as f64, close as f64 / both.max(1) as f64);
    println!(
        "ROI vs full frame: same mask {mask_frac:.4}, depth within 0.1 % {close_frac:.4} of {both}, bit-identical {exact}, worst {worst:.2e}"
    );
    assert!(both as f64 > 0.9 * n as f64);
    // SGM paths are cut at the window, but the aggregation margin lets them
    // run in: on this scene the ROI's values come out bit-identical.
    assert!(mask_frac > 0.995 && close_frac > 0.995, "mask {mask_frac} close {close_frac}");
    assert!(exact as f64 >= 0.99 * both as f64, "only {exact} of {both} identical");
    let _ = a.matcher;
}
