//! The depth stage's recent flights, by TOF frame, for the reconstruction
//! stage: a reconstruction built with TOF frame `k` refines the flight the
//! depth stage fitted on that same frame (`depth::refine`).
//!
//! The depth stage writes each analysed TOF frame in order (a copy into a
//! preallocated ring: no allocation); the reconstruction waits, bounded,
//! until the depth stage has got that far, then copies the entry out. The
//! lock is held only for those copies, never while either side computes.

use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::Duration;

use stairsense_msgs::StairsMsg;

use crate::depth::{DepthResult, StairModel, Verdict};

/// Entries kept: the depth stage runs ahead of the reconstruction by a few
/// TOF frames at most (one reconstruction takes ~3 TOF periods).
pub const FLIGHTS: usize = 8;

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

struct Book {
    ring: Vec<Flight>,
    /// The last TOF frame the depth stage is done with (analysed or rejected).
    done: Option<u64>,
    closed: bool,
}

/// Shared between the depth stage (writer) and the reconstruction (reader).
pub struct FlightBook {
    book: Mutex<Book>,
    cv: Condvar,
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

impl FlightBook {
    pub fn new() -> FlightBook {
        FlightBook {
            book: Mutex::new(Book { ring: (0..FLIGHTS).map(|_| Flight::empty()).collect(), done: None, closed: false }),
            cv: Condvar::new(),
        }
    }

    /// A poisoned lock still holds consistent data here (plain copies).
    fn lock(&self) -> MutexGuard<'_, Book> {
        self.book.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The depth stage's result for TOF frame `tof_seq`.
    pub fn record(&self, tof_seq: u64, result: &DepthResult, stairs: &StairsMsg) {
        let mut b = self.lock();
        let e = &mut b.ring[(tof_seq % FLIGHTS as u64) as usize];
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
        b.done = Some(b.done.map_or(tof_seq, |d| d.max(tof_seq)));
        drop(b);
        self.cv.notify_all();
    }

    /// TOF frame `tof_seq` was rejected (or there is no analyser): nothing to refine.
    pub fn skipped(&self, tof_seq: u64) {
        let mut b = self.lock();
        let e = &mut b.ring[(tof_seq % FLIGHTS as u64) as usize];
        if e.tof_seq == tof_seq {
            e.tof_seq = u64::MAX;
        }
        b.done = Some(b.done.map_or(tof_seq, |d| d.max(tof_seq)));
        drop(b);
        self.cv.notify_all();
    }

    /// No more frames: wakes a waiting reader.
    pub fn close(&self) {
        self.lock().closed = true;
        self.cv.notify_all();
    }

    /// Waits up to `wait` for the depth stage to be done with `tof_seq`,
    /// then copies its entry into `out`.
    pub fn get(&self, tof_seq: u64, wait: Duration, out: &mut Flight) -> Lookup {
        let deadline = std::time::Instant::now() + wait;
        let mut b = self.lock();
        while !b.closed && b.done.is_none_or(|d| d < tof_seq) {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() {
                return Lookup::NotYet;
            }
            b = match self.cv.wait_timeout(b, left) {
                Ok((g, _)) => g,
                Err(e) => e.into_inner().0,
            };
        }
        if b.done.is_none_or(|d| d < tof_seq) {
            return Lookup::NotYet;
        }
        let e = &b.ring[(tof_seq % FLIGHTS as u64) as usize];
        if e.tof_seq != tof_seq {
            return Lookup::Missing;
        }
        out.copy_from(e);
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
}
