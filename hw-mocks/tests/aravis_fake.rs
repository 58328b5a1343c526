//! The MER-502 driver against libaravis's in-process fake device serving dump
//! frames: byte-identical payloads per pixel format, metadata, reconnect,
//! and the conformance suite.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use stairsense_drivers::dump::{DumpReader, DumpRecord};
use stairsense_drivers::mer502::Mer502Options;
use stairsense_drivers::{FrameSource, MosaicLayout, PixelFormat, SourceError, SourceState, StreamId};
use stairsense_hw_mocks::aravis_fake::FakeMer502;
use stairsense_hw_mocks::conformance::{self, Expectations};
use stairsense_hw_mocks::synth::{synthesize, SynthConfig};

fn committed_dump() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("dumps/upstairs.mcap")
}

fn synth_dump(dir: &Path, format: PixelFormat) -> PathBuf {
    let out = dir.join(format!("pol-{}.mcap", format.name()));
    let cfg = SynthConfig { frames: 3, pixel_format: format, dense_every: 0, seed: 11, ..SynthConfig::default() };
    synthesize(&cfg, &out).unwrap();
    out
}

/// Streams `n` frames and checks each against the dump frame the fake filled
/// it from (fill k serves frame (k − 1) mod count, and seq = fill number).
fn check_byte_identical(dump: &Path, n: usize) {
    let fake = FakeMer502::from_dump(dump, StreamId::PolLeft, "TEST502").unwrap();
    let opts = fake.options(30.0);
    let mut src = fake.source(opts.clone(), StreamId::PolLeft);
    src.start().unwrap();
    let applied = src.applied().unwrap().clone();
    assert_eq!(applied.serial, "TEST502");
    assert_eq!(applied.exposure_feature, "ExposureTimeAbs", "the fake has only the pre-SFNC names");
    let mut got = 0;
    let mut first_seq = None;
    while got < n {
        let f = src.next_frame(Duration::from_secs(3)).unwrap();
        f.check().unwrap();
        let k = (f.meta.seq as usize).checked_sub(1).unwrap() % fake.frames().len();
        assert!(f.data() == fake.frames()[k].as_slice(), "seq {} payload differs from dump frame {k}", f.meta.seq);
        assert_eq!(f.meta.stream, StreamId::PolLeft);
        assert_eq!(f.meta.pixel_format, opts.pixel_format);
        assert_eq!((f.meta.width, f.meta.height), (opts.roi.unwrap().width, opts.roi.unwrap().height));
        assert_eq!(f.meta.layout, Some(MosaicLayout::IMX250MZR));
        assert!(f.meta.device_ts_ns > 0 && f.meta.host_rx_ns > 0);
        first_seq.get_or_insert(f.meta.seq);
        got += 1;
    }
    let (filled, mismatched) = fake.filled();
    assert_eq!(mismatched, 0);
    assert!(filled as usize >= n);
    src.stop().unwrap();
    assert_eq!(src.state(), SourceState::Ended);
}

#[test]
fn mono8_dump_frames_are_byte_identical() {
    check_byte_identical(&committed_dump(), 6);
}

#[test]
fn mono12_and_mono12p_frames_are_byte_identical() {
    let dir = tempdir();
    for f in [PixelFormat::Mono12, PixelFormat::Mono12p] {
        check_byte_identical(&synth_dump(&dir, f), 4);
    }
}

fn tempdir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("stairsense-aravis-{}-{}", std::process::id(), line!()));
    std::fs::create_dir_all(&d).unwrap();
    d
}
