//! Stereo matching of a 600×500 ROI of the angle image (the reconstruction's
//! budget case) on an analytic textured V-plate + wall.
//! `CARGO_BUILD_JOBS=2 cargo bench -p stairsense-recon --bench stereo`
//!
//! Measured 2026-12-13 on the shared 2-core dev VM (load average ≈ 5 from
//! other engineers' builds, so these are pessimistic and noisy), global rayon
//! pool, whole `compute_into` (remap from the original planes → depth and
//! normals in the left grid), before the speed-ups:
//!   half_8paths_400-3000mm (104 disparities)   98 ms  [90, 115]
//!   half_4paths_400-3000mm (104)               86 ms  [81, 93]
//!   half_8paths_500-1600mm (68)                48 ms  [45, 56]
//!   full_8paths_500-1600mm (131, full res)    191 ms  [186, 196]
//! After (10:06 UTC, load average 6–7, the old and new bench binaries run
//! alternately, two rounds each, medians old → new):
//!   half_8paths_500-1600mm (68)                 82 / 98 → 67 / 82 ms
//!   half_8paths_tof_1000-2000mm (38)            67 / 86 → 45 / 58 ms
//!   half_4paths_tof_1000-2000mm (38)            68 / 82 → 44 / 60 ms
//! (absolute values 2–4× what a quiet machine gives; read the ratios).

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{Isometry3, Rotation3, Translation3, Vector3};
use rayon::prelude::*;
use stairsense_recon::stereo::{Pinhole, Rectification, Roi, SgmPaths, StereoDepth, StereoMatcher, StereoParams};

fn cam() -> Pinhole {
    Pinhole {
        width: 1224,
        height: 1024,
        fx: 1846.2992,
        fy: 1846.9653,
        cx: 604.0391,
        cy: 518.9741,
        distortion: [0.0; 5],
    }
}

fn tex(p: &Vector3<f64>) -> f64 {
    let h = |x: f64, y: f64, z: f64| ((x * 12.9898 + y * 78.233 + z * 37.719).sin() * 43758.5453).fract().abs();
    let q = p / 3.0;
    h(q.x.floor(), q.y.floor(), q.z.floor()) + 0.5 * h((q.x * 2.0).floor(), (q.y * 2.0).floor(), (q.z * 2.0).floor())
}

/// V-plate (apex `apex_mm`) in front of a wall at `wall_mm`.
fn render(c: &Pinhole, origin_x: f64, apex_mm: f64, wall_mm: f64) -> Vec<f32> {
    let w = c.width as usize;
    (0..w * c.height as usize)
        .into_par_iter()
        .map(|i| {
            let d = c.ray((i % w) as f64, (i / w) as f64);
            let o = Vector3::new(origin_x, 0.0, 0.0);
            // z = apex + |x| on |x| < 300, else the wall.
            let mut best = wall_mm / d.z;
            for s in [-1.0f64, 1.0] {
                let t = (apex_mm + s * o.x) / (d.z - s * d.x);
                let p = o + d * t;
                if t > 0.0 && t < best && s * p.x >= 0.0 && p.x.abs() < 300.0 {
                    best = t;
                }
            }
            (1000.0 * tex(&(o + d * best))) as f32
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let iso = Isometry3::from_parts(Translation3::new(-50.0, 0.0, 0.0), Rotation3::identity().into());
    let (l, r) = (render(&cam(), 0.0, 600.0, 1500.0), render(&cam(), 50.0, 600.0, 1500.0));
    // The TOF-range cases: the same plate pushed back to 1.1–1.4 m before a
    // wall at 1.9 m, matched over the TOF band 1–2 m ± 15 % (38 disparities).
    let (lf, rf) = (render(&cam(), 0.0, 1100.0, 1900.0), render(&cam(), 50.0, 1100.0, 1900.0));
    let roi = Roi { x: 312, y: 262, width: 600, height: 500 };
    let mut g = c.benchmark_group("stereo_600x500");
    g.sample_size(10);
    for (name, s, paths, near, far) in [
        ("half_8paths_400-3000mm", 2, SgmPaths::Eight, 400.0, 3000.0),
        ("half_4paths_400-3000mm", 2, SgmPaths::Four, 400.0, 3000.0),
        ("half_8paths_500-1600mm", 2, SgmPaths::Eight, 500.0, 1600.0),
        ("full_8paths_500-1600mm", 1, SgmPaths::Eight, 500.0, 1600.0),
        // What the daemon runs: the ROI's TOF band (here 1–2 m) ± 15 %.
        ("half_8paths_tof_1000-2000mm", 2, SgmPaths::Eight, 1000.0, 2000.0),
        ("half_4paths_tof_1000-2000mm", 2, SgmPaths::Four, 1000.0, 2000.0),
    ] {
        let rect = Rectification::new(&cam(), &cam(), &iso, s).unwrap();
        let range = if name.contains("tof") {
            rect.tof_disparity_range(near, far, 0.15).unwrap()
        } else {
            rect.disparity_range(near, far).unwrap()
        };
        let params = StereoParams { paths, ..StereoParams::default() };
        let mut m = StereoMatcher::new(rect, params, roi.width, roi.height, range.count() as u32).unwrap();
        let mut out = StereoDepth::new(roi.width, roi.height);
        let (l, r) = if name.contains("tof") { (&lf, &rf) } else { (&l, &r) };
        let st = m.compute_into(l, r, roi, range, &mut out).unwrap();
        println!(
            "{name}: window {}×{} × {} disparities, coverage {:.3}",
            st.window_width, st.window_height, st.disparities, st.coverage
        );
        g.bench_function(name, |b| b.iter(|| m.compute_into(l, r, roi, range, &mut out).unwrap()));
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
