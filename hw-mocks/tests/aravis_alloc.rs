//! The MER-502 driver allocates nothing per frame in steady state: a counting
//! global allocator while frames stream from libaravis's fake camera.
//! (libaravis and GLib allocate through malloc, not Rust's allocator: what is
//! counted is the driver's own code.)

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Duration;

use stairsense_drivers::{FrameSource, StreamId};
use stairsense_hw_mocks::aravis_fake::FakeMer502;

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);
static ARMED: AtomicBool = AtomicBool::new(false);
/// crossbeam-channel's one-time waiter state (a thread's first block, a
/// channel side's first waiter): bounded separately, as in tests/pipeline_alloc.rs.
static LAZY: AtomicU64 = AtomicU64::new(0);
static FIRST_OFFENDER: Mutex<Option<String>> = Mutex::new(None);
thread_local! { static IN_HOOK: Cell<bool> = const { Cell::new(false) }; }

fn count() {
    if !ARMED.load(Ordering::Relaxed) {
        return;
    }
    if IN_HOOK.with(|c| c.replace(true)) {
        return;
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

#[test]
fn streaming_from_the_fake_camera_allocates_nothing_per_frame() {
    let dump = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("dumps/upstairs.mcap");
    let fake = FakeMer502::from_dump(&dump, StreamId::PolLeft, "ALLOC502").unwrap();
    let mut src = fake.source(fake.options(60.0), StreamId::PolLeft);
    src.start().unwrap();
    let mut next = || loop {
        match src.next_frame(Duration::from_secs(2)) {
            Ok(f) => return f,
            Err(e) if e.is_transient() => continue,
            Err(e) => panic!("{e}"),
        }
    };
    // Warm-up: the driver makes one ArvBuffer per pool buffer as each first comes round.
    for _ in 0..20 {
        drop(next());
    }
    ARMED.store(true, Ordering::Relaxed);
    let mut frames = 0;
    for _ in 0..60 {
        let f = next();
        std::hint::black_box(f.data()[0]);
        frames += 1;
    }
    ARMED.store(false, Ordering::Relaxed);
    let stats = src.stats();
    src.stop().unwrap();
    let first = FIRST_OFFENDER.lock().unwrap().take().unwrap_or_default();
    let n = ALLOCS.load(Ordering::Relaxed);
    assert_eq!(n, 0, "{n} allocations over {frames} frames; the first:\n{first}");
    assert!(LAZY.load(Ordering::Relaxed) <= 4);
    assert_eq!(stats.incomplete, 0);
}
