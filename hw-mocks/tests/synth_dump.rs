//! Whole dumps: determinism (SHA-256 of the file), stream timing and truth records.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use sha2::{Digest, Sha256};
use stairsense_drivers::dump::{DumpReader, DumpRecord};
use stairsense_drivers::{PixelFormat, StreamId};
use stairsense_hw_mocks::synth::{synthesize, Scene, SynthConfig, SynthError};

fn sha(path: &std::path::Path) -> Vec<u8> {
    Sha256::digest(std::fs::read(path).unwrap()).to_vec()
}

fn tmpdir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("synth-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn same_config_same_bytes_different_seed_different_bytes() {
    let dir = tmpdir("det");
    let cfg = SynthConfig {
        scene: Scene::Upstairs,
        frames: 2,
        seed: 17,
        right: true,
        pixel_format: PixelFormat::Mono12p,
        dense_every: 1,
        ..SynthConfig::default()
    };
    let a = dir.join("a.mcap");
    let b = dir.join("b.mcap");
    let c = dir.join("c.mcap");
    let ra = synthesize(&cfg, &a).unwrap();
    // Another thread count must not change a byte.
    let pool = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap();
    let rb = pool.install(|| synthesize(&cfg, &b)).unwrap();
    synthesize(&SynthConfig { seed: 18, ..cfg.clone() }, &c).unwrap();
    assert_eq!(ra.bytes, rb.bytes);
    assert_eq!(sha(&a), sha(&b), "same config must give the same file");
    assert_ne!(sha(&a), sha(&c), "another seed must give another file");
    assert_eq!((ra.frames, ra.pol_frames), (2, 4));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn dump_streams_timestamps_and_truth() {
    let dir = tmpdir("streams");
    let cfg = SynthConfig { scene: Scene::Upstairs, frames: 6, seed: 2, dense_every: 5, ..SynthConfig::default() };
    let path = dir.join("d.mcap");
    let rep = synthesize(&cfg, &path).unwrap();
    assert_eq!(rep.tof_frames, 3, "15 fps TOF over 6 frames at 30 fps");
    assert_eq!(rep.bytes, std::fs::metadata(&path).unwrap().len());
    let reader = DumpReader::open(&path).unwrap();
    let info = reader.info().clone();
    let scene = info.scene.clone().unwrap();
    assert_eq!(scene.scene, "upstairs");
    assert_eq!(scene.seed, 2);
    assert!(scene.stairs.is_some());
    assert_eq!(info.streams[&StreamId::PolLeft].frames, 6);
    assert_eq!(info.streams[&StreamId::TofDepth].frames, 3);
    assert_eq!(info.streams[&StreamId::TofIr].frames, 3);
    assert!(!info.streams.contains_key(&StreamId::PolRight));
    assert_eq!(info.dense_frames, vec![0, 5]);
    let mut last: std::collections::BTreeMap<StreamId, (u64, u64, u64)> = Default::default();
    let mut cursor = reader.cursor();
    while let Some(rec) = cursor.next() {
        if let DumpRecord::Frame { meta, data } = rec.unwrap() {
            meta.check_payload(data.len()).unwrap();
            if let Some(&(seq, host, dev)) = last.get(&meta.stream) {
                assert_eq!(meta.seq, seq + 1);
                assert!(meta.host_rx_ns > host && meta.device_ts_ns > dev);
                let period = if meta.stream.is_polarization() { 33_333_333.0 } else { 66_666_667.0 };
                let dt = (meta.device_ts_ns - dev) as f64;
                assert!((dt / period - 1.0).abs() < 1e-3, "{} device period {dt}", meta.stream);
            } else {
                assert_eq!(meta.seq, 0);
            }
            last.insert(meta.stream, (meta.seq, meta.host_rx_ns, meta.device_ts_ns));
        }
    }
    let truths = reader.truths().unwrap();
    assert_eq!(truths.len(), 6);
    for (k, t) in truths.iter().enumerate() {
        assert_eq!(t.frame, k as u64);
        let b = t.bbox_px.unwrap();
        assert!(
            b[0] >= -0.5 && b[1] >= -0.5 && b[2] <= 2447.5 && b[3] <= 2047.5 && b[0] < b[2] && b[1] < b[3],
            "{b:?}"
        );
        assert!(!t.edges_px.is_empty());
        assert_eq!(t.dense, k % 5 == 0);
    }
    // The rig moves forward with a head bob.
    let x: Vec<f64> = truths.iter().map(|t| t.world_from_pol.translation_mm[0]).collect();
    assert!(x.windows(2).all(|w| w[1] > w[0]), "{x:?}");
    let dense = reader.dense_truth(5).unwrap().unwrap();
    assert_eq!((dense.width, dense.height), (2448, 2048));
    assert_eq!(dense.normals.len(), 3 * dense.depth_mm.len());
    let hit = dense.depth_mm.iter().filter(|&&d| d > 0.0).count();
    assert!(hit > 2448 * 2048 * 9 / 10);
    for i in (0..dense.depth_mm.len()).step_by(9973) {
        if dense.depth_mm[i] > 0.0 {
            let n = &dense.normals[3 * i..3 * i + 3];
            assert!(((n[0] * n[0] + n[1] * n[1] + n[2] * n[2]) - 1.0).abs() < 1e-4);
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_configs_are_typed_errors() {
    let dir = tmpdir("bad");
    let p = dir.join("x.mcap");
    let e = synthesize(&SynthConfig { pixel_format: PixelFormat::Mono16, ..SynthConfig::default() }, &p).unwrap_err();
    assert!(matches!(e, SynthError::UnsupportedFormat(PixelFormat::Mono16)), "{e}");
    let e = synthesize(&SynthConfig { distance_m: Some(-1.0), ..SynthConfig::default() }, &p).unwrap_err();
    assert!(matches!(e, SynthError::BadParameter { name: "distance_m", .. }), "{e}");
    let e = synthesize(&SynthConfig { frames: 0, ..SynthConfig::default() }, &p).unwrap_err();
    assert!(matches!(e, SynthError::BadParameter { name: "frames", .. }), "{e}");
    let e =
        synthesize(&SynthConfig { frames: 1, ..SynthConfig::default() }, &dir.join("no/such/dir.mcap")).unwrap_err();
    assert!(matches!(e, SynthError::Dump(_)), "{e}");
    assert!("stairs".parse::<Scene>().is_err());
    for s in Scene::ALL {
        assert_eq!(s.name().parse::<Scene>().unwrap(), s);
    }
    std::fs::remove_dir_all(&dir).ok();
}
