//! The reconstruction chain (issue 8) on the acceptance scenes themselves:
//! a 90° V-plate at 0.5 m (seed 5) and upstairs at 1.2 m (seed 7), rendered
//! in memory by `recon_eval` with the stereo stand-in, 600×500 ROI, stereo
//! and TOF. `recon/benches/integrate.rs` times the same chain on a cheaper
//! analytic input (it converges in 4 CG iterations; these scenes take 5–6).

use criterion::{criterion_group, criterion_main, Criterion};
use stairsense::recon_eval::{eval_params, frame_roi, pinhole, render_frame, rigid, stereo_standin, StereoStandIn};
use stairsense_hw_mocks::synth::Scene;
use stairsense_recon::surface::{PolInput, ReconInput, ReconOutput, Reconstructor, StageTimes, StereoInput};

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("recon_chain");
    for (name, scene, seed, dist) in
        [("vplate90_seed5", Scene::Vplate, 5u64, None), ("upstairs_1.2m_seed7", Scene::Upstairs, 7, Some(1.2))]
    {
        let Ok(f) = render_frame(scene, seed, dist, 0) else { return };
        let roi = frame_roi(&f, 600, 500);
        let standin = stereo_standin(&f, &roi, &StereoStandIn::default(), seed);
        let Ok(mut rec) = Reconstructor::new(pinhole(&f.cam), roi, rigid(&f.pol_from_tof), eval_params()) else {
            return;
        };
        // The stand-in on the solve window (the ROI and its margin).
        let Ok((sd, sv)) = standin.cut(&rec.window()) else { return };
        let mut out = ReconOutput::new(&roi);
        let input = ReconInput {
            pol: PolInput { dop: &f.dop, aop: &f.aop, mask: &f.mask },
            tof_points_mm: Some(&f.tof_points_mm),
            stereo: Some(StereoInput { depth_mm: &sd, valid: &sv, normals: None }),
            right_camera: true,
            tof_age_ms: 0.0,
        };
        // Per-stage medians and minima over 40 frames, printed before criterion's figure.
        let mut t = Vec::with_capacity(40);
        for _ in 0..40 {
            if rec.reconstruct_into(&input, &mut out).is_err() {
                return;
            }
            t.push(out.stats.times);
        }
        println!(
            "stages {name}: {} ({} CG iterations, {} pieces)",
            StageTimes::median_line(&t),
            out.stats.solve.iterations,
            out.stats.solve.pieces
        );
        println!("stages {name} (min): {}", StageTimes::min_line(&t));
        g.bench_function(name, |b| b.iter(|| rec.reconstruct_into(&input, &mut out)));
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench
}
criterion_main!(benches);
