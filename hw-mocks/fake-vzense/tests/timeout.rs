//! A stalled camera times out (counted) and streaming resumes by itself.

mod common;

use std::time::{Duration, Instant};

use common::{is_timeout, Fake};
use stairsense_drivers::{FrameSource, SourceState};

#[test]
fn stall_longer_than_read_timeout_times_out_then_frames_resume() {
    let fake = Fake::acquire();
    let mut src = fake.open_started();
    let before = src.next_frame(Duration::from_secs(2)).unwrap();
    // Drain the IR half of the pair, so the next call has to read the camera.
    let _ir = src.next_frame(Duration::from_secs(2)).unwrap();

    fake.stall(600);
    let t0 = Instant::now();
    let e = src.next_frame(Duration::from_millis(150)).unwrap_err();
    assert!(is_timeout(&e), "expected a timeout, got {e}");
    assert!(e.is_transient());
    assert!(t0.elapsed() < Duration::from_millis(450), "timed out after {:?}", t0.elapsed());
    assert_eq!(src.stats().timeouts, 1);
    assert_eq!(src.state(), SourceState::Stalled);

    let after = common::next_frame_within(&mut src, Duration::from_secs(3));
    assert!(after.meta.seq > before.meta.seq);
    assert_eq!(src.state(), SourceState::Streaming);
    assert!(src.stats().timeouts >= 1);
}
