//! `stairsense bench depth`: the whole depth stage on a dump's TOF frames,
//! on this thread (one core), with its parts; and the cloud of the first
//! frame as a NumPy file, so a peer (Open3D) can be timed on the same points.

use std::io::Write;
use std::path::Path;
use std::time::Instant;

use serde::Serialize;

use super::{DepthAnalyzer, DepthResult, DepthTimings};

/// Mean per-frame times, ms.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct DepthBench {
    pub frames: usize,
    pub iterations: usize,
    pub total_ms: f64,
    pub cloud_ms: f64,
    pub normals_ms: f64,
    pub up_ms: f64,
    pub segment_ms: f64,
    pub levels_ms: f64,
    pub model_ms: f64,
    /// The best (least disturbed) frame time seen.
    pub min_ms: f64,
}

/// Runs the analyser `iterations` times over `frames` (TOF depth, mm).
pub fn run(analyzer: &mut DepthAnalyzer, frames: &[Vec<u16>], iterations: usize) -> DepthBench {
    let mut r = DepthResult::empty();
    let mut sum = DepthTimings::default();
    let mut b = DepthBench { frames: frames.len(), iterations, min_ms: f64::INFINITY, ..DepthBench::default() };
    // One warm-up pass: buffers reach their size, caches warm.
    for f in frames {
        let _ = analyzer.analyse_into(f, &mut r);
    }
    let mut n = 0usize;
    let mut total_s = 0.0;
    for _ in 0..iterations {
        for f in frames {
            let t0 = Instant::now();
            if analyzer.analyse_into(f, &mut r).is_err() {
                continue;
            }
            let dt = t0.elapsed().as_secs_f64();
            total_s += dt;
            b.min_ms = b.min_ms.min(dt * 1e3);
            let t = r.timings;
            sum.cloud_us += t.cloud_us;
            sum.normals_us += t.normals_us;
            sum.up_us += t.up_us;
            sum.segment_us += t.segment_us;
            sum.levels_us += t.levels_us;
            sum.model_us += t.model_us;
            n += 1;
        }
    }
    let k = n.max(1) as f64;
    let ms = |us: u32| us as f64 / k / 1e3;
    b.total_ms = total_s * 1e3 / k;
    b.cloud_ms = ms(sum.cloud_us);
    b.normals_ms = ms(sum.normals_us);
    b.up_ms = ms(sum.up_us);
    b.segment_ms = ms(sum.segment_us);
    b.levels_ms = ms(sum.levels_us);
    b.model_ms = ms(sum.model_us);
    if !b.min_ms.is_finite() {
        b.min_ms = 0.0;
    }
    b
}

/// Writes the analyser's current cloud (valid points only, mm, float32
/// N×3) as a `.npy` file.
pub fn write_cloud_npy(analyzer: &DepthAnalyzer, path: &Path) -> std::io::Result<usize> {
    let pts: Vec<[f32; 3]> = analyzer.cloud().points.iter().copied().filter(|p| p[2].is_finite()).collect();
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, 3), }}", pts.len());
    // Magic (6) + version (2) + length (2) + header, padded with spaces to 64 bytes, ending in \n.
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    f.write_all(b"\x93NUMPY\x01\x00")?;
    f.write_all(&(header.len() as u16).to_le_bytes())?;
    f.write_all(header.as_bytes())?;
    for p in &pts {
        for v in p {
            f.write_all(&v.to_le_bytes())?;
        }
    }
    f.flush()?;
    Ok(pts.len())
}
