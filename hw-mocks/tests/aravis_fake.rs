//! The MER-502 driver against libaravis's in-process fake device serving dump
//! frames: byte-identical payloads per pixel format, metadata, reconnect,
//! and the conformance suite.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use stairsense_drivers::mer502::{Mer502Options, TriggerMode};
use stairsense_drivers::{FrameSource, MosaicLayout, PixelFormat, SourceError, SourceState, StreamId};
use stairsense_hw_mocks::aravis_fake::FakeMer502;
use stairsense_hw_mocks::conformance::{self, Expectations};
use stairsense_hw_mocks::synth::{synthesize, SynthConfig};

fn committed_dump() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("dumps/upstairs.mcap")
}

fn synth_dump(dir: &Path, format: PixelFormat) -> PathBuf {
    let out = dir.join(format!("pol-{}.mcap", format.name()));
    let cfg = SynthConfig { frames: 3, pixel_format: format, dense_every: 0, seed: 11, ..SynthConfig::default() };
    synthesize(&cfg, &out).unwrap();
    out
}

/// Streams `n` frames and checks each against the dump frame the fake filled
/// it from (fill k serves frame (k − 1) mod count, and seq = fill number).
fn check_byte_identical(dump: &Path, n: usize) {
    let fake = FakeMer502::from_dump(dump, StreamId::PolLeft, "TEST502").unwrap();
    let opts = fake.options(30.0);
    let mut src = fake.source(opts.clone(), StreamId::PolLeft);
    src.start().unwrap();
    let applied = src.applied().unwrap().clone();
    assert_eq!(applied.serial, "TEST502");
    assert_eq!(applied.exposure_feature, "ExposureTimeAbs", "the fake has only the pre-SFNC names");
    let mut got = 0;
    let mut first_seq = None;
    while got < n {
        let f = src.next_frame(Duration::from_secs(3)).unwrap();
        f.check().unwrap();
        let k = (f.meta.seq as usize).checked_sub(1).unwrap() % fake.frames().len();
        assert!(f.data() == fake.frames()[k].as_slice(), "seq {} payload differs from dump frame {k}", f.meta.seq);
        assert_eq!(f.meta.stream, StreamId::PolLeft);
        assert_eq!(f.meta.pixel_format, opts.pixel_format);
        assert_eq!((f.meta.width, f.meta.height), (opts.roi.unwrap().width, opts.roi.unwrap().height));
        assert_eq!(f.meta.layout, Some(MosaicLayout::IMX250MZR));
        assert!(f.meta.device_ts_ns > 0 && f.meta.host_rx_ns > 0);
        first_seq.get_or_insert(f.meta.seq);
        got += 1;
    }
    let (filled, mismatched) = fake.filled();
    assert_eq!(mismatched, 0);
    assert!(filled as usize >= n);
    src.stop().unwrap();
    assert_eq!(src.state(), SourceState::Ended);
}

#[test]
fn mono8_dump_frames_are_byte_identical() {
    check_byte_identical(&committed_dump(), 6);
}

#[test]
fn mono12_and_mono12p_frames_are_byte_identical() {
    let dir = tempdir();
    for f in [PixelFormat::Mono12, PixelFormat::Mono12p] {
        check_byte_identical(&synth_dump(&dir.0, f), 4);
    }
}

/// A scratch directory, removed when the test ends (failed or not).
struct TempDir(PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn tempdir() -> TempDir {
    let d = std::env::temp_dir().join(format!("stairsense-aravis-{}-{}", std::process::id(), line!()));
    std::fs::create_dir_all(&d).unwrap();
    TempDir(d)
}

fn next_ok(src: &mut impl FrameSource, within: Duration) -> stairsense_drivers::Frame {
    let end = Instant::now() + within;
    loop {
        match src.next_frame(Duration::from_millis(500)) {
            Ok(f) => return f,
            Err(e) if e.is_transient() && Instant::now() < end => continue,
            Err(e) => panic!("no frame: {e}"),
        }
    }
}

#[test]
fn unplug_is_reported_and_replug_streams_again_without_restart() {
    let fake = FakeMer502::from_dump(&committed_dump(), StreamId::PolLeft, "PLUG502").unwrap();
    let mut src = fake.source(fake.options(30.0), StreamId::PolLeft);
    src.start().unwrap();
    let before = next_ok(&mut src, Duration::from_secs(3));
    fake.unplug();
    // The driver reports the loss as a transient Disconnected error and state.
    let t0 = Instant::now();
    let mut saw_disconnect = false;
    while t0.elapsed() < Duration::from_secs(3) {
        match src.next_frame(Duration::from_millis(200)) {
            Err(SourceError::Disconnected { .. }) => {
                saw_disconnect = true;
                break;
            }
            _ => continue,
        }
    }
    assert!(saw_disconnect, "no Disconnected after unplug");
    // While unplugged, opens fail with backoff: Reconnecting.
    std::thread::sleep(Duration::from_millis(300));
    assert!(matches!(src.state(), SourceState::Reconnecting | SourceState::Disconnected), "{:?}", src.state());
    assert_eq!(fake.opens(), 1);
    fake.replug();
    let after = next_ok(&mut src, Duration::from_secs(5));
    assert_eq!(src.state(), SourceState::Streaming);
    assert_eq!(src.stats().reconnects, 1);
    assert_eq!(fake.opens(), 2);
    assert!(after.meta.host_rx_ns > before.meta.host_rx_ns);
    after.check().unwrap();
    src.stop().unwrap();
}

#[test]
fn conformance_suite_passes_on_the_fake() {
    let fake = FakeMer502::from_dump(&committed_dump(), StreamId::PolLeft, "CONF502").unwrap();
    let exp = Expectations { finite: false, min_frames: 12, max_frames: 12, hold: 3, ..Expectations::default() };
    let report = conformance::run(|| fake.source(fake.options(30.0), StreamId::PolLeft), &exp).unwrap();
    assert_eq!(report.per_stream.get(&StreamId::PolLeft), Some(&12));
}

#[test]
fn reverse_x_and_odd_free_roi_go_into_the_layout() {
    let fake = FakeMer502::from_dump(&committed_dump(), StreamId::PolLeft, "REV502").unwrap();
    let opts = Mer502Options { reverse_x: Some(true), ..fake.options(30.0) };
    let mut src = fake.source(opts, StreamId::PolLeft);
    src.start().unwrap();
    let applied = src.applied().unwrap().clone();
    assert!(applied.reverse_x && !applied.reverse_y);
    let f = next_ok(&mut src, Duration::from_secs(3));
    assert_eq!(f.meta.layout, Some(MosaicLayout::IMX250MZR.adjusted(true, false, 0, 0)));
    assert_ne!(f.meta.layout, Some(MosaicLayout::IMX250MZR));
    src.stop().unwrap();
}

#[test]
fn software_trigger_mode_is_set_and_fired_at_the_configured_rate() {
    let fake = FakeMer502::from_dump(&committed_dump(), StreamId::PolLeft, "TRIG502").unwrap();
    let opts = Mer502Options { trigger: TriggerMode::Software, ..fake.options(10.0) };
    let mut src = fake.source(opts, StreamId::PolLeft);
    src.start().unwrap();
    assert_eq!(fake.register(0x300), Some(1), "TriggerMode = On");
    assert_eq!(fake.register(0x304), Some(1), "TriggerSource = Software");
    next_ok(&mut src, Duration::from_secs(3));
    let (t0, n0) = (Instant::now(), fake.triggers());
    std::thread::sleep(Duration::from_millis(1500));
    let rate_hz = (fake.triggers() - n0) as f64 / t0.elapsed().as_secs_f64();
    assert!((7.0..=13.0).contains(&rate_hz), "TriggerSoftware at {rate_hz:.1} Hz, configured 10 Hz");
    src.stop().unwrap();
}

#[test]
fn device_errors_are_typed() {
    let fake = FakeMer502::from_dump(&committed_dump(), StreamId::PolLeft, "ERR502").unwrap();
    // A format the device does not enumerate.
    let opts = Mer502Options { pixel_format: PixelFormat::Mono10, ..fake.options(30.0) };
    let mut src = fake.source(opts, StreamId::PolLeft);
    let e = src.start().unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, SourceError::Device { .. }), "{e:?}");
    assert!(msg.contains("Mono10") && msg.contains("Mono12p"), "names wanted and offered: {msg}");
    // An ROI outside the 2448x2048 sensor.
    let mut opts = fake.options(30.0);
    opts.roi = Some(stairsense_drivers::mer502::Roi { offset_x: 2000, offset_y: 0, width: 1000, height: 100 });
    let e = fake.source(opts, StreamId::PolLeft).start().unwrap_err().to_string();
    assert!(e.contains("2448x2048"), "{e}");
    // No such camera through the default opener.
    let opts = Mer502Options { serial: Some("NO-SUCH-CAMERA".into()), ..Mer502Options::default() };
    let e = stairsense_drivers::mer502::Mer502Source::new(opts, StreamId::PolLeft).unwrap().start().unwrap_err();
    assert!(e.to_string().contains("NO-SUCH-CAMERA"), "{e}");
}

#[test]
fn frames_held_by_consumers_are_never_overwritten() {
    let fake = FakeMer502::from_dump(&committed_dump(), StreamId::PolLeft, "HOLD502").unwrap();
    let opts = Mer502Options { buffers: 3, ..fake.options(60.0) };
    let mut src = fake.source(opts, StreamId::PolLeft);
    src.start().unwrap();
    let held = next_ok(&mut src, Duration::from_secs(3));
    let k = (held.meta.seq as usize - 1) % fake.frames().len();
    // Keep reading while holding one frame: the driver runs on 2 buffers and
    // must never queue the held one.
    for _ in 0..10 {
        let f = next_ok(&mut src, Duration::from_secs(3));
        assert!(held.data() == fake.frames()[k].as_slice(), "held frame changed");
        drop(f);
    }
    src.stop().unwrap();
    assert!(held.data() == fake.frames()[k].as_slice());
}

#[test]
fn a_slow_consumer_gets_recent_frames_and_drops_are_counted() {
    let fake = FakeMer502::from_dump(&committed_dump(), StreamId::PolLeft, "SLOW502").unwrap();
    let mut src = fake.source(fake.options(30.0), StreamId::PolLeft);
    src.start().unwrap();
    let first = next_ok(&mut src, Duration::from_secs(3));
    drop(first);
    std::thread::sleep(Duration::from_millis(600));
    let f = next_ok(&mut src, Duration::from_secs(3));
    let age_ms = (stairsense_drivers::clock::monotonic_ns() - f.meta.host_rx_ns) as f64 / 1e6;
    // The queue keeps the newest two frames: at 30 fps the older is ≤ ~70 ms old.
    assert!(age_ms < 150.0, "a frame {age_ms:.0} ms old after a 600 ms pause: stale frames queued");
    let dropped = src.stats().dropped;
    assert!(dropped >= 10, "~18 frames arrived during the pause, {dropped} counted as dropped");
    src.stop().unwrap();
}

#[test]
fn the_default_opener_finds_a_camera_by_serial_in_the_device_list() {
    // libaravis's "Fake" interface lists one camera, serial "1", with our XML.
    stairsense_drivers::mer502::enable_fake_interface(Some(&stairsense_hw_mocks::aravis_fake::genicam_path()));
    let listed = stairsense_drivers::mer502::list_cameras();
    let fake = listed.iter().find(|c| c.protocol == "Fake").expect("the fake interface's camera is listed");
    assert_eq!(fake.serial, "1");
    assert_eq!(fake.pixel_format, "Mono8");
    let opts = Mer502Options { serial: Some("1".into()), ..Mer502Options::default() };
    let mut src = stairsense_drivers::mer502::Mer502Source::new(opts, StreamId::PolLeft).unwrap();
    src.start().unwrap();
    let applied = src.applied().unwrap().clone();
    assert_eq!((applied.serial.as_str(), applied.width, applied.height), ("1", 2448, 2048), "full sensor by default");
    let f = next_ok(&mut src, Duration::from_secs(3));
    f.check().unwrap();
    src.stop().unwrap();
}
