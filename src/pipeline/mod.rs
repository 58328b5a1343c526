//! The staged pipeline: acquisition → pairing → polarization → depth →
//! output, on named threads joined by bounded queues.
//!
//! - The camera edge is one bounded queue that every acquisition thread feeds;
//!   when it is full the oldest frame is dropped (and counted) so a camera is
//!   never blocked. In `lossless` mode (deterministic fast replay) it blocks instead.
//! - Frames move by value; a buffer returns to its driver's pool when the
//!   stage that consumed it drops it.
//! - Each result carries its capture time and every stage's start and end.
//! - Sinks are built inside the thread that uses them (iceoryx2 ports are not `Send`).

pub mod pairing;
pub mod stats;

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicU8, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam_channel::{bounded, Receiver, RecvTimeoutError, Sender, TrySendError};
use serde::Serialize;
use stairsense_drivers::{Frame, FrameMeta, FrameSource, Rig, SourceError, SourceState, StreamId};
use stairsense_msgs::StairsMsg;

use crate::config::DetectorConfig;
use crate::depth::message::fill_stairs;
use crate::depth::{DepthAnalyzer, DepthOptions, DepthResult, Verdict};
use crate::detect::fusion::PlaneInput;
use crate::detect::stage::{DetectorState, LatestDetection};

use crate::flights::FlightBook;
use crate::polar::{Method, PolarConfig, PolarPipeline, Products, RawView, MASK_DARK, MASK_SATURATED};
use crate::recon::ReconStage;
use pairing::{Pair, Pairer, PairingStats};
pub use stairsense_msgs::monotonic_ns;
pub use stats::{LatencySummary, Stage, StageLatencies, StageTimes};

/// Pipeline settings (from the config's `[pipeline]`).
#[derive(Debug, Clone)]
pub struct PipelineOptions {
    pub pair_tolerance_ns: u64,
    /// How long a polarization frame may wait for its TOF partner (wall time).
    pub pair_wait_ns: u64,
    pub edge_depth: usize,
    pub stage_depth: usize,
    pub polar_threads: usize,
    pub health_period: Duration,
    /// Block at the camera edge instead of dropping (deterministic replay).
    pub lossless: bool,
    /// Keep every frame's record for the replay report.
    pub keep_records: bool,
    /// The rig: the depth stage needs the TOF model and `pol_from_tof`
    /// (without it stairs stay "unknown").
    pub rig: Option<Rig>,
    pub depth: DepthOptions,
    /// `[detector]`: without a model (or when it fails to load) the verdict
    /// is depth-only, said in health and the log.
    pub detector: DetectorConfig,
}

impl Default for PipelineOptions {
    fn default() -> Self {
        PipelineOptions {
            pair_tolerance_ns: 20_000_000,
            pair_wait_ns: 8_000_000,
            edge_depth: 2,
            stage_depth: 2,
            polar_threads: 1,
            health_period: Duration::from_millis(500),
            lossless: false,
            keep_records: false,
            rig: None,
            depth: DepthOptions::default(),
            detector: DetectorConfig::default(),
        }
    }
}

/// A sink failed; the frame's result is lost, the pipeline goes on.
#[derive(Debug, Clone, thiserror::Error)]
#[error("{sink}: {detail}")]
pub struct SinkError {
    pub sink: &'static str,
    pub detail: String,
}

/// Receives the polarization products (the `polar` service).
pub trait PolarSink {
    fn publish(&mut self, meta: &FrameMeta, times: &StageTimes, products: &Products) -> Result<(), SinkError>;
}

/// Receives per-frame results and health (the `stairs` and `health` services, reports).
pub trait OutputSink {
    fn frame(&mut self, record: &FrameRecord) -> Result<(), SinkError>;
    fn health(&mut self, health: &HealthSnapshot) -> Result<(), SinkError>;
}

pub type PolarSinkFactory = Box<dyn FnOnce() -> Result<Box<dyn PolarSink>, SinkError> + Send>;
pub type OutputSinkFactory = Box<dyn FnOnce() -> Result<Box<dyn OutputSink>, SinkError> + Send>;

/// What the pipeline found for one polarization frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FrameRecord {
    pub stream: StreamId,
    pub seq: u64,
    /// Host receive time of the frame (its capture time as the driver stamped it).
    pub capture_ns: u64,
    pub device_ts_ns: u64,
    pub tof_seq: Option<u64>,
    pub tof_capture_ns: Option<u64>,
    pub times: StageTimes,
    /// Mean DoP over valid pixels, and the valid fraction.
    pub mean_dop: f32,
    pub valid_fraction: f32,
    /// Median TOF depth of the paired frame, mm.
    pub tof_median_mm: Option<u16>,
    /// The polarization stage failed on this frame (bad payload, wrong format).
    pub polar_error: bool,
    /// The stairs result as published (the depth stage's latest, with the
    /// capture time of its TOF frame); `replay_report` writes it out.
    #[serde(skip)]
    pub stairs: StairsMsg,
    /// The TOF frame this record's stairs result was computed from.
    pub stairs_tof_seq: Option<u64>,
}

/// One source's health.
#[derive(Debug, Clone, Serialize)]
pub struct SourceHealth {
    pub name: String,
    pub state: SourceState,
    pub delivered: u64,
    pub dropped: u64,
    pub timeouts: u64,
    pub reconnects: u64,
}

/// What health reports.
#[derive(Debug, Clone, Serialize)]
pub struct HealthSnapshot {
    pub seq: u64,
    pub uptime_ns: u64,
    pub sources: Vec<SourceHealth>,
    /// Frames per stream that reached the edge, and that the edge dropped.
    pub edge_frames: [u64; 4],
    pub edge_drops: [u64; 4],
    pub bad_frames: u64,
    pub pairing: PairingStats,
    pub stages: Vec<(Stage, LatencySummary)>,
    pub published: u64,
    pub last_error: Option<String>,
    /// `stairsense_msgs::DETECTOR_*`.
    pub detector: u32,
    /// The reconstruction stage's state (`ReconHealth::OFF` without one).
    pub recon: crate::recon::ReconHealth,
}

/// Counters the threads share, lock-free except the rare last error.
struct Shared {
    stop: AtomicBool,
    sources: Vec<SourceCell>,
    edge_frames: [AtomicU64; 4],
    edge_drops: [AtomicU64; 4],
    bad_frames: AtomicU64,
    paired: AtomicU64,
    unpaired_pol: AtomicU64,
    unpaired_tof: AtomicU64,
    unpaired_right: AtomicU64,
    published: AtomicU64,
    last_error: Mutex<Option<String>>,
    detector: AtomicU64,
    started_ns: u64,
}

struct SourceCell {
    name: String,
    state: AtomicU8,
    delivered: AtomicU64,
    dropped: AtomicU64,
    timeouts: AtomicU64,
    reconnects: AtomicU64,
}

const STATES: [SourceState; 6] = [
    SourceState::Idle,
    SourceState::Streaming,
    SourceState::Stalled,
    SourceState::Disconnected,
    SourceState::Reconnecting,
    SourceState::Ended,
];

fn state_code(s: SourceState) -> u8 {
    STATES.iter().position(|x| *x == s).unwrap_or(0) as u8
}

impl Shared {
    fn error(&self, msg: String) {
        if let Ok(mut g) = self.last_error.lock() {
            *g = Some(msg);
        }
    }

    fn set_pairing(&self, p: &PairingStats) {
        self.paired.store(p.paired, Ordering::Relaxed);
        self.unpaired_pol.store(p.unpaired_pol, Ordering::Relaxed);
        self.unpaired_tof.store(p.unpaired_tof, Ordering::Relaxed);
        self.unpaired_right.store(p.unpaired_right, Ordering::Relaxed);
    }

    fn progress(&self) -> u64 {
        self.published.load(Ordering::Relaxed)
    }
}

/// Why the pipeline could not start.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error("starting thread `{name}`: {source}")]
    Spawn { name: String, source: std::io::Error },
    #[error("source {name}: {source}")]
    Source { name: String, source: SourceError },
    #[error(transparent)]
    Sink(#[from] SinkError),
    #[error("latency histograms: {0}")]
    Histogram(#[from] hdrhistogram::CreationError),
}

/// The end-of-run summary.
#[derive(Debug, Clone, Serialize)]
pub struct PipelineSummary {
    pub frames: u64,
    pub health: HealthSnapshot,
    pub records: Vec<FrameRecord>,
}

/// A running pipeline.
pub struct Pipeline {
    shared: Arc<Shared>,
    acquisition: Vec<JoinHandle<()>>,
    stages: Vec<JoinHandle<()>>,
    output: Option<JoinHandle<Result<PipelineSummary, PipelineError>>>,
}

/// A cheap handle for watchdogs and signal handlers.
#[derive(Clone)]
pub struct PipelineHandle {
    shared: Arc<Shared>,
}

impl PipelineHandle {
    /// Frames published so far: the watchdog pets only while this grows.
    pub fn progress(&self) -> u64 {
        self.shared.progress()
    }
    pub fn request_stop(&self) {
        self.shared.stop.store(true, Ordering::Relaxed);
    }
    /// True once every source has streamed at least one frame.
    pub fn all_streaming(&self) -> bool {
        self.shared.sources.iter().all(|s| s.delivered.load(Ordering::Relaxed) > 0)
    }
}

fn spawn<T: Send + 'static>(
    name: &str,
    f: impl FnOnce() -> T + Send + 'static,
) -> Result<JoinHandle<T>, PipelineError> {
    std::thread::Builder::new()
        .name(name.to_string())
        .spawn(f)
        .map_err(|source| PipelineError::Spawn { name: name.to_string(), source })
}

impl Pipeline {
    /// Starts every source and stage.
    pub fn start(
        sources: Vec<Box<dyn FrameSource>>,
        opts: PipelineOptions,
        polar_sink: PolarSinkFactory,
        output_sink: OutputSinkFactory,
    ) -> Result<Pipeline, PipelineError> {
        Pipeline::start_with(sources, opts, polar_sink, output_sink, None)
    }

    /// As `start`, with the reconstruction stage fed from the polar stage.
    pub fn start_with(
        sources: Vec<Box<dyn FrameSource>>,
        opts: PipelineOptions,
        polar_sink: PolarSinkFactory,
        output_sink: OutputSinkFactory,
        recon: Option<Arc<ReconStage>>,
    ) -> Result<Pipeline, PipelineError> {
        let shared = Arc::new(Shared {
            stop: AtomicBool::new(false),
            sources: sources
                .iter()
                .map(|s| SourceCell {
                    name: s.name().to_string(),
                    state: AtomicU8::new(0),
                    delivered: AtomicU64::new(0),
                    dropped: AtomicU64::new(0),
                    timeouts: AtomicU64::new(0),
                    reconnects: AtomicU64::new(0),
                })
                .collect(),
            edge_frames: Default::default(),
            edge_drops: Default::default(),
            bad_frames: AtomicU64::new(0),
            paired: AtomicU64::new(0),
            unpaired_pol: AtomicU64::new(0),
            unpaired_tof: AtomicU64::new(0),
            unpaired_right: AtomicU64::new(0),
            published: AtomicU64::new(0),
            last_error: Mutex::new(None),
            detector: AtomicU64::new(stairsense_msgs::DETECTOR_OFF as u64),
            started_ns: monotonic_ns(),
        });
        let edge_cap = opts.edge_depth.max(1) * 4;
        let (edge_tx, edge_rx) = bounded::<(Frame, u64)>(edge_cap);
        let (polar_tx, polar_rx) = bounded::<(Pair, StageTimes)>(opts.stage_depth.max(1));
        // The TOF frame goes to the depth stage as soon as the polar stage
        // takes its pair, the record once the polarization is decoded: the
        // two run side by side; one queue keeps them in order.
        let (depth_tx, depth_rx) = bounded::<ToDepth>(2 * opts.stage_depth.max(1));
        let (out_tx, out_rx) = bounded::<FrameRecord>(opts.stage_depth.max(1));

        // The products are the superpixel images: half the sensor in each direction.
        let (pw, ph) =
            opts.rig.as_ref().map_or((1224, 1024), |r| (r.pol_left.width as usize, r.pol_left.height as usize));
        let detector = DetectorState::from_config(&opts.detector, pw, ph);
        // Lossless replay: the same detections at the same frames on every run.
        let detector = Arc::new(if opts.lossless { detector.waiting() } else { detector });
        match &*detector {
            DetectorState::On(_) => shared.detector.store(stairsense_msgs::DETECTOR_ON as u64, Ordering::Relaxed),
            DetectorState::Off { reason } if opts.detector.model.is_some() => {
                shared.detector.store(stairsense_msgs::DETECTOR_FAILED as u64, Ordering::Relaxed);
                shared.error(format!("detector off: {reason} (depth-only)"));
            }
            DetectorState::Off { .. } => {}
        }
        let latencies = StageLatencies::new()?;
        let mut acquisition = Vec::new();
        for (i, mut src) in sources.into_iter().enumerate() {
            src.start().map_err(|source| PipelineError::Source { name: src.name().to_string(), source })?;
            let (tx, rx, sh, lossless) = (edge_tx.clone(), edge_rx.clone(), shared.clone(), opts.lossless);
            let name = format!("acq-{i}");
            acquisition.push(spawn(&name, move || acquire(src.as_mut(), i, &tx, &rx, &sh, lossless))?);
        }
        drop(edge_tx);
        let mut stages = Vec::new();
        {
            // Lossless (deterministic) replay pairs by capture time alone: a wall-clock
            // expiry would make the pairing depend on machine load.
            let wait = if opts.lossless { u64::MAX / 4 } else { opts.pair_wait_ns };
            let (sh, tol) = (shared.clone(), opts.pair_tolerance_ns);
            // Lossless replay with a stereo rig: a pair waits for its right frame
            // (see `pair_stage`); live, latency comes first and it never waits.
            let hold = opts.lossless && opts.rig.as_ref().is_some_and(|r| r.pol_right.is_some());
            stages.push(spawn("pairing", move || pair_stage(&edge_rx, &polar_tx, &sh, tol, wait, hold))?);
        }
        // The reconstruction refines the flights the depth stage fits.
        let flights = recon.as_ref().map(|r| r.flights());
        let recon_health = recon.clone();
        {
            let (sh, threads, det) = (shared.clone(), opts.polar_threads, detector.clone());
            stages.push(spawn("polar", move || {
                polar_stage(&polar_rx, &depth_tx, &sh, threads, polar_sink, &det, recon.as_deref())
            })?);
        }
        {
            let (sh, rig, depth, det) = (shared.clone(), opts.rig.clone(), opts.depth, detector.clone());
            stages.push(spawn("depth", move || {
                depth_stage(&depth_rx, &out_tx, &sh, rig, depth, &det, flights.as_deref())
            })?);
        }
        let sh = shared.clone();
        let output = spawn("publish", move || {
            output_stage(&out_rx, &sh, latencies, &opts, output_sink, recon_health.as_deref())
        })?;
        Ok(Pipeline { shared, acquisition, stages, output: Some(output) })
    }

    /// True once every stage has exited (sources ended, queues drained).
    pub fn is_finished(&self) -> bool {
        self.output.as_ref().is_none_or(|t| t.is_finished())
    }

    pub fn handle(&self) -> PipelineHandle {
        PipelineHandle { shared: self.shared.clone() }
    }

    /// Waits for the sources to end (or a stop request), drains the queues,
    /// and returns the summary.
    pub fn wait(mut self) -> Result<PipelineSummary, PipelineError> {
        for t in self.acquisition.drain(..) {
            let _ = t.join();
        }
        for t in self.stages.drain(..) {
            let _ = t.join();
        }
        match self.output.take().map(|t| t.join()) {
            Some(Ok(r)) => r,
            _ => Err(PipelineError::Sink(SinkError { sink: "publish", detail: "the output thread panicked".into() })),
        }
    }
}

/// Acquisition: pull frames, stamp them, push them over the edge.
fn acquire(
    src: &mut dyn FrameSource,
    index: usize,
    tx: &Sender<(Frame, u64)>,
    rx: &Receiver<(Frame, u64)>,
    sh: &Shared,
    lossless: bool,
) {
    let cell = &sh.sources[index];
    let mut warned_transient = false;
    loop {
        if sh.stop.load(Ordering::Relaxed) {
            break;
        }
        let res = src.next_frame(Duration::from_millis(100));
        cell.state.store(state_code(src.state()), Ordering::Relaxed);
        let frame = match res {
            Ok(f) => f,
            Err(SourceError::EndOfStream { .. }) => break,
            Err(e) if e.is_transient() => {
                if !matches!(e, SourceError::Timeout { .. }) {
                    // Warn once per outage; health carries the state meanwhile.
                    if !warned_transient {
                        tracing::warn!(source = src.name(), error = %e, "source interrupted");
                        warned_transient = true;
                    }
                    sh.error(e.to_string());
                }
                continue;
            }
            Err(e) => {
                tracing::error!(source = src.name(), error = %e, "source failed");
                sh.error(e.to_string());
                break;
            }
        };
        if warned_transient {
            tracing::info!(source = src.name(), "source streaming again");
            warned_transient = false;
        }
        let acquired_ns = monotonic_ns();
        let stats = src.stats();
        cell.delivered.store(stats.delivered, Ordering::Relaxed);
        cell.dropped.store(stats.dropped, Ordering::Relaxed);
        cell.timeouts.store(stats.timeouts, Ordering::Relaxed);
        cell.reconnects.store(stats.reconnects, Ordering::Relaxed);
        let stream = frame.meta.stream.index();
        sh.edge_frames[stream].fetch_add(1, Ordering::Relaxed);
        if lossless {
            if tx.send((frame, acquired_ns)).is_err() {
                break;
            }
            continue;
        }
        match tx.try_send((frame, acquired_ns)) {
            Ok(()) => {}
            Err(TrySendError::Disconnected(_)) => break,
            Err(TrySendError::Full(item)) => {
                // Newest wins: drop the oldest queued frame, then queue this one.
                if let Ok((old, _)) = rx.try_recv() {
                    sh.edge_drops[old.meta.stream.index()].fetch_add(1, Ordering::Relaxed);
                }
                if let Err(TrySendError::Full((f, _)) | TrySendError::Disconnected((f, _))) = tx.try_send(item) {
                    sh.edge_drops[f.meta.stream.index()].fetch_add(1, Ordering::Relaxed);
                }
            }
        }
    }
    cell.state.store(state_code(SourceState::Ended), Ordering::Relaxed);
    let _ = src.stop();
}

/// Pairs the polarization frames with TOF frames and attaches the right
/// camera's frame nearest in capture time (within the tolerance). The right
/// frames wait in a short ring: the pairer holds a left frame until its TOF
/// partner is known, and by then the next right frame has usually come.
/// With `hold_for_right` (lossless replay of a stereo rig) a pair whose right
/// frame has not come yet waits for it: until a right frame at least as late
/// arrives (attached if within the tolerance), or the next pair is ready, or
/// the end, so the output does not depend on which camera's frame a dump
/// stores first.
fn pair_stage(
    rx: &Receiver<(Frame, u64)>,
    tx: &Sender<(Pair, StageTimes)>,
    sh: &Shared,
    tolerance_ns: u64,
    wait_ns: u64,
    hold_for_right: bool,
) {
    let mut pairer = Pairer::new(tolerance_ns);
    // The right camera's latest frames, oldest first (their buffers go back
    // to the driver when they are dropped: the ring stays short).
    let mut rights: VecDeque<Frame> = VecDeque::with_capacity(RIGHT_RING);
    // A pair waiting for its right frame (only with `hold_for_right`).
    let mut held: Option<(Pair, StageTimes)> = None;
    // Acquisition times of pending frames, by stream and seq (bounded by the pairer).
    let mut acquired: [(u64, u64); pairing::PENDING * 2] = [(u64::MAX, 0); pairing::PENDING * 2];
    let mut slot = 0usize;
    let near = |r: &Frame, pol: &Frame| r.meta.host_rx_ns.abs_diff(pol.meta.host_rx_ns) <= tolerance_ns;
    let forward = |mut pair: Pair,
                   acquired: &[(u64, u64)],
                   rights: &mut VecDeque<Frame>,
                   held: &mut Option<(Pair, StageTimes)>,
                   unpaired_right: &mut u64| {
        let t = pair.pol.meta.host_rx_ns;
        let best = rights
            .iter()
            .enumerate()
            .filter(|(_, r)| near(r, &pair.pol))
            .min_by_key(|(_, r)| r.meta.host_rx_ns.abs_diff(t))
            .map(|(k, _)| k);
        if let Some(k) = best {
            // The older ones can match no later left frame: their buffers go back now.
            rights.drain(..k);
            *unpaired_right += k as u64;
            pair.right = rights.pop_front();
        }
        let start = monotonic_ns();
        let acq = acquired.iter().find(|(seq, _)| *seq == pair.pol.meta.seq).map_or(start, |(_, t)| *t);
        let times =
            StageTimes { acquired_ns: acq, pairing_start_ns: start, pairing_end_ns: start, ..StageTimes::default() };
        // Order is kept: a held pair goes before the next one.
        if let Some(h) = held.take() {
            let _ = tx.send(h);
        }
        if hold_for_right && pair.right.is_none() {
            *held = Some((pair, times));
        } else {
            let _ = tx.send((pair, times));
        }
    };
    // Reused every frame: at most PENDING + 1 pairs per push and PENDING per expiry.
    let mut out: Vec<Pair> = Vec::with_capacity(2 * pairing::PENDING + 2);
    loop {
        // Wake when the oldest pending frame has waited long enough, or for the next frame.
        let received = rx.recv_timeout(Duration::from_nanos(wait_ns.clamp(1_000_000, 50_000_000)));
        let now = monotonic_ns();
        let mut emit = |p: Pair| out.push(p);
        let (frame, acquired_ns) = match received {
            Ok(item) => item,
            Err(RecvTimeoutError::Timeout) => {
                pairer.expire(|f| waited(&acquired, f, now, wait_ns), &mut emit);
                for p in out.drain(..) {
                    forward(p, &acquired, &mut rights, &mut held, &mut pairer.stats.unpaired_right);
                }
                // On stop, acquisition ends first and closes the edge: the queues drain.
                continue;
            }
            Err(RecvTimeoutError::Disconnected) => break,
        };
        match frame.meta.stream {
            StreamId::PolLeft => {
                acquired[slot] = (frame.meta.seq, acquired_ns);
                slot = (slot + 1) % acquired.len();
                pairer.push_pol(frame, &mut emit);
            }
            StreamId::TofDepth => pairer.push_tof(frame, &mut emit),
            // The right camera feeds stereo (the recon stage); IR is not used yet.
            StreamId::PolRight => {
                // A held pair takes this frame if it is its partner, and goes on
                // once a right frame as late as it has come (they come in capture order).
                match held.take() {
                    Some((mut pair, times))
                        if frame.meta.host_rx_ns.saturating_add(tolerance_ns) >= pair.pol.meta.host_rx_ns =>
                    {
                        if near(&frame, &pair.pol) {
                            pair.right = Some(frame);
                        } else {
                            pairer.stats.unpaired_right += push_right(&mut rights, frame);
                        }
                        let _ = tx.send((pair, times));
                    }
                    other => {
                        held = other;
                        pairer.stats.unpaired_right += push_right(&mut rights, frame);
                    }
                }
            }
            StreamId::TofIr => {}
        }
        pairer.expire(|f| waited(&acquired, f, now, wait_ns), &mut emit);
        for p in out.drain(..) {
            forward(p, &acquired, &mut rights, &mut held, &mut pairer.stats.unpaired_right);
        }
        sh.set_pairing(&pairer.stats);
    }
    pairer.flush(&mut |p| out.push(p));
    for p in out.drain(..) {
        forward(p, &acquired, &mut rights, &mut held, &mut pairer.stats.unpaired_right);
    }
    if let Some(h) = held.take() {
        let _ = tx.send(h);
    }
    // Right frames still in the ring at the end were taken by no left frame.
    pairer.stats.unpaired_right += rights.len() as u64;
    sh.set_pairing(&pairer.stats);
}

/// Right frames kept for pairing (the pairer rarely holds a left frame longer).
const RIGHT_RING: usize = 3;

/// Appends a right frame, dropping the oldest when the ring is full;
/// returns how many were dropped (0 or 1).
fn push_right(rights: &mut VecDeque<Frame>, frame: Frame) -> u64 {
    let dropped = rights.len() >= RIGHT_RING && rights.pop_front().is_some();
    rights.push_back(frame);
    u64::from(dropped)
}

/// Whether a pending polarization frame has waited `wait_ns` since acquisition.
fn waited(acquired: &[(u64, u64)], f: &Frame, now: u64, wait_ns: u64) -> bool {
    let acq = acquired.iter().find(|(seq, _)| *seq == f.meta.seq).map_or(0, |(_, t)| *t);
    acq.saturating_add(wait_ns) <= now
}

/// What the polar stage hands the depth stage, in order: a pair's TOF frame
/// first (analysed while the polarization is decoded), then its record.
// Moved by value through a preallocated bounded queue: a Box per message
// would be an allocation per frame.
#[allow(clippy::large_enum_variant)]
enum ToDepth {
    Tof(Frame),
    Record(FrameRecord),
}

fn polar_stage(
    rx: &Receiver<(Pair, StageTimes)>,
    tx: &Sender<ToDepth>,
    sh: &Shared,
    threads: usize,
    sink: PolarSinkFactory,
    detector: &DetectorState,
    recon: Option<&ReconStage>,
) {
    let mut sink = match sink() {
        Ok(s) => s,
        Err(e) => {
            tracing::error!(error = %e, "polar sink unavailable; polar products are not published");
            sh.error(e.to_string());
            return;
        }
    };
    let mut pipe: Option<PolarPipeline> = None;
    // The right camera's frames are decoded only for the recon stage.
    let mut pipe_right: Option<PolarPipeline> = None;
    let mut warned_sink = false;
    let mut layout_checked = false;
    // The latest TOF frame (seq, capture, raw bytes) for the recon stage:
    // TOF runs at half the polarization rate, so most frames pair with none.
    let mut last_tof: (u64, u64, Vec<u8>) = (0, 0, Vec::new());
    while let Ok((mut pair, mut times)) = rx.recv() {
        times.polar_start_ns = monotonic_ns();
        let meta = pair.pol.meta;
        let tof_meta = pair.tof.as_ref().map(|t| (t.meta.seq, t.meta.host_rx_ns));
        // The TOF frame: kept for the recon stage, then on to the depth
        // stage at once (it does not wait for the polarization).
        if let Some(t) = pair.tof.take() {
            if recon.is_some() {
                last_tof.0 = t.meta.seq;
                last_tof.1 = t.meta.host_rx_ns;
                last_tof.2.clear();
                last_tof.2.extend_from_slice(t.data());
            }
            if tx.send(ToDepth::Tof(t)).is_err() {
                break;
            }
        }
        let mut record = FrameRecord {
            stream: meta.stream,
            seq: meta.seq,
            capture_ns: meta.host_rx_ns,
            device_ts_ns: meta.device_ts_ns,
            tof_seq: tof_meta.map(|t| t.0),
            tof_capture_ns: tof_meta.map(|t| t.1),
            times,
            mean_dop: 0.0,
            valid_fraction: 0.0,
            // The depth stage fills these from the TOF frame.
            tof_median_mm: None,
            polar_error: false,
            stairs: StairsMsg::ZERO,
            stairs_tof_seq: None,
        };
        let result = RawView::from_frame(&meta, pair.pol.data()).and_then(|raw| {
            if !layout_checked {
                // Once, on the first good frame: does the data agree with the configured layout?
                layout_checked = true;
                match crate::polar::check_layout(&raw, raw.layout()) {
                    Ok(report) => match report.warning() {
                        Some(w) => {
                            tracing::warn!(stream = %meta.stream, "{w}");
                            sh.error(w);
                        }
                        None => {
                            tracing::info!(stream = %meta.stream, verdict = ?report.verdict, "mosaic layout self-check")
                        }
                    },
                    Err(e) => tracing::warn!(stream = %meta.stream, error = %e, "mosaic layout self-check failed"),
                }
            }
            let fits =
                pipe.as_ref().is_some_and(|p| p.config().width == raw.width() && p.config().height == raw.height());
            if !fits {
                let mut cfg = PolarConfig::all(raw.width(), raw.height(), threads);
                cfg.bilinear = false;
                cfg.newton = false;
                cfg.keep_angles = false;
                pipe = Some(PolarPipeline::new(cfg)?);
            }
            match pipe.as_mut() {
                Some(p) => p.process(&raw, Method::Superpixel).map(Some),
                None => Ok(None),
            }
        });
        let products = match result {
            Ok(p) => p,
            Err(e) => {
                record.polar_error = true;
                sh.bad_frames.fetch_add(1, Ordering::Relaxed);
                sh.error(format!("{} frame {}: {e}", meta.stream, meta.seq));
                None
            }
        };
        if let Some(products) = products.as_ref() {
            let (mut sum, mut n) = (0.0f64, 0usize);
            for (d, m) in products.dop.iter().zip(&products.mask) {
                if m & (MASK_DARK | MASK_SATURATED) == 0 {
                    sum += *d as f64;
                    n += 1;
                }
            }
            record.mean_dop = if n > 0 { (sum / n as f64) as f32 } else { 0.0 };
            record.valid_fraction = n as f32 / products.dop.len().max(1) as f32;
        }
        record.times.polar_end_ns = monotonic_ns();
        let times = record.times;
        // The verdict goes on first; the side work below is off its path.
        if tx.send(ToDepth::Record(record)).is_err() {
            break;
        }
        if let Some(products) = products {
            // The detector takes the frame when due and free; never blocks.
            if let (Some(stage), StreamId::PolLeft) = (detector.stage(), meta.stream) {
                stage.offer(
                    meta.seq,
                    &PlaneInput::Polar {
                        width: products.width,
                        height: products.height,
                        intensity: &products.intensity,
                        dop: &products.dop,
                        max_code: crate::polar::raw::max_code(meta.pixel_format) as f32,
                    },
                );
            }
            if let Err(e) = sink.publish(&meta, &times, products) {
                if !warned_sink {
                    tracing::warn!(error = %e, "publishing polar products failed (warning once)");
                    warned_sink = true;
                }
                sh.error(e.to_string());
            }
            if let (Some(r), StreamId::PolLeft) = (recon, meta.stream) {
                if r.wants(meta.seq) {
                    let right = pair.right.as_ref().and_then(|f| decode_right(f, &mut pipe_right, threads, sh));
                    // The latest TOF frame within two TOF periods (≈ 130 ms at 15 fps).
                    let fresh = !last_tof.2.is_empty() && last_tof.1.abs_diff(meta.host_rx_ns) <= 140_000_000;
                    let tof = fresh.then(|| (last_tof.0, last_tof.1, &last_tof.2[..]));
                    // The detector's stairs box places the window.
                    let target = detector.stage().and_then(|s| s.latest()).and_then(|d| d.roi_px);
                    r.offer(meta.seq, meta.host_rx_ns, products, right, tof, target);
                }
            }
        }
        // The polarization frames' buffers go back to their pools here.
        drop(pair.pol);
        drop(pair.right);
    }
}

/// The right camera's products (superpixel), for stereo; errors are counted.
fn decode_right<'a>(
    f: &Frame,
    pipe: &'a mut Option<PolarPipeline>,
    threads: usize,
    sh: &Shared,
) -> Option<&'a Products> {
    let raw = match RawView::from_frame(&f.meta, f.data()) {
        Ok(r) => r,
        Err(e) => {
            sh.bad_frames.fetch_add(1, Ordering::Relaxed);
            sh.error(format!("{} frame {}: {e}", f.meta.stream, f.meta.seq));
            return None;
        }
    };
    let fits = pipe.as_ref().is_some_and(|p| p.config().width == raw.width() && p.config().height == raw.height());
    if !fits {
        let mut cfg = PolarConfig::all(raw.width(), raw.height(), threads);
        cfg.bilinear = false;
        cfg.newton = false;
        cfg.keep_angles = false;
        *pipe = PolarPipeline::new(cfg).ok();
    }
    match pipe.as_mut()?.process(&raw, Method::Superpixel) {
        Ok(p) => Some(p),
        Err(e) => {
            sh.bad_frames.fetch_add(1, Ordering::Relaxed);
            sh.error(format!("{} frame {}: {e}", f.meta.stream, f.meta.seq));
            None
        }
    }
}

/// Median of the valid depths of a TOF frame, mm, from every 4th pixel
/// (a summary figure: a quarter of the selection work on the verdict's path).
fn median_depth(depth_mm: &[u16], scratch: &mut Vec<u16>) -> Option<u16> {
    scratch.clear();
    scratch.extend(depth_mm.iter().step_by(4).copied().filter(|d| *d > 0));
    if scratch.is_empty() {
        return None;
    }
    let mid = scratch.len() / 2;
    Some(*scratch.select_nth_unstable(mid).1)
}

impl HealthSnapshot {
    fn empty() -> Self {
        HealthSnapshot {
            seq: 0,
            uptime_ns: 0,
            sources: Vec::new(),
            edge_frames: [0; 4],
            edge_drops: [0; 4],
            bad_frames: 0,
            pairing: PairingStats::default(),
            stages: Vec::new(),
            published: 0,
            last_error: None,
            detector: stairsense_msgs::DETECTOR_OFF,
            recon: crate::recon::ReconHealth::OFF,
        }
    }
}

/// Refreshes `h` in place; allocates only on first use and when the last error text grows.
fn fill_snapshot(
    h: &mut HealthSnapshot,
    sh: &Shared,
    latencies: &StageLatencies,
    seq: u64,
    recon: Option<&ReconStage>,
) {
    h.recon = recon.map_or(crate::recon::ReconHealth::OFF, |r| r.health());
    let load = |a: &AtomicU64| a.load(Ordering::Relaxed);
    h.seq = seq;
    h.uptime_ns = monotonic_ns().saturating_sub(sh.started_ns);
    if h.sources.len() != sh.sources.len() {
        h.sources = sh
            .sources
            .iter()
            .map(|c| SourceHealth {
                name: c.name.clone(),
                state: SourceState::Idle,
                delivered: 0,
                dropped: 0,
                timeouts: 0,
                reconnects: 0,
            })
            .collect();
    }
    for (dst, c) in h.sources.iter_mut().zip(&sh.sources) {
        dst.state = STATES.get(c.state.load(Ordering::Relaxed) as usize).copied().unwrap_or(SourceState::Idle);
        dst.delivered = load(&c.delivered);
        dst.dropped = load(&c.dropped);
        dst.timeouts = load(&c.timeouts);
        dst.reconnects = load(&c.reconnects);
    }
    h.edge_frames = std::array::from_fn(|i| load(&sh.edge_frames[i]));
    h.edge_drops = std::array::from_fn(|i| load(&sh.edge_drops[i]));
    h.bad_frames = load(&sh.bad_frames);
    h.pairing = PairingStats {
        paired: load(&sh.paired),
        unpaired_pol: load(&sh.unpaired_pol),
        unpaired_tof: load(&sh.unpaired_tof),
        unpaired_right: load(&sh.unpaired_right),
    };
    if h.stages.is_empty() {
        h.stages =
            Stage::ALL.iter().filter(|s| **s != Stage::Acquisition).map(|s| (*s, LatencySummary::default())).collect();
    }
    for (stage, summary) in h.stages.iter_mut() {
        *summary = latencies.summary(*stage);
    }
    h.published = load(&sh.published);
    h.detector = load(&sh.detector) as u32;
    if let Ok(g) = sh.last_error.lock() {
        match (&mut h.last_error, g.as_ref()) {
            (Some(dst), Some(src)) => dst.clone_from(src),
            (dst, src) => *dst = src.cloned(),
        }
    }
}

/// Stairs from depth: each TOF frame through the analyser as soon as it
/// arrives (beside the polar stage's decoding); every record, when the
/// polar stage is done with it, carries the latest result (TOF runs at
/// half the polarization rate).
fn depth_stage(
    rx: &Receiver<ToDepth>,
    tx: &Sender<FrameRecord>,
    sh: &Shared,
    rig: Option<Rig>,
    opts: DepthOptions,
    detector: &DetectorState,
    flights: Option<&FlightBook>,
) {
    let mut st = DepthState::new(rig, opts);
    while let Ok(m) = rx.recv() {
        match m {
            ToDepth::Tof(f) => st.analyse(f, sh, detector, flights),
            ToDepth::Record(mut record) => {
                st.attach(&mut record);
                if tx.send(record).is_err() {
                    break;
                }
            }
        }
    }
    if let Some(b) = flights {
        b.close();
    }
}

/// The depth stage's analyser and its latest result.
struct DepthState {
    analyzer: Option<DepthAnalyzer>,
    rig: Option<Rig>,
    foot: Option<stairsense_drivers::Transform>,
    opts: DepthOptions,
    depth: Vec<u16>,
    scratch: Vec<u16>,
    result: DepthResult,
    last: StairsMsg,
    last_tof: Option<u64>,
    /// The last TOF frame analysed: seq, median depth, analysis start and end.
    analysed: Option<(u64, Option<u16>, u64, u64)>,
    warned: bool,
    /// Algorithm 1's front and back detector frames (distinct results).
    front_back: Option<(Verdict, LatestDetection)>,
}

impl DepthState {
    fn new(rig: Option<Rig>, opts: DepthOptions) -> DepthState {
        let analyzer = rig.as_ref().map(|r| DepthAnalyzer::new(&r.tof, &r.pol_from_tof, opts));
        if analyzer.is_none() {
            tracing::warn!("no rig: the depth stage is off and stairs stay unknown");
        }
        let n = rig.as_ref().map_or(0, |r| r.tof.width as usize * r.tof.height as usize);
        DepthState {
            analyzer,
            foot: rig.as_ref().and_then(|r| r.foot_from_pol),
            rig,
            opts,
            depth: Vec::with_capacity(n),
            scratch: Vec::with_capacity(n),
            result: DepthResult::empty(),
            last: StairsMsg { reason: stairsense_msgs::REASON_NO_TOF, ..StairsMsg::ZERO },
            last_tof: None,
            analysed: None,
            warned: false,
            front_back: None,
        }
    }

    /// One TOF frame; its buffer goes back to its pool at the end.
    fn analyse(&mut self, f: Frame, sh: &Shared, detector: &DetectorState, flights: Option<&FlightBook>) {
        let start_ns = monotonic_ns();
        let mut recorded = false;
        self.depth.clear();
        self.depth.extend(f.data().chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]])));
        if let (Some(a), Some(rig)) = (self.analyzer.as_mut(), self.rig.as_ref()) {
            // The detector's latest: its ROI (widened to the image bottom,
            // where the floor in front of the stairs is) and its class.
            let latest = detector.stage().and_then(|s| s.latest());
            if let Some(d) = latest {
                self.front_back = match self.front_back {
                    Some((_, back)) if back.frame_seq != d.frame_seq => Some((back.verdict, d)),
                    Some(fb) => Some(fb),
                    None => Some((d.verdict, d)),
                };
            }
            let roi = latest.and_then(|d| d.roi_px).and_then(|r| {
                crate::detect::roi::pol_roi_to_tof(r, &rig.pol_left, rig.pol_left.width as usize, &rig.tof, 0.1)
            });
            a.set_roi(roi.map(|r| crate::depth::cloud::PixelRoi { row1: rig.tof.height, ..r }));
            a.set_detection(self.front_back.map(|(front, back)| (front, back.verdict)));
            match a.analyse_into(&self.depth, &mut self.result) {
                Ok(()) => {
                    fill_stairs(
                        &mut self.last,
                        &self.result,
                        f.meta.host_rx_ns,
                        self.foot.as_ref(),
                        self.opts.stability.k,
                    );
                    self.last_tof = Some(f.meta.seq);
                    if let Some(b) = flights {
                        b.record(f.meta.seq, &self.result, &self.last);
                        recorded = true;
                    }
                }
                Err(e) => {
                    sh.bad_frames.fetch_add(1, Ordering::Relaxed);
                    if !self.warned {
                        tracing::warn!(error = %e, "depth frame rejected (warning once)");
                        self.warned = true;
                    }
                    sh.error(format!("{} frame {}: {e}", f.meta.stream, f.meta.seq));
                }
            }
        }
        if let (Some(b), false) = (flights, recorded) {
            b.skipped(f.meta.seq);
        }
        let median = median_depth(&self.depth, &mut self.scratch);
        self.analysed = Some((f.meta.seq, median, start_ns, monotonic_ns()));
    }

    /// The latest verdict onto `record`; its own TOF frame's median and
    /// analysis times when it was paired with one.
    fn attach(&self, record: &mut FrameRecord) {
        record.stairs = self.last;
        record.stairs_tof_seq = self.last_tof;
        match self.analysed {
            Some((seq, median, start_ns, end_ns)) if record.tof_seq == Some(seq) => {
                record.tof_median_mm = median;
                record.times.depth_start_ns = start_ns;
                record.times.depth_end_ns = end_ns;
            }
            // No TOF frame of its own: no depth work for it.
            _ => (record.times.depth_start_ns, record.times.depth_end_ns) = (0, 0),
        }
    }
}

fn output_stage(
    rx: &Receiver<FrameRecord>,
    sh: &Shared,
    mut latencies: StageLatencies,
    opts: &PipelineOptions,
    sink: OutputSinkFactory,
    recon: Option<&ReconStage>,
) -> Result<PipelineSummary, PipelineError> {
    let mut sink = sink()?;
    let mut records = Vec::new();
    let mut frames = 0u64;
    let mut health_seq = 0u64;
    let mut next_health = monotonic_ns();
    let period_ns = opts.health_period.as_nanos() as u64;
    let mut warned = false;
    let mut health = HealthSnapshot::empty();
    loop {
        let item = match rx.recv_timeout(opts.health_period) {
            Ok(item) => Some(item),
            Err(RecvTimeoutError::Timeout) => None,
            Err(RecvTimeoutError::Disconnected) => break,
        };
        if let Some(mut record) = item {
            record.times.publish_start_ns = monotonic_ns();
            if let Err(e) = sink.frame(&record) {
                if !warned {
                    tracing::warn!(error = %e, "publishing results failed (warning once)");
                    warned = true;
                }
                sh.error(e.to_string());
            }
            record.times.publish_end_ns = monotonic_ns();
            latencies.record(&record.times);
            sh.published.fetch_add(1, Ordering::Relaxed);
            frames += 1;
            if opts.keep_records {
                records.push(record);
            }
        }
        let now = monotonic_ns();
        if now >= next_health {
            next_health = now + period_ns;
            fill_snapshot(&mut health, sh, &latencies, health_seq, recon);
            health_seq += 1;
            if let Err(e) = sink.health(&health) {
                sh.error(e.to_string());
            }
        }
    }
    fill_snapshot(&mut health, sh, &latencies, health_seq, recon);
    let _ = sink.health(&health);
    Ok(PipelineSummary { frames, health, records })
}

#[cfg(test)]
mod tests {
    use super::pairing::tests::frame;
    use super::*;
    use stairsense_drivers::BufferPool;

    /// The right frames' ring keeps the newest `RIGHT_RING`, and says what it drops.
    #[test]
    fn the_right_ring_drops_the_oldest_and_counts_it() {
        let pool = BufferPool::new(8, 4);
        let mut rights = VecDeque::with_capacity(RIGHT_RING);
        let dropped: Vec<u64> =
            (0..5).map(|s| push_right(&mut rights, frame(&pool, StreamId::PolRight, s, s * 33))).collect();
        assert_eq!(dropped, [0, 0, 0, 1, 1]);
        let seqs: Vec<u64> = rights.iter().map(|f| f.meta.seq).collect();
        assert_eq!(seqs, [2, 3, 4]);
    }
}
