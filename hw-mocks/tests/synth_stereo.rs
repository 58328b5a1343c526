//! The right camera: its pose follows the rig's stereo extrinsics, and its
//! image shows the disparity fx·B/z that the 50 mm baseline implies.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use stairsense_drivers::dump::DenseTruth;
use stairsense_drivers::PixelFormat;
use stairsense_hw_mocks::synth::{PolEye, PolRenderer, PolTruth, Scene, SceneModel, SynthConfig};

#[test]
fn right_camera_disparity_matches_baseline() {
    let cfg = SynthConfig {
        scene: Scene::Upstairs,
        seed: 12,
        right: true,
        noise: false,
        pixel_format: PixelFormat::Mono12,
        frames: 2,
        ..SynthConfig::default()
    };
    let model = SceneModel::build(&cfg).unwrap();
    let left = PolRenderer::new(&model, PolEye::Left).unwrap();
    let right = PolRenderer::new(&model, PolEye::Right).unwrap();
    let rl = model.rig().right_from_left.unwrap();
    let pl = model.world_from_pol(1);
    let pr = model.world_from_right(1).unwrap();
    let back = pr.inverse().compose(&pl); // right_from_left
    for i in 0..3 {
        assert!((back.translation_mm[i] - rl.translation_mm[i]).abs() < 1e-9);
    }
    let (w, h) = (left.width() as usize, left.height() as usize);
    let mut raw = vec![0u8; left.raw_len()];
    let mut lt = PolTruth::new(w as u32, h as u32);
    let mut rt = PolTruth::new(w as u32, h as u32);
    let mut dense = DenseTruth { frame: 0, width: 0, height: 0, depth_mm: vec![], normals: vec![] };
    left.render(1, &mut raw, Some(&mut lt), Some(&mut dense)).unwrap();
    right.render(1, &mut raw, Some(&mut rt), None).unwrap();
    let fx = left.camera().fx;
    let baseline = -rl.translation_mm[0];
    assert!((baseline - 50.0).abs() < 1e-9);
    // Block matching of the s0 image along rows: textured treads give a clear minimum.
    let (mut checked, mut good) = (0, 0);
    for row in (200..h - 200).step_by(97) {
        for col in (400..w - 200).step_by(151) {
            let z = dense.depth_mm[row * w + col] as f64;
            if z <= 0.0 {
                continue;
            }
            let want = fx * baseline / z;
            let sad = |d: usize| -> f64 {
                let mut s = 0.0;
                for dr in -6i64..=6 {
                    for dc in -12i64..=12 {
                        let r = (row as i64 + dr) as usize;
                        let cl = (col as i64 + dc) as usize;
                        let Some(cr) = cl.checked_sub(d) else { return f64::MAX };
                        s += (lt.s0[r * w + cl] - rt.s0[r * w + cr]).abs() as f64;
                    }
                }
                s
            };
            let best = (0..200usize).min_by(|&a, &b| sad(a).total_cmp(&sad(b))).unwrap();
            // Skip textureless blocks (flat SAD curve).
            let curve: Vec<f64> = (0..200).map(sad).collect();
            let min = curve[best];
            let med = {
                let mut c = curve.clone();
                c.sort_by(f64::total_cmp);
                c[100]
            };
            if med < 3.0 * min + 50.0 {
                continue;
            }
            checked += 1;
            if (best as f64 - want).abs() <= 2.0 {
                good += 1;
            }
        }
    }
    println!("{good} of {checked} textured blocks at fx·B/z ± 2 px");
    assert!(checked >= 20, "only {checked} textured blocks");
    assert!(good as f64 >= 0.9 * checked as f64, "{good} of {checked} blocks at the expected disparity");
}
