//! A fake device that needs no dump: fixed test patterns at a fixed rate,
//! out of a preallocated pool, with no allocation per frame. For pipeline
//! tests and soak runs.

use std::time::{Duration, Instant};

use stairsense_drivers::source::SourceStats;
use stairsense_drivers::{
    BufferPool, Frame, FrameMeta, FrameSource, MosaicLayout, PixelFormat, SourceError, SourceState, StreamId,
};

/// Settings of the pattern device.
#[derive(Debug, Clone)]
pub struct PatternOptions {
    /// Polarization frames to deliver (then end of stream); `None` runs forever.
    pub frames: Option<u64>,
    pub pol_width: u32,
    pub pol_height: u32,
    /// A TOF depth frame after every `tof_every`-th polarization frame (0: none).
    pub tof_every: u64,
    pub period: Duration,
    /// Pace at `period` in wall time; otherwise as fast as taken.
    pub realtime: bool,
    pub buffers: usize,
}

impl Default for PatternOptions {
    fn default() -> Self {
        PatternOptions {
            frames: Some(100),
            pol_width: 256,
            pol_height: 192,
            tof_every: 2,
            period: Duration::from_millis(33),
            realtime: false,
            buffers: 16,
        }
    }
}

/// The pattern device.
pub struct PatternSource {
    opts: PatternOptions,
    pol_pool: BufferPool,
    tof_pool: BufferPool,
    pol_seq: u64,
    tof_seq: u64,
    tof_due: bool,
    started: Option<Instant>,
    state: SourceState,
    stats: SourceStats,
}

pub const TOF_WIDTH: u32 = 64;
pub const TOF_HEIGHT: u32 = 48;

impl PatternSource {
    pub fn new(opts: PatternOptions) -> Self {
        let pol_len = (opts.pol_width * opts.pol_height) as usize;
        let tof_len = (TOF_WIDTH * TOF_HEIGHT * 2) as usize;
        PatternSource {
            pol_pool: BufferPool::new(opts.buffers, pol_len),
            tof_pool: BufferPool::new(opts.buffers, tof_len),
            opts,
            pol_seq: 0,
            tof_seq: 0,
            tof_due: false,
            started: None,
            state: SourceState::Idle,
            stats: SourceStats::default(),
        }
    }

    /// The byte at mosaic (row, col) of polarization frame `seq`: a ramp with a
    /// per-cell polarization signature, so every frame differs and decodes to a known DoP.
    pub fn pol_byte(seq: u64, row: u32, col: u32) -> u8 {
        let base = 60 + ((row / 2 + col / 2 + seq as u32) % 64) as u8;
        // Cell angle ↔ brightness: 0° brightest, 90° darkest (light polarized along 0°).
        match MosaicLayout::IMX250MZR.angle_at(row as usize, col as usize).degrees() {
            0 => base + 40,
            45 | 135 => base + 20,
            _ => base,
        }
    }
}

impl FrameSource for PatternSource {
    fn name(&self) -> &str {
        "pattern"
    }

    fn start(&mut self) -> Result<(), SourceError> {
        if self.state == SourceState::Idle {
            self.started = Some(Instant::now());
            self.state = SourceState::Streaming;
        }
        Ok(())
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<Frame, SourceError> {
        let Some(t0) = self.started else {
            return Err(SourceError::NotStarted { source_name: "pattern".into() });
        };
        if self.state == SourceState::Ended {
            return Err(SourceError::EndOfStream { source_name: "pattern".into() });
        }
        if !self.tof_due && self.opts.frames.is_some_and(|n| self.pol_seq >= n) {
            self.state = SourceState::Ended;
            return Err(SourceError::EndOfStream { source_name: "pattern".into() });
        }
        let period_ns = self.opts.period.as_nanos() as u64;
        let t_ns = if self.tof_due {
            self.pol_seq.saturating_sub(1) * period_ns + 1_000_000
        } else {
            self.pol_seq * period_ns
        };
        if self.opts.realtime {
            let due = t0 + Duration::from_nanos(t_ns);
            let now = Instant::now();
            if due > now + timeout {
                std::thread::sleep(timeout);
                self.stats.timeouts += 1;
                return Err(SourceError::Timeout {
                    source_name: "pattern".into(),
                    waited_ms: timeout.as_millis() as u64,
                });
            }
            std::thread::sleep(due.saturating_duration_since(now));
        }
        let host_rx_ns = 1_000_000_000 + t_ns;
        let frame = if self.tof_due {
            self.tof_due = false;
            let Some(mut buf) = self.tof_pool.try_take() else {
                self.stats.dropped += 1;
                return Err(SourceError::PoolExhausted { source_name: "pattern".into() });
            };
            let depth = 1500 + (self.tof_seq % 100) as u16;
            for px in buf.storage_mut().chunks_exact_mut(2) {
                px.copy_from_slice(&depth.to_le_bytes());
            }
            buf.set_len((TOF_WIDTH * TOF_HEIGHT * 2) as usize);
            let meta = FrameMeta {
                stream: StreamId::TofDepth,
                seq: self.tof_seq,
                device_ts_ns: host_rx_ns,
                host_rx_ns,
                width: TOF_WIDTH,
                height: TOF_HEIGHT,
                pixel_format: PixelFormat::Coord3dC16,
                layout: None,
                exposure_us: 0.0,
                gain_db: 0.0,
            };
            self.tof_seq += 1;
            Frame { meta, payload: buf }
        } else {
            let Some(mut buf) = self.pol_pool.try_take() else {
                self.stats.dropped += 1;
                self.pol_seq += 1;
                return Err(SourceError::PoolExhausted { source_name: "pattern".into() });
            };
            let (w, h, seq) = (self.opts.pol_width, self.opts.pol_height, self.pol_seq);
            let data = buf.storage_mut();
            for row in 0..h {
                for col in 0..w {
                    data[(row * w + col) as usize] = Self::pol_byte(seq, row, col);
                }
            }
            buf.set_len((w * h) as usize);
            let meta = FrameMeta {
                stream: StreamId::PolLeft,
                seq,
                device_ts_ns: host_rx_ns,
                host_rx_ns,
                width: w,
                height: h,
                pixel_format: PixelFormat::Mono8,
                layout: Some(MosaicLayout::IMX250MZR),
                exposure_us: 1000.0,
                gain_db: 0.0,
            };
            self.pol_seq += 1;
            self.tof_due = self.opts.tof_every > 0 && self.pol_seq.is_multiple_of(self.opts.tof_every);
            Frame { meta, payload: buf }
        };
        self.stats.delivered += 1;
        Ok(frame)
    }

    fn stop(&mut self) -> Result<(), SourceError> {
        if self.state != SourceState::Ended {
            self.state = SourceState::Idle;
            self.started = None;
        }
        Ok(())
    }

    fn state(&self) -> SourceState {
        self.state
    }

    fn stats(&self) -> SourceStats {
        self.stats
    }
}
