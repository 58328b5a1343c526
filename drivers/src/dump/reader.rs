//! Reads a dump. Every failure names the file, the record and the byte
//! offset; nothing in a corrupt or truncated file can make it panic.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mcap::records::Record;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use serde::Serialize;

use super::schema::{self, FRAME_META_NAME, IMAGE_NAME};
use super::truth::{DenseTruth, FrameTruth, SceneTruth};
use super::{
    DumpError, FORMAT_VERSION, META_FORMAT, META_RIG, META_SCENE, TOPIC_TRUTH_DEPTH, TOPIC_TRUTH_FRAME,
    TOPIC_TRUTH_NORMALS,
};
use crate::frame::{FrameMeta, StreamId};
use crate::monitor::StreamMonitor;
use crate::pixel::PixelFormat;
use crate::rig::Rig;

/// No single record may claim more than this: bounds what a corrupt length can allocate.
const RECORD_LIMIT_BYTES: usize = 512 << 20;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ChannelKind {
    Image(StreamId),
    Meta(StreamId),
    TruthFrame,
    TruthDepth,
    TruthNormals,
    Other,
}

/// One item of a dump, in file order.
#[derive(Debug)]
pub enum DumpRecord<'a> {
    /// A raw frame, its bytes borrowed from the reader until the next call.
    Frame {
        meta: FrameMeta,
        data: &'a [u8],
    },
    Truth(FrameTruth),
    /// Dense truth images: float32 little-endian, depth (1 channel) or normals (3).
    DenseDepth {
        frame: u64,
        width: u32,
        height: u32,
        data: &'a [u8],
    },
    DenseNormals {
        frame: u64,
        width: u32,
        height: u32,
        data: &'a [u8],
    },
}

/// Per-stream summary gathered by the validating pass at open.
#[derive(Debug, Clone, Serialize)]
pub struct StreamSummary {
    pub frames: u64,
    pub width: u32,
    pub height: u32,
    pub pixel_format: PixelFormat,
    pub bytes: u64,
    pub monitor: StreamMonitor,
}

/// What a dump holds, from its metadata and one full validating pass.
#[derive(Debug, Clone, Serialize)]
pub struct DumpInfo {
    pub format_version: String,
    pub rig: Option<Rig>,
    pub scene: Option<SceneTruth>,
    pub streams: BTreeMap<StreamId, StreamSummary>,
    pub truth_frames: u64,
    pub dense_frames: Vec<u64>,
    pub file_bytes: u64,
}

/// An opened, fully validated dump held in memory.
pub struct DumpReader {
    path: PathBuf,
    bytes: Vec<u8>,
    info: DumpInfo,
}

impl DumpReader {
    /// Reads `path` and validates every record, CRC and message in it.
    pub fn open(path: &Path) -> Result<Self, DumpError> {
        let bytes = std::fs::read(path).map_err(|source| DumpError::Io { path: path.to_path_buf(), source })?;
        Self::from_bytes(path, bytes)
    }

    /// Validates a dump already in memory; `path` is only used in errors.
    pub fn from_bytes(path: &Path, bytes: Vec<u8>) -> Result<Self, DumpError> {
        check_chunk_framing(&bytes).map_err(|(record, offset, detail)| DumpError::Corrupt {
            path: path.to_path_buf(),
            record,
            offset,
            detail,
        })?;
        let mut info = DumpInfo {
            format_version: String::new(),
            rig: None,
            scene: None,
            streams: BTreeMap::new(),
            truth_frames: 0,
            dense_frames: Vec::new(),
            file_bytes: bytes.len() as u64,
        };
        {
            let mut cur = RecordCursor::new(path, &bytes);
            while let Some(rec) = cur.next() {
                match rec? {
                    DumpRecord::Frame { meta, data } => {
                        let s = info.streams.entry(meta.stream).or_insert_with(|| StreamSummary {
                            frames: 0,
                            width: meta.width,
                            height: meta.height,
                            pixel_format: meta.pixel_format,
                            bytes: 0,
                            monitor: StreamMonitor::default(),
                        });
                        s.frames += 1;
                        s.bytes += data.len() as u64;
                        s.monitor.observe(&meta);
                    }
                    DumpRecord::Truth(_) => info.truth_frames += 1,
                    DumpRecord::DenseDepth { frame, .. } => info.dense_frames.push(frame),
                    DumpRecord::DenseNormals { .. } => {}
                }
            }
            info.format_version = cur.version.clone().unwrap_or_default();
            let md = &cur.metadata;
            if let Some(toml) = md.get(META_RIG).and_then(|m| m.get("toml")) {
                info.rig = Some(Rig::from_toml(toml).map_err(|e| DumpError::Corrupt {
                    path: path.to_path_buf(),
                    record: 0,
                    offset: 0,
                    detail: format!("metadata `rig` is not a valid rig: {e}"),
                })?);
            }
            if let Some(json) = md.get(META_SCENE).and_then(|m| m.get("json")) {
                info.scene = Some(serde_json::from_str(json).map_err(|e| DumpError::Corrupt {
                    path: path.to_path_buf(),
                    record: 0,
                    offset: 0,
                    detail: format!("metadata `scene` is not valid scene truth: {e}"),
                })?);
            }
        }
        Ok(DumpReader { path: path.to_path_buf(), bytes, info })
    }

    pub fn info(&self) -> &DumpInfo {
        &self.info
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// A new pass over the records, from the start.
    pub fn cursor(&self) -> RecordCursor<'_> {
        RecordCursor::new(&self.path, &self.bytes)
    }

    /// All per-frame truth, in order.
    pub fn truths(&self) -> Result<Vec<FrameTruth>, DumpError> {
        let mut out = Vec::new();
        let mut cur = self.cursor();
        while let Some(r) = cur.next() {
            if let DumpRecord::Truth(t) = r? {
                out.push(t);
            }
        }
        Ok(out)
    }

    /// Dense truth of `frame`, if the dump has it.
    pub fn dense_truth(&self, frame: u64) -> Result<Option<DenseTruth>, DumpError> {
        let mut cur = self.cursor();
        let mut depth = None;
        while let Some(r) = cur.next() {
            match r? {
                DumpRecord::DenseDepth { frame: f, width, height, data } if f == frame => {
                    depth = Some((width, height, f32s(data)));
                }
                DumpRecord::DenseNormals { frame: f, data, .. } if f == frame => {
                    if let Some((width, height, depth_mm)) = depth.take() {
                        return Ok(Some(DenseTruth { frame, width, height, depth_mm, normals: f32s(data) }));
                    }
                }
                _ => {}
            }
        }
        Ok(None)
    }
}

/// Checks that the records inside every uncompressed chunk tile it exactly.
///
/// mcap 0.26's linear reader trusts inner record lengths of uncompressed chunks
/// and underflows a counter when one overruns its chunk (found by our fuzzer);
/// this walk rejects such files first, with the exact offset. Returns
/// (top-level record index, byte offset, detail) on failure.
fn check_chunk_framing(bytes: &[u8]) -> Result<(), (u64, u64, String)> {
    const CHUNK: u8 = 0x06;
    const FOOTER: u8 = 0x02;
    let rd_u64 = |at: usize| bytes.get(at..at + 8).and_then(|b| b.try_into().ok()).map(u64::from_le_bytes);
    let rd_u32 = |at: usize| bytes.get(at..at + 4).and_then(|b| b.try_into().ok()).map(u32::from_le_bytes);
    let mut at = mcap::MAGIC.len();
    let mut index = 0u64;
    // Malformed framing elsewhere is the linear reader's to report; stop quietly.
    while let (Some(&opcode), Some(len)) = (bytes.get(at), rd_u64(at + 1)) {
        let body = at + 9;
        let Some(end) = usize::try_from(len).ok().and_then(|l| body.checked_add(l)) else { return Ok(()) };
        if opcode == FOOTER {
            return Ok(());
        }
        // A truncated file still gets its last chunk's available records checked:
        // the linear reader streams them before it notices the truncation.
        let truncated = end > bytes.len();
        let end = end.min(bytes.len());
        if opcode == CHUNK {
            // message_start_time, message_end_time, uncompressed_size, uncompressed_crc, compression, records_len
            let Some(comp_len) = rd_u32(body + 28) else { return Ok(()) };
            let comp_at = body + 32;
            let Some(records_at) = comp_at.checked_add(comp_len as usize) else { return Ok(()) };
            if comp_len == 0 {
                let Some(records_len) = rd_u64(records_at) else { return Ok(()) };
                let start = records_at + 8;
                let Some(stop) = usize::try_from(records_len)
                    .ok()
                    .and_then(|l| start.checked_add(l))
                    .filter(|s| *s <= end || truncated)
                else {
                    return Err((
                        index,
                        at as u64,
                        format!("chunk claims {records_len} bytes of records, more than it holds"),
                    ));
                };
                let mut inner = start;
                // Stop where the file ends (truncation is reported later), but
                // any record header we can read must fit the chunk.
                while inner < stop && inner + 9 <= end {
                    let inner_len = rd_u64(inner + 1).and_then(|l| usize::try_from(l).ok());
                    match inner_len.and_then(|l| (inner + 9).checked_add(l)) {
                        Some(next) if next <= stop => inner = next,
                        _ => {
                            return Err((
                                index,
                                inner as u64,
                                format!("a record inside the uncompressed chunk at byte {at} overruns the chunk"),
                            ));
                        }
                    }
                }
            }
        }
        if truncated {
            return Ok(());
        }
        at = end;
        index += 1;
    }
    Ok(())
}

fn f32s(b: &[u8]) -> Vec<f32> {
    b.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
}

/// A streaming pass over a dump's records. Not an `Iterator`: each record
/// borrows the cursor's decompression buffer until the next call.
pub struct RecordCursor<'a> {
    path: &'a Path,
    bytes: &'a [u8],
    fed: usize,
    linear: LinearReader,
    records: u64,
    channels: BTreeMap<u16, ChannelKind>,
    schemas: BTreeMap<u16, String>,
    pending_meta: [Option<FrameMeta>; 4],
    version: Option<String>,
    metadata: BTreeMap<String, BTreeMap<String, String>>,
    scratch: Vec<u8>,
    failed: bool,
}

impl<'a> RecordCursor<'a> {
    fn new(path: &'a Path, bytes: &'a [u8]) -> Self {
        let opts = LinearReaderOptions::default()
            .with_validate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true)
            .with_record_length_limit(RECORD_LIMIT_BYTES);
        RecordCursor {
            path,
            bytes,
            fed: 0,
            linear: LinearReader::new_with_options(opts),
            records: 0,
            channels: BTreeMap::new(),
            schemas: BTreeMap::new(),
            pending_meta: [None; 4],
            version: None,
            metadata: BTreeMap::new(),
            scratch: Vec::new(),
            failed: false,
        }
    }

    /// Marks the cursor finished: after an error nothing more is read.
    fn fail(&mut self, e: DumpError) -> DumpError {
        self.failed = true;
        e
    }

    fn corrupt(&self, detail: String) -> DumpError {
        DumpError::Corrupt { path: self.path.to_path_buf(), record: self.records, offset: self.fed as u64, detail }
    }

    /// The next record, or `None` at the clean end of the file. After an
    /// error the cursor stays finished.
    #[allow(clippy::should_implement_trait)]
    pub fn next(&mut self) -> Option<Result<DumpRecord<'_>, DumpError>> {
        if self.failed {
            return None;
        }
        self.advance()
    }

    fn advance(&mut self) -> Option<Result<DumpRecord<'_>, DumpError>> {
        loop {
            // Feed exactly what the reader asks for, so `fed` locates errors.
            let (opcode, body) = loop {
                match self.linear.next_event()? {
                    Ok(LinearReadEvent::ReadRequest(n)) => {
                        let n = n.min(self.bytes.len() - self.fed);
                        let dst = self.linear.insert(n);
                        dst.copy_from_slice(&self.bytes[self.fed..self.fed + n]);
                        self.linear.notify_read(n);
                        self.fed += n;
                    }
                    Ok(LinearReadEvent::Record { data, opcode }) => break (opcode, data),
                    Err(mcap::McapError::UnexpectedEof) | Err(mcap::McapError::UnexpectedEoc) => {
                        return Some(Err(self.fail(DumpError::Truncated {
                            path: self.path.to_path_buf(),
                            record: self.records,
                            offset: self.fed as u64,
                        })))
                    }
                    Err(mcap::McapError::BadMagic) if self.records == 0 => {
                        return Some(Err(self.fail(DumpError::NotADump {
                            path: self.path.to_path_buf(),
                            reason: "no MCAP magic at the start".into(),
                        })))
                    }
                    Err(e) => {
                        return Some(Err(self.fail(DumpError::Corrupt {
                            path: self.path.to_path_buf(),
                            record: self.records,
                            offset: self.fed as u64,
                            detail: e.to_string(),
                        })))
                    }
                }
            };
            self.records += 1;
            // Parse only the record types a dump's content lives in. The rest
            // (indexes, statistics, attachments…) is the linear reader's to check,
            // and mcap 0.26 can panic parsing a malformed attachment (found by fuzzing).
            if !matches!(
                opcode,
                mcap::records::op::SCHEMA
                    | mcap::records::op::CHANNEL
                    | mcap::records::op::MESSAGE
                    | mcap::records::op::METADATA
            ) {
                continue;
            }
            let rec = match mcap::parse_record(opcode, body) {
                Ok(r) => r,
                Err(e) => {
                    return Some(Err(self.fail(DumpError::Corrupt {
                        path: self.path.to_path_buf(),
                        record: self.records,
                        offset: self.fed as u64,
                        detail: format!("record opcode 0x{opcode:02x}: {e}"),
                    })))
                }
            };
            match rec {
                Record::Metadata(m) => {
                    if m.name == META_FORMAT {
                        let v = m.metadata.get("format_version").cloned().unwrap_or_default();
                        let major = v.split('.').next().and_then(|s| s.parse::<u32>().ok());
                        if major != Some(FORMAT_VERSION.0) {
                            return Some(Err(self.fail(DumpError::UnsupportedVersion {
                                path: self.path.to_path_buf(),
                                found: if v.is_empty() { "(none)".into() } else { v },
                                supported_major: FORMAT_VERSION.0,
                            })));
                        }
                        self.version = Some(v);
                    }
                    self.metadata.insert(m.name, m.metadata);
                }
                Record::Schema { header, .. } => {
                    self.schemas.insert(header.id, header.name);
                }
                Record::Channel(c) => {
                    let schema = self.schemas.get(&c.schema_id).map(String::as_str).unwrap_or("");
                    let kind = classify(&c.topic, schema);
                    self.channels.insert(c.id, kind);
                }
                Record::Message { header, data } => {
                    if self.version.is_none() {
                        return Some(Err(self.fail(DumpError::NotADump {
                            path: self.path.to_path_buf(),
                            reason: format!("a message precedes the `{META_FORMAT}` version record"),
                        })));
                    }
                    let Some(kind) = self.channels.get(&header.channel_id).copied() else {
                        return Some(Err(
                            self.fail(self.corrupt(format!("message on unknown channel {}", header.channel_id)))
                        ));
                    };
                    match kind {
                        ChannelKind::Other => continue,
                        ChannelKind::Meta(s) => match schema::decode_frame_meta(s, &data) {
                            Ok(m) => {
                                self.pending_meta[s.index()] = Some(m);
                                continue;
                            }
                            Err(e) => return Some(Err(self.fail(self.corrupt(format!("{s} frame_meta: {e}"))))),
                        },
                        ChannelKind::TruthFrame => {
                            return Some(serde_json::from_slice(&data).map(DumpRecord::Truth).map_err(|e| {
                                let e = self.corrupt(format!("/truth/frame: {e}"));
                                self.fail(e)
                            }))
                        }
                        ChannelKind::Image(_) | ChannelKind::TruthDepth | ChannelKind::TruthNormals => {
                            // Copy into the cursor's reused buffer so the record can outlive
                            // the reader's internal borrow (no allocation once grown).
                            self.scratch.clear();
                            self.scratch.extend_from_slice(&data);
                            let (path, record, offset) = (self.path, self.records, self.fed as u64);
                            let failed = &mut self.failed;
                            return Some(decode_payload(kind, &self.scratch, &mut self.pending_meta).map_err(
                                |detail| {
                                    *failed = true;
                                    DumpError::Corrupt { path: path.to_path_buf(), record, offset, detail }
                                },
                            ));
                        }
                    }
                }
                _ => {}
            }
        }
    }
}

fn classify(topic: &str, schema: &str) -> ChannelKind {
    match topic {
        TOPIC_TRUTH_FRAME => return ChannelKind::TruthFrame,
        TOPIC_TRUTH_DEPTH if schema == IMAGE_NAME => return ChannelKind::TruthDepth,
        TOPIC_TRUTH_NORMALS if schema == IMAGE_NAME => return ChannelKind::TruthNormals,
        _ => {}
    }
    let mut parts = topic.trim_start_matches('/').splitn(2, '/');
    let (Some(stream), Some(leaf)) = (parts.next(), parts.next()) else {
        return ChannelKind::Other;
    };
    match (StreamId::from_name(stream), leaf, schema) {
        (Some(s), "image_raw", IMAGE_NAME) => ChannelKind::Image(s),
        (Some(s), "frame_meta", FRAME_META_NAME) => ChannelKind::Meta(s),
        _ => ChannelKind::Other,
    }
}

/// Decodes an image-bearing message; errors get the file position attached by the caller.
fn decode_payload<'d>(
    kind: ChannelKind,
    data: &'d [u8],
    pending: &mut [Option<FrameMeta>; 4],
) -> Result<DumpRecord<'d>, String> {
    let img = schema::decode_image(data).map_err(|e| format!("{kind:?}: {e}"))?;
    match kind {
        ChannelKind::Image(s) => {
            let Some(meta) = pending[s.index()].take() else {
                return Err(format!("{s} image_raw has no preceding frame_meta"));
            };
            if (img.width, img.height) != (meta.width, meta.height) {
                return Err(format!(
                    "{s} frame {}: image is {}x{} but its frame_meta says {}x{}",
                    meta.seq, img.width, img.height, meta.width, meta.height
                ));
            }
            Ok(DumpRecord::Frame { meta, data: img.data })
        }
        _ => {
            let frame = img
                .frame_id
                .strip_prefix("frame:")
                .and_then(|f| f.parse().ok())
                .ok_or_else(|| format!("dense truth frame id `{}`", img.frame_id))?;
            let channels = if kind == ChannelKind::TruthDepth { 1 } else { 3 };
            let want = img.width as usize * img.height as usize * 4 * channels;
            if img.data.len() != want {
                return Err(format!("dense truth of frame {frame}: {} bytes, expected {want}", img.data.len()));
            }
            let (width, height, data) = (img.width, img.height, img.data);
            Ok(if kind == ChannelKind::TruthDepth {
                DumpRecord::DenseDepth { frame, width, height, data }
            } else {
                DumpRecord::DenseNormals { frame, width, height, data }
            })
        }
    }
}
