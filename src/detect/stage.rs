//! The detector as a pipeline stage: its own named thread, fed through a
//! bounded channel, at its own rate (every n-th frame, and never queueing
//! behind itself: a frame offered while the stage is busy is skipped). The
//! latest result is readable lock-free (a seqlock over atomics) by the
//! depth and reconstruction stages: the ROI to restrict to, and the class
//! for Algorithm 1.
//!
//! Frames are copied into one of two preallocated full-resolution slots
//! (memcpy, ≈ 1 ms for 1224×1024×2 floats); the slots circulate between the
//! caller and the worker, so nothing is allocated per frame.
//!
//! Wiring into the daemon (not done yet):
//! 1. At start: `DetectorState::from_config(&cfg.detector, 1224, 1024)`; it
//!    never fails (off = depth-only, already logged); keep it next to the
//!    pipeline and put `health_line()` into the health message.
//! 2. In the polar stage, after the pol_left products: `state.stage()?.offer(
//!    seq, &PlaneInput::Polar { width, height, intensity, dop, max_code })`
//!    (`max_code` from `polar::raw::max_code(pixel_format)`); never blocks.
//! 3. In the depth stage: `latest()` gives the class and the ROI;
//!    `roi::pol_roi_to_tof` turns the ROI into the `PixelRoi` of
//!    `CloudBuilder::build`; Algorithm 1 is `depth::fuse_algorithm1(front,
//!    back, depth_verdict)` with `front` the previous distinct `frame_seq`'s
//!    verdict and `back` the latest.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use crossbeam_channel::{bounded, Receiver, Sender, TrySendError};

use super::detector::{Detector, DetectorOptions};
use super::fusion::PlaneInput;
use super::runtime::Runtime;
use super::DetectError;
use crate::depth::Verdict;

/// What the stage needs (the `[detector]` config table, resolved).
#[derive(Debug, Clone, PartialEq)]
pub struct DetectStageConfig {
    pub model: PathBuf,
    pub fusion_model: Option<PathBuf>,
    pub runtime_library: Option<PathBuf>,
    pub detector: DetectorOptions,
    /// Offer every n-th frame to the detector (1 = every frame).
    pub every_n_frames: u32,
    /// Class names (from the model's metadata) that mean "upstairs" / "downstairs".
    pub up_class: String,
    pub down_class: String,
}

/// The latest detection, as the other stages read it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LatestDetection {
    /// Pol frame sequence number the result belongs to.
    pub frame_seq: u64,
    pub verdict: Verdict,
    pub score: f32,
    /// The ROI in the polarization products' pixels, or None when nothing was found.
    pub roi_px: Option<[f32; 4]>,
}

/// A seqlock: one writer (the worker), any number of lock-free readers.
#[derive(Debug, Default)]
struct SeqCell {
    seq: AtomicU64,
    words: [AtomicU64; 4],
}

impl SeqCell {
    fn write(&self, d: &LatestDetection) {
        let s = self.seq.load(Ordering::Relaxed);
        self.seq.store(s.wrapping_add(1), Ordering::Release);
        std::sync::atomic::fence(Ordering::Release);
        let v = match d.verdict {
            Verdict::None => 0u64,
            Verdict::Upstairs => 1,
            Verdict::Downstairs => 2,
        };
        let has = d.roi_px.is_some() as u64;
        let r = d.roi_px.unwrap_or([0.0; 4]);
        let pack = |a: f32, b: f32| ((a.to_bits() as u64) << 32) | b.to_bits() as u64;
        self.words[0].store(d.frame_seq, Ordering::Relaxed);
        self.words[1].store((v << 40) | (has << 32) | d.score.to_bits() as u64, Ordering::Relaxed);
        self.words[2].store(pack(r[0], r[1]), Ordering::Relaxed);
        self.words[3].store(pack(r[2], r[3]), Ordering::Relaxed);
        self.seq.store(s.wrapping_add(2), Ordering::Release);
    }

    fn read(&self) -> Option<LatestDetection> {
        loop {
            let s1 = self.seq.load(Ordering::Acquire);
            if s1 == 0 {
                return None;
            }
            if s1 % 2 == 1 {
                std::hint::spin_loop();
                continue;
            }
            let w: [u64; 4] = std::array::from_fn(|k| self.words[k].load(Ordering::Relaxed));
            std::sync::atomic::fence(Ordering::Acquire);
            if self.seq.load(Ordering::Relaxed) != s1 {
                continue;
            }
            let hi = |x: u64| f32::from_bits((x >> 32) as u32);
            let lo = |x: u64| f32::from_bits(x as u32);
            let verdict = match w[1] >> 40 {
                1 => Verdict::Upstairs,
                2 => Verdict::Downstairs,
                _ => Verdict::None,
            };
            let roi = ((w[1] >> 32) & 1 == 1).then(|| [hi(w[2]), lo(w[2]), hi(w[3]), lo(w[3])]);
            return Some(LatestDetection { frame_seq: w[0], verdict, score: lo(w[1]), roi_px: roi });
        }
    }
}

/// Counters for the health message.
#[derive(Debug, Default)]
struct Counters {
    offered: AtomicU64,
    skipped_rate: AtomicU64,
    skipped_busy: AtomicU64,
    done: AtomicU64,
    failed: AtomicU64,
    last_us: AtomicU64,
}

/// The stage's health, for the health message and the log.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DetectHealth {
    pub running: bool,
    pub offered: u64,
    pub skipped_rate: u64,
    pub skipped_busy: u64,
    pub done: u64,
    pub failed: u64,
    pub last_ms: f64,
    pub last_error: Option<String>,
}

struct Slot {
    seq: u64,
    width: usize,
    height: usize,
    max_code: f32,
    intensity: Vec<f32>,
    dop: Vec<f32>,
}

struct Shared {
    latest: SeqCell,
    counters: Counters,
    last_error: Mutex<Option<String>>,
}

/// The running stage. Dropping it stops the thread.
pub struct DetectStage {
    tx: Option<Sender<Slot>>,
    free: Receiver<Slot>,
    /// Returns a slot to the pool when a frame is refused after taking one.
    free_tx: Sender<Slot>,
    shared: Arc<Shared>,
    every_n: u64,
    worker: Option<JoinHandle<()>>,
    /// Lossless replay: `offer` waits for a free slot and for the frame's
    /// result, so every run sees the same detections at the same frames.
    waiting: bool,
    /// The seq of each frame the worker finished (read only when waiting).
    done: Receiver<u64>,
}

/// Slots circulating between the caller and the worker.
const SLOTS: usize = 2;

/// The detect thread's nice value (the capture-to-verdict stages run at 0).
const DETECT_NICE: i32 = 5;

impl DetectStage {
    /// Loads the runtime and the models, and starts the `detect` thread for
    /// `width`×`height` products. An error here means: run depth-only, and say so.
    pub fn start(cfg: &DetectStageConfig, width: usize, height: usize) -> Result<DetectStage, DetectError> {
        let rt = Runtime::from_config(cfg.runtime_library.as_deref())?;
        let mut det = Detector::load(rt, &cfg.model, cfg.fusion_model.as_deref(), cfg.detector)?;
        let class_of = |name: &str| det.names().iter().position(|n| n == name).map(|i| i as u32);
        let (up, down) = (class_of(&cfg.up_class), class_of(&cfg.down_class));
        if up.is_none() && down.is_none() {
            return Err(DetectError::NotYolo {
                path: cfg.model.clone(),
                detail: format!(
                    "its classes {:?} include neither `{}` nor `{}`",
                    det.names(),
                    cfg.up_class,
                    cfg.down_class
                ),
            });
        }
        let (tx, rx) = bounded::<Slot>(1);
        let (free_tx, free) = bounded::<Slot>(SLOTS);
        for _ in 0..SLOTS {
            let n = width * height;
            let slot = Slot { seq: 0, width, height, max_code: 1.0, intensity: vec![0.0; n], dop: vec![0.0; n] };
            let _ = free_tx.try_send(slot);
        }
        let shared = Arc::new(Shared {
            latest: SeqCell::default(),
            counters: Counters::default(),
            last_error: Mutex::new(None),
        });
        let sh = Arc::clone(&shared);
        let back = free_tx.clone();
        let (done_tx, done) = bounded::<u64>(SLOTS);
        let worker = std::thread::Builder::new()
            .name("detect".into())
            .spawn(move || {
                // The depth stage reads the latest result and never waits for
                // it: a lower priority keeps inference from delaying the
                // capture-to-verdict path on shared cores.
                crate::recon::set_thread_nice(DETECT_NICE);
                for slot in rx {
                    let t0 = std::time::Instant::now();
                    let planes = PlaneInput::Polar {
                        width: slot.width,
                        height: slot.height,
                        intensity: &slot.intensity,
                        dop: &slot.dop,
                        max_code: slot.max_code,
                    };
                    match det.detect(&planes) {
                        Ok(dets) => {
                            let best = dets.iter().find(|d| Some(d.class) == up || Some(d.class) == down);
                            let latest = LatestDetection {
                                frame_seq: slot.seq,
                                verdict: match best {
                                    Some(d) if Some(d.class) == up => Verdict::Upstairs,
                                    Some(_) => Verdict::Downstairs,
                                    None => Verdict::None,
                                },
                                score: best.map_or(0.0, |d| d.score),
                                roi_px: best.map(|d| d.bbox_px),
                            };
                            sh.latest.write(&latest);
                            sh.counters.done.fetch_add(1, Ordering::Relaxed);
                        }
                        Err(e) => {
                            sh.counters.failed.fetch_add(1, Ordering::Relaxed);
                            tracing::warn!("detector: frame {}: {e}", slot.seq);
                            if let Ok(mut g) = sh.last_error.lock() {
                                *g = Some(e.to_string());
                            }
                        }
                    }
                    sh.counters.last_us.store(t0.elapsed().as_micros() as u64, Ordering::Relaxed);
                    // Only a waiting caller reads it; otherwise it fills and is ignored.
                    let _ = done_tx.try_send(slot.seq);
                    if back.try_send(slot).is_err() {
                        break;
                    }
                }
            })
            .map_err(|e| DetectError::Run { what: "detect thread", detail: e.to_string() })?;
        Ok(DetectStage {
            tx: Some(tx),
            free,
            free_tx,
            shared,
            every_n: cfg.every_n_frames.max(1) as u64,
            worker: Some(worker),
            waiting: false,
            done,
        })
    }

    /// For lossless replay: `offer` then waits for a slot and for the
    /// frame's result (the same dump gives the same output).
    pub fn waiting(mut self) -> DetectStage {
        self.waiting = true;
        self
    }

    /// Offers one frame's products; returns whether the detector took it.
    /// Never blocks (unless `waiting`): a frame off the rate or while the
    /// detector is busy is skipped.
    pub fn offer(&self, seq: u64, planes: &PlaneInput<'_>) -> bool {
        let c = &self.shared.counters;
        c.offered.fetch_add(1, Ordering::Relaxed);
        if !seq.is_multiple_of(self.every_n) {
            c.skipped_rate.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        let PlaneInput::Polar { width, height, intensity, dop, max_code } = *planes else {
            c.skipped_busy.fetch_add(1, Ordering::Relaxed);
            return false;
        };
        let slot = if self.waiting { self.free.recv().ok() } else { self.free.try_recv().ok() };
        let Some(mut slot) = slot else {
            c.skipped_busy.fetch_add(1, Ordering::Relaxed);
            return false;
        };
        let n = width * height;
        if intensity.len() != n || dop.len() != n {
            c.failed.fetch_add(1, Ordering::Relaxed);
            let _ = self.free_tx.try_send(slot);
            return false;
        }
        if slot.intensity.len() != n {
            // A new frame size: grow once.
            slot.intensity.resize(n, 0.0);
            slot.dop.resize(n, 0.0);
        }
        slot.intensity.copy_from_slice(intensity);
        slot.dop.copy_from_slice(dop);
        (slot.seq, slot.width, slot.height, slot.max_code) = (seq, width, height, max_code);
        let Some(tx) = self.tx.as_ref() else { return false };
        if self.waiting {
            if tx.send(slot).is_err() {
                return false;
            }
            // This frame's result before the next frame (a worker that
            // ended closes the channel).
            while let Ok(finished) = self.done.recv() {
                if finished == seq {
                    break;
                }
            }
            return true;
        }
        match tx.try_send(slot) {
            Ok(()) => true,
            Err(TrySendError::Full(slot) | TrySendError::Disconnected(slot)) => {
                c.skipped_busy.fetch_add(1, Ordering::Relaxed);
                let _ = self.free_tx.try_send(slot);
                false
            }
        }
    }

    /// The latest result (lock-free), or None before the first.
    pub fn latest(&self) -> Option<LatestDetection> {
        self.shared.latest.read()
    }

    pub fn health(&self) -> DetectHealth {
        let c = &self.shared.counters;
        DetectHealth {
            running: self.worker.as_ref().is_some_and(|w| !w.is_finished()),
            offered: c.offered.load(Ordering::Relaxed),
            skipped_rate: c.skipped_rate.load(Ordering::Relaxed),
            skipped_busy: c.skipped_busy.load(Ordering::Relaxed),
            done: c.done.load(Ordering::Relaxed),
            failed: c.failed.load(Ordering::Relaxed),
            last_ms: c.last_us.load(Ordering::Relaxed) as f64 / 1e3,
            last_error: self.shared.last_error.lock().ok().and_then(|g| g.clone()),
        }
    }
}

impl Drop for DetectStage {
    fn drop(&mut self) {
        self.tx = None;
        if let Some(w) = self.worker.take() {
            let _ = w.join();
        }
    }
}

/// The detector as the daemon holds it: running, or off with the reason
/// (no model configured, or the runtime or the model failed to load). Off
/// means depth-only; it is logged once here and belongs in the health message.
pub enum DetectorState {
    On(DetectStage),
    Off { reason: String },
}

impl DetectorState {
    /// Starts the stage from the `[detector]` table, never failing: an error
    /// becomes `Off` with its message, logged as a warning.
    pub fn from_config(cfg: &crate::config::DetectorConfig, width: usize, height: usize) -> DetectorState {
        let Some(sc) = cfg.stage_config() else {
            let reason = "no detector.model configured".to_string();
            tracing::info!("detector off ({reason}): depth-only");
            return DetectorState::Off { reason };
        };
        match DetectStage::start(&sc, width, height) {
            Ok(s) => {
                tracing::info!(model = %sc.model.display(), every_n_frames = sc.every_n_frames, "detector on");
                DetectorState::On(s)
            }
            Err(e) => {
                let reason = e.to_string();
                tracing::warn!("detector off ({reason}): depth-only");
                DetectorState::Off { reason }
            }
        }
    }

    /// For lossless replay (see `DetectStage::waiting`).
    pub fn waiting(self) -> DetectorState {
        match self {
            DetectorState::On(s) => DetectorState::On(s.waiting()),
            off => off,
        }
    }

    pub fn stage(&self) -> Option<&DetectStage> {
        match self {
            DetectorState::On(s) => Some(s),
            DetectorState::Off { .. } => None,
        }
    }

    /// One line for the health message and the log.
    pub fn health_line(&self) -> String {
        match self {
            DetectorState::Off { reason } => format!("detector off: {reason} (depth-only)"),
            DetectorState::On(s) => {
                let h = s.health();
                let state = if h.running { "on" } else { "stopped" };
                format!(
                    "detector {state}: {} done, {} skipped (rate), {} skipped (busy), {} failed, last {:.1} ms{}",
                    h.done,
                    h.skipped_rate,
                    h.skipped_busy,
                    h.failed,
                    h.last_ms,
                    h.last_error.map(|e| format!(", last error: {e}")).unwrap_or_default()
                )
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seqlock_round_trip() {
        let c = SeqCell::default();
        assert_eq!(c.read(), None);
        let d = LatestDetection {
            frame_seq: 42,
            verdict: Verdict::Downstairs,
            score: 0.8,
            roi_px: Some([1.0, 2.0, 3.5, 4.25]),
        };
        c.write(&d);
        assert_eq!(c.read(), Some(d));
        let e = LatestDetection { frame_seq: 43, verdict: Verdict::None, score: 0.0, roi_px: None };
        c.write(&e);
        assert_eq!(c.read(), Some(e));
    }
}
