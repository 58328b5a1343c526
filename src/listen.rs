//! `stairsense listen`: a zero-copy subscriber of the daemon's services.
//!
//! It opens the `events` service and the chosen publish-subscribe services
//! under a prefix, blocks in an iceoryx2 `WaitSet` on the event listener (no
//! polling), and prints one line per received sample: plain text or JSON
//! lines. It stops after `count` samples, on SIGINT/SIGTERM, or when no sample
//! arrived for `timeout`. Gaps in `seq` are reported per line and in the
//! summary; a `seq` that goes backwards is counted as a publisher restart.
//!
//! The services must exist (the daemon creates them); until they do, `run`
//! retries every 50 ms within `timeout`. A daemon that is restarted later is
//! picked up by the same subscribers: iceoryx2 reconnects to the new
//! publisher on the next receive.

use std::io::Write;
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event as event_factory, publish_subscribe as pubsub_factory};
use iceoryx2::waitset::WaitSetRunResult;
use serde_json::json;
use stairsense_msgs::{
    monotonic_ns, sensor_state_name, DepthStats, HealthMsg, PolarHeader, ReconHeader, StairsMsg, EVENT_PUBLISHER_DEAD,
    EVENT_PUBLISHER_GONE, PLANE_AOP, PLANE_DOP, PLANE_INTENSITY, RECON_REASON_NONE, RECON_STATE_OFF, SENSOR_NAMES,
    SERVICE_EVENTS, SERVICE_HEALTH, SERVICE_POLAR, SERVICE_RECON, SERVICE_STAIRS, STAIRS_FLAG_REFINED_BY_POLARIZATION,
    STEP_FLAG_NOSING_REFINED,
};

/// Longest single WaitSet wait. iceoryx2 records SIGINT/SIGTERM in a flag that
/// the WaitSet checks before each wait; the signal interrupts the wait itself
/// only on the thread that takes it. When `run` is not on that thread (a
/// library caller, a test harness), the next slice sees the flag: a stop
/// within 200 ms, at 5 wake-ups a second while idle (no polling of data).
const SIGNAL_SLICE: Duration = Duration::from_millis(200);

/// Which service(s) to subscribe to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Service {
    Polar,
    Stairs,
    Health,
    Recon,
    All,
}

impl Service {
    fn includes(self, s: Service) -> bool {
        self == Service::All || self == s
    }
}

impl std::str::FromStr for Service {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "polar" => Ok(Service::Polar),
            "stairs" => Ok(Service::Stairs),
            "health" => Ok(Service::Health),
            "recon" => Ok(Service::Recon),
            "all" => Ok(Service::All),
            _ => Err(format!("unknown service {s:?} (polar, stairs, health, recon, all)")),
        }
    }
}

/// What `run` listens to and how it prints.
#[derive(Debug, Clone, PartialEq)]
pub struct ListenOptions {
    /// Service prefix, e.g. `"stairsense/"`.
    pub prefix: String,
    pub service: Service,
    /// Stop after this many samples (all services together); `None` = run until signal/timeout.
    pub count: Option<u64>,
    /// JSON lines instead of text.
    pub json: bool,
    /// Stop when no sample arrived for this long (also the wait for the services
    /// to appear); `Duration::ZERO` = wait forever.
    pub timeout: Duration,
    /// Also print a CRC-32 (zlib's) of each polar and recon payload's bytes (costs ~10 ms per full polar frame).
    pub checksum: bool,
}

impl Default for ListenOptions {
    fn default() -> Self {
        ListenOptions {
            prefix: stairsense_msgs::DEFAULT_PREFIX.to_owned(),
            service: Service::All,
            count: None,
            json: false,
            timeout: Duration::from_secs(5),
            checksum: false,
        }
    }
}

/// Why `run` stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum StopReason {
    /// `count` samples were received.
    Count,
    /// SIGINT or SIGTERM.
    Signal,
    /// No sample for `timeout`.
    Timeout,
}

/// Per-service counters of one `run`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct ServiceSummary {
    pub received: u64,
    /// Times `seq` jumped forward by more than 1.
    pub gaps: u64,
    /// Samples missing in those gaps.
    pub missed: u64,
    /// Times `seq` went backwards or repeated (publisher restarted).
    pub restarts: u64,
    pub first_seq: Option<u64>,
    pub last_seq: Option<u64>,
    /// Largest publish→receive latency seen, ns.
    pub max_latency_ns: u64,
}

impl ServiceSummary {
    /// Records `seq`; returns the number of missing samples before it.
    fn record(&mut self, seq: u64, latency_ns: u64) -> u64 {
        self.received += 1;
        self.max_latency_ns = self.max_latency_ns.max(latency_ns);
        if self.first_seq.is_none() {
            self.first_seq = Some(seq);
        }
        let missing = match self.last_seq {
            Some(last) if seq > last + 1 => {
                self.gaps += 1;
                self.missed += seq - last - 1;
                seq - last - 1
            }
            Some(last) if seq <= last => {
                self.restarts += 1;
                0
            }
            _ => 0,
        };
        self.last_seq = Some(seq);
        missing
    }
}

/// What one `run` saw.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct ListenSummary {
    pub stop: StopReason,
    /// Samples of all services.
    pub received: u64,
    pub polar: ServiceSummary,
    pub stairs: ServiceSummary,
    pub health: ServiceSummary,
    pub recon: ServiceSummary,
    /// Times the event service reported the publisher dead (`EVENT_PUBLISHER_DEAD`).
    pub publisher_dead_events: u64,
    /// Times the publisher left cleanly (`EVENT_PUBLISHER_GONE`).
    pub publisher_gone_events: u64,
}

/// What can go wrong listening.
#[derive(Debug, thiserror::Error)]
pub enum ListenError {
    #[error("invalid service name {name:?}: {reason}")]
    InvalidName { name: String, reason: String },
    #[error("cannot create the iceoryx2 node: {0}")]
    Node(String),
    #[error("service {service} did not appear within {waited:?} (is the daemon running with this prefix?): {reason}")]
    NoService { service: String, waited: Duration, reason: String },
    #[error("cannot create a port on {service}: {reason}")]
    Port { service: String, reason: String },
    #[error("waitset: {0}")]
    WaitSet(String),
    #[error("receiving on {service}: {reason}")]
    Receive { service: &'static str, reason: String },
    #[error("writing output: {0}")]
    Io(#[from] std::io::Error),
}

type PolarFactory = pubsub_factory::PortFactory<ipc::Service, [f32], PolarHeader>;
type StairsFactory = pubsub_factory::PortFactory<ipc::Service, StairsMsg, ()>;
type HealthFactory = pubsub_factory::PortFactory<ipc::Service, HealthMsg, ()>;
type ReconFactory = pubsub_factory::PortFactory<ipc::Service, [f32], ReconHeader>;

struct Ports {
    polar: Option<Subscriber<ipc::Service, [f32], PolarHeader>>,
    stairs: Option<Subscriber<ipc::Service, StairsMsg, ()>>,
    health: Option<Subscriber<ipc::Service, HealthMsg, ()>>,
    recon: Option<Subscriber<ipc::Service, [f32], ReconHeader>>,
    listener: Listener<ipc::Service>,
    // Services outlive their ports (declared after them: dropped later).
    _polar: Option<PolarFactory>,
    _stairs: Option<StairsFactory>,
    _health: Option<HealthFactory>,
    _recon: Option<ReconFactory>,
    _events: event_factory::PortFactory<ipc::Service>,
}

fn name(prefix: &str, service: &str) -> Result<ServiceName, ListenError> {
    let n = stairsense_msgs::service_name(prefix, service);
    ServiceName::new(&n).map_err(|e| ListenError::InvalidName { name: n, reason: format!("{e:?}") })
}

enum OpenOutcome {
    Open(Box<Ports>),
    Signal,
}

/// Opens what `opts` asks for, retrying while the services do not exist yet.
fn open_ports(node: &Node<ipc::Service>, opts: &ListenOptions) -> Result<OpenOutcome, ListenError> {
    let started = Instant::now();
    let events_name = name(&opts.prefix, SERVICE_EVENTS)?;
    let polar_name = name(&opts.prefix, SERVICE_POLAR)?;
    let stairs_name = name(&opts.prefix, SERVICE_STAIRS)?;
    let health_name = name(&opts.prefix, SERVICE_HEALTH)?;
    let recon_name = name(&opts.prefix, SERVICE_RECON)?;
    loop {
        // Open without QoS requirements: whatever the daemon created is fine.
        let attempt = (|| -> Result<Box<Ports>, (String, String)> {
            let err = |n: &ServiceName, e: &dyn std::fmt::Debug| (n.to_string(), format!("{e:?}"));
            let events = node.service_builder(&events_name).event().open().map_err(|e| err(&events_name, &e))?;
            let polar = match opts.service.includes(Service::Polar) {
                true => Some(
                    node.service_builder(&polar_name)
                        .publish_subscribe::<[f32]>()
                        .user_header::<PolarHeader>()
                        .open()
                        .map_err(|e| err(&polar_name, &e))?,
                ),
                false => None,
            };
            let stairs = match opts.service.includes(Service::Stairs) {
                true => Some(
                    node.service_builder(&stairs_name)
                        .publish_subscribe::<StairsMsg>()
                        .open()
                        .map_err(|e| err(&stairs_name, &e))?,
                ),
                false => None,
            };
            let health = match opts.service.includes(Service::Health) {
                true => Some(
                    node.service_builder(&health_name)
                        .publish_subscribe::<HealthMsg>()
                        .open()
                        .map_err(|e| err(&health_name, &e))?,
                ),
                false => None,
            };
            let recon = match opts.service.includes(Service::Recon) {
                true => Some(
                    node.service_builder(&recon_name)
                        .publish_subscribe::<[f32]>()
                        .user_header::<ReconHeader>()
                        .open()
                        .map_err(|e| err(&recon_name, &e))?,
                ),
                false => None,
            };
            let port_err = |n: &ServiceName, e: &dyn std::fmt::Debug| (n.to_string(), format!("port: {e:?}"));
            // Listener first: an event notified after this point wakes the WaitSet.
            let listener = events.listener_builder().create().map_err(|e| port_err(&events_name, &e))?;
            let polar_sub = match &polar {
                Some(s) => Some(s.subscriber_builder().create().map_err(|e| port_err(&polar_name, &e))?),
                None => None,
            };
            let stairs_sub = match &stairs {
                Some(s) => Some(s.subscriber_builder().create().map_err(|e| port_err(&stairs_name, &e))?),
                None => None,
            };
            let health_sub = match &health {
                Some(s) => Some(s.subscriber_builder().create().map_err(|e| port_err(&health_name, &e))?),
                None => None,
            };
            let recon_sub = match &recon {
                Some(s) => Some(s.subscriber_builder().create().map_err(|e| port_err(&recon_name, &e))?),
                None => None,
            };
            Ok(Box::new(Ports {
                polar: polar_sub,
                stairs: stairs_sub,
                health: health_sub,
                recon: recon_sub,
                listener,
                _polar: polar,
                _stairs: stairs,
                _health: health,
                _recon: recon,
                _events: events,
            }))
        })();
        match attempt {
            Ok(ports) => return Ok(OpenOutcome::Open(ports)),
            Err((service, reason)) => {
                // A port that cannot be created on an existing service is not
                // going to fix itself; a missing service may still appear.
                if reason.starts_with("port:") {
                    return Err(ListenError::Port { service, reason });
                }
                if !opts.timeout.is_zero() && started.elapsed() >= opts.timeout {
                    return Err(ListenError::NoService { service, waited: started.elapsed(), reason });
                }
            }
        }
        // Sleeps, and reports SIGINT/SIGTERM (the node handles them).
        if node.wait(Duration::from_millis(50)).is_err() {
            return Ok(OpenOutcome::Signal);
        }
    }
}

/// Zlib's CRC-32 (IEEE 802.3): what Python's `zlib.crc32` returns.
pub fn crc32(bytes: &[u8]) -> u32 {
    crc32fast::hash(bytes)
}

/// CRC-32 of f32 values as their little-endian bytes (the shared-memory bytes on x86/ARM).
pub fn crc32_f32(values: &[f32]) -> u32 {
    // SAFETY: f32 has no padding and any byte pattern is a valid u8.
    let bytes = unsafe { std::slice::from_raw_parts(values.as_ptr().cast::<u8>(), std::mem::size_of_val(values)) };
    crc32(bytes)
}

fn mean(v: &[f32]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64
}

struct Printer<'a> {
    out: &'a mut dyn Write,
    json: bool,
    checksum: bool,
}

impl Printer<'_> {
    fn polar(&mut self, h: &PolarHeader, data: &[f32], recv_ns: u64, missing: u64) -> Result<(), ListenError> {
        let plane = h.plane_len();
        let valid = h.payload_len() == data.len() && h.planes as usize >= 3;
        let p = |i: u32| -> &[f32] {
            let s = i as usize * plane;
            if valid {
                &data[s..s + plane]
            } else {
                &[]
            }
        };
        let (mi, md, ma) = (mean(p(PLANE_INTENSITY)), mean(p(PLANE_DOP)), mean(p(PLANE_AOP)));
        let latency = recv_ns.saturating_sub(h.publish_ns);
        let crc = self.checksum.then(|| crc32_f32(data));
        if self.json {
            let mut v = json!({
                "service": "polar", "seq": h.seq, "capture_ns": h.capture_ns, "publish_ns": h.publish_ns,
                "receive_ns": recv_ns, "latency_us": latency as f64 / 1e3,
                "capture_to_receive_us": recv_ns.saturating_sub(h.capture_ns) as f64 / 1e3,
                "gap": missing, "width": h.width, "height": h.height, "planes": h.planes,
                "elements": data.len(), "valid": valid, "layout_deg": h.layout_deg, "stream": h.stream,
                "mean_intensity": mi, "mean_dop": md, "mean_aop": ma,
                "stage_start_ns": h.stage_start_ns, "stage_end_ns": h.stage_end_ns,
            });
            if let Some(c) = crc {
                v["crc32"] = json!(c);
            }
            writeln!(self.out, "{v}")?;
        } else {
            write!(
                self.out,
                "polar  seq {:>6} {}x{} planes {} latency {:>8.1} us  mean I {:.2} DoP {:.4} AoP {:.3} rad",
                h.seq,
                h.width,
                h.height,
                h.planes,
                latency as f64 / 1e3,
                mi,
                md,
                ma
            )?;
            self.slice_tail(crc, valid, data.len(), missing)?;
        }
        Ok(())
    }

    fn stairs(&mut self, m: &StairsMsg, recv_ns: u64, missing: u64) -> Result<(), ListenError> {
        let latency = recv_ns.saturating_sub(m.publish_ns);
        if self.json {
            let steps = steps_json(m);
            let v = json!({
                "service": "stairs", "seq": m.seq, "capture_ns": m.capture_ns, "publish_ns": m.publish_ns,
                "receive_ns": recv_ns, "latency_us": latency as f64 / 1e3, "gap": missing,
                "verdict": StairsMsg::verdict_name(m.verdict), "verdict_code": m.verdict,
                "verdict_confidence": m.verdict_confidence, "stable_frames": m.stable_frames,
                "step_count": m.step_count, "yaw_deg": m.yaw_deg, "width_mm": m.width_mm,
                "confidence": m.confidence, "flags": m.flags, "steps": steps,
            });
            writeln!(self.out, "{v}")?;
        } else {
            write!(
                self.out,
                "stairs seq {:>6} {:<10} conf {:.2} stable {:>4} steps {:>2} latency {:>8.1} us",
                m.seq,
                StairsMsg::verdict_name(m.verdict),
                m.verdict_confidence,
                m.stable_frames,
                m.step_count,
                latency as f64 / 1e3
            )?;
            if let Some(s) = m.steps().first() {
                write!(
                    self.out,
                    "  first: riser {:.0} mm tread {:.0} mm at {:.0} mm",
                    s.riser_mm, s.tread_mm, s.edge_distance_horizontal_mm
                )?;
            }
            if missing > 0 {
                write!(self.out, "  GAP {missing}")?;
            }
            writeln!(self.out)?;
        }
        Ok(())
    }

    fn health(&mut self, m: &HealthMsg, recv_ns: u64, missing: u64) -> Result<(), ListenError> {
        let latency = recv_ns.saturating_sub(m.publish_ns);
        if self.json {
            let sensors: Vec<_> = m
                .sensors
                .iter()
                .enumerate()
                .filter(|(_, s)| s.present != 0)
                .map(|(i, s)| {
                    json!({
                        "sensor": SENSOR_NAMES[i], "state": sensor_state_name(s.state), "fps": s.fps,
                        "delivered": s.delivered, "dropped": s.dropped, "incomplete": s.incomplete,
                        "timeouts": s.timeouts, "reconnects": s.reconnects,
                    })
                })
                .collect();
            let stages: Vec<_> = m
                .stages()
                .iter()
                .map(|s| {
                    json!({
                        "name": s.name_str(), "p50_us": s.p50_us, "p99_us": s.p99_us, "max_us": s.max_us,
                        "frames": s.frames, "drops": s.drops,
                    })
                })
                .collect();
            let v = json!({
                "service": "health", "seq": m.seq, "publish_ns": m.publish_ns, "receive_ns": recv_ns,
                "latency_us": latency as f64 / 1e3, "gap": missing, "uptime_ns": m.uptime_ns,
                "sensors": sensors, "stages": stages,
                "last_error": m.last_error_str(), "last_error_ns": m.last_error_ns,
                "detector": m.detector_name(),
                "recon": {
                    "state": m.recon_state_name(),
                    "status": ReconHeader::status_name(m.recon_status),
                    "reason": ReconHeader::reason_name(m.recon_reason),
                },
            });
            writeln!(self.out, "{v}")?;
        } else {
            write!(self.out, "health seq {:>6} uptime {:.1} s", m.seq, m.uptime_ns as f64 / 1e9)?;
            for (i, s) in m.sensors.iter().enumerate().filter(|(_, s)| s.present != 0) {
                write!(self.out, "  {} {} {:.1} fps", SENSOR_NAMES[i], sensor_state_name(s.state), s.fps)?;
            }
            if m.recon != RECON_STATE_OFF {
                write!(self.out, "  recon {} {}", m.recon_state_name(), ReconHeader::status_name(m.recon_status))?;
                if m.recon_reason != RECON_REASON_NONE {
                    write!(self.out, "/{}", ReconHeader::reason_name(m.recon_reason))?;
                }
            }
            if m.last_error_ns != 0 {
                write!(self.out, "  last error: {}", m.last_error_str())?;
            }
            if missing > 0 {
                write!(self.out, "  GAP {missing}")?;
            }
            writeln!(self.out)?;
        }
        Ok(())
    }

    fn recon(&mut self, h: &ReconHeader, data: &[f32], recv_ns: u64, missing: u64) -> Result<(), ListenError> {
        let latency = recv_ns.saturating_sub(h.publish_ns);
        let valid = h.payload_len() == data.len();
        // Recomputed from the payload: a subscriber-side check of the header's stats.
        let stats = DepthStats::of(data);
        let crc = self.checksum.then(|| crc32_f32(data));
        // JSON has no NaN: invalid stats are null.
        let num = |x: f32| if x.is_finite() { json!(x) } else { serde_json::Value::Null };
        if self.json {
            let mut v = json!({
                "service": "recon", "seq": h.seq, "polar_seq": h.polar_seq,
                "tof_seq": if h.has_tof() { json!(h.tof_seq) } else { serde_json::Value::Null },
                "capture_ns": h.capture_ns, "publish_ns": h.publish_ns, "receive_ns": recv_ns,
                "latency_us": latency as f64 / 1e3,
                "capture_to_receive_us": recv_ns.saturating_sub(h.capture_ns) as f64 / 1e3,
                "gap": missing, "version": h.version,
                "status": ReconHeader::status_name(h.status), "status_code": h.status,
                "reason": ReconHeader::reason_name(h.reason), "reason_code": h.reason, "reason_flags": h.reason_flags,
                "image_width": h.image_width, "image_height": h.image_height,
                "roi_col0": h.roi_col0, "roi_row0": h.roi_row0, "width": h.width, "height": h.height,
                "fx": h.fx, "fy": h.fy, "cx": h.cx, "cy": h.cy, "distortion": h.distortion,
                "stage_start_ns": h.stage_start_ns, "stage_end_ns": h.stage_end_ns,
                "valid_count": h.valid_count, "valid_fraction": h.valid_fraction,
                "stereo_coverage": h.stereo_coverage,
                "depth_min_mm": num(h.depth_min_mm), "depth_max_mm": num(h.depth_max_mm),
                "depth_mean_mm": num(h.depth_mean_mm),
                "elements": data.len(), "valid": valid,
                "payload_valid_count": stats.valid_count, "payload_min_mm": num(stats.min_mm),
                "payload_max_mm": num(stats.max_mm), "payload_mean_mm": num(stats.mean_mm),
            });
            v["stairs"] = json!({
                "seq": h.stairs.seq, "verdict": StairsMsg::verdict_name(h.stairs.verdict),
                "flags": h.stairs.flags,
                "refined": h.stairs.flags & STAIRS_FLAG_REFINED_BY_POLARIZATION != 0,
                "step_count": h.stairs.step_count, "steps": steps_json(&h.stairs),
            });
            if let Some(c) = crc {
                v["crc32"] = json!(c);
            }
            writeln!(self.out, "{v}")?;
        } else {
            let state = match h.reason {
                0 => ReconHeader::status_name(h.status).to_owned(),
                r => format!("{}/{}", ReconHeader::status_name(h.status), ReconHeader::reason_name(r)),
            };
            let depth_range = match h.valid_count {
                0 => "none".to_owned(),
                _ => format!("{:.0}..{:.0} mm", h.depth_min_mm, h.depth_max_mm),
            };
            write!(
                self.out,
                "recon  seq {:>6} polar_seq {:>6} {:<20} roi {},{} {}x{} valid {:>5.1}% depth {} latency {:>8.1} us",
                h.seq,
                h.polar_seq,
                state,
                h.roi_col0,
                h.roi_row0,
                h.width,
                h.height,
                h.valid_fraction * 100.0,
                depth_range,
                latency as f64 / 1e3
            )?;
            let refined = h.stairs.flags & STAIRS_FLAG_REFINED_BY_POLARIZATION != 0;
            if let (true, Some(s)) =
                (refined, h.stairs.steps().iter().find(|s| s.flags & STEP_FLAG_NOSING_REFINED != 0))
            {
                write!(
                    self.out,
                    "  refined nosing {:.0} mm ahead, {:.0} mm below",
                    s.edge_distance_horizontal_mm, s.edge_distance_vertical_mm
                )?;
            }
            self.slice_tail(crc, valid, data.len(), missing)?;
        }
        Ok(())
    }

    /// The end of a slice sample's text line: checksum, a payload of the wrong size, a gap.
    fn slice_tail(&mut self, crc: Option<u32>, valid: bool, len: usize, missing: u64) -> Result<(), ListenError> {
        if let Some(c) = crc {
            write!(self.out, "  crc32 {c:08x}")?;
        }
        if !valid {
            write!(self.out, "  INVALID ({len} elements)")?;
        }
        if missing > 0 {
            write!(self.out, "  GAP {missing}")?;
        }
        writeln!(self.out)?;
        Ok(())
    }

    fn event(&mut self, what: &str) -> Result<(), ListenError> {
        if self.json {
            writeln!(self.out, "{}", json!({ "event": what, "receive_ns": monotonic_ns() }))?;
        } else {
            writeln!(self.out, "event  {what}")?;
        }
        Ok(())
    }
}

/// Subscribes as `opts` says and prints to `out` until `count`, a signal or the timeout.
///
/// iceoryx2's own log goes to stderr at level Error unless `IOX2_LOG_LEVEL` says otherwise
/// (its "no config file" warning would otherwise precede every run).
pub fn run(opts: &ListenOptions, out: &mut dyn Write) -> Result<ListenSummary, ListenError> {
    set_log_level_from_env_or(LogLevel::Error);
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<ipc::Service>()
        .map_err(|e| ListenError::Node(format!("{e:?}")))?;
    let mut summary = ListenSummary {
        stop: StopReason::Timeout,
        received: 0,
        polar: ServiceSummary::default(),
        stairs: ServiceSummary::default(),
        health: ServiceSummary::default(),
        recon: ServiceSummary::default(),
        publisher_dead_events: 0,
        publisher_gone_events: 0,
    };
    let ports = match open_ports(&node, opts)? {
        OpenOutcome::Open(p) => p,
        OpenOutcome::Signal => {
            summary.stop = StopReason::Signal;
            return Ok(summary);
        }
    };
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<ipc::Service>()
        .map_err(|e| ListenError::WaitSet(format!("{e:?}")))?;
    let guard = waitset.attach_notification(&ports.listener).map_err(|e| ListenError::WaitSet(format!("{e:?}")))?;

    let mut printer = Printer { out, json: opts.json, checksum: opts.checksum };
    let mut last_data = Instant::now();
    let done = |s: &ListenSummary| opts.count.is_some_and(|c| s.received >= c);

    loop {
        // Drain whatever is there (also what arrived before the listener existed).
        drain(&ports, &mut printer, &mut summary, opts.count, &mut last_data)?;
        if done(&summary) {
            summary.stop = StopReason::Count;
            break;
        }
        let wait = if opts.timeout.is_zero() {
            Duration::MAX
        } else {
            let waited = last_data.elapsed();
            if waited >= opts.timeout {
                summary.stop = StopReason::Timeout;
                break;
            }
            opts.timeout - waited
        }
        .min(SIGNAL_SLICE);
        let mut events: [u64; 2] = [0; 2];
        let mut listener_err = None;
        let result = waitset
            .wait_and_process_once_with_timeout(
                |id| {
                    if id.has_event_from(&guard) {
                        let r = ports.listener.try_wait(|ev| match ev.id.as_value() {
                            EVENT_PUBLISHER_DEAD => events[0] += 1,
                            EVENT_PUBLISHER_GONE => events[1] += 1,
                            _ => {}
                        });
                        if let Err(e) = r {
                            listener_err = Some(format!("{e:?}"));
                            return CallbackProgression::Stop;
                        }
                    }
                    CallbackProgression::Continue
                },
                wait,
            )
            .map_err(|e| ListenError::WaitSet(format!("{e:?}")))?;
        if let Some(e) = listener_err {
            return Err(ListenError::Receive { service: SERVICE_EVENTS, reason: e });
        }
        for _ in 0..events[0] {
            summary.publisher_dead_events += 1;
            printer.event("publisher_dead")?;
        }
        for _ in 0..events[1] {
            summary.publisher_gone_events += 1;
            printer.event("publisher_gone")?;
        }
        if matches!(result, WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt) {
            // Print what is already there, then stop.
            drain(&ports, &mut printer, &mut summary, opts.count, &mut last_data)?;
            summary.stop = StopReason::Signal;
            break;
        }
    }
    printer.out.flush()?;
    Ok(summary)
}

fn drain(
    ports: &Ports,
    printer: &mut Printer<'_>,
    summary: &mut ListenSummary,
    count: Option<u64>,
    last_data: &mut Instant,
) -> Result<(), ListenError> {
    let full = |s: &ListenSummary| count.is_some_and(|c| s.received >= c);
    let recv_err = |service: &'static str| {
        move |e: iceoryx2::port::ReceiveError| ListenError::Receive { service, reason: format!("{e:?}") }
    };
    let mut progress = true;
    // Round-robin over the services so that one busy service cannot starve the others.
    while progress && !full(summary) {
        progress = false;
        if let Some(sub) = &ports.polar {
            if let Some(sample) = sub.receive().map_err(recv_err(SERVICE_POLAR))? {
                let recv_ns = monotonic_ns();
                let h = *sample.user_header();
                let missing = summary.polar.record(h.seq, recv_ns.saturating_sub(h.publish_ns));
                summary.received += 1;
                printer.polar(&h, sample.payload(), recv_ns, missing)?;
                progress = true;
            }
        }
        if full(summary) {
            break;
        }
        if let Some(sub) = &ports.stairs {
            if let Some(sample) = sub.receive().map_err(recv_err(SERVICE_STAIRS))? {
                let recv_ns = monotonic_ns();
                let m = sample.payload();
                let missing = summary.stairs.record(m.seq, recv_ns.saturating_sub(m.publish_ns));
                summary.received += 1;
                printer.stairs(m, recv_ns, missing)?;
                progress = true;
            }
        }
        if full(summary) {
            break;
        }
        if let Some(sub) = &ports.health {
            if let Some(sample) = sub.receive().map_err(recv_err(SERVICE_HEALTH))? {
                let recv_ns = monotonic_ns();
                let m = sample.payload();
                let missing = summary.health.record(m.seq, recv_ns.saturating_sub(m.publish_ns));
                summary.received += 1;
                printer.health(m, recv_ns, missing)?;
                progress = true;
            }
        }
        if full(summary) {
            break;
        }
        if let Some(sub) = &ports.recon {
            if let Some(sample) = sub.receive().map_err(recv_err(SERVICE_RECON))? {
                let recv_ns = monotonic_ns();
                let h = *sample.user_header();
                let missing = summary.recon.record(h.seq, recv_ns.saturating_sub(h.publish_ns));
                summary.received += 1;
                printer.recon(&h, sample.payload(), recv_ns, missing)?;
                progress = true;
            }
        }
        if progress {
            *last_data = Instant::now();
            printer.out.flush()?;
        }
    }
    Ok(())
}

/// A stairs message's valid steps as JSON (the `stairs` samples' and the
/// refined flight in a `recon` sample's header).
fn steps_json(m: &StairsMsg) -> Vec<serde_json::Value> {
    m.steps()
        .iter()
        .map(|s| {
            json!({
                "riser_mm": s.riser_mm, "tread_mm": s.tread_mm,
                "edge_distance_horizontal_mm": s.edge_distance_horizontal_mm,
                "edge_distance_vertical_mm": s.edge_distance_vertical_mm,
                "edge_left_mm": s.edge_left_mm, "edge_right_mm": s.edge_right_mm,
                "flags": s.flags,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32_matches_zlib() {
        assert_eq!(crc32(b""), 0);
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32_f32(&[1.0]), crc32(&1.0f32.to_le_bytes()));
    }

    #[test]
    fn seq_gaps_and_restarts() {
        let mut s = ServiceSummary::default();
        assert_eq!(s.record(5, 10), 0);
        assert_eq!(s.record(6, 10), 0);
        assert_eq!(s.record(9, 30), 2);
        assert_eq!(s.record(0, 10), 0);
        assert_eq!((s.received, s.gaps, s.missed, s.restarts, s.max_latency_ns), (4, 1, 2, 1, 30));
        assert_eq!((s.first_seq, s.last_seq), (Some(5), Some(0)));
    }

    #[test]
    fn service_parses() {
        assert_eq!("polar".parse::<Service>(), Ok(Service::Polar));
        assert_eq!("recon".parse::<Service>(), Ok(Service::Recon));
        assert!(Service::All.includes(Service::Recon) && !Service::Polar.includes(Service::Recon));
        assert!("x".parse::<Service>().is_err());
    }
}
