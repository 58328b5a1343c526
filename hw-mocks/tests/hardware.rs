//! The conformance suite on real cameras. Ignored by default (CI has none);
//! run on a unit with the cameras attached, e.g.
//!   STAIRSENSE_MER502_SERIAL=FCS22080123 cargo test -p stairsense-hw-mocks --features aravis,v4l2 --test hardware -- --ignored
//!   STAIRSENSE_VZENSE_SDK=/opt/vzense/lib/libvzense_api.so cargo test ... -- --ignored dcam550_sdk
//!   STAIRSENSE_V4L2_NODE=/dev/video0 cargo test ... -- --ignored dcam550_v4l2

use std::time::Duration;

use stairsense_hw_mocks::conformance::{self, Expectations};

fn live() -> Expectations {
    Expectations { finite: false, min_frames: 30, max_frames: 30, hold: 3, timeout: Duration::from_secs(3) }
}

fn env(name: &str) -> String {
    std::env::var(name).unwrap_or_else(|_| panic!("set {name} to run this hardware test"))
}

#[test]
#[ignore = "needs a MER-502 attached; set STAIRSENSE_MER502_SERIAL"]
fn mer502_conformance() {
    use stairsense_drivers::mer502::{Mer502Options, Mer502Source};
    let opts = Mer502Options { serial: Some(env("STAIRSENSE_MER502_SERIAL")), ..Mer502Options::default() };
    let report =
        conformance::run(|| Mer502Source::new(opts.clone(), stairsense_drivers::StreamId::PolLeft).unwrap(), &live())
            .unwrap();
    assert_eq!(report.frames, 30);
}

#[test]
#[ignore = "needs a DCAM550 and the Vzense SDK; set STAIRSENSE_VZENSE_SDK"]
fn dcam550_sdk_conformance() {
    use stairsense_drivers::vzense::{VzenseSdkOptions, VzenseSdkSource};
    let opts = VzenseSdkOptions::new(env("STAIRSENSE_VZENSE_SDK"));
    let report = conformance::run(|| VzenseSdkSource::open(opts.clone()).unwrap(), &live()).unwrap();
    assert_eq!(report.frames, 30);
}

#[cfg(feature = "v4l2")]
#[test]
#[ignore = "needs a DCAM550 V4L2 node with a plain depth format; set STAIRSENSE_V4L2_NODE"]
fn dcam550_v4l2_conformance() {
    use stairsense_drivers::v4l2::{V4l2DepthOptions, V4l2DepthSource};
    let opts = V4l2DepthOptions::new(env("STAIRSENSE_V4L2_NODE"));
    let report = conformance::run(|| V4l2DepthSource::open(opts.clone()).unwrap(), &live()).unwrap();
    assert_eq!(report.frames, 30);
}
