//! Device clocks and counters made usable on the host: device timestamps
//! mapped onto CLOCK_MONOTONIC, and short hardware frame counters extended
//! to 64 bits. Pure, so every driver shares one tested implementation.

/// `CLOCK_MONOTONIC` in nanoseconds, the host clock every driver stamps
/// frames with. The same clock as `stairsense_msgs::monotonic_ns` (which
/// subscribers use without depending on drivers); a root-crate test checks
/// that the two agree.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    if rc != 0 {
        return 0;
    }
    (ts.tv_sec as u64).wrapping_mul(1_000_000_000).wrapping_add(ts.tv_nsec as u64)
}

/// Maps a device clock onto the host's monotonic clock.
///
/// Each frame gives one sample `host_rx − device_ts`: the true offset plus
/// the transfer latency, which is never negative. The smallest sample in a
/// sliding window is therefore the best offset estimate; a window (rather
/// than the all-time minimum) follows the slow drift between the two quartz
/// clocks. The mapped time is never later than the receive time, and it
/// never goes backwards.
#[derive(Debug, Clone)]
pub struct ClockMapper {
    window: [i128; Self::WINDOW],
    filled: usize,
    next: usize,
    last_device_ns: Option<u64>,
    last_mapped_ns: u64,
    resets: u64,
}

impl Default for ClockMapper {
    fn default() -> Self {
        Self::new()
    }
}

impl ClockMapper {
    /// Frames in the sliding window (about 4 s at 30 fps).
    pub const WINDOW: usize = 128;

    pub fn new() -> Self {
        ClockMapper {
            window: [0; Self::WINDOW],
            filled: 0,
            next: 0,
            last_device_ns: None,
            last_mapped_ns: 0,
            resets: 0,
        }
    }

    /// Feeds one frame and returns its capture time on the host clock, ns.
    /// A device timestamp of 0 (devices without a clock) maps to `host_rx_ns`.
    pub fn map(&mut self, device_ts_ns: u64, host_rx_ns: u64) -> u64 {
        if device_ts_ns == 0 {
            return host_rx_ns;
        }
        if let Some(prev) = self.last_device_ns {
            // A device clock that jumps back (device reset, reconnect) starts a new estimate.
            if device_ts_ns < prev {
                self.filled = 0;
                self.next = 0;
                self.resets += 1;
            }
        }
        self.last_device_ns = Some(device_ts_ns);
        let sample = host_rx_ns as i128 - device_ts_ns as i128;
        self.window[self.next] = sample;
        self.next = (self.next + 1) % Self::WINDOW;
        self.filled = (self.filled + 1).min(Self::WINDOW);
        let offset = self.window[..self.filled].iter().copied().min().unwrap_or(sample);
        let mapped = (device_ts_ns as i128 + offset).clamp(0, host_rx_ns as i128) as u64;
        // Monotonic output even while the window minimum moves.
        let mapped = mapped.max(self.last_mapped_ns).min(host_rx_ns);
        self.last_mapped_ns = mapped;
        mapped
    }

    /// How often the device clock jumped backwards.
    pub fn resets(&self) -> u64 {
        self.resets
    }
}

/// Extends a hardware frame counter of `bits` bits (GigE Vision block ids
/// are 16 bits and skip 0; U3V block ids are 64 bits) to a rising 64-bit
/// sequence, and counts the frames missing between consecutive deliveries.
#[derive(Debug, Clone)]
pub struct SeqExtender {
    bits: u32,
    zero_invalid: bool,
    last_raw: Option<u64>,
    last_extended: u64,
    restarts: u64,
}

impl SeqExtender {
    /// Counters that wrap within this many values of their maximum wrapped;
    /// a counter that goes back further restarted (device reset).
    const WRAP_WINDOW: u64 = 1024;

    pub fn new(bits: u32, zero_invalid: bool) -> Self {
        SeqExtender { bits: bits.clamp(1, 64), zero_invalid, last_raw: None, last_extended: 0, restarts: 0 }
    }

    fn max_raw(&self) -> u64 {
        if self.bits == 64 {
            u64::MAX
        } else {
            (1u64 << self.bits) - 1
        }
    }

    /// Returns `(extended_seq, missing_before_this_frame)`.
    pub fn push(&mut self, raw: u64) -> (u64, u64) {
        let max = self.max_raw();
        let raw = raw & max;
        let Some(last) = self.last_raw else {
            self.last_raw = Some(raw);
            self.last_extended = raw;
            return (raw, 0);
        };
        self.last_raw = Some(raw);
        let step = if raw > last {
            raw - last
        } else if last >= max.saturating_sub(Self::WRAP_WINDOW) && raw < Self::WRAP_WINDOW {
            // Wrapped: count up to the maximum, then from the first valid value.
            let first = u64::from(self.zero_invalid);
            (max - last) + (raw - first.min(raw)) + 1
        } else {
            // Restarted (or repeated): continue above the last value, no loss counted.
            self.restarts += 1;
            1
        };
        self.last_extended = self.last_extended.saturating_add(step);
        (self.last_extended, step - 1)
    }

    /// How often the counter went back without wrapping.
    pub fn restarts(&self) -> u64 {
        self.restarts
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mapper_finds_the_minimum_latency_offset() {
        let mut m = ClockMapper::new();
        let offset = 5_000_000_000i128;
        let latencies = [3_000_000u64, 1_000_000, 2_500_000, 1_200_000, 4_000_000];
        let mut out = Vec::new();
        for (k, lat) in latencies.iter().enumerate() {
            let dev = 1_000_000_000 + k as u64 * 33_333_333;
            let host = (dev as i128 + offset) as u64 + lat;
            let mapped = m.map(dev, host);
            assert!(mapped <= host, "never later than reception");
            out.push(mapped);
        }
        // After the 1 ms sample, capture = device + offset + 1 ms.
        let dev4 = 1_000_000_000 + 4 * 33_333_333u64;
        assert_eq!(out[4], (dev4 as i128 + offset) as u64 + 1_000_000);
        assert!(out.windows(2).all(|w| w[1] >= w[0]));
    }

    #[test]
    fn mapper_restarts_on_device_clock_reset() {
        let mut m = ClockMapper::new();
        m.map(10_000_000_000, 20_000_000_000);
        let mapped = m.map(1_000_000, 20_040_000_000);
        assert_eq!(m.resets(), 1);
        assert_eq!(mapped, 20_040_000_000);
        assert_eq!(m.map(0, 42), 42, "no device clock: the receive time");
    }

    #[test]
    fn seq_extends_16_bit_wraps_and_counts_gaps() {
        let mut s = SeqExtender::new(16, true);
        assert_eq!(s.push(65_533), (65_533, 0));
        assert_eq!(s.push(65_535), (65_535, 1));
        assert_eq!(s.push(1), (65_536, 0), "GigE Vision skips block id 0: no loss");
        assert_eq!(s.push(4), (65_539, 2));
        let mut u = SeqExtender::new(16, false);
        u.push(65_535);
        assert_eq!(u.push(0), (65_536, 0));
    }

    #[test]
    fn seq_restart_keeps_rising_without_counting_losses() {
        let mut s = SeqExtender::new(64, false);
        s.push(500);
        assert_eq!(s.push(1), (501, 0));
        assert_eq!(s.push(3), (503, 1));
        assert_eq!(s.restarts(), 1);
    }
}
