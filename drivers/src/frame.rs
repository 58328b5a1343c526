//! A frame as a driver received it: raw bytes in a pooled buffer plus metadata.

use serde::{Deserialize, Serialize};

use crate::layout::MosaicLayout;
use crate::pixel::PixelFormat;
use crate::pool::PooledBuf;

/// The sensor streams of the rig.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StreamId {
    PolLeft,
    PolRight,
    TofDepth,
    TofIr,
}

impl StreamId {
    pub const ALL: [StreamId; 4] = [StreamId::PolLeft, StreamId::PolRight, StreamId::TofDepth, StreamId::TofIr];

    pub const fn name(self) -> &'static str {
        match self {
            StreamId::PolLeft => "pol_left",
            StreamId::PolRight => "pol_right",
            StreamId::TofDepth => "tof_depth",
            StreamId::TofIr => "tof_ir",
        }
    }

    pub fn from_name(s: &str) -> Option<StreamId> {
        StreamId::ALL.into_iter().find(|id| id.name() == s)
    }

    pub const fn is_polarization(self) -> bool {
        matches!(self, StreamId::PolLeft | StreamId::PolRight)
    }

    /// Index 0..4, for per-stream arrays.
    pub const fn index(self) -> usize {
        self as usize
    }
}

impl std::fmt::Display for StreamId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Everything about a frame except its pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FrameMeta {
    pub stream: StreamId,
    /// Device frame counter (GenICam FrameID, PsFrame.frameIndex, V4L2 sequence).
    pub seq: u64,
    /// The device's own timestamp, in its clock, ns.
    pub device_ts_ns: u64,
    /// CLOCK_MONOTONIC when the host received the frame, ns.
    pub host_rx_ns: u64,
    pub width: u32,
    pub height: u32,
    pub pixel_format: PixelFormat,
    /// The mosaic layout as delivered (after ReverseX/Y and ROI offsets);
    /// `None` for streams without a polarizer mosaic.
    pub layout: Option<MosaicLayout>,
    pub exposure_us: f32,
    pub gain_db: f32,
}

/// What is wrong with a frame's payload.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error(
        "{stream} frame {seq}: payload is {got_bytes} bytes, but {width}x{height} {format} needs {expected_bytes}"
    )]
    PayloadSize {
        stream: StreamId,
        seq: u64,
        width: u32,
        height: u32,
        format: PixelFormat,
        expected_bytes: usize,
        got_bytes: usize,
    },
    #[error(
        "{stream} frame {seq}: {width}x{height} is not a valid size for {format} (need even, non-zero dimensions)"
    )]
    BadDimensions { stream: StreamId, seq: u64, width: u32, height: u32, format: PixelFormat },
    #[error("{stream} frame {seq}: pixel format {got} where {expected} was configured")]
    UnexpectedFormat { stream: StreamId, seq: u64, expected: PixelFormat, got: PixelFormat },
}

impl FrameMeta {
    /// Checks the declared geometry, and that `payload_len` matches it exactly.
    pub fn check_payload(&self, payload_len: usize) -> Result<(), FrameError> {
        let bad_dims = self.width == 0
            || self.height == 0
            || (self.layout.is_some() && (!self.width.is_multiple_of(2) || !self.height.is_multiple_of(2)));
        let expected = match self.pixel_format.payload_len(self.width, self.height) {
            Some(n) if !bad_dims => n,
            _ => {
                return Err(FrameError::BadDimensions {
                    stream: self.stream,
                    seq: self.seq,
                    width: self.width,
                    height: self.height,
                    format: self.pixel_format,
                })
            }
        };
        if expected != payload_len {
            return Err(FrameError::PayloadSize {
                stream: self.stream,
                seq: self.seq,
                width: self.width,
                height: self.height,
                format: self.pixel_format,
                expected_bytes: expected,
                got_bytes: payload_len,
            });
        }
        Ok(())
    }
}

/// A frame: metadata and a pooled payload. Share it as `Arc<Frame>`; the
/// buffer returns to the driver's pool when the last holder drops it.
#[derive(Debug)]
pub struct Frame {
    pub meta: FrameMeta,
    pub payload: PooledBuf,
}

impl Frame {
    pub fn data(&self) -> &[u8] {
        self.payload.as_slice()
    }

    /// Payload size against the declared format and size.
    pub fn check(&self) -> Result<(), FrameError> {
        self.meta.check_payload(self.payload.len())
    }
}
