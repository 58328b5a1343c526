//! The DCAM550 SDK backend allocates nothing per frame in steady state: a
//! counting global allocator while depth and IR stream from the fake SDK.
//! (The fake is a separate cdylib with its own allocator: what is counted is
//! the driver's own code.)

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Duration;

use common::{next_frame_within, Fake};
use stairsense_drivers::FrameSource;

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
fn streaming_from_the_fake_sdk_allocates_nothing_per_frame() {
    let fake = Fake::acquire();
    fake.set_fast(false);
    let mut src = fake.open_started();
    for _ in 0..20 {
        drop(next_frame_within(&mut src, Duration::from_secs(3)));
    }
    ARMED.store(true, Ordering::Relaxed);
    for _ in 0..40 {
        let f = next_frame_within(&mut src, Duration::from_secs(3));
        std::hint::black_box(f.data()[0]);
    }
    ARMED.store(false, Ordering::Relaxed);
    let stats = src.stats();
    drop(src);
    let first = FIRST_OFFENDER.lock().unwrap().take().unwrap_or_default();
    let n = ALLOCS.load(Ordering::Relaxed);
    assert_eq!(n, 0, "{n} allocations over 40 frames; the first:\n{first}");
    assert!(LAZY.load(Ordering::Relaxed) <= 4);
    assert_eq!(stats.incomplete, 0);
}
