//! No heap allocation per frame in steady state: a counting global allocator
//! over the whole process while the pipeline runs a zero-allocation source.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Duration;

use stairsense::pipeline::{
    FrameRecord, HealthSnapshot, OutputSink, Pipeline, PipelineOptions, PolarSink, SinkError, StageTimes,
};
use stairsense::polar::Products;
use stairsense_drivers::FrameMeta;
use stairsense_hw_mocks::pattern::{PatternOptions, PatternSource};

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);
/// While armed, every allocation is classified by its backtrace.
static ARMED: AtomicBool = AtomicBool::new(false);
/// crossbeam-channel's lazily made waiter state: a thread's `Context` the
/// first time it blocks, and a channel's waiter list the first time a side
/// blocks on it. Both happen once (per thread, per channel side) whenever
/// blocking first occurs, which on a loaded machine can be after warm-up.
/// They are counted apart and bounded; anything else fails the test.
static LAZY: AtomicU64 = AtomicU64::new(0);
static FIRST_OFFENDER: Mutex<Option<String>> = Mutex::new(None);
thread_local! { static IN_HOOK: Cell<bool> = const { Cell::new(false) }; }

fn count() {
    if !ARMED.load(Ordering::Relaxed) {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        return;
    }
    if IN_HOOK.with(|c| c.replace(true)) {
        return; // the hook's own allocations
    }
    let bt = std::backtrace::Backtrace::force_capture().to_string();
    if bt.contains("crossbeam_channel::context::Inner") || bt.contains("crossbeam_channel::waker::Entry") {
        LAZY.fetch_add(1, Ordering::Relaxed);
    } else {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        if let Ok(mut first) = FIRST_OFFENDER.lock() {
            first.get_or_insert(bt);
        }
    }
    IN_HOOK.with(|c| c.set(false));
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count();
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
    ARMED.store(true, Ordering::Relaxed);
    while DONE.load(Ordering::Relaxed) < 350 {
        std::thread::sleep(Duration::from_millis(1));
    }
    let (a1, f1) = (ALLOCS.load(Ordering::Relaxed), DONE.load(Ordering::Relaxed));
    ARMED.store(false, Ordering::Relaxed);
    let summary = p.wait().unwrap();
    assert_eq!(summary.frames, 400);
    assert!(f1 - f0 >= 300);
    let first = FIRST_OFFENDER.lock().unwrap().take().unwrap_or_default();
    assert_eq!(a1 - a0, 0, "{} allocations over {} frames in steady state; the first:\n{first}", a1 - a0, f1 - f0);
    // 4 pipeline threads × (their context + the channel sides they block on).
    let lazy = LAZY.load(Ordering::Relaxed);
    assert!(lazy <= 12, "{lazy} lazy crossbeam waiter allocations: more than one per thread and channel side");
}
