//! The generic FrameSource conformance suite over the fake SDK, paced at 30 fps.

mod common;

use std::time::Duration;

use common::Fake;
use stairsense_drivers::vzense::VzenseSdkSource;
use stairsense_drivers::StreamId;
use stairsense_hw_mocks::conformance::{self, Expectations};

#[test]
fn sdk_backend_over_fake_passes_conformance() {
    let fake = Fake::acquire();
    fake.set_fast(false);
    let opts = fake.options();
    let exp = Expectations { finite: false, min_frames: 24, max_frames: 24, timeout: Duration::from_secs(2), hold: 4 };
    let report = conformance::run(|| VzenseSdkSource::open(opts.clone()).unwrap(), &exp).unwrap();
    assert_eq!(report.frames, 24);
    assert_eq!(report.per_stream.get(&StreamId::TofDepth), Some(&12));
    assert_eq!(report.per_stream.get(&StreamId::TofIr), Some(&12));
}
