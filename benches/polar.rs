//! Criterion benchmarks of the polarization chains on a real 2448×2048
//! IMX250MZR frame (../shared/data/imx250mzr/camera_IMX250MZR.png, or
//! STAIRSENSE_POLAR_FRAME), falling back to a synthetic frame of that size.
//! Each chain on 1 thread and on all threads, plus the memcpy floor.

use std::path::PathBuf;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use stairsense::polar::io::load_png;
use stairsense::polar::{Method, PolarConfig, PolarPipeline, RawImage};
use stairsense_drivers::{MosaicLayout, PixelFormat};

fn frame() -> RawImage {
    let path = std::env::var_os("STAIRSENSE_POLAR_FRAME").map(PathBuf::from).unwrap_or_else(|| {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/imx250mzr/camera_IMX250MZR.png")
    });
    load_png(&path, MosaicLayout::IMX250MZR).unwrap_or_else(|_| {
        let (w, h) = (2448u32, 2048u32);
        let data = (0..w * h).map(|i| ((i % w) ^ (i / w)) as u8).collect();
        RawImage { data, width: w, height: h, format: PixelFormat::Mono8, layout: MosaicLayout::IMX250MZR }
    })
}

fn bench(c: &mut Criterion) {
    let img = frame();
    let Ok(raw) = img.view() else { return };
    let all = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let mut g = c.benchmark_group("polar");
    g.sample_size(20);
    g.throughput(Throughput::Bytes(img.data.len() as u64));
    for threads in [1, all] {
        let mut cfg = PolarConfig::all(raw.width(), raw.height(), threads);
        cfg.keep_angles = false;
        let Ok(mut p) = PolarPipeline::new(cfg) else {
            return;
        };
        for m in Method::ALL {
            g.bench_with_input(BenchmarkId::new(m.name(), threads), &m, |b, &m| {
                b.iter(|| {
                    let _ = std::hint::black_box(p.process(&raw, m));
                })
            });
        }
        if threads == all && all == 1 {
            break;
        }
    }
    // Memory floor for the bilinear chain: memcpy of (read + written)/2 bytes.
    let (r, w) = stairsense::polar::bench::chain_bytes(Method::Bilinear, raw.width(), raw.height(), raw.format());
    let n = (r + w).div_ceil(2);
    let src = vec![1u8; n];
    let mut dst = vec![0u8; n];
    g.bench_function("memcpy_floor_bilinear/1", |b| b.iter(|| dst.copy_from_slice(std::hint::black_box(&src))));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
