//! The DCAM550 SDK backend allocates nothing per frame in steady state: a
//! counting global allocator while depth and IR stream from the fake SDK.
//! (The fake is a separate cdylib with its own allocator: what is counted is
//! the driver's own code.)

mod common;

use std::time::Duration;

use common::{next_frame_within, Fake};
use stairsense_drivers::FrameSource;
use stairsense_hw_mocks::alloc_probe::{self, CountingAlloc};

#[global_allocator]
static A: CountingAlloc = CountingAlloc;

#[test]
fn streaming_from_the_fake_sdk_allocates_nothing_per_frame() {
    let fake = Fake::acquire();
    fake.set_fast(false);
    let mut src = fake.open_started();
    for _ in 0..20 {
        drop(next_frame_within(&mut src, Duration::from_secs(3)));
    }
    alloc_probe::arm();
    for _ in 0..40 {
        let f = next_frame_within(&mut src, Duration::from_secs(3));
        std::hint::black_box(f.data()[0]);
    }
    alloc_probe::disarm();
    let stats = src.stats();
    drop(src);
    let first = alloc_probe::first_offender();
    let (n, lazy) = alloc_probe::counts();
    assert_eq!(n, 0, "{n} allocations over 40 frames; the first:\n{first}");
    assert!(lazy <= 4);
    assert_eq!(stats.incomplete, 0);
}
