//! The reconstruction stage (issue 8) on its own `recon` thread: the left
//! camera's DoP/AoP, both cameras' intensity and the paired TOF depth of
//! every n-th polarization frame go through the stereo matcher and
//! `stairsense_recon::surface::Reconstructor` into a metric depth map of the
//! configured ROI, published as the `recon` slice service.
//!
//! It never holds the pipeline up: frames are copied into one of two
//! preallocated slots circulating between the polar stage and the worker; a
//! frame offered off the rate or while the worker is busy is skipped and
//! counted. The worker owns every buffer it needs (allocated at start).

use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use crossbeam_channel::{bounded, Receiver, Sender, TryRecvError, TrySendError};
use serde::Serialize;
use stairsense_drivers::dump::DenseTruth;
use stairsense_drivers::{CameraModel, Rig, Transform};
use stairsense_msgs::{StairsMsg, RECON_REASON_NONE, RECON_STATUS_NONE};
use stairsense_recon::stereo::{self, Rectification, StereoDepth, StereoMatcher, StereoParams};
use stairsense_recon::surface::{
    Degraded, PolInput, ReconInput, ReconOutput, ReconParams, Reconstructor, Status, StereoInput,
};
use stairsense_recon::{Pinhole, RigidTransform, Roi};

use crate::config::ReconConfig;
use crate::depth::message::fill_geometry;
use crate::depth::refine::{RefineOptions, RefineStats, StepRefiner, Surface};
use crate::depth::{Cloud, CloudBuilder, CloudOptions, StairModel};
use crate::flights::{Flight, FlightBook, Lookup};
use crate::pipeline::SinkError;
use crate::polar::planes::Products;

/// Why the stage could not start (the daemon then runs without it, and says so).
#[derive(Debug, thiserror::Error)]
pub enum ReconSetupError {
    #[error("recon.roi {roi:?} does not fit the {width}x{height} angle image")]
    Roi { roi: [u32; 4], width: u32, height: u32 },
    #[error("stereo: {0}")]
    Stereo(#[from] stereo::StereoError),
    #[error("reconstruction: {0}")]
    Recon(#[from] stairsense_recon::ReconError),
    #[error("cannot start the recon thread: {0}")]
    Thread(String),
}

/// What one reconstruction gave (the `recon` sample's header, and the
/// replay report's per-frame entry).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ReconSummary {
    /// The polarization frame it was built from, and the TOF frame paired with it.
    pub polar_seq: u64,
    pub tof_seq: Option<u64>,
    pub capture_ns: u64,
    pub status: &'static str,
    /// The degraded reason, when degraded.
    pub reason: Option<&'static str>,
    /// The same as `stairsense_msgs::RECON_STATUS_*` / `RECON_REASON_*` codes.
    #[serde(skip)]
    pub status_code: u8,
    #[serde(skip)]
    pub reason_code: u8,
    /// `CLOCK_MONOTONIC` ns: stereo and reconstruction start and end (0 = not run).
    #[serde(skip)]
    pub stage_ns: [[u64; 2]; 2],
    /// The window reconstructed, `[col0, row0, width, height]` angle-image pixels.
    pub roi: [u32; 4],
    /// The detector's stairs box it followed (x0, y0, x1, y1), if any.
    pub target_px: Option<[f32; 4]>,
    /// ROI pixels with a depth, and the stereo matcher's coverage of the ROI.
    pub valid_fraction: f32,
    pub stereo_coverage: f32,
    pub stereo_us: u32,
    pub recon_us: u32,
    /// Against the dump's dense truth, when it has some for this frame.
    pub recon_error_mm: Option<ReconError>,
    /// Steps of the depth stage's flight (of `tof_seq`) refined on this
    /// surface, and the refined first seen nosing (horizontal, vertical mm).
    pub refined_steps: u32,
    pub refined_first_edge_mm: Option<[f32; 2]>,
}

/// |z − z_true| over the ROI pixels that have both, mm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ReconError {
    pub pixels: usize,
    pub mean: f64,
    pub rmse: f64,
    pub max: f64,
}

/// The published result: header fields and the depth map (row-major over the ROI).
pub struct ReconFrame<'a> {
    pub summary: &'a ReconSummary,
    /// The depth stage's result for the TOF frame used, its steps refined
    /// on this surface (`ReconHeader::stairs`).
    pub stairs: &'a StairsMsg,
    /// The angle image's camera model (the depth map's pixels are its pixels).
    pub camera: &'a CameraModel,
    pub depth_mm: &'a [f32],
    pub start_ns: u64,
    pub end_ns: u64,
}

/// Receives each reconstruction (the `recon` service).
pub trait ReconSink: Send {
    fn publish(&mut self, frame: &ReconFrame<'_>) -> Result<(), SinkError>;
}

/// Dense truth by polarization frame seq (replay with a report).
pub type TruthLookup = Box<dyn FnMut(u64) -> Option<DenseTruth> + Send>;

struct Slot {
    polar_seq: u64,
    capture_ns: u64,
    tof_seq: Option<u64>,
    /// The TOF frame's capture time (the TOF prior's age is the difference).
    tof_capture_ns: u64,
    dop: Vec<f32>,
    aop: Vec<f32>,
    mask: Vec<u8>,
    left: Vec<f32>,
    right: Vec<f32>,
    has_right: bool,
    tof: Vec<u16>,
    has_tof: bool,
    /// The detector's stairs box in angle-image pixels (x0, y0, x1, y1).
    target: Option<[f32; 4]>,
}

#[derive(Default)]
struct Counters {
    offered: AtomicU64,
    skipped_rate: AtomicU64,
    skipped_busy: AtomicU64,
    done: AtomicU64,
    failed: AtomicU64,
    /// The latest attempt failed (set on a failure, cleared on a success).
    last_failed: AtomicBool,
    /// The latest reconstruction's codes for `health` (1 << 16 | status << 8
    /// | reason; 0 before the first): an atomic, not a mutex, so that the
    /// verdict's path never waits on the SCHED_IDLE thread.
    last_codes: AtomicU32,
}

struct Shared {
    counters: Counters,
    log: Mutex<Vec<ReconSummary>>,
    keep_log: bool,
    last_error: Mutex<Option<String>>,
}

/// Counters for health and the summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct ReconCounts {
    pub offered: u64,
    pub skipped_rate: u64,
    pub skipped_busy: u64,
    pub done: u64,
    pub failed: u64,
    /// Depth-stage flights not kept because this stage was copying that entry
    /// (the depth stage never waits for it).
    pub flights_skipped_busy: u64,
}

/// The stage's state for the health message (`HealthMsg::recon*`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct ReconHealth {
    /// `RECON_STATE_*`.
    pub state: u8,
    /// The latest reconstruction's `RECON_STATUS_*` and `RECON_REASON_*`.
    pub status: u8,
    pub reason: u8,
}

impl ReconHealth {
    /// No reconstruction stage.
    pub const OFF: ReconHealth =
        ReconHealth { state: stairsense_msgs::RECON_STATE_OFF, status: RECON_STATUS_NONE, reason: RECON_REASON_NONE };
}

/// The running stage. Dropping it (or `finish`) stops the thread.
pub struct ReconStage {
    /// Where the depth stage leaves its flights for the refinement.
    flights: Arc<FlightBook>,
    tx: Option<Sender<Slot>>,
    free: Receiver<Slot>,
    free_tx: Sender<Slot>,
    shared: Arc<Shared>,
    every_n: u64,
    /// Lossless replay: wait for a free slot instead of skipping (same dump, same output).
    blocking: bool,
    worker: Option<JoinHandle<()>>,
    /// The recon threads' ids (the worker and its pool), for the stop.
    tids: Arc<Mutex<Vec<libc::pid_t>>>,
}

const SLOTS: usize = 2;

/// The worker's longest park between looks at its channel (it is unparked
/// on every offer and at the stop: this only bounds a missed wake-up).
const WORKER_PARK: std::time::Duration = std::time::Duration::from_millis(50);

/// How long a stop waits for the reconstruction in hand (outside lossless replay).
const STOP_WAIT: std::time::Duration = std::time::Duration::from_millis(300);

/// The recon threads' nice value where SCHED_IDLE is refused (the pipeline's stages run at 0).
const RECON_NICE: libc::c_int = 10;

/// The calling thread's kernel id (Linux: nice and policy are per thread).
fn gettid() -> libc::pid_t {
    // SAFETY: a plain syscall without arguments.
    unsafe { libc::syscall(libc::SYS_gettid) as libc::pid_t }
}

/// Raises the calling thread's nice value (lower priority); false where refused.
pub fn set_thread_nice(nice: i32) -> bool {
    // SAFETY: a plain syscall on the calling thread.
    unsafe { libc::setpriority(libc::PRIO_PROCESS, gettid() as libc::id_t, nice) == 0 }
}

/// Puts the calling thread in SCHED_IDLE (it runs only on CPU time no
/// other thread wants), falling back to a raised nice value; where both are
/// refused it runs at the default, which is only slower for the other stages.
/// Records the thread's id in `tids` for `lift_priorities`.
fn lower_priority(nice: libc::c_int, tids: &Mutex<Vec<libc::pid_t>>) {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: a plain syscall on the calling thread (pid 0); `param` is valid.
    let idle = unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) == 0 };
    // In SCHED_IDLE the nice value is unused until `lift_priorities`: at 19,
    // the lift back to SCHED_OTHER needs only RLIMIT_NICE ≥ 1 (the unit's
    // `LimitNICE=+19`), not CAP_SYS_NICE.
    if idle {
        let _ = set_thread_nice(19);
    } else if !set_thread_nice(nice) {
        tracing::debug!("recon: could not lower the thread's priority");
    }
    if let Ok(mut g) = tids.lock() {
        g.push(gettid());
    }
}

/// Moves the recon threads out of SCHED_IDLE (to SCHED_OTHER, nice 0 where
/// permitted, else 19) for the stop. Every thread of a process must run to
/// exit: SCHED_IDLE threads on cores that other processes keep busy get
/// scheduled so rarely that the exit waited seconds for them (4–6 s with
/// three CPU hogs on 2 cores). Best effort: without CAP_SYS_NICE or
/// RLIMIT_NICE ≥ 1 the kernel refuses and the threads stay as they are.
fn lift_priorities(tids: &Mutex<Vec<libc::pid_t>>) {
    let Ok(g) = tids.lock() else { return };
    let param = libc::sched_param { sched_priority: 0 };
    let mut lifted = 0;
    for &tid in g.iter() {
        // SAFETY: plain syscalls on threads of this process; `param` is valid.
        // A thread that already exited makes them fail with ESRCH, harmlessly.
        unsafe {
            if libc::sched_setscheduler(tid, libc::SCHED_OTHER, &param) == 0 {
                lifted += 1;
                let _ = libc::setpriority(libc::PRIO_PROCESS, tid as libc::id_t, 0);
            }
        }
    }
    tracing::debug!(lifted, threads = g.len(), "recon: threads lifted out of SCHED_IDLE for the stop");
}

/// The angle image's default ROI: `width`×`height` centred (clamped to the image).
fn default_roi(cam: &CameraModel, width: u32, height: u32) -> [u32; 4] {
    let (w, h) = (width.min(cam.width), height.min(cam.height));
    [(cam.width - w) / 2, (cam.height - h) / 2, w, h]
}

/// Where the window `roi` goes for the stairs box `b` (x0, y0, x1, y1):
/// centred on it and inside the `image`. It stays put while that is within
/// 8 pixels of where it is (a jittering box does not move it; each move
/// recomputes its rays), and moves onto an 8-pixel grid (or the image's
/// far edge).
pub fn follow(b: [f32; 4], roi: [u32; 4], image: [u32; 2]) -> [u32; 4] {
    let [c0, r0, w, h] = roi;
    let place = |lo: f32, hi: f32, size: u32, extent: u32, now: u32| -> u32 {
        let room = extent.saturating_sub(size);
        let c = 0.5 * (lo + hi) - 0.5 * size as f32;
        // NaN (a broken box) casts to 0; then clamped into the image.
        let c = (c.max(0.0) as u32).min(room);
        if c.abs_diff(now) <= 8 {
            return now.min(room);
        }
        ((c + 4) / 8 * 8).min(room)
    };
    [place(b[0], b[2], w, image[0], c0), place(b[1], b[3], h, image[1], r0), w, h]
}

fn stereo_roi(r: &Roi) -> stereo::Roi {
    stereo::Roi { x: r.col0 as u32, y: r.row0 as u32, width: r.width as u32, height: r.height as u32 }
}

fn pinhole(c: &CameraModel) -> Pinhole {
    Pinhole { width: c.width as usize, height: c.height as usize, fx: c.fx, fy: c.fy, cx: c.cx, cy: c.cy }
}

fn stereo_pinhole(c: &CameraModel) -> stereo::Pinhole {
    stereo::Pinhole {
        width: c.width,
        height: c.height,
        fx: c.fx,
        fy: c.fy,
        cx: c.cx,
        cy: c.cy,
        distortion: c.distortion,
    }
}

fn isometry(t: &Transform) -> nalgebra::Isometry3<f64> {
    let r = nalgebra::Matrix3::from_fn(|i, j| t.rotation[i][j]);
    let rot = nalgebra::UnitQuaternion::from_matrix(&r);
    let tr = nalgebra::Translation3::new(t.translation_mm[0], t.translation_mm[1], t.translation_mm[2]);
    nalgebra::Isometry3::from_parts(tr, rot)
}

/// Everything the worker owns.
struct Worker {
    cam: CameraModel,
    /// The window now, and where it rests without a detection.
    roi: [u32; 4],
    home: [u32; 4],
    follow: bool,
    recon: Reconstructor,
    out: ReconOutput,
    stereo: Option<(StereoMatcher, StereoDepth, stereo::DisparityRange)>,
    cloud_builder: CloudBuilder,
    cloud: Cloud,
    cloud_opts: CloudOptions,
    sink: Box<dyn ReconSink>,
    truth: Option<TruthLookup>,
    warned: bool,
    warned_place: bool,
    /// The depth stage's flights, and this frame's copy of one.
    flights: Arc<FlightBook>,
    flight: Flight,
    refiner: StepRefiner,
    refined: StairModel,
    stairs: StairsMsg,
    foot_from_pol: Option<Transform>,
    /// How long to wait for the depth stage to reach a TOF frame.
    flight_wait: std::time::Duration,
}

impl ReconStage {
    /// Builds the matcher (when the rig has a right camera) and the
    /// reconstructor for the configured ROI, and starts the `recon` thread.
    pub fn start(
        rig: &Rig,
        cfg: &ReconConfig,
        sink: Box<dyn ReconSink>,
        truth: Option<TruthLookup>,
        keep_log: bool,
        blocking: bool,
    ) -> Result<ReconStage, ReconSetupError> {
        let cam = rig.pol_left;
        let roi = cfg.roi.unwrap_or_else(|| default_roi(&cam, cfg.roi_width, cfg.roi_height));
        let fits = roi[2] > 0
            && roi[3] > 0
            && roi[0].checked_add(roi[2]).is_some_and(|e| e <= cam.width)
            && roi[1].checked_add(roi[3]).is_some_and(|e| e <= cam.height);
        if !fits {
            return Err(ReconSetupError::Roi { roi, width: cam.width, height: cam.height });
        }
        let rroi =
            Roi { col0: roi[0] as usize, row0: roi[1] as usize, width: roi[2] as usize, height: roi[3] as usize };
        let params = ReconParams {
            stereo_baseline_mm: rig
                .right_from_left
                .map_or(50.0, |t| nalgebra::Vector3::from(t.translation_mm).norm() as f32),
            margin_px: cfg.margin_px as usize,
            ..ReconParams::default()
        };
        // TOF points arrive in the polarization frame (the depth stage's cloud builder).
        let recon = Reconstructor::new(pinhole(&cam), rroi, RigidTransform::IDENTITY, params)?;
        let out = ReconOutput::new(&rroi);
        let stereo = match (rig.pol_right, rig.right_from_left) {
            (Some(right), Some(rfl)) => {
                let rect = Rectification::new(&stereo_pinhole(&cam), &stereo_pinhole(&right), &isometry(&rfl), 2)?;
                let range = rect.disparity_range(f64::from(cfg.near_mm), f64::from(cfg.far_mm))?;
                // The reconstruction takes its stereo normals from the depth (its own
                // radius, as in the acceptance runs): the matcher's would be discarded.
                let sp = StereoParams { normals_radius_px: 0, ..StereoParams::default() };
                // Stereo covers the solve window: the ROI and its margin.
                let win = recon.window();
                let (ww, wh) = (win.width as u32, win.height as u32);
                let m = StereoMatcher::new(rect, sp, ww, wh, range.count() as u32)?;
                Some((m, StereoDepth::new(ww, wh), range))
            }
            _ => None,
        };
        let (tw, th) = (rig.tof.width as usize, rig.tof.height as usize);
        let flights = Arc::new(FlightBook::new());
        let mut worker = Worker {
            cam,
            roi,
            home: roi,
            follow: cfg.follow_detector,
            recon,
            out,
            stereo,
            cloud_builder: CloudBuilder::new(&rig.tof, &rig.pol_from_tof),
            cloud: Cloud::new(tw, th),
            cloud_opts: CloudOptions::default(),
            sink,
            truth,
            warned: false,
            warned_place: false,
            flights: Arc::clone(&flights),
            flight: Flight::scratch(),
            refiner: StepRefiner::with_capacity(roi[2] as usize * roi[3] as usize),
            refined: StairModel::empty(),
            stairs: StairsMsg::ZERO,
            foot_from_pol: rig.foot_from_pol,
            // The depth stage takes ~5 ms a frame, a reconstruction ≥ 50 ms:
            // it is normally done; lossless replay waits for it (determinism).
            flight_wait: std::time::Duration::from_millis(if blocking { 5000 } else { 20 }),
        };
        let (tx, rx) = bounded::<Slot>(1);
        let (free_tx, free) = bounded::<Slot>(SLOTS);
        let n = cam.width as usize * cam.height as usize;
        for _ in 0..SLOTS {
            let slot = Slot {
                polar_seq: 0,
                capture_ns: 0,
                tof_seq: None,
                tof_capture_ns: 0,
                dop: vec![0.0; n],
                aop: vec![0.0; n],
                mask: vec![0; n],
                left: vec![0.0; n],
                right: vec![0.0; n],
                has_right: false,
                tof: vec![0; tw * th],
                has_tof: false,
                target: None,
            };
            let _ = free_tx.try_send(slot);
        }
        let shared = Arc::new(Shared {
            counters: Counters::default(),
            log: Mutex::new(Vec::new()),
            keep_log,
            last_error: Mutex::new(None),
        });
        let sh = Arc::clone(&shared);
        let back = free_tx.clone();
        // Its own pool (the matcher and the solver split rows across it),
        // every thread in SCHED_IDLE: the reconstruction is best effort and
        // must not delay the stairs verdict on shared cores.
        let tids = Arc::new(Mutex::new(Vec::with_capacity(cfg.threads + 1)));
        let (pool_tids, worker_tids) = (Arc::clone(&tids), Arc::clone(&tids));
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(cfg.threads)
            .thread_name(|i| format!("recon-{i}"))
            .start_handler(move |_| lower_priority(RECON_NICE, &pool_tids))
            .build()
            .map_err(|e| ReconSetupError::Thread(e.to_string()))?;
        let handle = std::thread::Builder::new()
            .name("recon".into())
            .spawn(move || {
                lower_priority(RECON_NICE, &worker_tids);
                // Never blocked inside the channel: a receiver waiting there is
                // registered under the channel's lock, which every `try_send`
                // of the polar stage then takes (a SCHED_IDLE thread preempted
                // while registering would hold the polar stage up). It parks
                // instead; `offer` and `stop` unpark it.
                loop {
                    let slot = match rx.try_recv() {
                        Ok(slot) => slot,
                        Err(TryRecvError::Empty) => {
                            std::thread::park_timeout(WORKER_PARK);
                            continue;
                        }
                        Err(TryRecvError::Disconnected) => break,
                    };
                    pool.install(|| worker.run(&slot, &sh));
                    if back.try_send(slot).is_err() {
                        break;
                    }
                }
            })
            .map_err(|e| ReconSetupError::Thread(e.to_string()))?;
        Ok(ReconStage {
            flights,
            tx: Some(tx),
            free,
            free_tx,
            shared,
            every_n: u64::from(cfg.every_n_frames.max(1)),
            blocking,
            worker: Some(handle),
            tids,
        })
    }

    /// Whether a frame of this seq would be taken now (on the rate, a slot
    /// free): the polar stage decodes the right camera's frame only then.
    /// Counts the frame as offered, and as skipped when it is not taken.
    pub fn wants(&self, polar_seq: u64) -> bool {
        let c = &self.shared.counters;
        c.offered.fetch_add(1, Ordering::Relaxed);
        if !polar_seq.is_multiple_of(self.every_n) {
            c.skipped_rate.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        if !self.blocking && self.free.is_empty() {
            c.skipped_busy.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        true
    }

    /// Offers one left frame's products, the right camera's (when paired),
    /// the TOF depth (raw u16 mm) and the detector's stairs box (angle-image
    /// pixels x0, y0, x1, y1), after `wants` said yes. Never blocks outside
    /// lossless replay.
    pub fn offer(
        &self,
        polar_seq: u64,
        capture_ns: u64,
        left: &Products,
        right: Option<&Products>,
        tof: Option<(u64, u64, &[u8])>,
        target: Option<[f32; 4]>,
    ) -> bool {
        let c = &self.shared.counters;
        let slot = if self.blocking { self.free.recv().ok() } else { self.free.try_recv().ok() };
        let Some(mut slot) = slot else {
            c.skipped_busy.fetch_add(1, Ordering::Relaxed);
            return false;
        };
        let n = slot.dop.len();
        let sized = |p: &Products| p.dop.len() == n && p.aop.len() == n && p.intensity.len() == n && p.mask.len() == n;
        if !sized(left) {
            c.failed.fetch_add(1, Ordering::Relaxed);
            c.last_failed.store(true, Ordering::Relaxed);
            let _ = self.free_tx.try_send(slot);
            return false;
        }
        slot.dop.copy_from_slice(&left.dop);
        slot.aop.copy_from_slice(&left.aop);
        slot.mask.copy_from_slice(&left.mask);
        slot.left.copy_from_slice(&left.intensity);
        slot.has_right = false;
        if let Some(r) = right.filter(|r| sized(r)) {
            slot.right.copy_from_slice(&r.intensity);
            slot.has_right = true;
        }
        slot.has_tof = false;
        slot.tof_seq = None;
        slot.tof_capture_ns = capture_ns;
        if let Some((seq, tof_ns, bytes)) = tof.filter(|(_, _, b)| b.len() == 2 * slot.tof.len()) {
            for (d, b) in slot.tof.iter_mut().zip(bytes.chunks_exact(2)) {
                *d = u16::from_le_bytes([b[0], b[1]]);
            }
            slot.has_tof = true;
            slot.tof_seq = Some(seq);
            slot.tof_capture_ns = tof_ns;
        }
        (slot.polar_seq, slot.capture_ns, slot.target) = (polar_seq, capture_ns, target);
        let Some(tx) = self.tx.as_ref() else { return false };
        if self.blocking {
            let sent = tx.send(slot).is_ok();
            self.unpark_worker();
            return sent;
        }
        match tx.try_send(slot) {
            Ok(()) => {
                self.unpark_worker();
                true
            }
            Err(TrySendError::Full(slot) | TrySendError::Disconnected(slot)) => {
                c.skipped_busy.fetch_add(1, Ordering::Relaxed);
                let _ = self.free_tx.try_send(slot);
                false
            }
        }
    }

    /// The book the depth stage writes its flights into (the pipeline hands it over).
    pub fn flights(&self) -> Arc<FlightBook> {
        Arc::clone(&self.flights)
    }

    pub fn counts(&self) -> ReconCounts {
        let c = &self.shared.counters;
        let l = |a: &AtomicU64| a.load(Ordering::Relaxed);
        ReconCounts {
            offered: l(&c.offered),
            skipped_rate: l(&c.skipped_rate),
            skipped_busy: l(&c.skipped_busy),
            done: l(&c.done),
            failed: l(&c.failed),
            flights_skipped_busy: self.flights.skipped_busy(),
        }
    }

    /// What the health message says of this stage: its `RECON_STATE_*`, and
    /// the latest reconstruction's status and reason codes.
    pub fn health(&self) -> ReconHealth {
        let failed = self.shared.counters.last_failed.load(Ordering::Relaxed);
        let codes = self.shared.counters.last_codes.load(Ordering::Relaxed);
        let (status, reason) =
            if codes == 0 { (RECON_STATUS_NONE, RECON_REASON_NONE) } else { ((codes >> 8) as u8, codes as u8) };
        ReconHealth {
            state: if failed { stairsense_msgs::RECON_STATE_FAILED } else { stairsense_msgs::RECON_STATE_ON },
            status,
            reason,
        }
    }

    pub fn last_error(&self) -> Option<String> {
        self.shared.last_error.lock().ok().and_then(|g| g.clone())
    }

    /// Stops the thread after the frame in hand and returns every summary
    /// (when the log is kept).
    pub fn finish(mut self) -> Vec<ReconSummary> {
        self.stop();
        self.shared.log.lock().map(|mut g| std::mem::take(&mut *g)).unwrap_or_default()
    }

    /// Closes the work channel and lets the worker finish the frame in hand:
    /// to the end in lossless replay (its result belongs to the output),
    /// else for at most `STOP_WAIT`, then it is left to end on its own
    /// (a best-effort thread on loaded cores must not delay a shutdown).
    /// The threads leave SCHED_IDLE first (`lift_priorities`).
    /// Wakes the worker (lock-free: a futex wake at most).
    fn unpark_worker(&self) {
        if let Some(w) = &self.worker {
            w.thread().unpark();
        }
    }

    fn stop(&mut self) {
        self.tx = None;
        let Some(w) = self.worker.take() else { return };
        lift_priorities(&self.tids);
        w.thread().unpark();
        if self.blocking {
            let _ = w.join();
            return;
        }
        let t0 = std::time::Instant::now();
        while !w.is_finished() && t0.elapsed() < STOP_WAIT {
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        if w.is_finished() {
            let _ = w.join();
        } else {
            tracing::info!("recon: the reconstruction in hand is left to finish after the stop");
        }
    }
}

impl Drop for ReconStage {
    fn drop(&mut self) {
        self.stop();
    }
}

/// The first seen nosing of a refined flight, when its distance was refined.
fn refined_first_edge(model: &StairModel, stats: &RefineStats) -> Option<[f32; 2]> {
    let (i, s) = model.steps.iter().enumerate().find(|(_, s)| s.edge_seen)?;
    stats.steps.get(i).filter(|f| f.nosing).map(|_| [s.horizontal_mm, s.vertical_mm])
}

/// The true z of angle-image pixel (`col`, `row`) from dense truth at full
/// mosaic resolution: the harmonic mean of its 2×2 cell (exact at the
/// cell's centre for a plane), when the cell lies wholly on one surface
/// (every sample a hit, depths within 2 %, normals agreeing); else none.
pub fn truth_z_at(t: &DenseTruth, col: usize, row: usize) -> Option<f32> {
    let tw = t.width as usize;
    let (r, c) = (2 * row, 2 * col);
    if c + 1 >= tw || r + 1 >= t.height as usize {
        return None;
    }
    let idx = [r * tw + c, r * tw + c + 1, (r + 1) * tw + c, (r + 1) * tw + c + 1];
    let zs = idx.map(|i| t.depth_mm.get(i).copied().unwrap_or(0.0));
    let (lo, hi) = zs.iter().fold((f32::INFINITY, 0.0f32), |(a, b), z| (a.min(*z), b.max(*z)));
    let n = |i: usize| t.normals.get(3 * i..3 * i + 3).map_or([0.0; 3], |v| [v[0], v[1], v[2]]);
    let n0 = n(idx[0]);
    let same = idx.iter().all(|&i| {
        let m = n(i);
        m[0] * n0[0] + m[1] * n0[1] + m[2] * n0[2] > 0.999
    });
    (lo > 0.0 && hi - lo < 0.02 * lo && same).then(|| 4.0 / zs.iter().map(|z| 1.0 / z).sum::<f32>())
}

/// Names and `stairsense_msgs` codes of a status.
fn status_names(s: Status) -> (&'static str, Option<&'static str>, u8, u8) {
    use stairsense_msgs::*;
    let code = |d: Degraded| match d {
        Degraded::NoRightCamera => RECON_REASON_NO_RIGHT_CAMERA,
        Degraded::NoStereo => RECON_REASON_NO_STEREO,
        Degraded::LowDop => RECON_REASON_LOW_DOP,
        Degraded::NoTof => RECON_REASON_NO_TOF,
        Degraded::NoReference => RECON_REASON_NO_REFERENCE,
    };
    match s {
        Status::Ok => ("ok", None, RECON_STATUS_OK, RECON_REASON_NONE),
        Status::Degraded(d @ Degraded::NoReference) => ("none", Some(d.reason()), RECON_STATUS_NONE, code(d)),
        Status::Degraded(d) => ("degraded", Some(d.reason()), RECON_STATUS_DEGRADED, code(d)),
    }
}

impl Worker {
    fn run(&mut self, slot: &Slot, sh: &Shared) {
        let start_ns = stairsense_msgs::monotonic_ns();
        let t0 = std::time::Instant::now();
        let mut stage_ns = [[0u64; 2]; 2];
        self.place(slot.target, sh);
        let win = self.recon.window();
        // Stereo, when both cameras gave a frame.
        let mut stereo_cov = 0.0f32;
        let mut stereo_ok = false;
        if let (Some((m, depth, range)), true) = (self.stereo.as_mut(), slot.has_right) {
            let roi = stereo_roi(&win);
            stage_ns[0][0] = start_ns;
            let r = m.compute_into(&slot.left, &slot.right, roi, *range, depth);
            stage_ns[0][1] = stairsense_msgs::monotonic_ns();
            match r {
                Ok(_) => {
                    stereo_cov = depth.coverage() as f32;
                    stereo_ok = true;
                }
                Err(e) => self.error(sh, format!("stereo, frame {}: {e}", slot.polar_seq)),
            }
        }
        let stereo_us = t0.elapsed().as_micros().min(u32::MAX as u128) as u32;
        let t1 = std::time::Instant::now();
        stage_ns[1][0] = stairsense_msgs::monotonic_ns();
        let tof_points = if slot.has_tof {
            match self.cloud_builder.build(&slot.tof, &self.cloud_opts, None, &mut self.cloud) {
                Ok(_) => Some(&self.cloud.points[..]),
                Err(e) => {
                    self.error(sh, format!("TOF frame {:?}: {e}", slot.tof_seq));
                    None
                }
            }
        } else {
            None
        };
        let stereo_in = match (&self.stereo, stereo_ok) {
            (Some((_, d, _)), true) => Some(StereoInput { depth_mm: d.depth_mm(), valid: d.valid(), normals: None }),
            _ => None,
        };
        let input = ReconInput {
            pol: PolInput { dop: &slot.dop, aop: &slot.aop, mask: &slot.mask },
            tof_points_mm: tof_points,
            stereo: stereo_in,
            right_camera: self.stereo.is_some(),
            // Nothing measures the motion between the two frames: it widens the TOF's σ.
            tof_age_ms: slot.capture_ns.abs_diff(slot.tof_capture_ns) as f32 * 1e-6,
        };
        let status = match self.recon.reconstruct_into(&input, &mut self.out) {
            Ok(s) => s,
            Err(e) => {
                sh.counters.failed.fetch_add(1, Ordering::Relaxed);
                sh.counters.last_failed.store(true, Ordering::Relaxed);
                self.error(sh, format!("reconstruction, frame {}: {e}", slot.polar_seq));
                return;
            }
        };
        let recon_us = t1.elapsed().as_micros().min(u32::MAX as u128) as u32;
        stage_ns[1][1] = stairsense_msgs::monotonic_ns();
        let valid = self.out.valid.iter().filter(|v| **v != 0).count();
        let (status, reason, status_code, reason_code) = status_names(status);
        let recon_error_mm = self.truth.as_mut().and_then(|t| t(slot.polar_seq)).and_then(|t| self.error_vs(&t));
        let refine = self.refine_steps(slot);
        let summary = ReconSummary {
            polar_seq: slot.polar_seq,
            tof_seq: slot.tof_seq,
            capture_ns: slot.capture_ns,
            status,
            reason,
            status_code,
            reason_code,
            stage_ns,
            roi: self.roi,
            target_px: slot.target.filter(|_| self.follow),
            valid_fraction: valid as f32 / self.out.valid.len().max(1) as f32,
            stereo_coverage: stereo_cov,
            stereo_us,
            recon_us,
            recon_error_mm,
            refined_steps: refine.refined_steps as u32,
            refined_first_edge_mm: refined_first_edge(&self.refined, &refine),
        };
        let frame = ReconFrame {
            summary: &summary,
            stairs: &self.stairs,
            camera: &self.cam,
            depth_mm: &self.out.depth_mm,
            start_ns,
            end_ns: stairsense_msgs::monotonic_ns(),
        };
        if let Err(e) = self.sink.publish(&frame) {
            self.error(sh, e.to_string());
        }
        sh.counters.done.fetch_add(1, Ordering::Relaxed);
        sh.counters.last_failed.store(false, Ordering::Relaxed);
        let codes = 1 << 16 | u32::from(summary.status_code) << 8 | u32::from(summary.reason_code);
        sh.counters.last_codes.store(codes, Ordering::Relaxed);
        if sh.keep_log {
            if let Ok(mut g) = sh.log.lock() {
                g.push(summary);
            }
        }
    }

    /// The depth stage's flight of the slot's TOF frame into `self.stairs`,
    /// its steps refined on this frame's surface where it covers them.
    fn refine_steps(&mut self, slot: &Slot) -> RefineStats {
        self.refined.steps.clear();
        let found =
            slot.tof_seq.is_some_and(|k| self.flights.get(k, self.flight_wait, &mut self.flight) == Lookup::Found);
        let (mut m, stats) = if found {
            let surf = Surface { depth_mm: &self.out.depth_mm, cam: pinhole(&self.cam), roi: self.recon.roi() };
            let stats = self.refiner.refine(
                &self.flight.model,
                self.flight.up,
                &surf,
                &RefineOptions::default(),
                &mut self.refined,
            );
            (self.flight.stairs, stats)
        } else {
            (StairsMsg { verdict: stairsense_msgs::VERDICT_UNKNOWN, ..StairsMsg::ZERO }, RefineStats::default())
        };
        (m.seq, m.capture_ns) = (slot.polar_seq, slot.capture_ns);
        if found && !self.flight.model.steps.is_empty() {
            fill_geometry(&mut m, &self.refined, self.foot_from_pol.as_ref());
            for (dst, f) in m.steps.iter_mut().zip(&stats.steps) {
                if f.height {
                    dst.flags |= stairsense_msgs::STEP_FLAG_HEIGHT_REFINED;
                }
                if f.nosing {
                    dst.flags |= stairsense_msgs::STEP_FLAG_NOSING_REFINED;
                }
                if f.riser {
                    dst.flags |= stairsense_msgs::STEP_FLAG_RISER_REFINED;
                }
            }
            if stats.refined_steps > 0 {
                m.flags |= stairsense_msgs::STAIRS_FLAG_REFINED_BY_POLARIZATION;
            }
        }
        self.stairs = m;
        stats
    }

    /// Moves the window onto `target` (the detector's box), or home
    /// without one; where stereo cannot take it, it stays.
    fn place(&mut self, target: Option<[f32; 4]>, sh: &Shared) {
        let want = match target.filter(|_| self.follow) {
            Some(b) => follow(b, self.roi, [self.cam.width, self.cam.height]),
            None => self.home,
        };
        if want == self.roi {
            return;
        }
        // Near the corners the rectified window can outgrow the matcher's
        // buffers (sized for the window's size): stay where stereo works.
        if let Some((m, _, _)) = self.stereo.as_ref() {
            if !m.fits(stereo_roi(&self.recon.window_at(want[0] as usize, want[1] as usize))) {
                if !self.warned_place {
                    tracing::info!(want = ?want, at = ?self.roi, "recon: stereo cannot take the window there; it stays (logged once)");
                    self.warned_place = true;
                }
                return;
            }
        }
        match self.recon.move_to(want[0] as usize, want[1] as usize) {
            Ok(()) => self.roi = want,
            Err(e) => self.error(sh, format!("moving the window to {want:?}: {e}")),
        }
    }

    /// The depth map against dense truth (see `truth_z_at`).
    fn error_vs(&self, t: &DenseTruth) -> Option<ReconError> {
        let [c0, r0, w, h] = self.roi.map(|v| v as usize);
        let tw = t.width as usize;
        if tw < 2 * (c0 + w) || (t.height as usize) < 2 * (r0 + h) {
            return None;
        }
        let (mut n, mut sum, mut sq, mut max) = (0usize, 0.0f64, 0.0f64, 0.0f64);
        for r in 0..h {
            for c in 0..w {
                let z = self.out.depth_mm[r * w + c];
                if self.out.valid[r * w + c] == 0 || !z.is_finite() {
                    continue;
                }
                let Some(zt) = truth_z_at(t, c0 + c, r0 + r) else { continue };
                let e = (f64::from(z) - f64::from(zt)).abs();
                n += 1;
                sum += e;
                sq += e * e;
                max = max.max(e);
            }
        }
        (n > 0).then(|| ReconError { pixels: n, mean: sum / n as f64, rmse: (sq / n as f64).sqrt(), max })
    }

    /// Kept for health; logged once (the same failure tends to repeat every frame).
    fn error(&mut self, sh: &Shared, msg: String) {
        if !self.warned {
            tracing::warn!("recon: {msg} (warning once)");
            self.warned = true;
        }
        if let Ok(mut g) = sh.last_error.lock() {
            *g = Some(msg);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::follow;

    const IMAGE: [u32; 2] = [1224, 1024];
    const HOME: [u32; 4] = [312, 262, 600, 500];

    #[test]
    fn the_window_centres_on_the_box_on_an_8_pixel_grid() {
        // Box centre (700, 600): window origin (400, 350) → (400, 352).
        assert_eq!(follow([600.0, 500.0, 800.0, 700.0], HOME, IMAGE), [400, 352, 600, 500]);
    }

    #[test]
    fn a_jittering_box_does_not_move_it() {
        let at = [400, 352, 600, 500];
        // Centred origins within 8 px of where it is: it stays.
        assert_eq!(follow([604.0, 496.0, 812.0, 712.0], at, IMAGE), at);
        assert_eq!(follow([592.0, 504.0, 800.0, 700.0], at, IMAGE), at);
        // Further: it moves, onto the grid.
        assert_eq!(follow([620.0, 500.0, 820.0, 700.0], at, IMAGE), [424, 352, 600, 500]);
    }

    #[test]
    fn the_window_stays_inside_the_image() {
        assert_eq!(follow([0.0, 0.0, 10.0, 10.0], HOME, IMAGE), [0, 0, 600, 500]);
        // At the far edge the origin is the edge's, off the grid.
        assert_eq!(follow([1200.0, 1000.0, 1224.0, 1024.0], HOME, IMAGE), [624, 524, 600, 500]);
        // A box larger than the window: its centre part (here where it is).
        assert_eq!(follow([0.0, 0.0, 1224.0, 1024.0], HOME, IMAGE), [312, 262, 600, 500]);
        // A broken box: a corner, never outside.
        assert_eq!(follow([f32::NAN; 4], HOME, IMAGE), [0, 0, 600, 500]);
        assert_eq!(follow([f32::INFINITY; 4], HOME, IMAGE), [624, 524, 600, 500]);
        // A window as large as the image cannot move.
        assert_eq!(follow([100.0, 100.0, 200.0, 200.0], [0, 0, 1224, 1024], IMAGE), [0, 0, 1224, 1024]);
    }
}
