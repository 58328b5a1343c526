//! The depth stage allocates nothing per frame once its buffers have grown:
//! `DepthAnalyzer::analyse_into` over the TOF frames of the committed dumps
//! (upstairs, downstairs, flat: models found and not), many passes. One test
//! in this binary, so nothing else allocates concurrently.

use std::path::PathBuf;

use stairsense::depth::{DepthAnalyzer, DepthOptions, DepthResult};
use stairsense_drivers::dump::{DumpReader, DumpRecord};
use stairsense_drivers::StreamId;
use stairsense_hw_mocks::alloc_probe::{self, CountingAlloc};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

#[test]
fn analyse_into_allocates_nothing_in_steady_state() {
    let mut frames = Vec::new();
    let mut rig = None;
    for name in ["upstairs", "downstairs", "flat"] {
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("hw-mocks/dumps/{name}.mcap"));
        let reader = DumpReader::open(&path).unwrap();
        rig = reader.info().rig.clone();
        let mut cur = reader.cursor();
        while let Some(rec) = cur.next() {
            if let DumpRecord::Frame { meta, data } = rec.unwrap() {
                if meta.stream == StreamId::TofDepth {
                    frames.push(data.chunks_exact(2).map(|b| u16::from_le_bytes([b[0], b[1]])).collect::<Vec<u16>>());
                }
            }
        }
    }
    let rig = rig.unwrap();
    let mut a = DepthAnalyzer::new(&rig.tof, &rig.pol_from_tof, DepthOptions::default());
    let mut r = DepthResult::empty();
    // Warm-up: every buffer reaches the size these frames need.
    for _ in 0..2 {
        for f in &frames {
            a.analyse_into(f, &mut r).unwrap();
        }
    }
    let (a0, _) = alloc_probe::counts();
    alloc_probe::arm();
    let mut models = 0;
    for _ in 0..3 {
        for f in &frames {
            a.analyse_into(f, &mut r).unwrap();
            models += r.model.is_some() as usize;
        }
    }
    alloc_probe::disarm();
    let (a1, _) = alloc_probe::counts();
    assert!(models > 0, "no frame gave a stair model");
    assert_eq!(a1 - a0, 0, "{} allocations; the first:\n{}", a1 - a0, alloc_probe::first_offender());
}
