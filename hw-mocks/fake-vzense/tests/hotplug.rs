//! Unplug and replug: the same source reports the outage and then streams again.

mod common;

use std::time::{Duration, Instant};

use common::Fake;
use stairsense_drivers::{FrameSource, SourceError, SourceState};

#[test]
fn unplug_disconnects_and_replug_resumes_without_a_new_source() {
    let fake = Fake::acquire();
    let mut src = fake.open_started();
    let last = src.next_frame(Duration::from_secs(2)).unwrap();

    fake.unplug();
    let e = src.next_frame(Duration::from_millis(100)).unwrap_err();
    assert!(matches!(e, SourceError::Disconnected { .. }), "got {e}");
    assert!(e.is_transient());
    assert_eq!(src.state(), SourceState::Disconnected);

    // While unplugged, every call reports the outage and retries with backoff.
    for _ in 0..3 {
        let e = src.next_frame(Duration::from_millis(100)).unwrap_err();
        assert!(matches!(e, SourceError::Disconnected { .. }), "got {e}");
        assert_eq!(src.state(), SourceState::Reconnecting);
    }
    assert_eq!(src.stats().reconnects, 0);

    fake.replug();
    let t0 = Instant::now();
    let f = common::next_frame_within(&mut src, Duration::from_secs(3));
    assert!(t0.elapsed() < Duration::from_secs(1), "reconnect took {:?}", t0.elapsed());
    assert!(f.meta.seq > last.meta.seq, "seq keeps rising across the reconnect");
    f.check().unwrap();
    assert_eq!(src.state(), SourceState::Streaming);
    assert_eq!(src.stats().reconnects, 1);
    // And it keeps streaming.
    for _ in 0..4 {
        src.next_frame(Duration::from_secs(2)).unwrap();
    }
}
