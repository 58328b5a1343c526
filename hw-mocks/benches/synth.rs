//! Synthetic renderer benchmarks: one full-resolution polarization frame, one
//! TOF frame, and a whole 30-frame upstairs dump (2448×2048 Mono8 + TOF).

use criterion::{criterion_group, criterion_main, Criterion};
use stairsense_hw_mocks::synth::{synthesize, PolEye, PolRenderer, Scene, SceneModel, SynthConfig, TofRenderer};

fn bench(c: &mut Criterion) {
    let cfg = SynthConfig { scene: Scene::Upstairs, seed: 7, ..SynthConfig::default() };
    let model = match SceneModel::build(&cfg) {
        Ok(m) => m,
        Err(e) => panic!("scene: {e}"),
    };
    let mut g = c.benchmark_group("synth");
    g.sample_size(10);
    if let Ok(pol) = PolRenderer::new(&model, PolEye::Left) {
        let mut raw = vec![0u8; pol.raw_len()];
        g.bench_function("pol_frame_2448x2048_mono8", |b| {
            b.iter(|| pol.render(5, &mut raw, None, None).map(|s| s.stair_pixels).unwrap_or(0))
        });
    }
    let tof = TofRenderer::new(&model);
    let mut depth = vec![0u16; tof.pixels()];
    let mut ir = vec![0u16; tof.pixels()];
    g.bench_function("tof_frame_640x480", |b| b.iter(|| tof.render(3, &mut depth, &mut ir, None).is_ok()));
    let dir = std::env::temp_dir().join(format!("stairsense-synth-bench-{}", std::process::id()));
    if std::fs::create_dir_all(&dir).is_ok() {
        let path = dir.join("bench.mcap");
        g.bench_function("dump_30_frames_upstairs_mono8", |b| {
            b.iter(|| synthesize(&cfg, &path).map(|r| r.bytes).unwrap_or(0))
        });
        std::fs::remove_dir_all(&dir).ok();
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
