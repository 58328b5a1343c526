//! The MER-502 driver allocates nothing per frame in steady state: a counting
//! global allocator while frames stream from libaravis's fake camera.
//! (libaravis and GLib allocate through malloc, not Rust's allocator: what is
//! counted is the driver's own code.)

use std::time::Duration;

use stairsense_drivers::{FrameSource, StreamId};
use stairsense_hw_mocks::alloc_probe::{self, CountingAlloc};
use stairsense_hw_mocks::aravis_fake::FakeMer502;

#[global_allocator]
static A: CountingAlloc = CountingAlloc;

#[test]
fn streaming_from_the_fake_camera_allocates_nothing_per_frame() {
    let dump = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("dumps/upstairs.mcap");
    let fake = FakeMer502::from_dump(&dump, StreamId::PolLeft, "ALLOC502").unwrap();
    let mut src = fake.source(fake.options(60.0), StreamId::PolLeft);
    src.start().unwrap();
    let mut next = || loop {
        match src.next_frame(Duration::from_secs(2)) {
            Ok(f) => return f,
            Err(e) if e.is_transient() => continue,
            Err(e) => panic!("{e}"),
        }
    };
    // Warm-up: the driver makes one ArvBuffer per pool buffer as each first comes round.
    for _ in 0..20 {
        drop(next());
    }
    alloc_probe::arm();
    let mut frames = 0;
    for _ in 0..60 {
        let f = next();
        std::hint::black_box(f.data()[0]);
        frames += 1;
    }
    alloc_probe::disarm();
    let stats = src.stats();
    src.stop().unwrap();
    let first = alloc_probe::first_offender();
    let (n, lazy) = alloc_probe::counts();
    assert_eq!(n, 0, "{n} allocations over {frames} frames; the first:\n{first}");
    assert!(lazy <= 4);
    assert_eq!(stats.incomplete, 0);
}
