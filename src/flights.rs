//! The depth stage's recent flights, by TOF frame, for the reconstruction
//! stage: a reconstruction built with TOF frame `k` refines the flight the
//! depth stage fitted on that same frame (`depth::refine`).
//!
//! The depth stage writes each analysed TOF frame in order (a copy into a
//! preallocated ring: no allocation); the reconstruction waits, bounded,
//! until the depth stage has got that far, then copies the entry out.
//!
//! The writer never waits on the reader. The reconstruction runs in
//! SCHED_IDLE, and a reader preempted inside a lock the depth stage needs
//! would hold the verdict back for as long as other work keeps the cores
//! busy (a priority inversion). So each entry has its own lock, which the
//! writer only tries (a reader copying that very entry is 8 frames behind:
//! the writer skips it and counts it); the reader's wait has a lock of its
//! own, which the writer never takes.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Condvar, Mutex, MutexGuard, TryLockError};
use std::time::Duration;

use stairsense_msgs::StairsMsg;

use crate::depth::{DepthResult, StairModel, Verdict};

/// Entries kept: the depth stage runs ahead of the reconstruction by a few
/// TOF frames at most (one reconstruction takes ~3 TOF periods).
pub const FLIGHTS: usize = 8;

/// How often the writer tries an entry's lock before it skips the entry.
const WRITER_TRIES: u32 = 64;

/// The reader's longest sleep between checks: the writer notifies without
/// the reader's lock, so a wake-up between the reader's check and its wait
/// is lost and costs at most this.
const READER_POLL: Duration = Duration::from_millis(2);

/// One TOF frame's result as the refinement needs it.
#[derive(Debug, Clone)]
pub struct Flight {
    pub tof_seq: u64,
    /// The `stairs` message made from it (verdict, reason, depth geometry).
    pub stairs: StairsMsg,
    /// The fitted flight (`direction` None and no steps without one).
    pub model: StairModel,
    pub up: [f32; 3],
}

impl Flight {
    fn empty() -> Flight {
        Flight { tof_seq: u64::MAX, stairs: StairsMsg::ZERO, model: StairModel::empty(), up: [0.0, -1.0, 0.0] }
    }

    /// Copies `src` into `self` without allocating (once `self`'s step buffer has room).
    pub fn copy_from(&mut self, src: &Flight) {
        self.tof_seq = src.tof_seq;
        self.stairs = src.stairs;
        self.model.clone_from(&src.model);
        self.up = src.up;
    }

    /// An entry to copy into (its step buffer preallocated).
    pub fn scratch() -> Flight {
        Flight::empty()
    }
}

/// Shared between the depth stage (writer) and the reconstruction (reader).
pub struct FlightBook {
    ring: Vec<Mutex<Flight>>,
    /// One past the last TOF frame the depth stage is done with (0: none yet).
    done_end: AtomicU64,
    closed: AtomicBool,
    /// The reader's, for `cv` (the writer only notifies).
    wait: Mutex<()>,
    cv: Condvar,
    /// Entries the writer skipped because the reader held them.
    skipped_busy: AtomicU64,
}

/// What a lookup found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lookup {
    /// Copied into the caller's entry.
    Found,
    /// The depth stage is done with that frame but kept no result for it
    /// (rejected, no rig, or overwritten: the reconstruction fell behind).
    Missing,
    /// The depth stage had not got to it within the wait (or stopped).
    NotYet,
}

impl Default for FlightBook {
    fn default() -> Self {
        FlightBook::new()
    }
}

/// A poisoned lock still holds consistent data here (plain copies).
fn relock<'a, T>(r: Result<MutexGuard<'a, T>, std::sync::PoisonError<MutexGuard<'a, T>>>) -> MutexGuard<'a, T> {
    r.unwrap_or_else(|e| e.into_inner())
}

impl FlightBook {
    pub fn new() -> FlightBook {
        FlightBook {
            ring: (0..FLIGHTS).map(|_| Mutex::new(Flight::empty())).collect(),
            done_end: AtomicU64::new(0),
            closed: AtomicBool::new(false),
            wait: Mutex::new(()),
            cv: Condvar::new(),
            skipped_busy: AtomicU64::new(0),
        }
    }

    /// Entries the writer skipped because the reader was copying them.
    pub fn skipped_busy(&self) -> u64 {
        self.skipped_busy.load(Ordering::Relaxed)
    }

    /// The entry of `tof_seq`, or None (counted) while the reader holds it.
    fn try_entry(&self, tof_seq: u64) -> Option<MutexGuard<'_, Flight>> {
        let slot = &self.ring[(tof_seq % FLIGHTS as u64) as usize];
        for _ in 0..WRITER_TRIES {
            match slot.try_lock() {
                Ok(g) => return Some(g),
                Err(TryLockError::Poisoned(p)) => return Some(p.into_inner()),
                Err(TryLockError::WouldBlock) => std::hint::spin_loop(),
            }
        }
        self.skipped_busy.fetch_add(1, Ordering::Relaxed);
        None
    }

    /// The depth stage is done with `tof_seq`: wakes a waiting reader.
    fn mark_done(&self, tof_seq: u64) {
        self.done_end.fetch_max(tof_seq.saturating_add(1), Ordering::Release);
        self.cv.notify_all();
    }

    /// The depth stage's result for TOF frame `tof_seq`.
    pub fn record(&self, tof_seq: u64, result: &DepthResult, stairs: &StairsMsg) {
        if let Some(mut e) = self.try_entry(tof_seq) {
            e.tof_seq = tof_seq;
            e.stairs = *stairs;
            match &result.model {
                Some(m) => e.model.clone_from(m),
                None => {
                    e.model.steps.clear();
                    e.model.direction = Verdict::None;
                }
            }
            e.up = result.up;
        }
        self.mark_done(tof_seq);
    }

    /// TOF frame `tof_seq` was rejected (or there is no analyser): nothing to refine.
    pub fn skipped(&self, tof_seq: u64) {
        if let Some(mut e) = self.try_entry(tof_seq) {
            if e.tof_seq == tof_seq {
                e.tof_seq = u64::MAX;
            }
        }
        self.mark_done(tof_seq);
    }

    /// No more frames: wakes a waiting reader.
    pub fn close(&self) {
        self.closed.store(true, Ordering::Release);
        self.cv.notify_all();
    }

    fn has(&self, tof_seq: u64) -> bool {
        self.done_end.load(Ordering::Acquire) > tof_seq
    }

    /// Nothing more to wait for: `tof_seq` is done, or the writer closed.
    fn settled(&self, tof_seq: u64) -> bool {
        self.has(tof_seq) || self.closed.load(Ordering::Acquire)
    }

    /// Waits up to `wait` for the depth stage to be done with `tof_seq`,
    /// then copies its entry into `out`.
    pub fn get(&self, tof_seq: u64, wait: Duration, out: &mut Flight) -> Lookup {
        let deadline = std::time::Instant::now() + wait;
        while !self.settled(tof_seq) {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() {
                return Lookup::NotYet;
            }
            let g = relock(self.wait.lock());
            if self.settled(tof_seq) {
                break;
            }
            drop(self.cv.wait_timeout(g, left.min(READER_POLL)));
        }
        if !self.has(tof_seq) {
            return Lookup::NotYet;
        }
        let e = relock(self.ring[(tof_seq % FLIGHTS as u64) as usize].lock());
        if e.tof_seq != tof_seq {
            return Lookup::Missing;
        }
        out.copy_from(&e);
        Lookup::Found
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    fn result(riser: f32) -> DepthResult {
        let mut r = DepthResult::empty();
        let mut m = StairModel::empty();
        m.direction = Verdict::Upstairs;
        m.steps.push(crate::depth::Step {
            riser_mm: riser,
            tread_mm: 280.0,
            horizontal_mm: 1500.0,
            vertical_mm: 900.0,
            edge_left_mm: [0.0; 3],
            edge_right_mm: [0.0; 3],
            edge_points: 10,
            edge_rms_mm: 1.0,
            edge_seen: true,
        });
        r.model = Some(m);
        r
    }

    #[test]
    fn a_reader_waits_for_the_writer_and_gets_that_frame() {
        let book = Arc::new(FlightBook::new());
        let b2 = Arc::clone(&book);
        let writer = std::thread::spawn(move || {
            for k in 0..5u64 {
                std::thread::sleep(Duration::from_millis(5));
                b2.record(k, &result(150.0 + k as f32), &StairsMsg::ZERO);
            }
        });
        let mut out = Flight::scratch();
        assert_eq!(book.get(4, Duration::from_secs(5), &mut out), Lookup::Found);
        assert_eq!((out.tof_seq, out.model.steps[0].riser_mm), (4, 154.0));
        assert_eq!(book.get(2, Duration::ZERO, &mut out), Lookup::Found);
        assert_eq!(out.model.steps[0].riser_mm, 152.0);
        writer.join().unwrap();
    }

    #[test]
    fn rejected_overwritten_and_future_frames_are_told_apart() {
        let book = FlightBook::new();
        let mut out = Flight::scratch();
        assert_eq!(book.get(0, Duration::from_millis(1), &mut out), Lookup::NotYet);
        book.record(0, &result(150.0), &StairsMsg::ZERO);
        book.skipped(1);
        assert_eq!(book.get(1, Duration::ZERO, &mut out), Lookup::Missing);
        for k in 2..=2 + FLIGHTS as u64 {
            book.record(k, &result(150.0), &StairsMsg::ZERO);
        }
        // Frame 2 was overwritten by frame 2 + FLIGHTS.
        assert_eq!(book.get(2, Duration::ZERO, &mut out), Lookup::Missing);
        assert_eq!(book.get(100, Duration::from_millis(1), &mut out), Lookup::NotYet);
        book.close();
        assert_eq!(book.get(100, Duration::from_secs(5), &mut out), Lookup::NotYet);
    }

    /// A reader holding an entry (preempted mid-copy) does not block the
    /// writer: on this same thread a blocking lock would never return. The
    /// entry is skipped and counted, and the reader is told it is missing.
    #[test]
    fn the_writer_skips_an_entry_the_reader_holds() {
        let book = FlightBook::new();
        book.record(1, &result(151.0), &StairsMsg::ZERO);
        let held = book.ring[(1 + FLIGHTS) % FLIGHTS].lock().unwrap();
        book.record(1 + FLIGHTS as u64, &result(159.0), &StairsMsg::ZERO);
        book.record(2, &result(152.0), &StairsMsg::ZERO);
        assert_eq!(book.skipped_busy(), 1);
        drop(held);
        let mut out = Flight::scratch();
        assert_eq!(book.get(1 + FLIGHTS as u64, Duration::ZERO, &mut out), Lookup::Missing);
        assert_eq!(book.get(2, Duration::ZERO, &mut out), Lookup::Found);
        assert_eq!(out.model.steps[0].riser_mm, 152.0);
    }
}
