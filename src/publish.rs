//! The pipeline's sinks on iceoryx2: products to `polar`, per-frame results
//! to `stairs`, health to `health`. One set of publishers (thread-safe
//! variant) is shared by the polar and output threads, so each service has
//! one publisher and a restarted daemon still finds a free slot.

use std::sync::Arc;

use stairsense_drivers::{FrameMeta, SourceState, StreamId};
use stairsense_msgs::{HealthMsg, StairsMsg, MAX_STAGES, STAGE_ACQUISITION, STAGE_PAIRING, STAGE_POLAR};

use crate::ipc::{self, IpcConfig, IpcError, ThreadsafePublishers};
use crate::pipeline::monotonic_ns;
use crate::pipeline::{FrameRecord, HealthSnapshot, OutputSink, PolarSink, SinkError, StageTimes};
use crate::polar::Products;
use crate::recon::{ReconFrame, ReconSink};

fn sink_err(sink: &'static str) -> impl Fn(IpcError) -> SinkError {
    move |e| SinkError { sink, detail: e.to_string() }
}

/// Opens the services; the returned handle is shared by both sinks.
pub fn open(cfg: &IpcConfig) -> Result<Arc<ThreadsafePublishers>, IpcError> {
    ThreadsafePublishers::new(cfg).map(Arc::new)
}

/// Publishes polarization products.
pub struct IpcPolarSink {
    pubs: Arc<ThreadsafePublishers>,
    seq: u64,
}

impl IpcPolarSink {
    pub fn new(pubs: Arc<ThreadsafePublishers>) -> Self {
        IpcPolarSink { pubs, seq: 0 }
    }
}

impl PolarSink for IpcPolarSink {
    fn publish(&mut self, meta: &FrameMeta, t: &StageTimes, products: &Products) -> Result<(), SinkError> {
        let mut h = ipc::polar_header(meta, meta.seq);
        h.stage_start_ns[STAGE_ACQUISITION] = meta.host_rx_ns;
        h.stage_end_ns[STAGE_ACQUISITION] = t.acquired_ns;
        h.stage_start_ns[STAGE_PAIRING] = t.pairing_start_ns;
        h.stage_end_ns[STAGE_PAIRING] = t.pairing_end_ns;
        h.stage_start_ns[STAGE_POLAR] = t.polar_start_ns;
        h.stage_end_ns[STAGE_POLAR] = t.polar_end_ns;
        self.seq += 1;
        self.pubs.publish_polar(&h, products).map(|_| ()).map_err(sink_err("polar"))
    }
}

/// Publishes per-frame results and health; keeps its messages preallocated.
pub struct IpcOutputSink {
    pubs: Arc<ThreadsafePublishers>,
    stairs: StairsMsg,
    health: HealthMsg,
    last_edge_frames: [u64; 4],
    last_health_ns: u64,
}

impl IpcOutputSink {
    pub fn new(pubs: Arc<ThreadsafePublishers>) -> Self {
        IpcOutputSink {
            pubs,
            stairs: StairsMsg::ZERO,
            health: HealthMsg::ZERO,
            last_edge_frames: [0; 4],
            last_health_ns: 0,
        }
    }
}

fn state_code(s: SourceState) -> u8 {
    match s {
        SourceState::Idle => stairsense_msgs::SENSOR_IDLE,
        SourceState::Streaming => stairsense_msgs::SENSOR_STREAMING,
        SourceState::Stalled => stairsense_msgs::SENSOR_STALLED,
        SourceState::Disconnected => stairsense_msgs::SENSOR_DISCONNECTED,
        SourceState::Reconnecting => stairsense_msgs::SENSOR_RECONNECTING,
        SourceState::Ended => stairsense_msgs::SENSOR_ENDED,
    }
}

impl OutputSink for IpcOutputSink {
    fn frame(&mut self, r: &FrameRecord) -> Result<(), SinkError> {
        // One sample per polarization frame: the depth stage's latest result
        // (capture_ns is its TOF frame's), so subscribers can rely on the cadence.
        let m = &mut self.stairs;
        *m = r.stairs;
        m.seq = r.seq;
        self.pubs.publish_stairs(m).map(|_| ()).map_err(sink_err("stairs"))
    }

    fn health(&mut self, s: &HealthSnapshot) -> Result<(), SinkError> {
        let now = monotonic_ns();
        let dt_s = if self.last_health_ns > 0 { (now - self.last_health_ns) as f64 / 1e9 } else { 0.0 };
        let h = &mut self.health;
        h.seq = s.seq;
        h.uptime_ns = s.uptime_ns;
        // One source feeds every stream in replay; with cameras each has its own.
        let state = s.sources.iter().map(|x| x.state).next().unwrap_or(SourceState::Idle);
        let reconnects: u64 = s.sources.iter().map(|x| x.reconnects).sum();
        let timeouts: u64 = s.sources.iter().map(|x| x.timeouts).sum();
        for id in StreamId::ALL {
            let i = id.index();
            let sensor = &mut h.sensors[i];
            sensor.present = (s.edge_frames[i] > 0) as u8;
            sensor.state = if sensor.present == 1 { state_code(state) } else { stairsense_msgs::SENSOR_IDLE };
            sensor.delivered = s.edge_frames[i];
            sensor.dropped = s.edge_drops[i];
            sensor.fps = if dt_s > 0.0 {
                ((s.edge_frames[i] - self.last_edge_frames[i].min(s.edge_frames[i])) as f64 / dt_s) as f32
            } else {
                0.0
            };
            sensor.timeouts = timeouts;
            sensor.reconnects = reconnects;
            self.last_edge_frames[i] = s.edge_frames[i];
        }
        let n = s.stages.len().min(MAX_STAGES);
        h.stage_count = n as u32;
        for (dst, (stage, l)) in h.stages.iter_mut().zip(&s.stages) {
            dst.set_name(stage.name());
            dst.p50_us = l.p50_us as f32;
            dst.p99_us = l.p99_us as f32;
            dst.max_us = l.max_us as f32;
            dst.frames = l.frames;
            dst.drops = 0;
        }
        if let Some(first) = h.stages.first_mut() {
            first.drops = s.edge_drops.iter().sum();
        }
        match &s.last_error {
            Some(e) if h.last_error_str() != e.as_str() => h.set_last_error(e, now),
            _ => {}
        }
        h.detector = s.detector;
        (h.recon, h.recon_status, h.recon_reason) = (s.recon.state, s.recon.status, s.recon.reason);
        self.last_health_ns = now;
        self.pubs.publish_health(h).map(|_| ()).map_err(sink_err("health"))
    }
}

/// Publishes reconstructions on `recon`.
pub struct IpcReconSink {
    pubs: Arc<ThreadsafePublishers>,
    seq: u64,
}

impl IpcReconSink {
    pub fn new(pubs: Arc<ThreadsafePublishers>) -> Self {
        IpcReconSink { pubs, seq: 0 }
    }
}

impl ReconSink for IpcReconSink {
    fn publish(&mut self, f: &ReconFrame<'_>) -> Result<(), SinkError> {
        use stairsense_msgs::{ReconHeader, RECON_SEQ_NONE, RECON_STAGE_RECONSTRUCTION, RECON_STAGE_STEREO};
        let s = f.summary;
        let c = f.camera;
        let mut h = ReconHeader::ZERO;
        h.seq = self.seq;
        h.polar_seq = s.polar_seq;
        h.tof_seq = s.tof_seq.unwrap_or(RECON_SEQ_NONE);
        h.capture_ns = s.capture_ns;
        h.status = s.status_code;
        h.reason = s.reason_code;
        h.reason_flags = ReconHeader::reason_flag(s.reason_code);
        for (i, stage) in [RECON_STAGE_STEREO, RECON_STAGE_RECONSTRUCTION].into_iter().enumerate() {
            h.stage_start_ns[stage] = s.stage_ns[i][0];
            h.stage_end_ns[stage] = s.stage_ns[i][1];
        }
        (h.image_width, h.image_height) = (c.width, c.height);
        (h.roi_col0, h.roi_row0, h.width, h.height) = (s.roi[0], s.roi[1], s.roi[2], s.roi[3]);
        (h.fx, h.fy, h.cx, h.cy, h.distortion) = (c.fx, c.fy, c.cx, c.cy, c.distortion);
        h.stereo_coverage = s.stereo_coverage;
        h.stairs = *f.stairs;
        self.seq += 1;
        self.pubs.publish_recon(&h, f.depth_mm).map(|_| ()).map_err(sink_err("recon"))
    }
}
