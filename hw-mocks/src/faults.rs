//! Fault injection around any [`FrameSource`]: what a flaky cable, a busy
//! USB bus or a misconfigured camera looks like from the daemon's side.
//!
//! Plans are written as a comma-separated spec, the same from the CLI and
//! from tests, e.g. `drop@5,truncate@7:1000,stall@10:300ms,disconnect%40:500ms`.
//! A trigger is `@N` (the N-th frame from the inner source, 0-based),
//! `%N` (every N-th) or `~P` (with probability P, seeded).

use std::str::FromStr;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use stairsense_drivers::source::SourceStats;
use stairsense_drivers::{BufferPool, Frame, FrameSource, PixelFormat, SourceError, SourceState};

/// One kind of fault.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fault {
    /// The frame never arrives.
    Drop,
    /// The payload loses its last `bytes` bytes.
    Truncate { bytes: usize },
    /// The payload gains `bytes` extra bytes.
    Oversize { bytes: usize },
    /// `count` distinct payload bytes are flipped.
    FlipBytes { count: usize },
    /// The device clock steps forward by `ns` from this frame on.
    TimestampJump { ns: u64 },
    /// The device clock steps back by `ns` from this frame on.
    TimestampReverse { ns: u64 },
    /// No frame for `ms` of wall time; then the held frame arrives.
    Stall { ms: u64 },
    /// The device disappears: frames captured in the next `ms` (capture time) are lost, then it reconnects.
    Disconnect { ms: u64 },
    /// The frame claims a different pixel format than it carries.
    WrongFormat { format: PixelFormat },
}

/// When a fault fires.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Trigger {
    At(u64),
    Every(u64),
    Probability(f64),
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultRule {
    pub fault: Fault,
    pub trigger: Trigger,
}

/// A set of rules with the seed for probabilistic triggers and byte flips.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FaultPlan {
    pub rules: Vec<FaultRule>,
    pub seed: u64,
}

/// A fault spec that does not parse; names the item and what is allowed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("fault spec item `{item}`: {reason}. Form: KIND(@N|%N|~P)[:ARG], KIND one of drop, truncate:BYTES, oversize:BYTES, flip:COUNT, ts-jump:DUR, ts-reverse:DUR, stall:DUR, disconnect:DUR, format:mono8|mono12|mono12p|mono16; DUR like 250ms or 2s")]
pub struct FaultSpecError {
    pub item: String,
    pub reason: String,
}

fn parse_duration_ms(s: &str) -> Option<u64> {
    if let Some(v) = s.strip_suffix("ms") {
        v.parse().ok()
    } else if let Some(v) = s.strip_suffix('s') {
        v.parse::<f64>().ok().filter(|v| *v >= 0.0).map(|v| (v * 1000.0).round() as u64)
    } else {
        None
    }
}

impl FromStr for FaultRule {
    type Err = FaultSpecError;
    fn from_str(item: &str) -> Result<Self, Self::Err> {
        let err = |reason: &str| FaultSpecError { item: item.to_string(), reason: reason.to_string() };
        let (head, arg) = match item.split_once(':') {
            Some((h, a)) => (h, Some(a)),
            None => (item, None),
        };
        let pos = head.find(['@', '%', '~']).ok_or_else(|| err("missing trigger @N, %N or ~P"))?;
        let (kind, trig) = head.split_at(pos);
        let (sym, val) = trig.split_at(1);
        let trigger = match sym {
            "@" => Trigger::At(val.parse().map_err(|_| err("@ needs a frame index"))?),
            "%" => match val.parse::<u64>() {
                Ok(n) if n > 0 => Trigger::Every(n),
                _ => return Err(err("% needs a period ≥ 1")),
            },
            _ => match val.parse::<f64>() {
                Ok(p) if (0.0..=1.0).contains(&p) => Trigger::Probability(p),
                _ => return Err(err("~ needs a probability in [0, 1]")),
            },
        };
        let num = |what: &str| -> Result<usize, FaultSpecError> {
            arg.ok_or_else(|| err(&format!("needs :{what}")))?
                .parse()
                .map_err(|_| err(&format!("{what} must be a whole number")))
        };
        let dur = || -> Result<u64, FaultSpecError> {
            arg.and_then(parse_duration_ms).ok_or_else(|| err("needs a duration such as :250ms or :2s"))
        };
        let fault = match kind {
            "drop" => Fault::Drop,
            "truncate" => Fault::Truncate { bytes: num("BYTES")? },
            "oversize" => Fault::Oversize { bytes: num("BYTES")? },
            "flip" => Fault::FlipBytes { count: num("COUNT")? },
            "ts-jump" => Fault::TimestampJump { ns: dur()? * 1_000_000 },
            "ts-reverse" => Fault::TimestampReverse { ns: dur()? * 1_000_000 },
            "stall" => Fault::Stall { ms: dur()? },
            "disconnect" => Fault::Disconnect { ms: dur()? },
            "format" => Fault::WrongFormat {
                format: match arg {
                    Some("mono8") => PixelFormat::Mono8,
                    Some("mono12") => PixelFormat::Mono12,
                    Some("mono12p") => PixelFormat::Mono12p,
                    Some("mono16") => PixelFormat::Mono16,
                    _ => return Err(err("format needs :mono8, :mono12, :mono12p or :mono16")),
                },
            },
            _ => return Err(err("unknown fault kind")),
        };
        Ok(FaultRule { fault, trigger })
    }
}

impl FaultPlan {
    /// Parses a comma-separated spec. An empty spec is an empty plan.
    pub fn parse(spec: &str, seed: u64) -> Result<Self, FaultSpecError> {
        let rules =
            spec.split(',').map(str::trim).filter(|s| !s.is_empty()).map(str::parse).collect::<Result<_, _>>()?;
        Ok(FaultPlan { rules, seed })
    }
}

/// Counts of injected faults, by kind.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct FaultCounts {
    pub dropped: u64,
    pub truncated: u64,
    pub oversized: u64,
    pub flipped: u64,
    pub ts_jumps: u64,
    pub ts_reversals: u64,
    pub stalls: u64,
    pub disconnects: u64,
    pub lost_while_disconnected: u64,
    pub wrong_format: u64,
}

enum Hold {
    None,
    Stall { frame: Frame, until: Instant },
    Disconnected { until_capture_ns: u64 },
}

/// Wraps a source and injects the plan's faults.
pub struct FaultySource<S> {
    inner: S,
    plan: FaultPlan,
    name: String,
    rng: ChaCha8Rng,
    /// Frames pulled from the inner source so far (the trigger index).
    index: u64,
    ts_offset_ns: i128,
    hold: Hold,
    oversize_pool: Option<BufferPool>,
    counts: FaultCounts,
    reconnects: u64,
    state_override: Option<SourceState>,
}

impl<S: FrameSource> FaultySource<S> {
    pub fn new(inner: S, plan: FaultPlan) -> Self {
        let name = format!("faulty({})", inner.name());
        FaultySource {
            rng: ChaCha8Rng::seed_from_u64(plan.seed),
            inner,
            plan,
            name,
            index: 0,
            ts_offset_ns: 0,
            hold: Hold::None,
            oversize_pool: None,
            counts: FaultCounts::default(),
            reconnects: 0,
            state_override: None,
        }
    }

    pub fn counts(&self) -> FaultCounts {
        self.counts
    }

    pub fn inner(&self) -> &S {
        &self.inner
    }

    fn fires(&mut self, t: Trigger, index: u64) -> bool {
        match t {
            Trigger::At(n) => index == n,
            Trigger::Every(n) => index % n == n - 1,
            Trigger::Probability(p) => self.rng.gen_bool(p),
        }
    }

    /// Applies the faults due for this frame; an error means it was consumed.
    fn apply(&mut self, mut frame: Frame, index: u64) -> Result<Frame, SourceError> {
        for i in 0..self.plan.rules.len() {
            let rule = self.plan.rules[i];
            if !self.fires(rule.trigger, index) {
                continue;
            }
            match rule.fault {
                Fault::Drop => {
                    self.counts.dropped += 1;
                    return Err(self.transient_drop());
                }
                Fault::Truncate { bytes } => {
                    let n = frame.payload.len().saturating_sub(bytes);
                    frame.payload.set_len(n);
                    self.counts.truncated += 1;
                }
                Fault::Oversize { bytes } => {
                    frame = self.oversize(frame, bytes)?;
                    self.counts.oversized += 1;
                }
                Fault::FlipBytes { count } => {
                    let data = frame.payload.as_mut_slice();
                    let count = count.min(data.len());
                    // Distinct positions, so exactly `count` bytes differ afterwards.
                    let mut flipped = 0;
                    let mut guard = 0usize;
                    let mut seen: Vec<usize> = Vec::with_capacity(count);
                    while flipped < count && guard < count * 64 + 64 {
                        guard += 1;
                        let i = self.rng.gen_range(0..data.len());
                        if seen.contains(&i) {
                            continue;
                        }
                        seen.push(i);
                        data[i] ^= self.rng.gen_range(1..=255u8);
                        flipped += 1;
                    }
                    self.counts.flipped += 1;
                }
                Fault::TimestampJump { ns } => {
                    self.ts_offset_ns += ns as i128;
                    self.counts.ts_jumps += 1;
                }
                Fault::TimestampReverse { ns } => {
                    self.ts_offset_ns -= ns as i128;
                    self.counts.ts_reversals += 1;
                }
                Fault::Stall { ms } => {
                    self.counts.stalls += 1;
                    self.hold = Hold::Stall { frame, until: Instant::now() + Duration::from_millis(ms) };
                    self.state_override = Some(SourceState::Stalled);
                    return Err(SourceError::Timeout { source_name: self.name.clone(), waited_ms: 0 });
                }
                Fault::Disconnect { ms } => {
                    self.counts.disconnects += 1;
                    self.counts.lost_while_disconnected += 1;
                    self.hold = Hold::Disconnected { until_capture_ns: frame.meta.host_rx_ns + ms * 1_000_000 };
                    self.state_override = Some(SourceState::Disconnected);
                    return Err(self.disconnected());
                }
                Fault::WrongFormat { format } => {
                    frame.meta.pixel_format = format;
                    self.counts.wrong_format += 1;
                }
            }
        }
        let ts = frame.meta.device_ts_ns as i128 + self.ts_offset_ns;
        frame.meta.device_ts_ns = ts.clamp(0, u64::MAX as i128) as u64;
        Ok(frame)
    }

    fn transient_drop(&self) -> SourceError {
        SourceError::Timeout { source_name: self.name.clone(), waited_ms: 0 }
    }

    fn disconnected(&self) -> SourceError {
        SourceError::Disconnected { source_name: self.name.clone(), reason: "injected disconnect".into() }
    }

    fn oversize(&mut self, frame: Frame, bytes: usize) -> Result<Frame, SourceError> {
        let need = frame.payload.len() + bytes;
        if frame.payload.capacity() >= need {
            let mut frame = frame;
            let old = frame.payload.len();
            frame.payload.set_len(need);
            frame.payload.as_mut_slice()[old..].fill(0xA5);
            return Ok(frame);
        }
        // Bigger than the driver's buffers: move into a buffer of our own, allocated once.
        let pool = match &self.oversize_pool {
            Some(p) if p.capacity_bytes() >= need => p.clone(),
            _ => {
                let p = BufferPool::new(4, need);
                self.oversize_pool = Some(p.clone());
                p
            }
        };
        let mut buf = pool.try_take().ok_or_else(|| SourceError::PoolExhausted { source_name: self.name.clone() })?;
        let old = frame.payload.len();
        buf.fill_from(frame.payload.as_slice());
        buf.set_len(need);
        buf.as_mut_slice()[old..].fill(0xA5);
        Ok(Frame { meta: frame.meta, payload: buf })
    }
}

impl<S: FrameSource> FrameSource for FaultySource<S> {
    fn name(&self) -> &str {
        &self.name
    }

    fn start(&mut self) -> Result<(), SourceError> {
        self.inner.start()
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<Frame, SourceError> {
        match std::mem::replace(&mut self.hold, Hold::None) {
            Hold::None => {}
            Hold::Stall { frame, until } => {
                let now = Instant::now();
                if until > now + timeout {
                    std::thread::sleep(timeout);
                    self.hold = Hold::Stall { frame, until };
                    return Err(SourceError::Timeout {
                        source_name: self.name.clone(),
                        waited_ms: timeout.as_millis() as u64,
                    });
                }
                std::thread::sleep(until.saturating_duration_since(now));
                self.state_override = None;
                return Ok(frame);
            }
            Hold::Disconnected { until_capture_ns } => {
                // Frames captured while the device is away are lost, one error each.
                let frame = self.inner.next_frame(timeout)?;
                self.index += 1;
                if frame.meta.host_rx_ns < until_capture_ns {
                    self.counts.lost_while_disconnected += 1;
                    self.hold = Hold::Disconnected { until_capture_ns };
                    return Err(self.disconnected());
                }
                self.reconnects += 1;
                self.state_override = None;
                let index = self.index - 1;
                return self.apply(frame, index);
            }
        }
        let frame = self.inner.next_frame(timeout)?;
        let index = self.index;
        self.index += 1;
        self.apply(frame, index)
    }

    fn stop(&mut self) -> Result<(), SourceError> {
        self.hold = Hold::None;
        self.state_override = None;
        self.inner.stop()
    }

    fn state(&self) -> SourceState {
        self.state_override.unwrap_or_else(|| self.inner.state())
    }

    fn stats(&self) -> SourceStats {
        let mut s = self.inner.stats();
        let lost = self.counts.dropped + self.counts.lost_while_disconnected;
        s.dropped += lost;
        s.delivered = s.delivered.saturating_sub(lost);
        s.reconnects += self.reconnects;
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_specs_and_rejects_bad_ones() {
        let p = FaultPlan::parse(
            "drop@5, truncate%3:100, stall~0.5:250ms, disconnect@9:2s, format@1:mono12, ts-jump@2:10ms",
            1,
        )
        .unwrap();
        assert_eq!(p.rules.len(), 6);
        assert_eq!(p.rules[0], FaultRule { fault: Fault::Drop, trigger: Trigger::At(5) });
        assert_eq!(p.rules[1].fault, Fault::Truncate { bytes: 100 });
        assert_eq!(p.rules[2], FaultRule { fault: Fault::Stall { ms: 250 }, trigger: Trigger::Probability(0.5) });
        assert_eq!(p.rules[3].fault, Fault::Disconnect { ms: 2000 });
        assert_eq!(p.rules[5].fault, Fault::TimestampJump { ns: 10_000_000 });
        for bad in ["drop", "drop@x", "truncate@1", "stall@1:5", "frob@1", "drop%0", "drop~2"] {
            let e = FaultPlan::parse(bad, 0).unwrap_err();
            assert_eq!(e.item, bad);
        }
        assert!(FaultPlan::parse("", 0).unwrap().rules.is_empty());
    }
}
