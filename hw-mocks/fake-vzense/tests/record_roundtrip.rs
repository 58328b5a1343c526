//! Recording round trip: record from the fake cameras (the MER-502 on
//! libaravis's fake device, the DCAM550 on the fake SDK), replay the dump,
//! and get byte-identical frames with the same metadata.

mod common;

use std::collections::BTreeMap;
use std::time::Duration;

use common::{next_frame_within, Fake};
use sha2::{Digest, Sha256};
use stairsense_drivers::dump::{Recorder, RecordingSource};
use stairsense_drivers::vzense::VzenseSdkSource;
use stairsense_drivers::{FrameMeta, FrameSource, Rig, SourceError, StreamId};
use stairsense_hw_mocks::aravis_fake::FakeMer502;
use stairsense_hw_mocks::replay::{ReplayOptions, ReplaySource, ReplayTiming};

type Seen = BTreeMap<(StreamId, u64), (FrameMeta, [u8; 32])>;

fn digest(data: &[u8]) -> [u8; 32] {
    Sha256::digest(data).into()
}

#[test]
fn recorded_fake_frames_replay_byte_identical() {
    let vz = Fake::acquire();
    vz.set_fast(false);
    let pol = FakeMer502::from_dump(&common::dump_path(), StreamId::PolLeft, "REC502").unwrap();
    let dir = std::env::temp_dir().join(format!("stairsense-rec-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("recorded.mcap");

    let tof = VzenseSdkSource::open(vz.options()).unwrap();
    let mut rig = Rig::paper_default(false);
    rig.tof = tof.depth_camera().unwrap();
    let recorder = Recorder::create(&out, &rig, 24, 2448 * 2048 * 2).unwrap();
    let mut pol_src = RecordingSource::new(pol.source(pol.options(10.0), StreamId::PolLeft), recorder.clone());
    let mut tof_src = RecordingSource::new(tof, recorder.clone());
    pol_src.start().unwrap();
    tof_src.start().unwrap();

    let mut seen = Seen::new();
    let (mut n_pol, mut n_tof) = (0, 0);
    while n_pol < 8 || n_tof < 12 {
        if n_pol < 8 {
            let f = next_frame_within(&mut pol_src, Duration::from_secs(3));
            seen.insert((f.meta.stream, f.meta.seq), (f.meta, digest(f.data())));
            n_pol += 1;
        }
        if n_tof < 12 {
            let f = next_frame_within(&mut tof_src, Duration::from_secs(3));
            seen.insert((f.meta.stream, f.meta.seq), (f.meta, digest(f.data())));
            n_tof += 1;
        }
    }
    pol_src.stop().unwrap();
    tof_src.stop().unwrap();
    let stats = recorder.finish().unwrap();
    assert_eq!(stats.skipped, 0, "the writer kept up at this rate");
    assert_eq!(stats.written as usize, seen.len());

    let mut replay =
        ReplaySource::open(&out, ReplayOptions { timing: ReplayTiming::Fast, ..Default::default() }).unwrap();
    assert_eq!(replay.reader().info().rig.as_ref().map(|r| r.tof), Some(rig.tof), "rig with SDK intrinsics");
    replay.start().unwrap();
    let mut replayed = Seen::new();
    loop {
        match replay.next_frame(Duration::from_secs(2)) {
            Ok(f) => {
                replayed.insert((f.meta.stream, f.meta.seq), (f.meta, digest(f.data())));
            }
            Err(SourceError::EndOfStream { .. }) => break,
            Err(e) => panic!("{e}"),
        }
    }
    assert_eq!(replayed.len(), seen.len());
    for (key, (meta, hash)) in &seen {
        let (rmeta, rhash) = replayed.get(key).unwrap_or_else(|| panic!("{key:?} missing from the replay"));
        assert_eq!(rhash, hash, "{key:?} payload differs after the round trip");
        assert_eq!(rmeta, meta, "{key:?} metadata differs after the round trip");
    }
    let per_stream = |s| seen.keys().filter(|(id, _)| *id == s).count();
    assert_eq!(per_stream(StreamId::PolLeft), 8);
    assert!(per_stream(StreamId::TofDepth) >= 5 && per_stream(StreamId::TofIr) >= 5);
    let _ = std::fs::remove_dir_all(&dir);
}
