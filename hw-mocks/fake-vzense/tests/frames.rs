//! The SDK backend over the fake delivers the dump's TOF frames unchanged.

mod common;

use std::time::Duration;

use common::{dump_path, Fake};
use stairsense_drivers::dump::{DumpReader, DumpRecord};
use stairsense_drivers::{FrameSource, PixelFormat, StreamId};

#[test]
fn delivers_byte_identical_depth_and_ir_with_metadata_and_intrinsics() {
    let fake = Fake::acquire();
    let reader = DumpReader::open(&dump_path()).unwrap();
    let mut expected = Vec::new();
    let mut cur = reader.cursor();
    while let Some(rec) = cur.next() {
        if let DumpRecord::Frame { meta, data } = rec.unwrap() {
            if matches!(meta.stream, StreamId::TofDepth | StreamId::TofIr) {
                expected.push((meta, data.to_vec()));
            }
        }
    }
    assert!(expected.len() >= 4, "the dump has TOF frames");

    let mut src = fake.open_started();
    let rig = reader.info().rig.clone().expect("dump rig");
    assert_eq!(src.depth_camera(), Some(rig.tof), "intrinsics are the dump rig's TOF camera");
    assert_eq!(src.device_info().serial, "FAKE550U0001");

    for (i, (meta, data)) in expected.iter().enumerate() {
        let f = src.next_frame(Duration::from_secs(2)).unwrap();
        assert_eq!(f.meta.stream, meta.stream, "frame {i}: stream order");
        assert_eq!(f.meta.seq, meta.seq, "frame {i}: seq = frameIndex");
        assert_eq!((f.meta.width, f.meta.height), (meta.width, meta.height), "frame {i}: size");
        assert_eq!(f.meta.pixel_format, meta.pixel_format, "frame {i}: format");
        let want_format = if meta.stream == StreamId::TofDepth { PixelFormat::Coord3dC16 } else { PixelFormat::Mono16 };
        assert_eq!(f.meta.pixel_format, want_format);
        // The fake reports the hardware timestamp in ms, the backend's default tick.
        assert_eq!(f.meta.device_ts_ns, meta.device_ts_ns / 1_000_000 * 1_000_000, "frame {i}: device time");
        assert!(f.data() == data.as_slice(), "frame {i}: payload differs from the dump");
        f.check().unwrap();
    }
    let stats = src.stats();
    assert_eq!(stats.delivered, expected.len() as u64);
    assert_eq!((stats.incomplete, stats.dropped, stats.timeouts), (0, 0, 0));
}

#[test]
fn size_mismatch_is_counted_incomplete_and_skipped() {
    let fake = Fake::acquire();
    let mut src = fake.open_started();
    fake.corrupt_next(1);
    let f = src.next_frame(Duration::from_secs(2)).unwrap();
    // The depth frame of the first group was short: the IR frame of that group comes first.
    assert_eq!(f.meta.stream, StreamId::TofIr);
    f.check().unwrap();
    assert_eq!(src.stats().incomplete, 1);
}

#[test]
fn held_frames_return_to_the_pool() {
    let fake = Fake::acquire();
    let mut src = fake.open_started();
    let total = src.pool().count();
    let held: Vec<_> = (0..3).map(|_| src.next_frame(Duration::from_secs(2)).unwrap()).collect();
    assert!(src.pool().available() <= total - 3);
    drop(held);
    src.stop().unwrap();
    assert_eq!(src.pool().available(), total);
}
