//! A real GigE Vision stream on loopback: `arv-fake-gv-camera-0.8` serving
//! full 2448×2048 frames over UDP. On loopback many packets are lost at this
//! size (FIELD-NOTES §2), so frames arrive incomplete: the driver must count
//! and skip them, never crash, and keep streaming.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use stairsense_drivers::mer502::{Mer502Options, Mer502Source};
use stairsense_drivers::{FrameSource, PixelFormat, SourceState, StreamId};

struct Server(Child);

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn start_server(serial: &str, lost_per_thousand: f64) -> Server {
    let xml = stairsense_hw_mocks::aravis_fake::genicam_path();
    let child = Command::new("arv-fake-gv-camera-0.8")
        .args(["-i", "127.0.0.1", "-s", serial, "-g"])
        .arg(&xml)
        .args(["-r", &lost_per_thousand.to_string()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("arv-fake-gv-camera-0.8 not found: install aravis-tools (scripts/setup.sh does)");
    Server(child)
}

#[test]
fn lossy_gige_loopback_counts_incomplete_frames_and_keeps_streaming() {
    let _server = start_server("GVLOOP", 0.2);
    std::thread::sleep(Duration::from_millis(800));
    let mut src = Mer502Source::new(src_opts(), StreamId::PolLeft).unwrap();
    let t_open = Instant::now();
    loop {
        match src.start() {
            Ok(()) => break,
            Err(e) if t_open.elapsed() < Duration::from_secs(10) => {
                eprintln!("waiting for the GigE simulator: {e}");
                std::thread::sleep(Duration::from_millis(500));
                src = Mer502Source::new(src_opts(), StreamId::PolLeft).unwrap();
            }
            Err(e) => panic!("GigE simulator not reachable: {e}"),
        }
    }
    let applied = src.applied().unwrap().clone();
    assert!(applied.is_gige);
    assert_eq!((applied.width, applied.height), (2448, 2048));
    let t0 = Instant::now();
    let mut good = 0u64;
    let mut last_good = None;
    while t0.elapsed() < Duration::from_secs(6) {
        match src.next_frame(Duration::from_millis(500)) {
            Ok(f) => {
                f.check().unwrap();
                good += 1;
                last_good = Some(Instant::now());
            }
            Err(e) => assert!(e.is_transient(), "{e}"),
        }
    }
    let stats = src.stats();
    eprintln!("gige loopback: {good} complete, stats {stats:?}, state {:?}", src.state());
    assert!(stats.incomplete > 0, "no incomplete frames counted: {stats:?}");
    assert!(good > 0, "no complete frame at all");
    assert!(last_good.is_some_and(|t| t.elapsed() < Duration::from_secs(3)), "streaming stopped");
    assert_ne!(src.state(), SourceState::Disconnected);
    src.stop().unwrap();
}

/// Full frames at 20 fps from the simulator; its `-r 0.2` loses 0.2 ‰ of the
/// ~3600 packets of each frame on top of what loopback itself drops, so
/// roughly half the frames complete.
fn src_opts() -> Mer502Options {
    Mer502Options {
        device_id: Some("127.0.0.1".into()),
        pixel_format: PixelFormat::Mono8,
        fps: 20.0,
        buffers: 8,
        stall_ms: 3000,
        ..Mer502Options::default()
    }
}
