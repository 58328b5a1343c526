//! `stairsense bench polar`: times each chain on one thread and on all
//! threads, next to the memory floor measured in the same run.
//!
//! Memory floor: the chain reads R and writes W bytes; a memcpy of (R+W)/2
//! bytes moves the same R+W bytes through memory. ratio = chain / floor
//! (1.0 would mean the chain runs at memory speed).

use std::fmt;
use std::time::Instant;

use serde::{Deserialize, Serialize};
use stairsense_drivers::PixelFormat;

use super::bilinear::Rounding;
use super::error::PolarError;
use super::kernel::{rows_per_band, simd_name, MAX_BANDS};
use super::newton::PAD;
use super::pipeline::{Method, PolarConfig, PolarPipeline};
use super::pool::BandPool;
use super::raw::RawView;

/// What to run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BenchOptions {
    /// Timed frames per measurement (median and min are reported).
    pub iterations: usize,
    pub warmup: usize,
    /// "All threads"; 0 = `available_parallelism`.
    pub threads: usize,
    pub newton: bool,
    pub rounding: Rounding,
}

impl Default for BenchOptions {
    fn default() -> Self {
        BenchOptions { iterations: 30, warmup: 3, threads: 0, newton: true, rounding: Rounding::OpenCv }
    }
}

/// One chain at one thread count.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ChainTiming {
    pub chain: String,
    pub threads: usize,
    pub ms_median: f64,
    pub ms_min: f64,
    pub bytes_read: usize,
    pub bytes_written: usize,
    /// memcpy of (read + written)/2 bytes on the same number of threads.
    pub floor_ms: f64,
    pub ratio_to_floor: f64,
}

/// Everything `stairsense bench polar` prints (table) or emits (`--json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BenchReport {
    pub width: usize,
    pub height: usize,
    pub format: PixelFormat,
    pub iterations: usize,
    pub threads_all: usize,
    pub simd: String,
    pub chains: Vec<ChainTiming>,
}

impl BenchReport {
    /// Median ms of `chain` on `threads`.
    pub fn ms(&self, chain: &str, threads: usize) -> Option<f64> {
        self.chains.iter().find(|c| c.chain == chain && c.threads == threads).map(|c| c.ms_median)
    }
}

impl fmt::Display for BenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "polar bench: {}x{} {}, {} frames per row, SIMD {}",
            self.width, self.height, self.format, self.iterations, self.simd
        )?;
        writeln!(
            f,
            "{:<11} {:>7} {:>10} {:>9} {:>9} {:>9} {:>9} {:>8}",
            "chain", "threads", "ms median", "ms min", "MB read", "MB write", "floor ms", "x floor"
        )?;
        for c in &self.chains {
            writeln!(
                f,
                "{:<11} {:>7} {:>10.3} {:>9.3} {:>9.1} {:>9.1} {:>9.3} {:>8.2}",
                c.chain,
                c.threads,
                c.ms_median,
                c.ms_min,
                c.bytes_read as f64 / 1e6,
                c.bytes_written as f64 / 1e6,
                c.floor_ms,
                c.ratio_to_floor
            )?;
        }
        Ok(())
    }
}

fn median_min(mut t: Vec<f64>) -> (f64, f64) {
    t.sort_by(|a, b| a.total_cmp(b));
    let min = t.first().copied().unwrap_or(0.0);
    let med = t.get(t.len() / 2).copied().unwrap_or(0.0);
    (med, min)
}

/// Bytes a chain reads and writes per frame (each plane counted once per pass).
pub fn chain_bytes(method: Method, w: usize, h: usize, format: PixelFormat) -> (usize, usize) {
    let payload = format.payload_len(w as u32, h as u32).unwrap_or(0);
    let (mut r, mut wr) = (payload, 0usize);
    let src = if format == PixelFormat::Mono8 {
        payload
    } else {
        wr += w * h * 2;
        w * h * 2
    };
    let full_out = w * h * 13;
    match method {
        Method::Superpixel => {
            r += if format == PixelFormat::Mono8 { 0 } else { src };
            wr += full_out / 4;
        }
        Method::Bilinear => {
            r += if format == PixelFormat::Mono8 { 0 } else { src };
            wr += full_out;
        }
        Method::Newton => {
            let pad = (w + 2 * PAD) * (h + 2 * PAD) * 4;
            let orth = (w + 2) * (h + 2) * 4;
            r += if format == PixelFormat::Mono8 { 0 } else { src };
            wr += pad;
            r += pad;
            wr += orth;
            r += pad + orth;
            wr += full_out;
        }
    }
    (r, wr)
}

/// Times a memcpy of `bytes` on `pool`, split in bands.
fn floor_ms(pool: &BandPool, src: &[u8], dst: &mut [u8], bytes: usize, opts: &BenchOptions) -> f64 {
    let bytes = bytes.min(src.len()).min(dst.len());
    let chunk = bytes.div_ceil(rows_per_band(1 << 16, pool.threads()).max(1)).max(1);
    let chunk = bytes.div_ceil(MAX_BANDS.min((1 << 16) / chunk.max(1)).max(1)).max(chunk);
    let mut times = Vec::with_capacity(opts.iterations);
    for it in 0..opts.warmup + opts.iterations {
        let mut jobs: [Option<(&[u8], &mut [u8])>; MAX_BANDS] = {
            let mut i = src[..bytes].chunks(chunk).zip(dst[..bytes].chunks_mut(chunk));
            std::array::from_fn(|_| i.next())
        };
        let t = Instant::now();
        pool.for_each(&mut jobs, &|j| {
            if let Some((s, d)) = j.as_mut() {
                d.copy_from_slice(s);
            }
        });
        if it >= opts.warmup {
            times.push(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    std::hint::black_box(&dst);
    median_min(times).0
}

/// Runs every chain on 1 thread and on all threads, with the memory floor.
pub fn run_polar_bench(raw: &RawView<'_>, opts: &BenchOptions) -> Result<BenchReport, PolarError> {
    let (w, h) = (raw.width(), raw.height());
    let all = if opts.threads == 0 {
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
    } else {
        opts.threads
    };
    let mut counts = vec![1];
    if all > 1 {
        counts.push(all);
    }
    let methods: Vec<Method> = Method::ALL.into_iter().filter(|m| opts.newton || *m != Method::Newton).collect();
    let max_bytes = methods
        .iter()
        .map(|m| {
            let (r, wr) = chain_bytes(*m, w, h, raw.format());
            (r + wr).div_ceil(2)
        })
        .max()
        .unwrap_or(0);
    let src = vec![1u8; max_bytes];
    let mut dst = vec![0u8; max_bytes];
    let mut chains = Vec::new();
    for &threads in &counts {
        let mut cfg = PolarConfig::all(w, h, threads);
        cfg.keep_angles = false;
        cfg.newton = opts.newton;
        cfg.rounding = opts.rounding;
        let mut p = PolarPipeline::new(cfg)?;
        let pool = BandPool::new(threads)?;
        for &m in &methods {
            let mut times = Vec::with_capacity(opts.iterations);
            for it in 0..opts.warmup + opts.iterations {
                let t = Instant::now();
                let out = p.process(raw, m)?;
                std::hint::black_box(out);
                if it >= opts.warmup {
                    times.push(t.elapsed().as_secs_f64() * 1e3);
                }
            }
            let (med, min) = median_min(times);
            let (r, wr) = chain_bytes(m, w, h, raw.format());
            let fl = floor_ms(&pool, &src, &mut dst, (r + wr).div_ceil(2), opts);
            chains.push(ChainTiming {
                chain: m.name().into(),
                threads,
                ms_median: med,
                ms_min: min,
                bytes_read: r,
                bytes_written: wr,
                floor_ms: fl,
                ratio_to_floor: if fl > 0.0 { med / fl } else { 0.0 },
            });
        }
    }
    Ok(BenchReport {
        width: w,
        height: h,
        format: raw.format(),
        iterations: opts.iterations,
        threads_all: all,
        simd: simd_name().into(),
        chains,
    })
}
