//! The staged pipeline end to end, with fake sources and recording sinks.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use stairsense::pipeline::{
    FrameRecord, HealthSnapshot, OutputSink, Pipeline, PipelineOptions, PolarSink, SinkError, StageTimes,
};
use stairsense::polar::Products;
use stairsense_drivers::{FrameMeta, FrameSource, SourceState};
use stairsense_hw_mocks::conformance::{self, Expectations};
use stairsense_hw_mocks::faults::{FaultPlan, FaultySource};
use stairsense_hw_mocks::pattern::{PatternOptions, PatternSource};

#[derive(Default)]
struct Seen {
    polar: Vec<(u64, f32)>,
    frames: Vec<FrameRecord>,
    health: Vec<HealthSnapshot>,
}

struct Recorder {
    seen: Arc<Mutex<Seen>>,
    delay: Duration,
}

impl PolarSink for Recorder {
    fn publish(&mut self, meta: &FrameMeta, _: &StageTimes, p: &Products) -> Result<(), SinkError> {
        std::thread::sleep(self.delay);
        let mean = p.dop.iter().sum::<f32>() / p.dop.len() as f32;
        self.seen.lock().unwrap().polar.push((meta.seq, mean));
        Ok(())
    }
}

impl OutputSink for Recorder {
    fn frame(&mut self, r: &FrameRecord) -> Result<(), SinkError> {
        self.seen.lock().unwrap().frames.push(*r);
        Ok(())
    }
    fn health(&mut self, h: &HealthSnapshot) -> Result<(), SinkError> {
        self.seen.lock().unwrap().health.push(h.clone());
        Ok(())
    }
}

fn run(
    source: Box<dyn FrameSource>,
    opts: PipelineOptions,
    polar_delay: Duration,
) -> (stairsense::pipeline::PipelineSummary, Arc<Mutex<Seen>>) {
    let seen = Arc::new(Mutex::new(Seen::default()));
    let (a, b) = (seen.clone(), seen.clone());
    let p = Pipeline::start(
        vec![source],
        opts,
        Box::new(move || Ok(Box::new(Recorder { seen: a, delay: polar_delay }) as Box<dyn PolarSink>)),
        Box::new(move || Ok(Box::new(Recorder { seen: b, delay: Duration::ZERO }) as Box<dyn OutputSink>)),
    )
    .unwrap();
    let summary = p.wait().unwrap();
    (summary, seen)
}

#[test]
fn pattern_source_passes_conformance() {
    conformance::run(
        || PatternSource::new(PatternOptions { frames: Some(20), ..PatternOptions::default() }),
        &Expectations::default(),
    )
    .unwrap();
}

#[test]
fn lossless_replay_processes_every_frame_in_order_and_is_deterministic() {
    let opts = || PipelineOptions { lossless: true, keep_records: true, ..PipelineOptions::default() };
    let src = || {
        Box::new(PatternSource::new(PatternOptions { frames: Some(40), ..PatternOptions::default() }))
            as Box<dyn FrameSource>
    };
    let (s1, seen1) = run(src(), opts(), Duration::ZERO);
    let (s2, _) = run(src(), opts(), Duration::ZERO);
    assert_eq!(s1.frames, 40);
    let seqs: Vec<u64> = s1.records.iter().map(|r| r.seq).collect();
    assert_eq!(seqs, (0..40).collect::<Vec<_>>());
    // Same input, same output (stage times aside).
    let strip = |r: &FrameRecord| (r.seq, r.capture_ns, r.tof_seq, r.mean_dop.to_bits(), r.tof_median_mm);
    assert_eq!(s1.records.iter().map(strip).collect::<Vec<_>>(), s2.records.iter().map(strip).collect::<Vec<_>>());
    // The pattern has TOF after every second pol frame, 1 ms later: all TOF frames pair.
    assert_eq!(s1.health.pairing.paired, 20);
    assert_eq!(s1.health.pairing.unpaired_tof, 0);
    assert!(s1.records.iter().all(|r| r.mean_dop > 0.05 && !r.polar_error));
    // Every stage time is ordered and present.
    for r in &s1.records {
        let t = r.times;
        assert!(
            t.acquired_ns <= t.pairing_end_ns
                && t.pairing_end_ns <= t.polar_start_ns
                && t.polar_start_ns <= t.polar_end_ns
        );
        assert!(t.polar_end_ns <= t.publish_start_ns && t.publish_start_ns <= t.publish_end_ns, "{t:?}");
    }
    assert_eq!(seen1.lock().unwrap().polar.len(), 40);
}

#[test]
fn a_stalled_stage_drops_at_the_edge_and_never_blocks_acquisition() {
    // 30 fps real-time source, polar stage takes 100 ms per frame.
    let src = PatternSource::new(PatternOptions { frames: Some(30), realtime: true, ..PatternOptions::default() });
    let t0 = Instant::now();
    let (s, _) = run(
        Box::new(src),
        PipelineOptions { keep_records: true, ..PipelineOptions::default() },
        Duration::from_millis(100),
    );
    let elapsed = t0.elapsed();
    let h = &s.health;
    // The source delivered everything at its own pace: acquisition was never held up.
    assert_eq!(h.sources[0].delivered, 45, "30 pol + 15 TOF frames");
    assert!(h.edge_drops[0] > 10, "edge drops {:?}", h.edge_drops);
    assert!(s.frames < 20, "only some frames got through: {}", s.frames);
    assert_eq!(h.edge_frames[0], 30);
    assert!(elapsed < Duration::from_secs(4), "{elapsed:?}");
    // What got through is in order.
    let seqs: Vec<u64> = s.records.iter().map(|r| r.seq).collect();
    assert!(seqs.windows(2).all(|w| w[0] < w[1]), "{seqs:?}");
}

#[test]
fn health_reports_a_disconnect_and_the_reconnect() {
    let src = PatternSource::new(PatternOptions { frames: Some(60), realtime: true, ..PatternOptions::default() });
    let faulty = FaultySource::new(src, FaultPlan::parse("disconnect@20:600ms", 1).unwrap());
    let opts =
        PipelineOptions { health_period: Duration::from_millis(50), keep_records: true, ..PipelineOptions::default() };
    let (s, seen) = run(Box::new(faulty), opts, Duration::ZERO);
    let seen = seen.lock().unwrap();
    let states: Vec<SourceState> = seen.health.iter().map(|h| h.sources[0].state).collect();
    let first_disc =
        states.iter().position(|s| *s == SourceState::Disconnected).expect("health never said disconnected");
    assert!(states[first_disc..].contains(&SourceState::Streaming), "never streamed again: {states:?}");
    assert_eq!(s.health.sources[0].reconnects, 1);
    assert!(s.health.last_error.as_deref().unwrap_or("").contains("disconnect"));
    // Frames after the outage made it through without a restart.
    assert!(s.records.iter().any(|r| r.seq > 40));
}
