//! Per-stream bookkeeping of what arrives: counts, sequence gaps, timestamp
//! reversals and jumps, rate. Used by health, `inspect` and the fault tests.

use serde::Serialize;

use crate::frame::FrameMeta;

/// What one frame told the monitor, beyond "one more frame".
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Anomaly {
    /// Sequence numbers skipped: `missing` frames never arrived.
    SeqGap { missing: u64 },
    /// Sequence number went backwards or repeated.
    SeqReversal,
    /// Device timestamp went backwards.
    TimestampReversal,
    /// Device timestamp advanced by more than `jump_factor` nominal periods.
    TimestampJump { delta_ns: u64 },
}

/// Running statistics of one stream.
#[derive(Debug, Clone, Default, Serialize)]
pub struct StreamMonitor {
    pub frames: u64,
    pub missing: u64,
    pub seq_reversals: u64,
    pub ts_reversals: u64,
    pub ts_jumps: u64,
    pub first_rx_ns: Option<u64>,
    pub last_rx_ns: Option<u64>,
    /// Largest host-receive gap between consecutive frames.
    pub max_gap_ns: u64,
    #[serde(skip)]
    last_seq: Option<u64>,
    #[serde(skip)]
    last_device_ts_ns: Option<u64>,
    /// Median-free running period estimate (EWMA of device deltas), ns.
    #[serde(skip)]
    period_ns: f64,
}

impl StreamMonitor {
    /// A jump is a device-time step of more than this many periods.
    pub const JUMP_FACTOR: f64 = 3.0;

    pub fn observe(&mut self, m: &FrameMeta) -> Option<Anomaly> {
        self.frames += 1;
        self.first_rx_ns.get_or_insert(m.host_rx_ns);
        if let Some(prev) = self.last_rx_ns {
            self.max_gap_ns = self.max_gap_ns.max(m.host_rx_ns.saturating_sub(prev));
        }
        self.last_rx_ns = Some(m.host_rx_ns);

        let mut anomaly = None;
        if let Some(prev) = self.last_seq {
            if m.seq <= prev {
                self.seq_reversals += 1;
                anomaly = Some(Anomaly::SeqReversal);
            } else if m.seq > prev + 1 {
                let missing = m.seq - prev - 1;
                self.missing += missing;
                anomaly = Some(Anomaly::SeqGap { missing });
            }
        }
        self.last_seq = Some(m.seq);

        if let Some(prev) = self.last_device_ts_ns {
            if m.device_ts_ns < prev {
                self.ts_reversals += 1;
                anomaly = Some(Anomaly::TimestampReversal);
            } else {
                let delta = m.device_ts_ns - prev;
                // Seq gaps legitimately stretch the device delta.
                let frames_spanned = match anomaly {
                    Some(Anomaly::SeqGap { missing }) => missing + 1,
                    _ => 1,
                } as f64;
                let per_frame = delta as f64 / frames_spanned;
                if self.period_ns > 0.0 && per_frame > Self::JUMP_FACTOR * self.period_ns {
                    self.ts_jumps += 1;
                    anomaly = Some(Anomaly::TimestampJump { delta_ns: delta });
                } else if self.period_ns == 0.0 {
                    self.period_ns = per_frame;
                } else {
                    self.period_ns = 0.8 * self.period_ns + 0.2 * per_frame;
                }
            }
        }
        self.last_device_ts_ns = Some(m.device_ts_ns);
        anomaly
    }

    /// Mean rate over the frames seen, by host receive time.
    pub fn fps(&self) -> Option<f64> {
        let (a, b) = (self.first_rx_ns?, self.last_rx_ns?);
        (self.frames > 1 && b > a).then(|| (self.frames - 1) as f64 * 1e9 / (b - a) as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{PixelFormat, StreamId};

    fn meta(seq: u64, ts: u64) -> FrameMeta {
        FrameMeta {
            stream: StreamId::TofDepth,
            seq,
            device_ts_ns: ts,
            host_rx_ns: ts,
            width: 2,
            height: 2,
            pixel_format: PixelFormat::Coord3dC16,
            layout: None,
            exposure_us: 0.0,
            gain_db: 0.0,
        }
    }

    #[test]
    fn detects_gaps_reversals_and_jumps() {
        let mut m = StreamMonitor::default();
        let p = 33_000_000;
        assert_eq!(m.observe(&meta(0, 0)), None);
        assert_eq!(m.observe(&meta(1, p)), None);
        assert_eq!(m.observe(&meta(4, 4 * p)), Some(Anomaly::SeqGap { missing: 2 }));
        assert_eq!(m.observe(&meta(5, 3 * p)), Some(Anomaly::TimestampReversal));
        assert_eq!(m.observe(&meta(6, 20 * p)), Some(Anomaly::TimestampJump { delta_ns: 17 * p }));
        assert_eq!(m.observe(&meta(6, 21 * p)), Some(Anomaly::SeqReversal));
        assert_eq!((m.missing, m.ts_reversals, m.ts_jumps, m.seq_reversals), (2, 1, 1, 1));
    }
}
