//! The player and the fault injector, through the driver trait.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use stairsense_drivers::dump::{DumpReader, DumpRecord, DumpWriter};
use stairsense_drivers::monitor::{Anomaly, StreamMonitor};
use stairsense_drivers::{
    Frame, FrameError, FrameMeta, FrameSource, MosaicLayout, PixelFormat, Rig, SourceError, SourceState, StreamId,
};
use stairsense_hw_mocks::conformance::{self, Expectations};
use stairsense_hw_mocks::faults::{FaultPlan, FaultySource};
use stairsense_hw_mocks::replay::{ReplayOptions, ReplaySource, ReplayTiming};

const PERIOD_NS: u64 = 33_333_333;
const FRAMES: u64 = 10;

/// A small two-stream dump: pol 64×48 Mono8 and TOF depth 32×24, 30 fps.
fn sample_dump(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("stairsense-replay-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    let mut w = DumpWriter::create(&path, &Rig::paper_default(false), None).unwrap();
    for seq in 0..FRAMES {
        for (stream, fmt, width, height, off) in [
            (StreamId::PolLeft, PixelFormat::Mono8, 64, 48, 0),
            (StreamId::TofDepth, PixelFormat::Coord3dC16, 32, 24, 1_000_000),
        ] {
            let meta = FrameMeta {
                stream,
                seq,
                device_ts_ns: 7_000 + seq * PERIOD_NS,
                host_rx_ns: 1_000_000_000 + seq * PERIOD_NS + off,
                width,
                height,
                pixel_format: fmt,
                layout: stream.is_polarization().then_some(MosaicLayout::IMX250MZR),
                exposure_us: 1000.0,
                gain_db: 0.0,
            };
            let n = fmt.payload_len(width, height).unwrap();
            let data: Vec<u8> = (0..n).map(|i| (i as u64 * 31 + seq * 7 + off) as u8).collect();
            w.write_frame(&meta, &data).unwrap();
        }
    }
    w.finish().unwrap();
    path
}

fn fast() -> ReplayOptions {
    // Enough buffers for `drain`, which keeps every frame.
    ReplayOptions { timing: ReplayTiming::Fast, buffers: 4 * FRAMES as usize, ..ReplayOptions::default() }
}

fn drain<S: FrameSource>(s: &mut S) -> (Vec<Frame>, Vec<SourceError>) {
    let mut frames = Vec::new();
    let mut errors = Vec::new();
    s.start().unwrap();
    loop {
        match s.next_frame(Duration::from_secs(2)) {
            Ok(f) => frames.push(f),
            Err(SourceError::EndOfStream { .. }) => break,
            Err(e) => errors.push(e),
        }
        assert!(errors.len() < 1000, "runaway errors");
    }
    (frames, errors)
}

#[test]
fn replay_passes_conformance() {
    let path = sample_dump("conf.mcap");
    let r = conformance::run(|| ReplaySource::open(&path, fast()).unwrap(), &Expectations::default()).unwrap();
    assert_eq!(r.frames, 2 * FRAMES as usize);
    let r = conformance::run(
        || FaultySource::new(ReplaySource::open(&path, fast()).unwrap(), FaultPlan::default()),
        &Expectations::default(),
    )
    .unwrap();
    assert_eq!(r.frames, 2 * FRAMES as usize);
    // Transient faults are survivable by contract.
    let plan = FaultPlan::parse("drop%4,stall@3:20ms,disconnect@9:40ms", 3).unwrap();
    let r = conformance::run(
        || FaultySource::new(ReplaySource::open(&path, fast()).unwrap(), plan.clone()),
        &Expectations::default(),
    )
    .unwrap();
    assert!(r.frames < 2 * FRAMES as usize && r.frames > 0);
}

#[test]
fn replay_payloads_equal_the_dump() {
    let path = sample_dump("eq.mcap");
    let reader = DumpReader::open(&path).unwrap();
    let mut expected = Vec::new();
    let mut cur = reader.cursor();
    while let Some(r) = cur.next() {
        if let DumpRecord::Frame { meta, data } = r.unwrap() {
            expected.push((meta, data.to_vec()));
        }
    }
    let (frames, errors) = drain(&mut ReplaySource::from_reader(Arc::new(reader), fast()));
    assert!(errors.is_empty());
    assert_eq!(frames.len(), expected.len());
    for (f, (m, d)) in frames.iter().zip(&expected) {
        assert_eq!(&f.meta, m);
        assert!(f.data() == d.as_slice());
    }
}

#[test]
fn recorded_timing_follows_the_dump_and_step_waits() {
    let path = sample_dump("timing.mcap");
    let mut s = ReplaySource::open(&path, ReplayOptions { timing: ReplayTiming::Recorded, ..fast() }).unwrap();
    let t0 = Instant::now();
    let (frames, _) = drain(&mut s);
    let elapsed = t0.elapsed();
    let span = Duration::from_nanos((FRAMES - 1) * PERIOD_NS + 1_000_000);
    assert_eq!(frames.len(), 2 * FRAMES as usize);
    assert!(elapsed >= span, "recorded timing took {elapsed:?}, the dump spans {span:?}");

    let mut s =
        ReplaySource::open(&path, ReplayOptions { timing: ReplayTiming::Step, ..ReplayOptions::default() }).unwrap();
    let step = s.step_handle();
    s.start().unwrap();
    assert!(matches!(s.next_frame(Duration::from_millis(50)), Err(SourceError::Timeout { .. })));
    step.step();
    let f = s.next_frame(Duration::from_millis(500)).unwrap();
    assert_eq!(f.meta.seq, 0);
    assert!(matches!(s.next_frame(Duration::from_millis(50)), Err(SourceError::Timeout { .. })));
}

#[test]
fn looping_keeps_seq_and_time_rising() {
    let path = sample_dump("loop.mcap");
    let mut s = ReplaySource::open(&path, ReplayOptions { looping: true, streams: vec![StreamId::TofDepth], ..fast() })
        .unwrap();
    s.start().unwrap();
    let mut mon = StreamMonitor::default();
    for i in 0..(3 * FRAMES) {
        let f = s.next_frame(Duration::from_secs(1)).unwrap();
        assert_eq!(f.meta.stream, StreamId::TofDepth);
        assert_eq!(f.meta.seq, i);
        assert_eq!(mon.observe(&f.meta), None, "frame {i}");
    }
}

#[test]
fn buffers_go_back_only_when_the_last_consumer_drops() {
    let path = sample_dump("pool.mcap");
    let mut s = ReplaySource::open(&path, ReplayOptions { buffers: 3, ..fast() }).unwrap();
    s.start().unwrap();
    let a = Arc::new(s.next_frame(Duration::from_secs(1)).unwrap());
    let a2 = a.clone();
    let snapshot = a.data().to_vec();
    let b = s.next_frame(Duration::from_secs(1)).unwrap();
    let c = s.next_frame(Duration::from_secs(1)).unwrap();
    // All three buffers are out: the player must wait, not reuse one.
    assert!(matches!(s.next_frame(Duration::from_millis(100)), Err(SourceError::Timeout { .. })));
    drop(a);
    assert!(matches!(s.next_frame(Duration::from_millis(100)), Err(SourceError::Timeout { .. })));
    assert_eq!(a2.data(), snapshot.as_slice(), "a held frame was overwritten");
    drop(a2);
    let d = s.next_frame(Duration::from_secs(1)).unwrap();
    assert_eq!(d.meta.seq, 1);
    drop((b, c, d));
    assert!(s.pool().available() >= 1);
}

fn faulty(path: &std::path::Path, spec: &str) -> FaultySource<ReplaySource> {
    FaultySource::new(
        ReplaySource::open(path, ReplayOptions { streams: vec![StreamId::PolLeft], ..fast() }).unwrap(),
        FaultPlan::parse(spec, 9).unwrap(),
    )
}

#[test]
fn each_fault_is_observable() {
    let path = sample_dump("faults.mcap");
    let (clean, _) =
        drain(&mut ReplaySource::open(&path, ReplayOptions { streams: vec![StreamId::PolLeft], ..fast() }).unwrap());
    let full = clean[0].data().len();

    // Drop: one frame fewer, and the monitor sees the sequence gap.
    let mut s = faulty(&path, "drop@4");
    let (frames, _) = drain(&mut s);
    assert_eq!(frames.len(), FRAMES as usize - 1);
    let mut mon = StreamMonitor::default();
    let anomalies: Vec<_> = frames.iter().filter_map(|f| mon.observe(&f.meta)).collect();
    assert_eq!(anomalies, vec![Anomaly::SeqGap { missing: 1 }]);
    assert_eq!(s.stats().dropped, 1);

    // Truncated and oversized payloads fail the size check, naming the frame.
    for (spec, got) in
        [("truncate@2:100", full - 100), ("oversize@2:64", full + 64), ("oversize@2:100000", full + 100_000)]
    {
        let (frames, _) = drain(&mut faulty(&path, spec));
        assert_eq!(frames.len(), FRAMES as usize);
        match frames[2].check() {
            Err(FrameError::PayloadSize { seq: 2, got_bytes, expected_bytes, .. }) => {
                assert_eq!((got_bytes, expected_bytes), (got, full), "{spec}")
            }
            other => panic!("{spec}: {other:?}"),
        }
        assert!(frames.iter().enumerate().all(|(i, f)| i == 2 || f.check().is_ok()));
    }

    // Flipped bytes: exactly that many bytes differ; the size still checks.
    let (frames, _) = drain(&mut faulty(&path, "flip@3:25"));
    let diff = frames[3].data().iter().zip(clean[3].data()).filter(|(a, b)| a != b).count();
    assert_eq!(diff, 25);
    assert!(frames[3].check().is_ok());
    assert_eq!(frames[4].data(), clean[4].data());

    // Timestamp jump and reversal: one anomaly each, at the right frame.
    for (spec, want) in [
        ("ts-jump@5:500ms", Anomaly::TimestampJump { delta_ns: PERIOD_NS + 500_000_000 }),
        ("ts-reverse@5:100ms", Anomaly::TimestampReversal),
    ] {
        let (frames, _) = drain(&mut faulty(&path, spec));
        let mut mon = StreamMonitor::default();
        let seen: Vec<_> =
            frames.iter().map(|f| (f.meta.seq, mon.observe(&f.meta))).filter(|(_, a)| a.is_some()).collect();
        assert_eq!(seen, vec![(5, Some(want))], "{spec}");
    }

    // Stall: the source reports Stalled and times out, then delivers the held frame.
    let mut s = faulty(&path, "stall@2:300ms");
    s.start().unwrap();
    for want in 0..2 {
        assert_eq!(s.next_frame(Duration::from_secs(1)).unwrap().meta.seq, want);
    }
    let t0 = Instant::now();
    assert!(matches!(s.next_frame(Duration::from_millis(50)), Err(SourceError::Timeout { .. })));
    assert_eq!(s.state(), SourceState::Stalled);
    let mut timeouts = 0;
    let f = loop {
        match s.next_frame(Duration::from_millis(50)) {
            Ok(f) => break f,
            Err(SourceError::Timeout { .. }) => timeouts += 1,
            Err(e) => panic!("{e}"),
        }
    };
    assert_eq!(f.meta.seq, 2);
    assert!(t0.elapsed() >= Duration::from_millis(300) && timeouts >= 3, "{:?} {timeouts}", t0.elapsed());
    assert_eq!(s.state(), SourceState::Streaming);

    // Disconnect for 90 ms of capture time: frames 3, 4 and 5 (33 ms apart) are
    // lost, each call says Disconnected, then the source reconnects at frame 6.
    let mut s = faulty(&path, "disconnect@3:90ms");
    let (frames, errors) = drain(&mut s);
    let seqs: Vec<u64> = frames.iter().map(|f| f.meta.seq).collect();
    assert_eq!(seqs, vec![0, 1, 2, 6, 7, 8, 9]);
    assert_eq!(errors.len(), 3);
    assert!(errors.iter().all(|e| matches!(e, SourceError::Disconnected { .. })));
    assert_eq!(s.stats().reconnects, 1);
    assert_eq!(s.state(), SourceState::Ended);

    // Wrong pixel format: the frame claims Mono12 but carries Mono8 bytes.
    let (frames, _) = drain(&mut faulty(&path, "format@1:mono12"));
    assert_eq!(frames[1].meta.pixel_format, PixelFormat::Mono12);
    assert!(
        matches!(frames[1].check(), Err(FrameError::PayloadSize { expected_bytes, .. }) if expected_bytes == 2 * full)
    );
}
