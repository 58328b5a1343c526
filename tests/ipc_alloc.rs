//! Heap allocations per `publish_polar` / `publish_stairs` / `publish_health`
//! / `publish_recon` in steady state, counted by a global allocator on the publishing thread,
//! with a live subscriber receiving every sample.
//!
//! Our code allocates nothing per frame. iceoryx2 0.10 itself allocates one
//! small `Rc` per loan (`SampleMutUninit::new` → `ChunkMutSharedState::new`,
//! the shared state its flatbuffer-capable samples carry) and frees it on
//! send: there is no loan API without it in 0.10. The test therefore allows
//! exactly that: at most one allocation of at most 128 bytes per publish,
//! freed again within the call. Anything more is a regression.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use iceoryx2::prelude::*;
use stairsense::ipc::{IpcConfig, IpcPublishers};
use stairsense::polar::planes::Products;
use stairsense_msgs::*;

struct Counting;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
    static FREES: Cell<u64> = const { Cell::new(0) };
    static LARGEST: Cell<usize> = const { Cell::new(0) };
}

/// What iceoryx2 0.10 allocates per loan (see the module doc).
const ICEORYX2_ALLOCS_PER_LOAN: u64 = 1;
const ICEORYX2_LOAN_ALLOC_MAX_BYTES: usize = 128;

// SAFETY: forwards to the system allocator; the bookkeeping touches only
// const-initialised thread locals (no allocation, no re-entrancy).
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCS.with(|a| a.set(a.get() + 1));
            LARGEST.with(|l| l.set(l.get().max(layout.size())));
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        if COUNTING.with(Cell::get) {
            FREES.with(|a| a.set(a.get() + 1));
        }
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCS.with(|a| a.set(a.get() + 1));
            FREES.with(|a| a.set(a.get() + 1));
            LARGEST.with(|l| l.set(l.get().max(new_size)));
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Count {
    allocs: u64,
    frees: u64,
    largest: usize,
}

fn counted<T>(f: impl FnOnce() -> T) -> (T, Count) {
    let (a0, f0) = (ALLOCS.with(Cell::get), FREES.with(Cell::get));
    LARGEST.with(|l| l.set(0));
    COUNTING.with(|c| c.set(true));
    let r = f();
    COUNTING.with(|c| c.set(false));
    let c = Count {
        allocs: ALLOCS.with(Cell::get) - a0,
        frees: FREES.with(Cell::get) - f0,
        largest: LARGEST.with(Cell::get),
    };
    (r, c)
}

#[test]
fn publish_allocates_nothing_per_frame() {
    const W: usize = 1224;
    const H: usize = 1024;
    let prefix = format!("sstest/{}/alloc/", std::process::id());
    let cfg = IpcConfig {
        prefix: prefix.clone(),
        node_name: "stairsense-alloc-test".into(),
        polar_max_subscribers: 1,
        polar_buffer: 2,
        max_subscribers: 2,
        ..IpcConfig::default()
    };
    assert_eq!((cfg.max_width, cfg.max_height), (W, H), "full-size frames");
    let pubs = IpcPublishers::new(&cfg).unwrap();

    // A subscriber on its own node, receiving everything (same process: the
    // allocator counts only the publishing calls).
    let node = NodeBuilder::new().signal_handling_mode(SignalHandlingMode::Disabled).create::<ipc::Service>().unwrap();
    let name = |s: &str| ServiceName::new(&service_name(&prefix, s)).unwrap();
    let polar_svc = node
        .service_builder(&name(SERVICE_POLAR))
        .publish_subscribe::<[f32]>()
        .user_header::<PolarHeader>()
        .open()
        .unwrap();
    let stairs_svc = node.service_builder(&name(SERVICE_STAIRS)).publish_subscribe::<StairsMsg>().open().unwrap();
    let health_svc = node.service_builder(&name(SERVICE_HEALTH)).publish_subscribe::<HealthMsg>().open().unwrap();
    let recon_svc = node
        .service_builder(&name(SERVICE_RECON))
        .publish_subscribe::<[f32]>()
        .user_header::<ReconHeader>()
        .open()
        .unwrap();
    let events_svc = node.service_builder(&name(SERVICE_EVENTS)).event().open().unwrap();
    let polar_sub = polar_svc.subscriber_builder().create().unwrap();
    let stairs_sub = stairs_svc.subscriber_builder().create().unwrap();
    let health_sub = health_svc.subscriber_builder().create().unwrap();
    let recon_sub = recon_svc.subscriber_builder().create().unwrap();
    let listener = events_svc.listener_builder().create().unwrap();

    let mut products = Products::new(W, H);
    for (i, v) in products.dop.iter_mut().enumerate() {
        *v = (i % 1000) as f32 / 1000.0;
    }
    let stairs = StairsMsg { step_count: 2, verdict: VERDICT_DOWNSTAIRS, ..StairsMsg::ZERO };
    let mut health = HealthMsg::ZERO;
    health.stage_count = 1;
    health.stages[0].set_name("polar");

    // The largest ROI the default config allows, with holes (0 and NaN) that
    // the publisher turns into NaN while it copies.
    let (rw, rh) = (cfg.recon_max_width, cfg.recon_max_height);
    assert_eq!((rw, rh), (640, 512), "default maximum ROI");
    let depth: Vec<f32> = (0..rw * rh)
        .map(|i| match i % 7 {
            0 => f32::NAN,
            1 => 0.0,
            k => 500.0 + (i % 3000) as f32 + k as f32,
        })
        .collect();
    let expected_valid = (0..rw * rh).filter(|i| i % 7 >= 2).count();
    let recon_base = ReconHeader {
        status: RECON_STATUS_DEGRADED,
        reason: RECON_REASON_NO_TOF,
        width: rw as u32,
        height: rh as u32,
        image_width: 1224,
        image_height: 1024,
        fx: 1400.0,
        fy: 1400.0,
        cx: 612.0,
        cy: 512.0,
        ..ReconHeader::ZERO
    };

    let mut per_frame = Vec::new();
    for seq in 0..60u64 {
        let header = PolarHeader { seq, capture_ns: monotonic_ns(), ..PolarHeader::ZERO };
        let stairs = StairsMsg { seq, ..stairs };
        let health = HealthMsg { seq, ..health };
        let (p, np) = counted(|| pubs.publish_polar(&header, &products));
        let (s, ns) = counted(|| pubs.publish_stairs(&stairs));
        let (h, nh) = counted(|| pubs.publish_health(&health));
        let recon = ReconHeader { seq, polar_seq: seq, ..recon_base };
        let (r, nr) = counted(|| pubs.publish_recon(&recon, &depth));
        let (p, s, h, r) = (p.unwrap(), s.unwrap(), h.unwrap(), r.unwrap());
        assert_eq!((p.subscribers, s.subscribers, h.subscribers, r.subscribers, p.listeners), (1, 1, 1, 1, 1));
        per_frame.push([np, ns, nh, nr]);

        let sample = polar_sub.receive().unwrap().unwrap();
        assert_eq!(sample.user_header().seq, seq);
        assert_eq!(sample.payload().len(), 3 * W * H);
        assert_eq!(sample.payload()[W * H + 999], 0.999);
        drop(sample);
        assert_eq!(stairs_sub.receive().unwrap().unwrap().payload().seq, seq);
        assert_eq!(health_sub.receive().unwrap().unwrap().payload().stages[0].name_str(), "polar");
        let sample = recon_sub.receive().unwrap().unwrap();
        assert_eq!(sample.user_header().seq, seq);
        assert_eq!(sample.payload().len(), rw * rh);
        assert_eq!(sample.user_header().valid_count as usize, expected_valid);
        assert!(sample.payload()[1].is_nan() && sample.payload()[2] == depth[2]);
        drop(sample);
        let mut ids = Vec::new();
        listener.try_wait(|e| ids.push(e.id.as_value())).unwrap();
        assert_eq!(ids.len(), 4, "one event per publish: {ids:?}");
    }
    // The first frames may set up connections (iceoryx2 connects lazily).
    let steady = &per_frame[10..];
    for (k, calls) in steady.iter().enumerate() {
        for (c, what) in calls.iter().zip(["publish_polar", "publish_stairs", "publish_health", "publish_recon"]) {
            assert!(
                c.allocs <= ICEORYX2_ALLOCS_PER_LOAN
                    && c.frees == c.allocs
                    && c.largest <= ICEORYX2_LOAN_ALLOC_MAX_BYTES,
                "{what}, frame {}: {c:?} (budget: iceoryx2's {ICEORYX2_ALLOCS_PER_LOAN} loan allocation \
                 of <= {ICEORYX2_LOAN_ALLOC_MAX_BYTES} B, freed in the call); all frames: {per_frame:?}",
                k + 10
            );
        }
    }
    println!("steady-state allocations per call [polar, stairs, health, recon]: {:?}", steady[0]);
}
