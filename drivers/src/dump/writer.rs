//! Writes a dump. The recorder device and `synth` both write through this.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Metadata};
use mcap::{Compression, WriteOptions};

use super::schema::{self, CAMERA_INFO_NAME, FRAME_META_NAME, IMAGE_NAME};
use super::truth::{DenseTruth, FrameTruth, SceneTruth};
use super::{
    DumpError, FORMAT_VERSION, META_FORMAT, META_RIG, META_SCENE, TOPIC_TRUTH_DEPTH, TOPIC_TRUTH_FRAME,
    TOPIC_TRUTH_NORMALS,
};
use crate::frame::{FrameMeta, StreamId};
use crate::rig::{CameraModel, Rig};

#[derive(Clone, Copy)]
struct StreamChannels {
    image: u16,
    meta: u16,
}

struct Schemas {
    image: u16,
    meta: u16,
    camera_info: u16,
}

/// Writes one recording: zstd chunks, full index and summary.
pub struct DumpWriter {
    path: PathBuf,
    mcap: mcap::Writer<BufWriter<File>>,
    rig: Rig,
    schemas: Schemas,
    streams: [Option<StreamChannels>; 4],
    truth_frame: Option<u16>,
    truth_dense: Option<(u16, u16)>,
    /// Reused CDR buffer: no allocation per frame once it has grown.
    scratch: Vec<u8>,
    mcap_seq: u32,
}

impl DumpWriter {
    /// Creates `path` and writes the version, rig and (for synthetic dumps) scene truth.
    pub fn create(path: &Path, rig: &Rig, scene: Option<&SceneTruth>) -> Result<Self, DumpError> {
        let io_err = |source| DumpError::Io { path: path.to_path_buf(), source };
        let file = File::create(path).map_err(io_err)?;
        let wr = |e: mcap::McapError| DumpError::Write { path: path.to_path_buf(), detail: e.to_string() };
        let mut mcap = WriteOptions::new()
            .profile("ros2")
            .library(concat!("stairsense-drivers ", env!("CARGO_PKG_VERSION")))
            .compression(Some(Compression::Zstd))
            .compression_level(1)
            .chunk_size(Some(4 << 20))
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(wr)?;
        let mut format = BTreeMap::new();
        format.insert("format_version".to_string(), format!("{}.{}", FORMAT_VERSION.0, FORMAT_VERSION.1));
        format.insert("writer".to_string(), "stairsense".to_string());
        mcap.write_metadata(&Metadata { name: META_FORMAT.into(), metadata: format }).map_err(wr)?;
        let rig_toml =
            rig.to_toml().map_err(|e| DumpError::Write { path: path.to_path_buf(), detail: e.to_string() })?;
        mcap.write_metadata(&Metadata {
            name: META_RIG.into(),
            metadata: BTreeMap::from([("toml".to_string(), rig_toml)]),
        })
        .map_err(wr)?;
        if let Some(scene) = scene {
            let json = serde_json::to_string(scene)
                .map_err(|e| DumpError::Write { path: path.to_path_buf(), detail: e.to_string() })?;
            mcap.write_metadata(&Metadata {
                name: META_SCENE.into(),
                metadata: BTreeMap::from([("json".to_string(), json)]),
            })
            .map_err(wr)?;
        }
        let schemas = Schemas {
            image: mcap.add_schema(IMAGE_NAME, "ros2msg", schema::image_schema().as_bytes()).map_err(wr)?,
            meta: mcap.add_schema(FRAME_META_NAME, "ros2msg", schema::FRAME_META_SCHEMA.as_bytes()).map_err(wr)?,
            camera_info: mcap
                .add_schema(CAMERA_INFO_NAME, "ros2msg", schema::camera_info_schema().as_bytes())
                .map_err(wr)?,
        };
        Ok(DumpWriter {
            path: path.to_path_buf(),
            mcap,
            rig: rig.clone(),
            schemas,
            streams: [None; 4],
            truth_frame: None,
            truth_dense: None,
            scratch: Vec::new(),
            mcap_seq: 0,
        })
    }

    fn err(&self, e: mcap::McapError) -> DumpError {
        DumpError::Write { path: self.path.clone(), detail: e.to_string() }
    }

    /// The camera model of a stream, at the resolution of its raw image.
    fn raw_camera(&self, stream: StreamId) -> Option<CameraModel> {
        let sp = match stream {
            StreamId::PolLeft => Some(self.rig.pol_left),
            StreamId::PolRight => self.rig.pol_right,
            StreamId::TofDepth | StreamId::TofIr => return Some(self.rig.tof),
        }?;
        Some(sp.mosaic_from_angle_image())
    }

    fn channels(&mut self, stream: StreamId, stamp_ns: u64) -> Result<StreamChannels, DumpError> {
        if let Some(c) = self.streams[stream.index()] {
            return Ok(c);
        }
        let name = stream.name();
        let md = BTreeMap::new();
        let image = self
            .mcap
            .add_channel(self.schemas.image, &format!("/{name}/image_raw"), "cdr", &md)
            .map_err(|e| self.err(e))?;
        let meta = self
            .mcap
            .add_channel(self.schemas.meta, &format!("/{name}/frame_meta"), "cdr", &md)
            .map_err(|e| self.err(e))?;
        if let Some(cam) = self.raw_camera(stream) {
            let info = self
                .mcap
                .add_channel(self.schemas.camera_info, &format!("/{name}/camera_info"), "cdr", &md)
                .map_err(|e| self.err(e))?;
            schema::encode_camera_info(&mut self.scratch, stamp_ns, name, &cam);
            self.put(info, stamp_ns)?;
        }
        let c = StreamChannels { image, meta };
        self.streams[stream.index()] = Some(c);
        Ok(c)
    }

    fn put(&mut self, channel_id: u16, log_time: u64) -> Result<(), DumpError> {
        let header = MessageHeader { channel_id, sequence: self.mcap_seq, log_time, publish_time: log_time };
        self.mcap_seq = self.mcap_seq.wrapping_add(1);
        let data = std::mem::take(&mut self.scratch);
        let r = self.mcap.write_to_known_channel(&header, &data).map_err(|e| self.err(e));
        self.scratch = data;
        r
    }

    /// Writes one raw frame: its metadata, then its bytes exactly as given.
    pub fn write_frame(&mut self, meta: &FrameMeta, data: &[u8]) -> Result<(), DumpError> {
        let ch = self.channels(meta.stream, meta.host_rx_ns)?;
        schema::encode_frame_meta(&mut self.scratch, meta);
        self.put(ch.meta, meta.host_rx_ns)?;
        schema::encode_image(
            &mut self.scratch,
            meta.host_rx_ns,
            meta.stream.name(),
            meta.width,
            meta.height,
            meta.pixel_format.ros_encoding(),
            meta.pixel_format.row_bytes(meta.width),
            data,
        );
        self.put(ch.image, meta.host_rx_ns)
    }

    /// Writes per-frame truth (synthetic dumps).
    pub fn write_truth(&mut self, truth: &FrameTruth) -> Result<(), DumpError> {
        let id = match self.truth_frame {
            Some(id) => id,
            None => {
                let schema = self
                    .mcap
                    .add_schema("stairsense/FrameTruth", "jsonschema", br#"{"type":"object"}"#)
                    .map_err(|e| self.err(e))?;
                let id = self
                    .mcap
                    .add_channel(schema, TOPIC_TRUTH_FRAME, "json", &BTreeMap::new())
                    .map_err(|e| self.err(e))?;
                self.truth_frame = Some(id);
                id
            }
        };
        self.scratch.clear();
        serde_json::to_writer(&mut self.scratch, truth)
            .map_err(|e| DumpError::Write { path: self.path.clone(), detail: e.to_string() })?;
        self.put(id, truth.host_rx_ns)
    }

    /// Writes dense depth and normal truth for one frame (float32 little-endian).
    pub fn write_dense(&mut self, dense: &DenseTruth, stamp_ns: u64) -> Result<(), DumpError> {
        let (depth, normals) = match self.truth_dense {
            Some(ids) => ids,
            None => {
                let md = BTreeMap::new();
                let d = self
                    .mcap
                    .add_channel(self.schemas.image, TOPIC_TRUTH_DEPTH, "cdr", &md)
                    .map_err(|e| self.err(e))?;
                let n = self
                    .mcap
                    .add_channel(self.schemas.image, TOPIC_TRUTH_NORMALS, "cdr", &md)
                    .map_err(|e| self.err(e))?;
                self.truth_dense = Some((d, n));
                (d, n)
            }
        };
        let frame_id = format!("frame:{}", dense.frame);
        let bytes: Vec<u8> = dense.depth_mm.iter().flat_map(|v| v.to_le_bytes()).collect();
        schema::encode_image(
            &mut self.scratch,
            stamp_ns,
            &frame_id,
            dense.width,
            dense.height,
            "32FC1",
            dense.width * 4,
            &bytes,
        );
        self.put(depth, stamp_ns)?;
        let bytes: Vec<u8> = dense.normals.iter().flat_map(|v| v.to_le_bytes()).collect();
        schema::encode_image(
            &mut self.scratch,
            stamp_ns,
            &frame_id,
            dense.width,
            dense.height,
            "32FC3",
            dense.width * 12,
            &bytes,
        );
        self.put(normals, stamp_ns)
    }

    /// Writes the summary and index, and flushes the file.
    pub fn finish(mut self) -> Result<(), DumpError> {
        self.mcap.finish().map_err(|e| self.err(e))?;
        let path = self.path.clone();
        let buf = self.mcap.into_inner();
        buf.into_inner()
            .map_err(|e| DumpError::Io { path: path.clone(), source: e.into_error() })?
            .sync_all()
            .map_err(|source| DumpError::Io { path, source })
    }
}
