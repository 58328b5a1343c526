//! Pairs each TOF depth frame with the polarization frame nearest in capture
//! time, within a tolerance. Pure logic, no threads: the pairing stage feeds
//! it frames in arrival order and forwards what it emits.
//!
//! Every polarization frame comes out exactly once, paired or not (the
//! polarization stage runs on all of them); a TOF frame with no partner is
//! dropped and counted.

use std::collections::VecDeque;

use stairsense_drivers::Frame;

/// Capacity of each pending queue; bounded so a dead stream cannot grow memory.
pub const PENDING: usize = 8;

/// A polarization frame and, when one was close enough, its TOF depth frame.
#[derive(Debug)]
pub struct Pair {
    pub pol: Frame,
    pub tof: Option<Frame>,
    /// The right polarization camera's frame nearest in time, within the
    /// tolerance (stereo); attached by the pairing stage.
    pub right: Option<Frame>,
}

/// Pairing counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct PairingStats {
    pub paired: u64,
    pub unpaired_pol: u64,
    pub unpaired_tof: u64,
    /// Right-camera frames that no left frame took (older than the one
    /// taken, pushed out of the pairing stage's ring, or left at the end).
    pub unpaired_right: u64,
}

/// The pairing state.
#[derive(Debug)]
pub struct Pairer {
    tolerance_ns: u64,
    pol: VecDeque<Frame>,
    tof: VecDeque<Frame>,
    pub stats: PairingStats,
}

impl Pairer {
    pub fn new(tolerance_ns: u64) -> Self {
        Pairer {
            tolerance_ns,
            pol: VecDeque::with_capacity(PENDING),
            tof: VecDeque::with_capacity(PENDING),
            stats: PairingStats::default(),
        }
    }

    pub fn push_pol(&mut self, f: Frame, out: &mut impl FnMut(Pair)) {
        if self.pol.len() == PENDING {
            if let Some(p) = self.pol.pop_front() {
                self.stats.unpaired_pol += 1;
                out(Pair { pol: p, tof: None, right: None });
            }
        }
        self.pol.push_back(f);
        self.resolve(out);
    }

    pub fn push_tof(&mut self, f: Frame, out: &mut impl FnMut(Pair)) {
        if self.tof.len() == PENDING {
            self.tof.pop_front();
            self.stats.unpaired_tof += 1;
        }
        self.tof.push_back(f);
        self.resolve(out);
    }

    /// Releases pending polarization frames, oldest first, while `expired`
    /// says they have waited long enough for a partner.
    pub fn expire(&mut self, mut expired: impl FnMut(&Frame) -> bool, out: &mut impl FnMut(Pair)) {
        while let Some(p) = self.pol.front() {
            if !expired(p) {
                break;
            }
            if let Some(p) = self.pol.pop_front() {
                self.stats.unpaired_pol += 1;
                out(Pair { pol: p, tof: None, right: None });
            }
        }
    }

    /// Emits everything still pending, unpaired (end of stream).
    pub fn flush(&mut self, out: &mut impl FnMut(Pair)) {
        while let Some(p) = self.pol.pop_front() {
            self.stats.unpaired_pol += 1;
            out(Pair { pol: p, tof: None, right: None });
        }
        self.stats.unpaired_tof += self.tof.len() as u64;
        self.tof.clear();
    }

    fn resolve(&mut self, out: &mut impl FnMut(Pair)) {
        let tol = self.tolerance_ns;
        loop {
            let (Some(p), Some(t)) = (self.pol.front(), self.tof.front()) else { return };
            let (pt, tt) = (p.meta.host_rx_ns, t.meta.host_rx_ns);
            if tt + tol < pt {
                // The TOF frame is too old for any pending polarization frame.
                self.tof.pop_front();
                self.stats.unpaired_tof += 1;
            } else if pt + tol < tt {
                // No TOF frame will come close to this polarization frame any more.
                if let Some(p) = self.pol.pop_front() {
                    self.stats.unpaired_pol += 1;
                    out(Pair { pol: p, tof: None, right: None });
                }
            } else {
                // Within tolerance; but a later polarization frame may be nearer.
                if let Some(next) = self.pol.get(1) {
                    if next.meta.host_rx_ns.abs_diff(tt) < pt.abs_diff(tt) {
                        if let Some(p) = self.pol.pop_front() {
                            self.stats.unpaired_pol += 1;
                            out(Pair { pol: p, tof: None, right: None });
                        }
                        continue;
                    }
                } else if tt > pt {
                    // Only one candidate so far and it precedes the TOF frame: a later
                    // polarization frame could still be nearer; wait for it (or expiry).
                    if tt - pt > tol / 2 {
                        return;
                    }
                }
                if let (Some(p), Some(t)) = (self.pol.pop_front(), self.tof.pop_front()) {
                    self.stats.paired += 1;
                    out(Pair { pol: p, tof: Some(t), right: None });
                }
            }
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use stairsense_drivers::{BufferPool, FrameMeta, PixelFormat, StreamId};

    /// A 2×2 frame of `stream` captured (and received) at `t_ms`.
    pub(crate) fn frame(pool: &BufferPool, stream: StreamId, seq: u64, t_ms: u64) -> Frame {
        Frame {
            meta: FrameMeta {
                stream,
                seq,
                device_ts_ns: t_ms * 1_000_000,
                host_rx_ns: t_ms * 1_000_000,
                width: 2,
                height: 2,
                pixel_format: PixelFormat::Mono8,
                layout: None,
                exposure_us: 0.0,
                gain_db: 0.0,
            },
            payload: pool.try_take().unwrap(),
        }
    }

    #[test]
    fn pairs_nearest_and_counts_the_rest() {
        let pool = BufferPool::new(64, 4);
        let mut p = Pairer::new(20_000_000);
        let mut got: Vec<(u64, Option<u64>)> = Vec::new();
        let mut out = |pair: Pair| got.push((pair.pol.meta.seq, pair.tof.map(|t| t.meta.seq)));
        // pol at 30 fps (0, 33, 67, 100, 133), TOF at 15 fps (2, 69, 136) arriving interleaved.
        p.push_pol(frame(&pool, StreamId::PolLeft, 0, 0), &mut out);
        p.push_tof(frame(&pool, StreamId::TofDepth, 0, 2), &mut out);
        p.push_pol(frame(&pool, StreamId::PolLeft, 1, 33), &mut out);
        p.push_pol(frame(&pool, StreamId::PolLeft, 2, 67), &mut out);
        p.push_tof(frame(&pool, StreamId::TofDepth, 1, 69), &mut out);
        p.push_pol(frame(&pool, StreamId::PolLeft, 3, 100), &mut out);
        p.push_pol(frame(&pool, StreamId::PolLeft, 4, 133), &mut out);
        p.push_tof(frame(&pool, StreamId::TofDepth, 2, 300), &mut out);
        p.flush(&mut out);
        assert_eq!(got, vec![(0, Some(0)), (1, None), (2, Some(1)), (3, None), (4, None)]);
        assert_eq!(p.stats, PairingStats { paired: 2, unpaired_pol: 3, unpaired_tof: 1, unpaired_right: 0 });
        assert_eq!(pool.available(), 64, "every frame was released");
    }

    #[test]
    fn a_tof_frame_goes_to_the_nearer_pol_frame() {
        let pool = BufferPool::new(16, 4);
        let mut p = Pairer::new(20_000_000);
        let mut got = Vec::new();
        let mut out = |pair: Pair| got.push((pair.pol.meta.seq, pair.tof.map(|t| t.meta.seq)));
        p.push_pol(frame(&pool, StreamId::PolLeft, 0, 0), &mut out);
        p.push_pol(frame(&pool, StreamId::PolLeft, 1, 33), &mut out);
        p.push_tof(frame(&pool, StreamId::TofDepth, 0, 18), &mut out);
        p.flush(&mut out);
        assert_eq!(got, vec![(0, None), (1, Some(0))]);
    }
}
