//! The dump format: round trip, version checks, and corruption never panics.

// Helpers outside #[test] fns are test code too (clippy's allow-unwrap-in-tests misses them).
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use stairsense_drivers::dump::{DumpError, DumpReader, DumpRecord, DumpWriter, FrameTruth, SceneLabel, SceneTruth};
use stairsense_drivers::{FrameMeta, MosaicLayout, PixelFormat, Rig, StreamId, Transform};

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("stairsense-dump-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn meta(stream: StreamId, seq: u64, format: PixelFormat, w: u32, h: u32) -> FrameMeta {
    FrameMeta {
        stream,
        seq,
        device_ts_ns: 1_000_000 + seq * 33_333_333,
        host_rx_ns: 5_000_000_000 + seq * 33_333_333 + stream.index() as u64,
        width: w,
        height: h,
        pixel_format: format,
        layout: stream.is_polarization().then_some(MosaicLayout::IMX250MZR),
        exposure_us: 4000.0 + seq as f32,
        gain_db: 1.5,
    }
}

/// Pseudo-random but reproducible payload bytes.
fn payload(n: usize, salt: u64) -> Vec<u8> {
    let mut x = salt.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 24) as u8
        })
        .collect()
}

/// Writes a small dump with every stream and truth; returns what was written.
fn write_sample(path: &Path) -> Vec<(FrameMeta, Vec<u8>)> {
    let rig = Rig::paper_default(true);
    let scene = SceneTruth {
        scene: "flat".into(),
        label: SceneLabel::None,
        seed: 7,
        stairs: None,
        refractive_index: 1.5,
        params: serde_json::json!({"test": true}),
    };
    let mut w = DumpWriter::create(path, &rig, Some(&scene)).unwrap();
    let mut written = Vec::new();
    for seq in 0..4u64 {
        for (stream, fmt, width, height) in [
            (StreamId::PolLeft, PixelFormat::Mono12p, 64, 48),
            (StreamId::PolRight, PixelFormat::Mono8, 64, 48),
            (StreamId::TofDepth, PixelFormat::Coord3dC16, 32, 24),
            (StreamId::TofIr, PixelFormat::Mono16, 32, 24),
        ] {
            let m = meta(stream, seq, fmt, width, height);
            let data = payload(fmt.payload_len(width, height).unwrap(), seq * 10 + stream.index() as u64);
            w.write_frame(&m, &data).unwrap();
            written.push((m, data));
        }
        w.write_truth(&FrameTruth {
            frame: seq,
            host_rx_ns: 5_000_000_000 + seq * 33_333_333,
            world_from_pol: Transform::IDENTITY,
            label: SceneLabel::None,
            bbox_px: None,
            edges_px: vec![],
            dense: false,
            tof_poses: vec![],
        })
        .unwrap();
    }
    w.finish().unwrap();
    written
}

#[test]
fn round_trip_is_byte_identical() {
    let path = tmp("roundtrip.mcap");
    let written = write_sample(&path);
    let r = DumpReader::open(&path).unwrap();
    let info = r.info();
    assert_eq!(info.format_version, "1.0");
    assert_eq!(info.rig.as_ref().unwrap(), &Rig::paper_default(true));
    assert_eq!(info.scene.as_ref().unwrap().seed, 7);
    assert_eq!(info.truth_frames, 4);
    assert_eq!(info.streams.len(), 4);
    assert_eq!(info.streams[&StreamId::PolLeft].frames, 4);
    let mut got = Vec::new();
    let mut cur = r.cursor();
    while let Some(rec) = cur.next() {
        if let DumpRecord::Frame { meta, data } = rec.unwrap() {
            got.push((meta, data.to_vec()));
        }
    }
    assert_eq!(got.len(), written.len());
    for (g, w) in got.iter().zip(&written) {
        assert_eq!(g.0, w.0);
        assert!(g.1 == w.1, "payload of {:?} differs", w.0);
    }
}

#[test]
fn rejects_unknown_major_version_and_non_dumps() {
    use std::collections::BTreeMap;
    let path = tmp("v2.mcap");
    {
        let f = std::fs::File::create(&path).unwrap();
        let mut w = mcap::Writer::new(std::io::BufWriter::new(f)).unwrap();
        let md = BTreeMap::from([("format_version".to_string(), "2.0".to_string())]);
        w.write_metadata(&mcap::records::Metadata { name: "stairsense".into(), metadata: md }).unwrap();
        w.finish().unwrap();
    }
    match DumpReader::open(&path) {
        Err(DumpError::UnsupportedVersion { found, supported_major: 1, .. }) => assert_eq!(found, "2.0"),
        other => panic!("expected UnsupportedVersion, got {:?}", other.err()),
    }
    let junk = tmp("junk.mcap");
    std::fs::write(&junk, b"this is not an mcap file at all").unwrap();
    let e = DumpReader::open(&junk).err().unwrap();
    assert!(e.to_string().contains("junk.mcap"), "{e}");
    let missing = DumpReader::open(Path::new("/nonexistent/x.mcap")).err().unwrap();
    assert!(matches!(missing, DumpError::Io { .. }));
}

#[test]
fn truncation_names_file_record_and_offset() {
    let path = tmp("trunc-src.mcap");
    write_sample(&path);
    let bytes = std::fs::read(&path).unwrap();
    let cut = bytes.len() / 2;
    let e = DumpReader::from_bytes(Path::new("half.mcap"), bytes[..cut].to_vec()).err().unwrap();
    let msg = e.to_string();
    assert!(matches!(e, DumpError::Truncated { .. } | DumpError::Corrupt { .. }), "{msg}");
    assert!(msg.contains("half.mcap") && msg.contains("byte"), "{msg}");
}

fn sample_bytes() -> &'static [u8] {
    static BYTES: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    BYTES.get_or_init(|| {
        let path = tmp("prop-src.mcap");
        write_sample(&path);
        std::fs::read(&path).unwrap()
    })
}

fn drain(r: &DumpReader) -> Result<usize, DumpError> {
    let mut n = 0;
    let mut cur = r.cursor();
    while let Some(rec) = cur.next() {
        rec?;
        n += 1;
    }
    Ok(n)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    /// Every truncation is an error, never a panic.
    #[test]
    fn any_truncation_is_an_error(cut_frac in 0.0f64..1.0) {
        let bytes = sample_bytes();
        let cut = ((bytes.len() as f64) * cut_frac) as usize;
        prop_assume!(cut < bytes.len());
        let r = DumpReader::from_bytes(Path::new("t.mcap"), bytes[..cut].to_vec());
        prop_assert!(r.is_err());
    }

    /// Byte flips anywhere give an error or a readable dump, never a panic.
    #[test]
    fn byte_flips_never_panic(flips in proptest::collection::vec((0.0f64..1.0, 1u8..=255), 1..8)) {
        let mut bytes = sample_bytes().to_vec();
        let n = bytes.len();
        for (pos, x) in flips {
            let i = ((n as f64) * pos) as usize % n;
            bytes[i] ^= x;
        }
        if let Ok(r) = DumpReader::from_bytes(Path::new("f.mcap"), bytes) {
            let _ = drain(&r);
        }
    }
}

/// Found by the fuzzer: an uncompressed chunk whose inner record overruns it
/// made mcap's linear reader underflow. It must be a typed error.
#[test]
fn overrunning_uncompressed_chunk_is_corrupt_not_a_panic() {
    for name in ["chunk-overrun.mcap", "chunk-overrun-truncated.mcap"] {
        let bytes = std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(name)).unwrap();
        let e = DumpReader::from_bytes(Path::new("overrun.mcap"), bytes).err().unwrap();
        assert!(matches!(e, DumpError::Corrupt { .. }), "{e}");
        assert!(e.to_string().contains("overruns the chunk"), "{e}");
    }
}

/// Found by the fuzzer: a malformed attachment made mcap's record parser panic.
#[test]
fn malformed_attachment_is_not_a_panic() {
    let bytes = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/attachment-short.mcap")).unwrap();
    if let Ok(r) = DumpReader::from_bytes(Path::new("att.mcap"), bytes) {
        let _ = drain(&r);
    }
}
