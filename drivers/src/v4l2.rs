//! Raw V4L2 depth nodes (feature `v4l2`, crate `v4l` 0.14): for cameras
//! whose node already delivers plain 16-bit depth (Z16, Y16).
//!
//! The DCAM550U's own node most likely does not: its SDK receives YUYV and
//! decodes it with calibration tables (see the field notes), so format
//! negotiation refuses anything but the accepted depth fourccs, listing what
//! the node offers. Format choice, fourcc parsing and sequence-gap counting
//! are plain functions, tested without a device.

use std::io;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::Deserialize;
use v4l::buffer::{Flags as BufferFlags, Type};
use v4l::capability::Flags as CapFlags;
use v4l::io::mmap::Stream;
use v4l::io::traits::{CaptureStream, Stream as _};
use v4l::video::capture::Parameters;
use v4l::video::Capture;
use v4l::{Device, Format, FourCC};

use crate::clock::{monotonic_ns, SeqExtender};
use crate::source::SourceStats;
use crate::{BufferPool, Frame, FrameMeta, FrameSource, PixelFormat, SourceError, SourceState, StreamId};

/// The env var naming a node for the hardware tests.
pub const NODE_ENV: &str = "STAIRSENSE_V4L2_NODE";
/// ENODEV: the node went away (unplugged).
const ENODEV: i32 = 19;

fn default_width() -> u32 {
    640
}
fn default_height() -> u32 {
    480
}
fn default_buffers() -> u32 {
    4
}
fn default_fourccs() -> Vec<String> {
    vec!["Z16".into(), "Y16".into()]
}
fn default_stream() -> StreamId {
    StreamId::TofDepth
}

/// Settings of a V4L2 depth node.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct V4l2DepthOptions {
    /// `/dev/videoN`, or better a stable `/dev/v4l/by-id/…` symlink.
    pub device: PathBuf,
    #[serde(default = "default_width")]
    pub width: u32,
    #[serde(default = "default_height")]
    pub height: u32,
    /// Frame rate to request (`VIDIOC_S_PARM`); unset: the driver's.
    #[serde(default)]
    pub fps: Option<u32>,
    /// mmap buffers the driver fills (and pooled buffers, twice as many).
    #[serde(default = "default_buffers")]
    pub buffers: u32,
    /// Fourccs taken as plain 16-bit depth, in order of preference.
    #[serde(default = "default_fourccs")]
    pub accepted_fourccs: Vec<String>,
    /// The stream the frames are delivered as.
    #[serde(default = "default_stream")]
    pub stream: StreamId,
}

impl V4l2DepthOptions {
    pub fn new(device: impl Into<PathBuf>) -> Self {
        V4l2DepthOptions {
            device: device.into(),
            width: default_width(),
            height: default_height(),
            fps: None,
            buffers: default_buffers(),
            accepted_fourccs: default_fourccs(),
            stream: default_stream(),
        }
    }
}

/// A V4L2 failure; every variant names the node.
#[derive(Debug, thiserror::Error)]
pub enum V4l2Error {
    #[error("{device}: {operation}: {source}")]
    Io { device: PathBuf, operation: &'static str, source: io::Error },
    #[error("fourcc {fourcc:?} is not 1–4 printable ASCII characters")]
    BadFourcc { fourcc: String },
    #[error("{device} is not a streaming video capture node")]
    NotCapture { device: PathBuf },
    #[error("{device} offers no plain depth format (accepted: {}; offered: {})", accepted.join(", "), if offered.is_empty() { "none".to_string() } else { offered.join(", ") })]
    NoDepthFormat { device: PathBuf, offered: Vec<String>, accepted: Vec<String> },
    #[error("{device}: asked for {wanted}, the driver chose {chosen}")]
    FormatNotTaken { device: PathBuf, wanted: String, chosen: String },
    #[error("option {option}: {detail}")]
    InvalidOption { option: &'static str, detail: String },
}

impl V4l2Error {
    fn io(device: &Path, operation: &'static str, source: io::Error) -> Self {
        V4l2Error::Io { device: device.to_path_buf(), operation, source }
    }
}

/// Parses a fourcc as written in config ("Z16", "Y16 ", "Z16 "): 1–4
/// printable ASCII characters, padded with spaces as V4L2 spells them.
pub fn parse_fourcc(s: &str) -> Result<[u8; 4], V4l2Error> {
    let b = s.as_bytes();
    if b.is_empty() || b.len() > 4 || !b.iter().all(|c| c.is_ascii_graphic() || *c == b' ') {
        return Err(V4l2Error::BadFourcc { fourcc: s.to_string() });
    }
    let mut out = [b' '; 4];
    out[..b.len()].copy_from_slice(b);
    Ok(out)
}

/// A fourcc for humans, trailing spaces trimmed; non-ASCII bytes as hex.
pub fn fourcc_name(code: [u8; 4]) -> String {
    if code.iter().all(|c| c.is_ascii_graphic() || *c == b' ') {
        String::from_utf8_lossy(&code).trim_end().to_string()
    } else {
        format!("0x{:08X}", u32::from_le_bytes(code))
    }
}

/// The first accepted fourcc (in preference order) that the node offers.
pub fn choose_format(offered: &[[u8; 4]], accepted: &[[u8; 4]]) -> Option<[u8; 4]> {
    accepted.iter().copied().find(|a| offered.contains(a))
}

/// What the driver chose, checked against the request: same fourcc, 16-bit
/// rows without padding (a padded stride would need a row-by-row copy).
pub fn check_negotiated(
    device: &Path,
    wanted: [u8; 4],
    chosen: [u8; 4],
    width: u32,
    height: u32,
    stride_bytes: u32,
) -> Result<(), V4l2Error> {
    let describe = |f: [u8; 4], w: u32, h: u32| format!("{} {w}x{h}", fourcc_name(f));
    if chosen != wanted || width == 0 || height == 0 || (stride_bytes != 0 && stride_bytes != width * 2) {
        return Err(V4l2Error::FormatNotTaken {
            device: device.to_path_buf(),
            wanted: fourcc_name(wanted),
            chosen: format!("{} (stride {stride_bytes} bytes)", describe(chosen, width, height)),
        });
    }
    Ok(())
}

/// One node for `stairsense devices`.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct V4l2DeviceInfo {
    pub path: PathBuf,
    pub card: String,
    pub driver: String,
    pub bus: String,
    /// Capture fourccs the node offers.
    pub formats: Vec<String>,
    /// Why the node could not be queried (permissions, busy), if so.
    pub error: Option<String>,
}

/// Every `/dev/video*` node with what it offers. No node: an empty list.
pub fn list_v4l2_devices() -> Vec<V4l2DeviceInfo> {
    let Ok(entries) = std::fs::read_dir("/dev") else { return Vec::new() };
    let mut paths: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("video")))
        .collect();
    paths.sort();
    paths
        .into_iter()
        .map(|path| {
            let mut info = V4l2DeviceInfo {
                path: path.clone(),
                card: String::new(),
                driver: String::new(),
                bus: String::new(),
                formats: Vec::new(),
                error: None,
            };
            match Device::with_path(&path).and_then(|d| Ok((d.query_caps()?, d.enum_formats().unwrap_or_default()))) {
                Ok((caps, formats)) => {
                    info.card = caps.card;
                    info.driver = caps.driver;
                    info.bus = caps.bus;
                    info.formats = formats.iter().map(|f| fourcc_name(f.fourcc.repr)).collect();
                }
                Err(e) => info.error = Some(e.to_string()),
            }
            info
        })
        .collect()
}

/// The negotiated format.
#[derive(Debug, Clone, Copy)]
struct Negotiated {
    fourcc: [u8; 4],
    width: u32,
    height: u32,
}

/// A V4L2 node streaming plain 16-bit depth, as a [`FrameSource`].
pub struct V4l2DepthSource {
    name: String,
    opts: V4l2DepthOptions,
    device: Option<Device>,
    stream: Option<Stream<'static>>,
    format: Negotiated,
    pool: BufferPool,
    /// The 32-bit V4L2 sequence, extended to 64 bits; gaps are the driver's drops.
    seq: SeqExtender,
    started: bool,
    state: SourceState,
    stats: SourceStats,
    warned_incomplete: bool,
    warned_pool: bool,
}

impl V4l2DepthSource {
    /// Opens the node and negotiates the format; streaming starts with `start`.
    pub fn open(opts: V4l2DepthOptions) -> Result<Self, V4l2Error> {
        if opts.buffers < 2 {
            return Err(V4l2Error::InvalidOption { option: "buffers", detail: format!("{} < 2", opts.buffers) });
        }
        let (device, format) = negotiate(&opts)?;
        let pool = BufferPool::new(opts.buffers as usize * 2, format.width as usize * format.height as usize * 2);
        Ok(V4l2DepthSource {
            name: format!("v4l2:{}", opts.device.display()),
            opts,
            device: Some(device),
            stream: None,
            format,
            pool,
            seq: SeqExtender::new(32, false),
            started: false,
            state: SourceState::Idle,
            stats: SourceStats::default(),
            warned_incomplete: false,
            warned_pool: false,
        })
    }

    /// The negotiated fourcc, width and height.
    pub fn format(&self) -> (String, u32, u32) {
        (fourcc_name(self.format.fourcc), self.format.width, self.format.height)
    }

    fn device_error(&self, operation: &'static str, e: &io::Error) -> SourceError {
        SourceError::Device { source_name: self.name.clone(), operation, detail: e.to_string() }
    }

    fn pixel_format(&self) -> PixelFormat {
        if &self.format.fourcc == b"Y16 " && self.opts.stream == StreamId::TofIr {
            PixelFormat::Mono16
        } else {
            PixelFormat::Coord3dC16
        }
    }

    fn drop_stream(&mut self) {
        if let Some(mut s) = self.stream.take() {
            match s.stop() {
                Ok(()) => drop(s),
                Err(e) if e.raw_os_error() == Some(ENODEV) => drop(s),
                // v4l's Drop panics when STREAMOFF fails for another reason: leak instead.
                Err(e) => {
                    tracing::warn!(source = %self.name, error = %e, "VIDIOC_STREAMOFF failed; buffers leaked");
                    std::mem::forget(s);
                }
            }
        }
    }

    fn disconnected(&mut self, reason: String) -> SourceError {
        self.drop_stream();
        self.device = None;
        self.seq = SeqExtender::new(32, false);
        self.state = SourceState::Disconnected;
        tracing::warn!(source = %self.name, %reason, "V4L2 node gone; reopening");
        SourceError::Disconnected { source_name: self.name.clone(), reason }
    }

    /// Reopens a node that went away, with the format it had.
    fn reopen(&mut self) -> Result<(), SourceError> {
        self.state = SourceState::Reconnecting;
        match negotiate(&self.opts) {
            Ok((d, f)) if f.width == self.format.width && f.height == self.format.height => {
                self.device = Some(d);
                self.stats.reconnects += 1;
                Ok(())
            }
            Ok(_) => Err(SourceError::Disconnected {
                source_name: self.name.clone(),
                reason: "node came back with another frame size".into(),
            }),
            Err(e) => Err(SourceError::Disconnected { source_name: self.name.clone(), reason: e.to_string() }),
        }
    }
}

fn negotiate(opts: &V4l2DepthOptions) -> Result<(Device, Negotiated), V4l2Error> {
    let path = opts.device.as_path();
    let accepted = opts.accepted_fourccs.iter().map(|f| parse_fourcc(f)).collect::<Result<Vec<_>, _>>()?;
    let device = Device::with_path(path).map_err(|e| V4l2Error::io(path, "open", e))?;
    let caps = device.query_caps().map_err(|e| V4l2Error::io(path, "VIDIOC_QUERYCAP", e))?;
    if !caps.capabilities.contains(CapFlags::VIDEO_CAPTURE) || !caps.capabilities.contains(CapFlags::STREAMING) {
        return Err(V4l2Error::NotCapture { device: path.to_path_buf() });
    }
    let offered: Vec<[u8; 4]> = device
        .enum_formats()
        .map_err(|e| V4l2Error::io(path, "VIDIOC_ENUM_FMT", e))?
        .iter()
        .map(|f| f.fourcc.repr)
        .collect();
    let Some(wanted) = choose_format(&offered, &accepted) else {
        return Err(V4l2Error::NoDepthFormat {
            device: path.to_path_buf(),
            offered: offered.iter().map(|f| fourcc_name(*f)).collect(),
            accepted: accepted.iter().map(|f| fourcc_name(*f)).collect(),
        });
    };
    let chosen = device
        .set_format(&Format::new(opts.width, opts.height, FourCC::new(&wanted)))
        .map_err(|e| V4l2Error::io(path, "VIDIOC_S_FMT", e))?;
    check_negotiated(path, wanted, chosen.fourcc.repr, chosen.width, chosen.height, chosen.stride)?;
    if (chosen.width, chosen.height) != (opts.width, opts.height) {
        tracing::warn!(device = %path.display(), asked_w = opts.width, asked_h = opts.height,
            width = chosen.width, height = chosen.height, "driver chose another frame size; using it");
    }
    if let Some(fps) = opts.fps {
        device.set_params(&Parameters::with_fps(fps)).map_err(|e| V4l2Error::io(path, "VIDIOC_S_PARM", e))?;
    }
    Ok((device, Negotiated { fourcc: wanted, width: chosen.width, height: chosen.height }))
}

impl FrameSource for V4l2DepthSource {
    fn name(&self) -> &str {
        &self.name
    }

    fn start(&mut self) -> Result<(), SourceError> {
        if self.started {
            return Ok(());
        }
        if let Some(d) = &self.device {
            let s = Stream::with_buffers(d, Type::VideoCapture, self.opts.buffers)
                .map_err(|e| self.device_error("VIDIOC_REQBUFS", &e))?;
            self.stream = Some(s);
            self.state = SourceState::Streaming;
        }
        self.started = true;
        Ok(())
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<Frame, SourceError> {
        if !self.started {
            return Err(SourceError::NotStarted { source_name: self.name.clone() });
        }
        let deadline = Instant::now() + timeout;
        if self.device.is_none() {
            self.reopen()?;
        }
        if self.stream.is_none() {
            let Some(d) = &self.device else {
                return Err(SourceError::NotStarted { source_name: self.name.clone() });
            };
            let s = Stream::with_buffers(d, Type::VideoCapture, self.opts.buffers)
                .map_err(|e| self.device_error("VIDIOC_REQBUFS", &e))?;
            self.stream = Some(s);
        }
        let expected_bytes = self.format.width as usize * self.format.height as usize * 2;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let Some(stream) = self.stream.as_mut() else {
                return Err(SourceError::NotStarted { source_name: self.name.clone() });
            };
            stream.set_timeout(left.clamp(Duration::from_millis(1), Duration::from_millis(i32::MAX as u64)));
            let (data, meta) = match CaptureStream::next(stream) {
                Ok(x) => x,
                Err(e) if e.kind() == io::ErrorKind::TimedOut => {
                    self.stats.timeouts += 1;
                    self.state = SourceState::Stalled;
                    return Err(SourceError::Timeout {
                        source_name: self.name.clone(),
                        waited_ms: timeout.as_millis() as u64,
                    });
                }
                Err(e) if e.raw_os_error() == Some(ENODEV) => return Err(self.disconnected(e.to_string())),
                Err(e) => return Err(self.device_error("VIDIOC_DQBUF", &e)),
            };
            let host_rx_ns = monotonic_ns();
            let used = (meta.bytesused as usize).min(data.len());
            let (seq, missing) = self.seq.push(u64::from(meta.sequence));
            self.stats.dropped += missing;
            let device_ts_ns = (meta.timestamp.sec as u64)
                .saturating_mul(1_000_000_000)
                .saturating_add((meta.timestamp.usec as u64).saturating_mul(1000));
            let corrupt = meta.flags.contains(BufferFlags::ERROR);
            if used != expected_bytes || corrupt {
                self.stats.incomplete += 1;
                if !std::mem::replace(&mut self.warned_incomplete, true) {
                    tracing::warn!(source = %self.name, seq, used, expected_bytes, corrupt,
                        "incomplete V4L2 buffer skipped (further ones are counted only)");
                }
            } else if let Some(mut buf) = self.pool.try_take() {
                buf.fill_from(&data[..used]);
                let meta = FrameMeta {
                    stream: self.opts.stream,
                    seq,
                    device_ts_ns,
                    host_rx_ns,
                    width: self.format.width,
                    height: self.format.height,
                    pixel_format: self.pixel_format(),
                    layout: None,
                    exposure_us: 0.0,
                    gain_db: 0.0,
                };
                self.stats.delivered += 1;
                self.state = SourceState::Streaming;
                return Ok(Frame { meta, payload: buf });
            } else {
                self.stats.dropped += 1;
                if !std::mem::replace(&mut self.warned_pool, true) {
                    tracing::warn!(source = %self.name, "every frame buffer is held by consumers; frames dropped");
                }
                return Err(SourceError::PoolExhausted { source_name: self.name.clone() });
            }
            if Instant::now() >= deadline {
                self.stats.timeouts += 1;
                return Err(SourceError::Timeout {
                    source_name: self.name.clone(),
                    waited_ms: timeout.as_millis() as u64,
                });
            }
        }
    }

    fn stop(&mut self) -> Result<(), SourceError> {
        self.drop_stream();
        self.seq = SeqExtender::new(32, false);
        self.started = false;
        self.state = SourceState::Idle;
        Ok(())
    }

    fn state(&self) -> SourceState {
        self.state
    }

    fn stats(&self) -> SourceStats {
        self.stats
    }
}

impl Drop for V4l2DepthSource {
    fn drop(&mut self) {
        self.drop_stream();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fourccs_parse_padded_and_reject_garbage() {
        assert_eq!(parse_fourcc("Z16").unwrap(), *b"Z16 ");
        assert_eq!(parse_fourcc("Y16 ").unwrap(), *b"Y16 ");
        assert_eq!(parse_fourcc("YUYV").unwrap(), *b"YUYV");
        assert!(parse_fourcc("").is_err());
        assert!(parse_fourcc("TOOLONG").is_err());
        assert!(parse_fourcc("Z1\u{e9}").is_err());
        assert_eq!(fourcc_name(*b"Z16 "), "Z16");
        assert_eq!(fourcc_name([0xff, 0, 0, 0]), "0x000000FF");
    }

    #[test]
    fn format_choice_follows_preference_and_refuses_yuyv() {
        let accepted = [*b"Z16 ", *b"Y16 "];
        assert_eq!(choose_format(&[*b"Y16 ", *b"Z16 "], &accepted), Some(*b"Z16 "));
        assert_eq!(choose_format(&[*b"YUYV", *b"Y16 "], &accepted), Some(*b"Y16 "));
        assert_eq!(choose_format(&[*b"YUYV", *b"MJPG"], &accepted), None);
    }

    #[test]
    fn negotiated_format_is_checked() {
        let p = Path::new("/dev/video9");
        assert!(check_negotiated(p, *b"Z16 ", *b"Z16 ", 640, 480, 1280).is_ok());
        assert!(check_negotiated(p, *b"Z16 ", *b"Z16 ", 640, 480, 0).is_ok());
        let e = check_negotiated(p, *b"Z16 ", *b"YUYV", 640, 480, 1280).unwrap_err();
        assert!(e.to_string().contains("YUYV"), "{e}");
        assert!(check_negotiated(p, *b"Z16 ", *b"Z16 ", 640, 480, 1344).is_err(), "padded rows");
    }

    #[test]
    fn sequence_gaps_are_counted_and_wraps_extended() {
        let mut t = SeqExtender::new(32, false);
        assert_eq!(t.push(10), (10, 0));
        assert_eq!(t.push(11), (11, 0));
        assert_eq!(t.push(14), (14, 2));
        let mut t = SeqExtender::new(32, false);
        t.push(u64::from(u32::MAX - 1));
        assert_eq!(t.push(u64::from(u32::MAX)), (u32::MAX as u64, 0));
        assert_eq!(t.push(1), (u32::MAX as u64 + 2, 1), "wrap past 0, frame 0 missing");
        // A restart (sequence back to 0) is no gap, and seq keeps rising.
        let (before, _) = t.push(100);
        assert_eq!(t.push(0), (before + 1, 0));
    }

    #[test]
    fn options_parse_with_defaults() {
        let o: V4l2DepthOptions = toml::from_str(r#"device = "/dev/v4l/by-id/usb-x-video-index0""#).unwrap();
        assert_eq!(o, V4l2DepthOptions::new("/dev/v4l/by-id/usb-x-video-index0"));
        assert!(toml::from_str::<V4l2DepthOptions>("device = \"/dev/video0\"\nformat = \"Z16\"").is_err());
    }

    #[test]
    fn listing_without_nodes_is_empty_not_an_error() {
        let nodes = list_v4l2_devices();
        assert!(nodes.iter().all(|n| n.path.to_string_lossy().starts_with("/dev/video")));
    }

    #[test]
    fn missing_node_is_a_typed_error() {
        let e = V4l2DepthSource::open(V4l2DepthOptions::new("/dev/video-does-not-exist")).err().unwrap();
        assert!(matches!(e, V4l2Error::Io { operation: "open", .. }), "{e}");
        assert!(e.to_string().contains("/dev/video-does-not-exist"));
    }

    /// Needs a node that streams Z16/Y16: `STAIRSENSE_V4L2_NODE=/dev/videoN`.
    #[test]
    #[ignore = "needs a V4L2 depth node; set STAIRSENSE_V4L2_NODE=/dev/videoN"]
    fn hardware_node_streams_depth() {
        let node = std::env::var(NODE_ENV).expect("STAIRSENSE_V4L2_NODE");
        let mut s = V4l2DepthSource::open(V4l2DepthOptions::new(node)).unwrap();
        s.start().unwrap();
        for _ in 0..10 {
            let f = s.next_frame(Duration::from_secs(2)).unwrap();
            f.check().unwrap();
        }
        s.stop().unwrap();
    }
}
