//! The recorder's writer: how fast real sensor frames go into a dump (zstd
//! chunks), which bounds what `stairsense record` keeps up with. Frames are
//! the committed upstairs dump's (noisy synthetic sensor data, compressing
//! like real frames), not the fake camera's ramp (which compresses 10×).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use stairsense_drivers::dump::{DumpReader, DumpRecord, DumpWriter};
use stairsense_drivers::{FrameMeta, Rig, StreamId};

fn frames(stream: StreamId) -> Vec<(FrameMeta, Vec<u8>)> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("dumps/upstairs.mcap");
    let reader = match DumpReader::open(&path) {
        Ok(r) => r,
        Err(e) => panic!("{e}"),
    };
    let mut out = Vec::new();
    let mut cur = reader.cursor();
    while let Some(Ok(rec)) = cur.next() {
        if let DumpRecord::Frame { meta, data } = rec {
            if meta.stream == stream {
                out.push((meta, data.to_vec()));
            }
        }
    }
    out
}

fn bench(c: &mut Criterion) {
    let dir = std::env::temp_dir().join(format!("stairsense-record-bench-{}", std::process::id()));
    if std::fs::create_dir_all(&dir).is_err() {
        return;
    }
    let mut g = c.benchmark_group("record");
    g.sample_size(10);
    for stream in [StreamId::PolLeft, StreamId::TofDepth] {
        let fs = frames(stream);
        let bytes: usize = fs.iter().map(|(_, d)| d.len()).sum();
        g.throughput(Throughput::Bytes((bytes / fs.len().max(1)) as u64));
        let path = dir.join(format!("{stream}.mcap"));
        let mut writer = match DumpWriter::create(&path, &Rig::paper_default(false), None) {
            Ok(w) => w,
            Err(e) => panic!("{e}"),
        };
        let mut k = 0usize;
        g.bench_function(format!("write_frame_{stream}"), |b| {
            b.iter(|| {
                let (mut meta, data) = fs[k % fs.len()].clone();
                meta.seq = k as u64;
                k += 1;
                writer.write_frame(&meta, &data).is_ok()
            })
        });
        let _ = writer.finish();
    }
    g.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, bench);
criterion_main!(benches);
