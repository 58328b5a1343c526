//! `stairsense inspect`: what a dump holds, and pictures of one frame.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use serde::Serialize;
use stairsense_drivers::dump::{DumpError, DumpReader, DumpRecord, FrameTruth, SceneTruth};
use stairsense_drivers::{FrameMeta, PixelFormat, Rig, StreamId};

use crate::polar::{self, Method, PolarConfig, PolarPipeline, RawView};
use crate::viz::{self, Rgb, VizError};

/// Why `inspect` failed.
#[derive(Debug, thiserror::Error)]
pub enum InspectError {
    #[error(transparent)]
    Dump(#[from] DumpError),
    #[error(transparent)]
    Viz(#[from] VizError),
    #[error(transparent)]
    Polar(#[from] polar::PolarError),
    #[error("{path}: frame {frame} not found: the dump has {available} pol_left frames (0..{available})")]
    NoSuchFrame { path: PathBuf, frame: u64, available: u64 },
    #[error("{path}: {detail}")]
    Io { path: PathBuf, detail: String },
    #[error("depth stage: {0}")]
    Depth(#[from] crate::depth::cloud::CloudError),
    #[error("reconstruction: {0}")]
    Recon(#[from] crate::recon::ReconSetupError),
}

/// One stream, as `inspect` reports it.
#[derive(Debug, Clone, Serialize)]
pub struct StreamReport {
    pub frames: u64,
    pub width: u32,
    pub height: u32,
    pub pixel_format: PixelFormat,
    pub fps: Option<f64>,
    pub duration_s: f64,
    pub missing_frames: u64,
    pub max_gap_ms: f64,
    pub seq_reversals: u64,
    pub ts_reversals: u64,
    pub ts_jumps: u64,
    pub mbytes: f64,
}

/// Truth, summarised.
#[derive(Debug, Clone, Serialize)]
pub struct TruthReport {
    pub scene: SceneTruth,
    pub frames_with_truth: u64,
    pub dense_frames: Vec<u64>,
    pub frames_with_stairs_in_view: u64,
}

/// The summary `inspect FILE` prints.
#[derive(Debug, Clone, Serialize)]
pub struct InspectSummary {
    pub file: String,
    pub file_mbytes: f64,
    pub format_version: String,
    pub streams: BTreeMap<StreamId, StreamReport>,
    pub rig: Option<Rig>,
    pub truth: Option<TruthReport>,
}

/// Builds the summary of an opened dump.
pub fn summarize(reader: &DumpReader) -> Result<InspectSummary, DumpError> {
    let info = reader.info();
    let streams = info
        .streams
        .iter()
        .map(|(id, s)| {
            let m = &s.monitor;
            let duration_s = match (m.first_rx_ns, m.last_rx_ns) {
                (Some(a), Some(b)) => (b.saturating_sub(a)) as f64 / 1e9,
                _ => 0.0,
            };
            let r = StreamReport {
                frames: s.frames,
                width: s.width,
                height: s.height,
                pixel_format: s.pixel_format,
                fps: m.fps(),
                duration_s,
                missing_frames: m.missing,
                max_gap_ms: m.max_gap_ns as f64 / 1e6,
                seq_reversals: m.seq_reversals,
                ts_reversals: m.ts_reversals,
                ts_jumps: m.ts_jumps,
                mbytes: s.bytes as f64 / 1e6,
            };
            (*id, r)
        })
        .collect();
    let truth = match &info.scene {
        Some(scene) => {
            let truths = reader.truths()?;
            Some(TruthReport {
                scene: scene.clone(),
                frames_with_truth: truths.len() as u64,
                dense_frames: info.dense_frames.clone(),
                frames_with_stairs_in_view: truths.iter().filter(|t| t.bbox_px.is_some()).count() as u64,
            })
        }
        None => None,
    };
    Ok(InspectSummary {
        file: reader.path().display().to_string(),
        file_mbytes: info.file_bytes as f64 / 1e6,
        format_version: info.format_version.clone(),
        streams,
        rig: info.rig.clone(),
        truth,
    })
}

impl fmt::Display for InspectSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "{}  ({:.1} MB, stairsense dump format {})", self.file, self.file_mbytes, self.format_version)?;
        writeln!(f, "\nstreams:")?;
        writeln!(
            f,
            "  {:<10} {:>6} {:>11} {:<12} {:>7} {:>8} {:>8} {:>9} {:>10}",
            "stream", "frames", "size", "format", "fps", "dur s", "missing", "max gap", "ts anom."
        )?;
        for (id, s) in &self.streams {
            writeln!(
                f,
                "  {:<10} {:>6} {:>11} {:<12} {:>7} {:>8.2} {:>8} {:>6.1} ms {:>10}",
                id.name(),
                s.frames,
                format!("{}x{}", s.width, s.height),
                s.pixel_format.name(),
                s.fps.map_or("-".into(), |v| format!("{v:.2}")),
                s.duration_s,
                s.missing_frames,
                s.max_gap_ms,
                s.ts_reversals + s.ts_jumps + s.seq_reversals,
            )?;
        }
        if let Some(rig) = &self.rig {
            writeln!(f, "\nrig:")?;
            let cam = |name: &str, c: &stairsense_drivers::CameraModel, f: &mut fmt::Formatter<'_>| {
                writeln!(
                    f,
                    "  {name:<10} {}x{}  fx {:.2} fy {:.2} cx {:.2} cy {:.2}  dist {:?}",
                    c.width, c.height, c.fx, c.fy, c.cx, c.cy, c.distortion
                )
            };
            cam("pol_left", &rig.pol_left, f)?;
            if let Some(r) = &rig.pol_right {
                cam("pol_right", r, f)?;
            }
            cam("tof", &rig.tof, f)?;
            let t = rig.pol_from_tof.translation_mm;
            writeln!(f, "  pol_from_tof     t = ({:.2}, {:.2}, {:.2}) mm", t[0], t[1], t[2])?;
            if let Some(rl) = &rig.right_from_left {
                let t = rl.translation_mm;
                writeln!(f, "  right_from_left  t = ({:.2}, {:.2}, {:.2}) mm", t[0], t[1], t[2])?;
            }
        }
        match &self.truth {
            None => writeln!(f, "\ntruth: none (not a synthetic dump)")?,
            Some(t) => {
                let s = &t.scene;
                writeln!(
                    f,
                    "\ntruth: scene `{}`, label {}, seed {}, n = {}",
                    s.scene,
                    s.label.name(),
                    s.seed,
                    s.refractive_index
                )?;
                if let Some(st) = &s.stairs {
                    let r: Vec<f64> = st.steps.iter().map(|x| x.riser_mm).collect();
                    let g: Vec<f64> = st.steps.iter().map(|x| x.tread_mm).collect();
                    let range = |v: &[f64]| {
                        let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
                        let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                        format!("{lo:.1}–{hi:.1}")
                    };
                    writeln!(
                        f,
                        "  stairs: {} steps, riser {} mm, tread {} mm, width {:.0} mm, yaw {:.1}°, first edge at {:.0} mm",
                        st.steps.len(),
                        range(&r),
                        range(&g),
                        st.width_mm,
                        st.yaw_deg,
                        st.first_edge_mm
                    )?;
                }
                writeln!(
                    f,
                    "  {} frames with truth, stairs in view in {}, dense truth for frames {:?}",
                    t.frames_with_truth, t.frames_with_stairs_in_view, t.dense_frames
                )?;
            }
        }
        Ok(())
    }
}

/// Writes the pictures of pol_left frame `frame` into `out_dir`; returns their paths.
pub fn render_frame(reader: &DumpReader, frame: u64, out_dir: &Path) -> Result<Vec<PathBuf>, InspectError> {
    std::fs::create_dir_all(out_dir)
        .map_err(|e| InspectError::Io { path: out_dir.to_path_buf(), detail: e.to_string() })?;
    let available = reader.info().streams.get(&StreamId::PolLeft).map_or(0, |s| s.frames);
    // The pol frame, the TOF frames nearest in capture time, and the truth.
    let mut pol: Option<(FrameMeta, Vec<u8>)> = None;
    let mut tof: BTreeMap<StreamId, (FrameMeta, Vec<u8>)> = BTreeMap::new();
    let mut right: Option<(FrameMeta, Vec<u8>)> = None;
    let mut truth: Option<FrameTruth> = None;
    let mut pol_index = 0u64;
    let mut cur = reader.cursor();
    while let Some(rec) = cur.next() {
        match rec? {
            DumpRecord::Frame { meta, data } if meta.stream == StreamId::PolLeft => {
                if pol_index == frame {
                    pol = Some((meta, data.to_vec()));
                }
                pol_index += 1;
            }
            DumpRecord::Frame { meta, data } if meta.stream == StreamId::PolRight => {
                // The right frame of the same exposure (the pair shares its capture time).
                let better = match (&pol, &right) {
                    (_, None) => true,
                    (Some((p, _)), Some((old, _))) => {
                        meta.host_rx_ns.abs_diff(p.host_rx_ns) < old.host_rx_ns.abs_diff(p.host_rx_ns)
                    }
                    (None, Some(_)) => true,
                };
                if better {
                    right = Some((meta, data.to_vec()));
                }
            }
            DumpRecord::Frame { meta, data } if matches!(meta.stream, StreamId::TofDepth | StreamId::TofIr) => {
                let better = match (&pol, tof.get(&meta.stream)) {
                    (_, None) => true,
                    (Some((p, _)), Some((old, _))) => {
                        meta.host_rx_ns.abs_diff(p.host_rx_ns) < old.host_rx_ns.abs_diff(p.host_rx_ns)
                    }
                    (None, Some(_)) => true,
                };
                if better {
                    tof.insert(meta.stream, (meta, data.to_vec()));
                }
            }
            DumpRecord::Truth(t) if t.frame == frame => truth = Some(t),
            _ => {}
        }
    }
    let (meta, data) = pol.ok_or(InspectError::NoSuchFrame { path: reader.path().to_path_buf(), frame, available })?;
    let mut written = Vec::new();
    let name = |what: &str| out_dir.join(format!("frame{frame:04}_{what}.png"));

    // Raw mosaic, every pixel as the sensor saw it, scaled to 8 bits.
    let raw = RawView::from_frame(&meta, &data)?;
    let (w, h) = (raw.width(), raw.height());
    let mut codes = vec![0u16; w * h];
    polar::unpack::unpack(&raw, &mut codes)?;
    let shift = meta.pixel_format.significant_bits().saturating_sub(8);
    let mosaic: Vec<u8> = codes.iter().map(|c| (c >> shift).min(255) as u8).collect();
    let p = name("mosaic");
    viz::write_png(&p, w, h, png::ColorType::Grayscale, &mosaic)?;
    written.push(p);

    // Polarization products at half resolution (superpixel).
    let mut cfg = PolarConfig::all(w, h, 1);
    cfg.bilinear = false;
    cfg.newton = false;
    cfg.keep_angles = false;
    let mut pipe = PolarPipeline::new(cfg)?;
    let prod = pipe.process(&raw, Method::Superpixel)?;
    let (pw, ph) = (prod.width, prod.height);
    let intensity = viz::normalize_to_u8(&prod.intensity, 0.01, 0.99);
    let dop: Vec<u8> = prod.dop.iter().map(|d| ((d / 0.3).clamp(0.0, 1.0) * 255.0) as u8).collect();
    let p = name("dop");
    viz::write_png(&p, pw, ph, png::ColorType::Grayscale, &dop)?;
    written.push(p);
    let aop = Rgb {
        width: pw,
        height: ph,
        data: prod
            .aop
            .iter()
            .zip(&prod.dop)
            .flat_map(|(a, d)| {
                let c = viz::turbo(*a as f64 / std::f64::consts::PI);
                let k = (d / 0.05).clamp(0.0, 1.0);
                c.map(|v| (v as f32 * k) as u8)
            })
            .collect(),
    };
    let p = name("aop");
    aop.write_png(&p)?;
    written.push(p);

    // Truth overlay on the intensity image (half resolution: full-res px / 2).
    if let Some(t) = &truth {
        let mut img = Rgb::from_gray(pw, ph, &intensity);
        let half = |q: [f64; 2]| [(q[0] - 0.5) / 2.0, (q[1] - 0.5) / 2.0];
        if let Some(b) = t.bbox_px {
            let a = half([b[0], b[1]]);
            let c = half([b[2], b[3]]);
            img.rect([a[0], a[1], c[0], c[1]], [0, 255, 0], 3);
        }
        for e in &t.edges_px {
            img.line(half(e[0]), half(e[1]), [255, 40, 40], 3);
        }
        let p = name("truth");
        img.write_png(&p)?;
        written.push(p);
    }

    if let Some((m, d)) = tof.get(&StreamId::TofDepth) {
        let depth: Vec<u16> = d.chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]])).collect();
        let img = viz::depth_to_rgb(m.width as usize, m.height as usize, &depth, 300.0, 4000.0);
        let p = name("tof_depth");
        img.write_png(&p)?;
        written.push(p);
        if let Some(rig) = reader.info().rig.as_ref().filter(|r| r.tof.width == m.width && r.tof.height == m.height) {
            let p = name("segmentation");
            draw_segmentation(rig, &depth, &p)?;
            written.push(p);
        }
    }
    // The reconstruction of this frame, and its error against the dense truth.
    if let Some(rig) = reader.info().rig.as_ref() {
        let right_prod = match right.as_ref().filter(|(m, _)| m.host_rx_ns.abs_diff(meta.host_rx_ns) <= 20_000_000) {
            Some((m, d)) => {
                let raw = RawView::from_frame(m, d)?;
                let mut cfg = PolarConfig::all(raw.width(), raw.height(), 1);
                (cfg.bilinear, cfg.newton, cfg.keep_angles) = (false, false, false);
                let mut pipe = PolarPipeline::new(cfg)?;
                Some(pipe.process(&raw, Method::Superpixel)?.clone())
            }
            None => None,
        };
        let dense = reader.dense_truth(frame)?;
        let tof_depth = tof.get(&StreamId::TofDepth).map(|(m, d)| (m.seq, m.host_rx_ns, &d[..]));
        written.extend(draw_recon(rig, frame, meta.host_rx_ns, prod, right_prod.as_ref(), tof_depth, dense, &name)?);
    }
    if let Some((m, d)) = tof.get(&StreamId::TofIr) {
        let ir: Vec<f32> = d.chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]]) as f32).collect();
        let p = name("tof_ir");
        viz::write_png(
            &p,
            m.width as usize,
            m.height as usize,
            png::ColorType::Grayscale,
            &viz::normalize_to_u8(&ir, 0.01, 0.99),
        )?;
        written.push(p);
    }
    Ok(written)
}

/// The reconstruction of one frame (the daemon's stage, run once): its depth
/// map in a colour map over the ROI, and |z − z_true| (0–20 mm) when the
/// dump has dense truth for the frame.
#[allow(clippy::too_many_arguments)]
fn draw_recon(
    rig: &Rig,
    frame: u64,
    capture_ns: u64,
    left: &crate::polar::Products,
    right: Option<&crate::polar::Products>,
    tof: Option<(u64, u64, &[u8])>,
    truth: Option<stairsense_drivers::dump::DenseTruth>,
    name: &dyn Fn(&str) -> PathBuf,
) -> Result<Vec<PathBuf>, InspectError> {
    use crate::recon::{ReconFrame, ReconSink, ReconStage};
    use std::sync::{Arc, Mutex};
    type Captured = Arc<Mutex<Option<([u32; 4], Vec<f32>, Option<&'static str>)>>>;
    struct Capture(Captured);
    impl ReconSink for Capture {
        fn publish(&mut self, f: &ReconFrame<'_>) -> Result<(), crate::pipeline::SinkError> {
            if let Ok(mut g) = self.0.lock() {
                *g = Some((f.summary.roi, f.depth_mm.to_vec(), f.summary.reason));
            }
            Ok(())
        }
    }
    let captured: Captured = Arc::default();
    let cfg = crate::config::ReconConfig { every_n_frames: 1, ..Default::default() };
    let stage = ReconStage::start(rig, &cfg, Box::new(Capture(captured.clone())), None, false, true)?;
    stage.offer(frame, capture_ns, left, right, tof, None);
    let _ = stage.finish();
    let Some((roi, depth, reason)) = captured.lock().ok().and_then(|mut g| g.take()) else { return Ok(Vec::new()) };
    if let Some(r) = reason {
        tracing::info!(frame, "reconstruction degraded: {r}");
    }
    let (w, h) = (roi[2] as usize, roi[3] as usize);
    let mut finite: Vec<f32> = depth.iter().copied().filter(|z| z.is_finite()).collect();
    if finite.is_empty() {
        return Ok(Vec::new());
    }
    finite.sort_unstable_by(f32::total_cmp);
    let (lo, hi) = (finite[finite.len() / 100], finite[finite.len() * 99 / 100].max(finite[0] + 1.0));
    let paint = |v: &[f32], lo: f32, hi: f32| Rgb {
        width: w,
        height: h,
        data: v
            .iter()
            .flat_map(
                |z| if z.is_finite() { viz::turbo(((z - lo) / (hi - lo)).clamp(0.0, 1.0) as f64) } else { [0; 3] },
            )
            .collect(),
    };
    let mut written = Vec::new();
    let p = name("recon");
    paint(&depth, lo, hi).write_png(&p)?;
    written.push(p);
    if let Some(t) = truth {
        let err: Vec<f32> = (0..w * h)
            .map(|i| match crate::recon::truth_z_at(&t, roi[0] as usize + i % w, roi[1] as usize + i / w) {
                Some(zt) if depth[i].is_finite() => (depth[i] - zt).abs(),
                _ => f32::NAN,
            })
            .collect();
        let p = name("recon_error");
        paint(&err, 0.0, 20.0).write_png(&p)?;
        written.push(p);
    }
    Ok(written)
}

/// The depth stage on one TOF frame, drawn: horizontal surfaces in greens,
/// vertical ones in reds (one shade per plane), the fitted nosings as
/// yellow lines (cyan when the flight goes down), over the depth image.
fn draw_segmentation(rig: &Rig, depth: &[u16], path: &Path) -> Result<(), InspectError> {
    use crate::depth::{DepthAnalyzer, DepthOptions, PlaneKind, Verdict};
    let (w, h) = (rig.tof.width as usize, rig.tof.height as usize);
    let mut a = DepthAnalyzer::new(&rig.tof, &rig.pol_from_tof, DepthOptions::default());
    let r = a.analyse(depth)?;
    let mut img = viz::depth_to_rgb(w, h, depth, 300.0, 4000.0);
    for px in img.data.chunks_exact_mut(3) {
        for v in px.iter_mut() {
            *v /= 3;
        }
    }
    let seg = a.segmentation();
    let d = a.segmentation_step();
    let gw = w.div_ceil(d);
    for row in 0..h {
        for col in 0..w {
            let label = seg.labels.get((row / d) * gw + col / d).copied().unwrap_or(0) as usize;
            let Some(plane) = label.checked_sub(1).and_then(|i| seg.planes.get(i)) else { continue };
            let shade = (60 + (label * 53) % 160) as u8;
            let c = match plane.kind {
                PlaneKind::Horizontal => [shade / 3, 255 - shade / 2, shade / 2],
                PlaneKind::Vertical => [255 - shade / 3, shade / 3, shade / 4],
            };
            img.put(col as i64, row as i64, c);
        }
    }
    if let Some(m) = &r.model {
        let tof_from_pol = rig.pol_from_tof.inverse();
        let colour = if m.direction == Verdict::Downstairs { [0, 230, 255] } else { [255, 230, 0] };
        let to_px = |p: [f32; 3]| {
            let q = tof_from_pol.apply([p[0] as f64, p[1] as f64, p[2] as f64]);
            rig.tof.project(q)
        };
        for s in m.steps.iter().filter(|s| s.edge_seen) {
            if let (Some(a), Some(b)) = (to_px(s.edge_left_mm), to_px(s.edge_right_mm)) {
                img.line(a, b, colour, 2);
            }
        }
    }
    img.write_png(path)?;
    Ok(())
}
