//! Message schemas (ros2msg text) and their CDR codecs.

use super::cdr::{CdrError, CdrReader, CdrWriter};
use crate::frame::{FrameMeta, StreamId};
use crate::layout::MosaicLayout;
use crate::pixel::PixelFormat;
use crate::rig::CameraModel;

const SEP: &str = "================================================================================\n";

const HEADER_DEPS: &str = "================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
";

pub const IMAGE_NAME: &str = "sensor_msgs/msg/Image";
pub const CAMERA_INFO_NAME: &str = "sensor_msgs/msg/CameraInfo";
pub const FRAME_META_NAME: &str = "stairsense/msg/FrameMeta";

pub fn image_schema() -> String {
    format!(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n{HEADER_DEPS}"
    )
}

pub fn camera_info_schema() -> String {
    format!(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi\n{HEADER_DEPS}{SEP}MSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n"
    )
}

/// What a driver knows about a frame that sensor_msgs/Image cannot hold.
pub const FRAME_META_SCHEMA: &str = "# Per-frame driver metadata; the image itself is on the sibling image_raw topic.
uint64 seq            # device frame counter
uint64 device_ts_ns   # device clock
uint64 host_rx_ns     # CLOCK_MONOTONIC at host receive
uint32 width
uint32 height
uint32 pfnc           # GenICam PFNC pixel format code
bool has_mosaic
uint16[4] mosaic_deg  # polarizer angle at (0,0), (0,1), (1,0), (1,1)
float32 exposure_us
float32 gain_db
";

fn header(w: &mut CdrWriter<'_>, stamp_ns: u64, frame_id: &str) {
    w.i32((stamp_ns / 1_000_000_000) as i32);
    w.u32((stamp_ns % 1_000_000_000) as u32);
    w.string(frame_id);
}

fn read_header<'a>(r: &mut CdrReader<'a>) -> Result<(u64, &'a str), CdrError> {
    let sec = r.i32("header.stamp.sec")?;
    let nsec = r.u32("header.stamp.nanosec")?;
    let id = r.string("header.frame_id")?;
    Ok(((sec.max(0) as u64) * 1_000_000_000 + nsec as u64, id))
}

/// A decoded sensor_msgs/Image that borrows its data.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageView<'a> {
    pub stamp_ns: u64,
    pub frame_id: &'a str,
    pub height: u32,
    pub width: u32,
    pub encoding: &'a str,
    pub step: u32,
    pub data: &'a [u8],
}

#[allow(clippy::too_many_arguments)]
pub fn encode_image(
    out: &mut Vec<u8>,
    stamp_ns: u64,
    frame_id: &str,
    width: u32,
    height: u32,
    encoding: &str,
    step: u32,
    data: &[u8],
) {
    let mut w = CdrWriter::new(out);
    header(&mut w, stamp_ns, frame_id);
    w.u32(height);
    w.u32(width);
    w.string(encoding);
    w.u8(0);
    w.u32(step);
    w.bytes(data);
}

pub fn decode_image(buf: &[u8]) -> Result<ImageView<'_>, CdrError> {
    let mut r = CdrReader::new(buf)?;
    let (stamp_ns, frame_id) = read_header(&mut r)?;
    let height = r.u32("height")?;
    let width = r.u32("width")?;
    let encoding = r.string("encoding")?;
    let _big_endian = r.u8("is_bigendian")?;
    let step = r.u32("step")?;
    let data = r.bytes("data")?;
    Ok(ImageView { stamp_ns, frame_id, height, width, encoding, step, data })
}

pub fn encode_camera_info(out: &mut Vec<u8>, stamp_ns: u64, frame_id: &str, cam: &CameraModel) {
    let mut w = CdrWriter::new(out);
    header(&mut w, stamp_ns, frame_id);
    w.u32(cam.height);
    w.u32(cam.width);
    w.string("plumb_bob");
    w.f64_seq(&cam.distortion);
    for v in [cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0] {
        w.f64(v);
    }
    for v in [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0] {
        w.f64(v);
    }
    for v in [cam.fx, 0.0, cam.cx, 0.0, 0.0, cam.fy, cam.cy, 0.0, 0.0, 0.0, 1.0, 0.0] {
        w.f64(v);
    }
    w.u32(0);
    w.u32(0);
    for _ in 0..4 {
        w.u32(0);
    }
    w.u8(0);
}

pub fn decode_camera_info(buf: &[u8]) -> Result<CameraModel, CdrError> {
    let mut r = CdrReader::new(buf)?;
    read_header(&mut r)?;
    let height = r.u32("height")?;
    let width = r.u32("width")?;
    r.string("distortion_model")?;
    let d = r.f64_seq("d", 16)?;
    let mut k = [0.0; 9];
    for v in &mut k {
        *v = r.f64("k")?;
    }
    let mut distortion = [0.0; 5];
    for (dst, src) in distortion.iter_mut().zip(d) {
        *dst = src;
    }
    Ok(CameraModel { width, height, fx: k[0], fy: k[4], cx: k[2], cy: k[5], distortion })
}

pub fn encode_frame_meta(out: &mut Vec<u8>, m: &FrameMeta) {
    let mut w = CdrWriter::new(out);
    w.u64(m.seq);
    w.u64(m.device_ts_ns);
    w.u64(m.host_rx_ns);
    w.u32(m.width);
    w.u32(m.height);
    w.u32(m.pixel_format.pfnc());
    w.u8(m.layout.is_some() as u8);
    for d in m.layout.map_or([0; 4], |l| l.degrees()) {
        w.u16(d);
    }
    w.f32(m.exposure_us);
    w.f32(m.gain_db);
}

/// Why a FrameMeta message is not acceptable.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MetaError {
    #[error(transparent)]
    Cdr(#[from] CdrError),
    #[error(transparent)]
    PixelFormat(#[from] crate::pixel::UnsupportedPixelFormat),
    #[error(transparent)]
    Layout(#[from] crate::layout::InvalidLayout),
}

pub fn decode_frame_meta(stream: StreamId, buf: &[u8]) -> Result<FrameMeta, MetaError> {
    let mut r = CdrReader::new(buf)?;
    let seq = r.u64("seq")?;
    let device_ts_ns = r.u64("device_ts_ns")?;
    let host_rx_ns = r.u64("host_rx_ns")?;
    let width = r.u32("width")?;
    let height = r.u32("height")?;
    let pixel_format = PixelFormat::from_pfnc(r.u32("pfnc")?)?;
    let has_mosaic = r.u8("has_mosaic")? != 0;
    let mut deg = [0u16; 4];
    for d in &mut deg {
        *d = r.u16("mosaic_deg")?;
    }
    let layout = if has_mosaic { Some(MosaicLayout::from_degrees(deg)?) } else { None };
    let exposure_us = r.f32("exposure_us")?;
    let gain_db = r.f32("gain_db")?;
    Ok(FrameMeta { stream, seq, device_ts_ns, host_rx_ns, width, height, pixel_format, layout, exposure_us, gain_db })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::Rig;

    #[test]
    fn codecs_round_trip() {
        let mut buf = Vec::new();
        encode_image(&mut buf, 1_500_000_123, "pol_left", 4, 2, "mono8", 4, &[1, 2, 3, 4, 5, 6, 7, 8]);
        let v = decode_image(&buf).unwrap();
        assert_eq!((v.stamp_ns, v.frame_id, v.width, v.height, v.step), (1_500_000_123, "pol_left", 4, 2, 4));
        assert_eq!(v.data, &[1, 2, 3, 4, 5, 6, 7, 8]);
        let cam = Rig::paper_default(false).tof;
        encode_camera_info(&mut buf, 0, "tof", &cam);
        assert_eq!(decode_camera_info(&buf).unwrap(), cam);
        let m = FrameMeta {
            stream: StreamId::PolLeft,
            seq: 9,
            device_ts_ns: 11,
            host_rx_ns: 12,
            width: 2448,
            height: 2048,
            pixel_format: PixelFormat::Mono12p,
            layout: Some(MosaicLayout::IMX250MZR),
            exposure_us: 5000.0,
            gain_db: 3.5,
        };
        encode_frame_meta(&mut buf, &m);
        assert_eq!(decode_frame_meta(StreamId::PolLeft, &buf).unwrap(), m);
        assert!(decode_frame_meta(StreamId::PolLeft, &buf[..buf.len() - 1]).is_err());
    }
}
