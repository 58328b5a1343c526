//! No heap allocation per frame in steady state: a counting global allocator
//! over the whole process while the pipeline runs a zero-allocation source.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use stairsense::pipeline::{
    FrameRecord, HealthSnapshot, OutputSink, Pipeline, PipelineOptions, PolarSink, SinkError, StageTimes,
};
use stairsense::polar::Products;
use stairsense_drivers::FrameMeta;
use stairsense_hw_mocks::alloc_probe::{self, CountingAlloc};
use stairsense_hw_mocks::pattern::{PatternOptions, PatternSource};

// crossbeam's one-time waiter state is bounded separately (see alloc_probe).
#[global_allocator]
static A: CountingAlloc = CountingAlloc;

/// Counts frames; allocates nothing.
struct Probe(&'static AtomicU64);

impl PolarSink for Probe {
    fn publish(&mut self, _: &FrameMeta, _: &StageTimes, p: &Products) -> Result<(), SinkError> {
        std::hint::black_box(p.dop[0]);
        Ok(())
    }
}
impl OutputSink for Probe {
    fn frame(&mut self, _: &FrameRecord) -> Result<(), SinkError> {
        self.0.fetch_add(1, Ordering::Relaxed);
        Ok(())
    }
    fn health(&mut self, h: &HealthSnapshot) -> Result<(), SinkError> {
        std::hint::black_box(h.published);
        Ok(())
    }
}

static DONE: AtomicU64 = AtomicU64::new(0);

#[test]
fn steady_state_allocates_nothing_per_frame() {
    // 400 frames at 200 fps in real time, health at 20 Hz (health is periodic, and must not allocate either).
    let src = PatternSource::new(PatternOptions {
        frames: Some(400),
        realtime: true,
        period: Duration::from_millis(5),
        ..PatternOptions::default()
    });
    let opts =
        PipelineOptions { health_period: Duration::from_millis(50), lossless: true, ..PipelineOptions::default() };
    let p = Pipeline::start(
        vec![Box::new(src)],
        opts,
        Box::new(|| Ok(Box::new(Probe(&DONE)) as Box<dyn PolarSink>)),
        Box::new(|| Ok(Box::new(Probe(&DONE)) as Box<dyn OutputSink>)),
    )
    .unwrap();
    // Warm-up: first frames set up buffers, thread-locals and histograms.
    while DONE.load(Ordering::Relaxed) < 50 {
        std::thread::sleep(Duration::from_millis(1));
    }
    let (a0, f0) = (alloc_probe::counts().0, DONE.load(Ordering::Relaxed));
    alloc_probe::arm();
    while DONE.load(Ordering::Relaxed) < 350 {
        std::thread::sleep(Duration::from_millis(1));
    }
    alloc_probe::disarm();
    let (a1, f1) = (alloc_probe::counts().0, DONE.load(Ordering::Relaxed));
    let summary = p.wait().unwrap();
    assert_eq!(summary.frames, 400);
    assert!(f1 - f0 >= 300);
    let first = alloc_probe::first_offender();
    assert_eq!(a1 - a0, 0, "{} allocations over {} frames in steady state; the first:\n{first}", a1 - a0, f1 - f0);
    // 4 pipeline threads × (their context + the channel sides they block on).
    let lazy = alloc_probe::counts().1;
    assert!(lazy <= 12, "{lazy} lazy crossbeam waiter allocations: more than one per thread and channel side");
}
