//! The depth building blocks on one 640×480 synthetic TOF frame, one core:
//! cloud, normals, up, segmentation, tread levels, and the whole stage with
//! the stair model (issue 6's budget is ≤ 5 ms for the whole depth stage).

use criterion::{criterion_group, criterion_main, Criterion};
use stairsense::depth::*;
use stairsense_drivers::dump::{DumpReader, DumpRecord};
use stairsense_drivers::StreamId;

fn bench(c: &mut Criterion) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("hw-mocks/dumps/upstairs.mcap");
    let Ok(reader) = DumpReader::open(&path) else { return };
    let Some(rig) = reader.info().rig.clone() else { return };
    let mut depth = Vec::new();
    let mut cur = reader.cursor();
    while let Some(Ok(rec)) = cur.next() {
        if let DumpRecord::Frame { meta, data } = rec {
            if meta.stream == StreamId::TofDepth {
                depth = data.chunks_exact(2).map(|b| u16::from_le_bytes([b[0], b[1]])).collect();
                break;
            }
        }
    }
    let (w, h) = (rig.tof.width as usize, rig.tof.height as usize);
    let builder = CloudBuilder::new(&rig.tof, &rig.pol_from_tof);
    let mut cloud = Cloud::new(w, h);
    let mut normals = vec![[0.0f32; 3]; w * h];
    let mut est = NormalEstimator::new(w, h);
    let mut seg = Segmentation::default();
    let mut segmenter = Segmenter::new(w, h);
    let mut finder = LevelFinder::new(5.0);
    let mut levels = Vec::with_capacity(64);
    let mut g = c.benchmark_group("depth");
    g.bench_function("cloud_640x480", |b| b.iter(|| builder.build(&depth, &CloudOptions::default(), None, &mut cloud)));
    let _ = builder.build(&depth, &CloudOptions::default(), None, &mut cloud);
    g.bench_function("normals_640x480", |b| b.iter(|| est.compute(&cloud, &NormalOptions::default(), &mut normals)));
    let up = estimate_up(&normals, [0.0, -1.0, 0.0]);
    g.bench_function("up", |b| b.iter(|| estimate_up(&normals, [0.0, -1.0, 0.0])));
    g.bench_function("segment", |b| {
        b.iter(|| segmenter.run(&cloud, &normals, up.up, &SegmentOptions::default(), &mut seg))
    });
    g.bench_function("levels", |b| {
        b.iter(|| finder.find(&cloud, &normals, up.up, &LevelOptions::default(), &mut levels))
    });
    g.bench_function("all_640x480", |b| {
        b.iter(|| {
            let _ = builder.build(&depth, &CloudOptions::default(), None, &mut cloud);
            est.compute(&cloud, &NormalOptions::default(), &mut normals);
            let up = estimate_up(&normals, [0.0, -1.0, 0.0]);
            segmenter.run(&cloud, &normals, up.up, &SegmentOptions::default(), &mut seg);
            finder.find(&cloud, &normals, up.up, &LevelOptions::default(), &mut levels);
        })
    });
    // The whole stage as the pipeline runs it (decimated segmentation, stair model).
    let mut analyzer = DepthAnalyzer::new(&rig.tof, &rig.pol_from_tof, DepthOptions::default());
    let mut result = DepthResult::empty();
    g.bench_function("stage_640x480", |b| b.iter(|| analyzer.analyse_into(&depth, &mut result)));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
