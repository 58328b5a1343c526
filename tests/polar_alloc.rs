//! The frame path allocates nothing after set-up: a counting global allocator
//! watches `PolarPipeline::process` over many frames, every method, several
//! formats, on a multi-threaded pool. One test in this binary, so nothing
//! else allocates concurrently, except the test harness's own main thread:
//! it files the running test in a map after spawning it, and on a loaded
//! machine that can land inside the measured loop. Its allocations are not
//! counted (the frame path never runs on it).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use stairsense::polar::unpack::pack_mono12p;
use stairsense::polar::{Method, PolarConfig, PolarPipeline, RawView, ZenithModel};
use stairsense_drivers::{MosaicLayout, PixelFormat};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);
/// Set when the test runs on a thread of its own: the harness's "main" thread is then not counted.
static SKIP_MAIN: AtomicBool = AtomicBool::new(false);

fn count() {
    if SKIP_MAIN.load(Ordering::SeqCst) && std::thread::current().name() == Some("main") {
        return;
    }
    ALLOCS.fetch_add(1, Ordering::SeqCst);
}

// SAFETY: forwards to the system allocator, only counting calls.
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
static GLOBAL: Counting = Counting;

#[test]
fn no_allocation_per_frame() {
    SKIP_MAIN.store(std::thread::current().name() != Some("main"), Ordering::SeqCst);
    let (w, h) = (256usize, 128usize);
    let px: Vec<u16> = (0..w * h).map(|i| ((i * 37) % 4096) as u16).collect();
    let mono8: Vec<u8> = px.iter().map(|&p| (p >> 4) as u8).collect();
    let mono12p = pack_mono12p(&px);
    let raw8 = RawView::new(&mono8, w as u32, h as u32, PixelFormat::Mono8, MosaicLayout::IMX250MZR).unwrap();
    let raw12 = RawView::new(&mono12p, w as u32, h as u32, PixelFormat::Mono12p, MosaicLayout::IMX250MZR).unwrap();
    let zen = ZenithModel::new(1.5).unwrap();
    let mut zenith = vec![0.0f32; w * h];
    let mut mask = vec![0u8; w * h];
    for threads in [1, 2, 3] {
        let mut p = PolarPipeline::new(PolarConfig::all(w, h, threads)).unwrap();
        // Warm-up: first touches, lazy statics (CPU feature detection).
        for raw in [&raw8, &raw12] {
            for m in Method::ALL {
                p.process(raw, m).unwrap();
            }
        }
        let before = ALLOCS.load(Ordering::SeqCst);
        for _ in 0..20 {
            for raw in [&raw8, &raw12] {
                for m in Method::ALL {
                    let out = p.process(raw, m).unwrap();
                    if m == Method::Bilinear {
                        mask.copy_from_slice(&out.mask);
                        zen.zenith_plane(&out.dop, &mut zenith, &mut mask).unwrap();
                    }
                }
                p.demosaic(raw, Method::Newton).unwrap();
            }
        }
        let after = ALLOCS.load(Ordering::SeqCst);
        assert_eq!(after - before, 0, "{threads} threads: {} allocations in the frame loop", after - before);
    }
}
