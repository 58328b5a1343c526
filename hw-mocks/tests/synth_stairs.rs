//! Stair truth: within the configured ranges and consistent with the geometry;
//! the stairs project inside the image.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use stairsense_hw_mocks::synth::{PolEye, PolRenderer, Scene, SceneModel, SynthConfig};

#[test]
fn stair_truth_within_ranges_and_consistent() {
    for scene in [Scene::Upstairs, Scene::Downstairs] {
        for seed in 0..40u64 {
            let cfg = SynthConfig { scene, seed, ..SynthConfig::default() };
            let model = SceneModel::build(&cfg).unwrap();
            let st = model.scene_truth().stairs.clone().unwrap();
            let n = st.steps.len();
            assert!((3..=8).contains(&n), "{n} steps");
            assert!((750.0..=1500.0).contains(&st.width_mm));
            assert!(st.yaw_deg.abs() <= 10.0);
            let (rmin, rmax) =
                st.steps.iter().fold((f64::MAX, f64::MIN), |a, s| (a.0.min(s.riser_mm), a.1.max(s.riser_mm)));
            assert!(rmin >= 100.0 && rmax <= 200.0 && rmax - rmin <= 10.0 + 1e-9, "risers {rmin}..{rmax}");
            // Treads between edges (the landing tread excluded).
            let goings: Vec<f64> = match scene {
                Scene::Upstairs => st.steps[..n - 1].iter().map(|s| s.tread_mm).collect(),
                _ => st.steps[1..].iter().map(|s| s.tread_mm).collect(),
            };
            let (gmin, gmax) = goings.iter().fold((f64::MAX, f64::MIN), |a, &g| (a.0.min(g), a.1.max(g)));
            assert!(gmin >= 220.0 && gmax <= 370.0 && gmax - gmin <= 10.0 + 1e-9, "treads {gmin}..{gmax}");
            let yaw = st.yaw_deg.to_radians();
            let axis = [yaw.cos(), yaw.sin()];
            for (k, s) in st.steps.iter().enumerate() {
                assert!((0.0..=32.0).contains(&s.nosing_mm));
                let [l, r] = s.edge_world_mm;
                let len = ((l[0] - r[0]).powi(2) + (l[1] - r[1]).powi(2) + (l[2] - r[2]).powi(2)).sqrt();
                assert!((len - st.width_mm).abs() < 1e-6 && (l[2] - r[2]).abs() < 1e-9);
                // Left end is on the left (+y side of the flight axis).
                assert!(-axis[1] * (l[0] - r[0]) + axis[0] * (l[1] - r[1]) > 0.0);
                let along = |p: [f64; 3]| p[0] * axis[0] + p[1] * axis[1];
                if k == 0 {
                    assert!((along(l) - st.first_edge_mm).abs() < 1e-6);
                    let z0 = if scene == Scene::Upstairs { s.riser_mm } else { 0.0 };
                    assert!((l[2] - z0).abs() < 1e-9, "first edge height {}", l[2]);
                } else {
                    let prev = &st.steps[k - 1];
                    let dz = l[2] - prev.edge_world_mm[0][2];
                    let dx = along(l) - along(prev.edge_world_mm[0]);
                    match scene {
                        Scene::Upstairs => {
                            assert!((dz - s.riser_mm).abs() < 1e-6 && (dx - prev.tread_mm).abs() < 1e-6);
                        }
                        _ => {
                            assert!((dz + prev.riser_mm).abs() < 1e-6 && (dx - s.tread_mm).abs() < 1e-6);
                        }
                    }
                }
            }
        }
    }
}

#[test]
fn upstairs_bbox_inside_image_in_every_frame() {
    let cfg = SynthConfig { scene: Scene::Upstairs, seed: 9, frames: 30, noise: false, ..SynthConfig::default() };
    let model = SceneModel::build(&cfg).unwrap();
    let pol = PolRenderer::new(&model, PolEye::Left).unwrap();
    let mut raw = vec![0u8; pol.raw_len()];
    let (w, h) = (pol.width() as f64, pol.height() as f64);
    for k in [0u32, 14, 29] {
        let st = pol.render(k, &mut raw, None, None).unwrap();
        let b = st.stair_bbox_px.unwrap();
        assert!(
            b[0] >= -0.5 && b[1] >= -0.5 && b[2] <= w - 0.5 && b[3] <= h - 0.5 && b[0] < b[2] && b[1] < b[3],
            "frame {k}: {b:?}"
        );
        assert!(st.stair_pixels > 100_000, "frame {k}: {} stair pixels", st.stair_pixels);
        let edges = pol.visible_edges(k);
        assert!(!edges.is_empty(), "frame {k}: no visible edge");
        for e in &edges {
            for p in e {
                // Visible edges lie in the image and inside the stair box (± a pixel).
                assert!(
                    p[0] >= b[0] - 1.0 && p[0] <= b[2] + 1.0 && p[1] >= b[1] - 1.0 && p[1] <= b[3] + 1.0,
                    "{p:?} outside {b:?}"
                );
            }
        }
        assert_eq!(st.world_from_cam, model.world_from_pol(k));
        let z = st.world_from_cam.translation_mm[2];
        assert!((985.0..=1315.0).contains(&z), "camera height {z}");
    }
}

/// Walking away: the rig's distance to the first edge grows frame by frame.
#[test]
fn walking_away_moves_back_from_the_stairs() {
    use stairsense_hw_mocks::synth::{Scene, SceneModel, SynthConfig};
    for away in [false, true] {
        let cfg =
            SynthConfig { scene: Scene::Upstairs, frames: 20, seed: 4, walk_away: away, ..SynthConfig::default() };
        let model = SceneModel::build(&cfg).unwrap();
        let x: Vec<f64> = (0..20).map(|k| model.world_from_pol(k).translation_mm[0]).collect();
        let moved = x[19] - x[0];
        if away {
            assert!(moved < -300.0, "walking away moved {moved} mm along x");
        } else {
            assert!(moved > 300.0, "walking towards moved {moved} mm along x");
        }
    }
}
