//! No heap allocation per frame in steady state: a counting global allocator
//! over the whole process while the pipeline runs a zero-allocation source.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use stairsense::pipeline::{
    FrameRecord, HealthSnapshot, OutputSink, Pipeline, PipelineOptions, PolarSink, SinkError, StageTimes,
};
use stairsense::polar::Products;
use stairsense_drivers::FrameMeta;
use stairsense_hw_mocks::pattern::{PatternOptions, PatternSource};

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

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
    let (a0, f0) = (ALLOCS.load(Ordering::Relaxed), DONE.load(Ordering::Relaxed));
    while DONE.load(Ordering::Relaxed) < 350 {
        std::thread::sleep(Duration::from_millis(1));
    }
    let (a1, f1) = (ALLOCS.load(Ordering::Relaxed), DONE.load(Ordering::Relaxed));
    let summary = p.wait().unwrap();
    assert_eq!(summary.frames, 400);
    assert!(f1 - f0 >= 300);
    assert_eq!(a1 - a0, 0, "{} allocations over {} frames in steady state", a1 - a0, f1 - f0);
}
