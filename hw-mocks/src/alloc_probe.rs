//! Test support for "no heap allocation per frame": a counting global
//! allocator. While armed, every allocation is attributed by its backtrace;
//! crossbeam-channel's one-time waiter state (a thread's `Context` the first
//! time it blocks, a channel side's waiter list the first time it gets a
//! waiter) is counted apart, because on a loaded machine it can happen after
//! warm-up. The test harness's main thread (libtest filing the running
//! test) is not the frame path and is not counted. Install it in a test binary with
//! `#[global_allocator] static A: CountingAlloc = CountingAlloc;`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Mutex;

/// The counting allocator (System underneath).
pub struct CountingAlloc;

static ARMED: AtomicBool = AtomicBool::new(false);
static ALLOCS: AtomicU64 = AtomicU64::new(0);
static LAZY: AtomicU64 = AtomicU64::new(0);
static FIRST_OFFENDER: Mutex<Option<String>> = Mutex::new(None);
thread_local! { static IN_HOOK: Cell<bool> = const { Cell::new(false) }; }

fn count() {
    if !ARMED.load(Ordering::Relaxed) || IN_HOOK.with(|c| c.replace(true)) {
        return; // not armed, or the hook's own allocations
    }
    let bt = std::backtrace::Backtrace::force_capture().to_string();
    if bt.contains("test::run_tests") {
        // The test harness's own main thread filing the running test (late on a loaded machine).
    } else if bt.contains("crossbeam_channel::context::Inner") || bt.contains("crossbeam_channel::waker::Entry") {
        LAZY.fetch_add(1, Ordering::Relaxed);
    } else {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        if let Ok(mut first) = FIRST_OFFENDER.lock() {
            first.get_or_insert(bt);
        }
    }
    IN_HOOK.with(|c| c.set(false));
}

// SAFETY: forwards to System; counting has no effect on the allocation.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        // SAFETY: the caller's contract, passed on.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: the caller's contract, passed on.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count();
        // SAFETY: the caller's contract, passed on.
        unsafe { System.realloc(p, l, n) }
    }
}

/// Starts attributing allocations.
pub fn arm() {
    ARMED.store(true, Ordering::Relaxed);
}

/// Stops attributing allocations.
pub fn disarm() {
    ARMED.store(false, Ordering::Relaxed);
}

/// Allocations while armed: (counted, crossbeam's one-time waiter state).
pub fn counts() -> (u64, u64) {
    (ALLOCS.load(Ordering::Relaxed), LAZY.load(Ordering::Relaxed))
}

/// The backtrace of the first counted allocation (empty when none).
pub fn first_offender() -> String {
    FIRST_OFFENDER.lock().ok().and_then(|mut f| f.take()).unwrap_or_default()
}
