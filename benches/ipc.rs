//! IPC benchmarks (iceoryx2, `stairsense::ipc`).
//!
//! 1. Percentile pass (printed to stdout, run by `cargo bench --bench ipc`):
//!    publish→receive latency of a `stairs` message, subscriber on another
//!    thread with its own node, two ways: polling `receive()` (a control
//!    loop that checks for a new verdict every cycle: the transport alone),
//!    and blocked in a WaitSet on the `events` listener (the way `stairsense
//!    listen` waits: transport + the kernel's wake-up of a sleeping thread).
//!    Latency = receive `CLOCK_MONOTONIC` − the message's `publish_ns`.
//!    Messages are paced (one every `STAIRSENSE_IPC_PERIOD_US`, default
//!    200 µs) so that it measures latency, not queueing. Target: p99 ≤ 50 µs.
//!    Also the per-call cost of `publish_polar` for a full 1224×1024×3 frame
//!    and of `publish_recon` for the largest default ROI (640×512 f32, 1/7
//!    holes: the copy, NaN normalisation and stats pass).
//! 2. Criterion means: `publish_stairs`, `publish_polar` (full and half size).
//!
//! `STAIRSENSE_IPC_SAMPLES` sets the latency sample count (default 20000).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use criterion::{BenchmarkId, Criterion, Throughput};
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use stairsense::ipc::{IpcConfig, IpcPublishers};
use stairsense::polar::planes::Products;
use stairsense_msgs::*;

fn prefix(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!("ssbench/{}/{tag}/{}/", std::process::id(), N.fetch_add(1, Ordering::Relaxed))
}

fn env_usize(k: &str, default: usize) -> usize {
    std::env::var(k).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

fn pct(sorted: &[u64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() as f64 - 1.0) * p / 100.0).round() as usize;
    sorted[i.min(sorted.len() - 1)] as f64 / 1e3
}

fn report(name: &str, mut ns: Vec<u64>) -> (f64, f64) {
    ns.sort_unstable();
    let (p50, p90, p99, p999) = (pct(&ns, 50.0), pct(&ns, 90.0), pct(&ns, 99.0), pct(&ns, 99.9));
    let max = ns.last().copied().unwrap_or(0) as f64 / 1e3;
    println!(
        "{name}: n={} p50={p50:.1} us p90={p90:.1} us p99={p99:.1} us p99.9={p999:.1} us max={max:.1} us",
        ns.len()
    );
    (p50, p99)
}

/// How the subscriber waits for the next sample.
#[derive(Clone, Copy, PartialEq)]
enum Wait {
    Poll,
    WaitSet,
}

/// Subscriber thread: own node, polling or in a WaitSet on the events
/// listener; records `monotonic_ns() - publish_ns` of every stairs sample.
fn latency_subscriber(prefix: String, n: usize, ready: Arc<AtomicBool>, wait: Wait) -> Vec<u64> {
    let mut lat = Vec::with_capacity(n);
    let node = NodeBuilder::new().signal_handling_mode(SignalHandlingMode::Disabled).create::<ipc::Service>().unwrap();
    let name = |s: &str| ServiceName::new(&service_name(&prefix, s)).unwrap();
    let stairs = node.service_builder(&name(SERVICE_STAIRS)).publish_subscribe::<StairsMsg>().open().unwrap();
    let events = node.service_builder(&name(SERVICE_EVENTS)).event().open().unwrap();
    let listener = events.listener_builder().create().unwrap();
    let sub = stairs.subscriber_builder().create().unwrap();
    let waitset =
        WaitSetBuilder::new().signal_handling_mode(SignalHandlingMode::Disabled).create::<ipc::Service>().unwrap();
    let guard = waitset.attach_notification(&listener).unwrap();
    ready.store(true, Ordering::Release);
    let deadline = Instant::now() + Duration::from_secs(120);
    if wait == Wait::Poll {
        while lat.len() < n && Instant::now() < deadline {
            while let Ok(Some(s)) = sub.receive() {
                let now = monotonic_ns();
                lat.push(now.saturating_sub(s.payload().publish_ns));
            }
            std::hint::spin_loop();
        }
        return lat;
    }
    while lat.len() < n && Instant::now() < deadline {
        let r = waitset
            .wait_and_process_once_with_timeout(
                |id| {
                    if id.has_event_from(&guard) {
                        let _ = listener.try_wait(|_| {});
                        while let Ok(Some(s)) = sub.receive() {
                            let now = monotonic_ns();
                            lat.push(now.saturating_sub(s.payload().publish_ns));
                        }
                    }
                    CallbackProgression::Continue
                },
                Duration::from_millis(500),
            )
            .unwrap();
        if r != WaitSetRunResult::AllEventsHandled {
            break;
        }
    }
    lat
}

fn percentile_pass() {
    let n = env_usize("STAIRSENSE_IPC_SAMPLES", 20_000);
    let period = Duration::from_micros(env_usize("STAIRSENSE_IPC_PERIOD_US", 200) as u64);
    let cores = std::thread::available_parallelism().map(|c| c.get()).unwrap_or(1);
    println!("--- ipc percentile pass ({cores} cores; stairs message {} B) ---", std::mem::size_of::<StairsMsg>());

    for (wait, what) in [(Wait::Poll, "polling receive()"), (Wait::WaitSet, "WaitSet wake-up")] {
        stairs_latency(n, period, wait, what);
    }
    polar_cost();
    recon_cost();
}

/// `stairs`: publish -> receive latency, subscriber on another thread.
fn stairs_latency(n: usize, period: Duration, wait: Wait, what: &str) {
    let p = prefix("latency");
    let cfg = IpcConfig {
        prefix: p.clone(),
        max_width: 64,
        max_height: 48,
        subscriber_buffer: 64,
        history: 0,
        ..IpcConfig::default()
    };
    let pubs = IpcPublishers::new(&cfg).unwrap();
    let ready = Arc::new(AtomicBool::new(false));
    let sub = {
        let (p, ready) = (p.clone(), ready.clone());
        std::thread::spawn(move || latency_subscriber(p, n, ready, wait))
    };
    while !ready.load(Ordering::Acquire) {
        std::thread::sleep(Duration::from_millis(1));
    }
    let mut msg = StairsMsg { verdict: VERDICT_UPSTAIRS, step_count: 4, ..StairsMsg::ZERO };
    let mut publish_cost = Vec::with_capacity(n);
    let mut next = Instant::now();
    for seq in 0..n as u64 {
        msg.seq = seq;
        msg.capture_ns = monotonic_ns();
        let t = Instant::now();
        pubs.publish_stairs(&msg).unwrap();
        publish_cost.push(t.elapsed().as_nanos() as u64);
        next += period;
        // Sleep most of the period, spin the rest: regular pacing without a busy core.
        let now = Instant::now();
        if next > now + Duration::from_micros(100) {
            std::thread::sleep(next - now - Duration::from_micros(80));
        }
        while Instant::now() < next {
            std::hint::spin_loop();
        }
    }
    let lat = sub.join().unwrap();
    let got = lat.len();
    let (_, p99) = report(&format!("stairs publish->receive latency ({what}, other thread)"), lat);
    println!("  received {got}/{n}; target p99 <= 50 us: {}", if p99 <= 50.0 { "met" } else { "NOT met" });
    report("publish_stairs call (loan + write + send + notify)", publish_cost);
}

/// `polar`: cost of publishing a full 1224x1024x3 f32 frame (15 MB copied into shm).
fn polar_cost() {
    let p = prefix("polar");
    let cfg = IpcConfig { prefix: p, polar_max_subscribers: 1, polar_buffer: 2, ..IpcConfig::default() };
    let pubs = IpcPublishers::new(&cfg).unwrap();
    let products = Products::new(cfg.max_width, cfg.max_height);
    let mut cost = Vec::new();
    for seq in 0..env_usize("STAIRSENSE_IPC_POLAR_FRAMES", 200) as u64 {
        let h = PolarHeader { seq, ..PolarHeader::ZERO };
        let t = Instant::now();
        pubs.publish_polar(&h, &products).unwrap();
        cost.push(t.elapsed().as_nanos() as u64);
    }
    report(
        &format!(
            "publish_polar {}x{}x3 f32 ({:.1} MB)",
            cfg.max_width,
            cfg.max_height,
            products.width as f64 * products.height as f64 * 12.0 / 1e6
        ),
        cost,
    );
}

/// `recon`: cost of publishing the largest default depth map (640x512 f32, 1.3 MB).
fn recon_cost() {
    let p = prefix("recon");
    let cfg = IpcConfig { prefix: p, recon_max_subscribers: 1, recon_buffer: 2, ..IpcConfig::default() };
    let pubs = IpcPublishers::new(&cfg).unwrap();
    let (w, h) = (cfg.recon_max_width, cfg.recon_max_height);
    let depth: Vec<f32> = (0..w * h).map(|i| if i % 7 == 0 { f32::NAN } else { 500.0 + (i % 3000) as f32 }).collect();
    let mut cost = Vec::new();
    for seq in 0..env_usize("STAIRSENSE_IPC_RECON_FRAMES", 500) as u64 {
        let hdr = ReconHeader { seq, status: RECON_STATUS_OK, width: w as u32, height: h as u32, ..ReconHeader::ZERO };
        let t = Instant::now();
        pubs.publish_recon(&hdr, &depth).unwrap();
        cost.push(t.elapsed().as_nanos() as u64);
    }
    report(&format!("publish_recon {w}x{h} f32 ({:.1} MB)", (w * h * 4) as f64 / 1e6), cost);
}

fn criterion_benches(c: &mut Criterion) {
    let p = prefix("criterion");
    let cfg = IpcConfig { prefix: p, polar_max_subscribers: 1, polar_buffer: 2, ..IpcConfig::default() };
    let pubs = IpcPublishers::new(&cfg).unwrap();
    let mut g = c.benchmark_group("ipc");
    let msg = StairsMsg { verdict: VERDICT_UPSTAIRS, ..StairsMsg::ZERO };
    g.bench_function("publish_stairs", |b| b.iter(|| pubs.publish_stairs(std::hint::black_box(&msg)).unwrap()));
    g.sample_size(20);
    for (w, h) in [(cfg.max_width, cfg.max_height), (cfg.max_width / 2, cfg.max_height / 2)] {
        let products = Products::new(w, h);
        g.throughput(Throughput::Bytes((w * h * 12) as u64));
        let hdr = PolarHeader::ZERO;
        g.bench_with_input(BenchmarkId::new("publish_polar", format!("{w}x{h}")), &products, |b, p| {
            b.iter(|| pubs.publish_polar(&hdr, p).unwrap())
        });
    }
    g.finish();
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let listing = args.iter().any(|a| a == "--list");
    let benching = args.iter().any(|a| a == "--bench");
    if benching && !listing {
        percentile_pass();
    }
    let mut c = Criterion::default().configure_from_args();
    criterion_benches(&mut c);
    c.final_summary();
}
