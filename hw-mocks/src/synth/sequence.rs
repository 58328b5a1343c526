//! The whole run: render every frame in host-time order and write the dump.
//! Rendering (rayon, all cores) and writing (zstd, its own workers) overlap:
//! a writer thread takes finished frames through a short queue.

use std::path::Path;
use std::time::Instant;

use stairsense_drivers::dump::{DenseTruth, DumpWriter, FrameTruth, TofPose};
use stairsense_drivers::{FrameMeta, StreamId};

use super::pol::{PolEye, PolRenderer};
use super::tof::TofRenderer;
use super::{SceneModel, SynthConfig, SynthError, SynthReport};

struct PolJob {
    left: (FrameMeta, Vec<u8>),
    right: Option<(FrameMeta, Vec<u8>)>,
    truth: FrameTruth,
    dense: Option<DenseTruth>,
}

enum Job {
    Pol(Box<PolJob>),
    /// Truth of a polarization frame period that was not rendered (`tof_only`).
    Truth(Box<FrameTruth>),
    Tof {
        depth: (FrameMeta, Vec<u8>),
        ir: (FrameMeta, Vec<u8>),
    },
}

#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Event {
    Pol(u32),
    Tof(u32),
}

fn u16_le(v: &[u16]) -> Vec<u8> {
    let mut out = Vec::with_capacity(v.len() * 2);
    for x in v {
        out.extend_from_slice(&x.to_le_bytes());
    }
    out
}

/// Renders `cfg` and writes the MCAP dump to `out`.
pub fn synthesize(cfg: &SynthConfig, out: &Path) -> Result<SynthReport, SynthError> {
    let start = Instant::now();
    let model = SceneModel::build(cfg)?;
    let writer = DumpWriter::create(out, model.rig(), Some(model.scene_truth()))?;
    let left = PolRenderer::new(&model, PolEye::Left)?;
    let right = if cfg.right { Some(PolRenderer::new(&model, PolEye::Right)?) } else { None };
    let tof = TofRenderer::new(&model);

    // Events in host receive order (ties: polarization first).
    let mut events: Vec<(u64, Event)> = (0..model.pol_frames())
        .map(|k| (model.pol_meta(StreamId::PolLeft, k).host_rx_ns, Event::Pol(k)))
        .chain((0..model.tof_frames()).map(|j| (model.tof_meta(StreamId::TofDepth, j).host_rx_ns, Event::Tof(j))))
        .collect();
    events.sort();

    let raw_len = left.raw_len();
    let (tx, rx) = crossbeam_channel::bounded::<Job>(2);
    let (ret_tx, ret_rx) = crossbeam_channel::bounded::<Vec<u8>>(6);
    let mut counts = (0u32, 0u32);
    let result = std::thread::scope(|s| {
        let handle = s.spawn(move || -> Result<(), SynthError> {
            let mut writer = writer;
            for job in rx {
                match job {
                    Job::Pol(job) => {
                        let PolJob { left, right, truth, dense } = *job;
                        writer.write_frame(&left.0, &left.1)?;
                        // Hand the buffer back for reuse (dropped when the queue is full).
                        ret_tx.try_send(left.1).ok();
                        if let Some((meta, data)) = right {
                            writer.write_frame(&meta, &data)?;
                            ret_tx.try_send(data).ok();
                        }
                        writer.write_truth(&truth)?;
                        if let Some(d) = dense {
                            writer.write_dense(&d, truth.host_rx_ns)?;
                        }
                    }
                    Job::Truth(truth) => writer.write_truth(&truth)?,
                    Job::Tof { depth, ir } => {
                        writer.write_frame(&depth.0, &depth.1)?;
                        writer.write_frame(&ir.0, &ir.1)?;
                    }
                }
            }
            writer.finish()?;
            Ok(())
        });
        let tof_poses = |k: u32| -> Vec<TofPose> {
            (0..model.tof_frames())
                .filter(|&j| model.pol_frame_at(model.tof_time_s(j)) == k)
                .map(|j| TofPose { frame: j as u64, world_from_tof: model.world_from_tof(j) })
                .collect()
        };
        let buffer = || ret_rx.try_recv().unwrap_or_else(|_| vec![0u8; raw_len]);
        let mut depth = vec![0u16; tof.pixels()];
        let mut ir = vec![0u16; tof.pixels()];
        let render = (|| -> Result<(), SynthError> {
            for &(_, ev) in &events {
                let job = match ev {
                    Event::Pol(k) if cfg.tof_only => Job::Truth(Box::new(FrameTruth {
                        frame: k as u64,
                        host_rx_ns: model.pol_meta(StreamId::PolLeft, k).host_rx_ns,
                        world_from_pol: model.world_from_pol(k),
                        label: cfg.scene.label(),
                        bbox_px: None,
                        edges_px: left.visible_edges(k),
                        dense: false,
                        tof_poses: tof_poses(k),
                    })),
                    Event::Pol(k) => {
                        let want_dense = cfg.dense_every > 0 && k % cfg.dense_every == 0;
                        let mut dense = want_dense.then(|| DenseTruth {
                            frame: k as u64,
                            width: left.width(),
                            height: left.height(),
                            depth_mm: Vec::new(),
                            normals: Vec::new(),
                        });
                        let mut raw = buffer();
                        let stats = left.render(k, &mut raw, None, dense.as_mut())?;
                        let meta = model.pol_meta(StreamId::PolLeft, k);
                        let right_frame = match &right {
                            Some(r) => {
                                let mut rraw = buffer();
                                r.render(k, &mut rraw, None, None)?;
                                counts.0 += 1;
                                Some((model.pol_meta(StreamId::PolRight, k), rraw))
                            }
                            None => None,
                        };
                        counts.0 += 1;
                        let truth = FrameTruth {
                            frame: k as u64,
                            host_rx_ns: meta.host_rx_ns,
                            world_from_pol: stats.world_from_cam,
                            label: cfg.scene.label(),
                            bbox_px: stats.stair_bbox_px,
                            edges_px: left.visible_edges(k),
                            dense: want_dense,
                            tof_poses: tof_poses(k),
                        };
                        Job::Pol(Box::new(PolJob { left: (meta, raw), right: right_frame, truth, dense }))
                    }
                    Event::Tof(j) => {
                        tof.render(j, &mut depth, &mut ir, None)?;
                        counts.1 += 1;
                        Job::Tof {
                            depth: (model.tof_meta(StreamId::TofDepth, j), u16_le(&depth)),
                            ir: (model.tof_meta(StreamId::TofIr, j), u16_le(&ir)),
                        }
                    }
                };
                if tx.send(job).is_err() {
                    return Err(SynthError::WriterGone);
                }
            }
            Ok(())
        })();
        drop(tx);
        let written = handle.join().map_err(|_| SynthError::WriterGone)?;
        // A writer error explains a render-side WriterGone: report it first.
        written?;
        render
    });
    result?;
    let bytes = std::fs::metadata(out)
        .map_err(|source| {
            SynthError::Dump(stairsense_drivers::dump::DumpError::Io { path: out.to_path_buf(), source })
        })?
        .len();
    Ok(SynthReport {
        frames: cfg.frames,
        pol_frames: counts.0,
        tof_frames: counts.1,
        bytes,
        render_ms: start.elapsed().as_secs_f64() * 1e3,
    })
}
