//! The binary on the (fake) cameras: `devices`, `record`, and `run` driving
//! the MER-502 driver on libaravis's fake camera and the DCAM550 SDK backend
//! on the fake libvzense_api.

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_stairsense"))
}

fn repo(p: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(p)
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("stairsense-cam-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

/// The fake SDK, built next to the binary (it is a dev-dependency).
fn fake_sdk() -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_BIN_EXE_stairsense")).parent().unwrap().to_path_buf();
    for d in [dir.clone(), dir.join("deps")] {
        let p = d.join("libvzense_api.so");
        if p.is_file() {
            return p;
        }
    }
    panic!("libvzense_api.so (the fake SDK) not built in {}", dir.display());
}

fn fake_config(name: &str, prefix: &str) -> PathBuf {
    let cfg = tmp(name);
    std::fs::write(
        &cfg,
        format!(
            "[sensors.polarization]\ndevice_id = \"Fake_1\"\nfake_genicam = {:?}\nfps = 15\n\n\
             [sensors.tof]\nbackend = \"sdk\"\n[sensors.tof.sdk]\nsdk_path = {:?}\ndata_mode = \"depth_and_ir_15\"\n\n\
             [publish]\nprefix = {prefix:?}\n",
            repo("hw-mocks/data/fake-mer502.xml"),
            fake_sdk()
        ),
    )
    .unwrap();
    cfg
}

#[test]
fn devices_without_cameras_says_so_and_exits_0() {
    let out = bin().arg("devices").env_remove("STAIRSENSE_VZENSE_SDK").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("No camera found"), "{text}");
    assert!(text.contains("none found") && text.contains("not checked"), "{text}");
}

#[test]
fn devices_lists_fake_cameras_with_model_serial_format() {
    let out = bin()
        .args(["devices", "--json", "--aravis-fake"])
        .arg(repo("hw-mocks/data/fake-mer502.xml"))
        .arg("--vzense-sdk")
        .arg(fake_sdk())
        .env("STAIRSENSE_FAKE_VZENSE_DUMP", repo("hw-mocks/dumps/upstairs.mcap"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let cam = &v["genicam"][0];
    assert_eq!(cam["protocol"], "Fake");
    assert_eq!(cam["pixel_format"], "Mono8");
    assert!(!cam["firmware"].as_str().unwrap().is_empty());
    let vz = &v["vzense_sdk"];
    assert_eq!(vz["status"], "listed");
    assert_eq!(vz["devices"][0]["serial"], "FAKE550U0001");
    assert!(vz["devices"][0]["firmware"].as_str().unwrap().contains("fake"));
}

#[test]
fn record_from_fake_cameras_makes_a_dump_inspect_reads() {
    let cfg = fake_config("rec.toml", "stairsense-rec/");
    let out_dump = tmp("rec.mcap");
    let out = bin()
        .args(["record", "--seconds", "2", "--config"])
        .arg(&cfg)
        .arg("-o")
        .arg(&out_dump)
        .env("STAIRSENSE_FAKE_VZENSE_DUMP", repo("hw-mocks/dumps/upstairs.mcap"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("0 not recorded"), "{text}");
    let out = bin().args(["inspect", "--json"]).arg(&out_dump).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let text = v.to_string();
    for stream in ["pol_left", "tof_depth", "tof_ir"] {
        assert!(text.contains(stream), "{stream} missing from {text}");
    }
}

#[test]
fn run_on_fake_cameras_publishes_polar_and_exits_0_on_sigterm() {
    let prefix = format!("stairsense-camrun-{}/", std::process::id());
    let cfg = fake_config("run.toml", &prefix);
    let mut daemon = bin()
        .args(["run", "--config"])
        .arg(&cfg)
        .env("STAIRSENSE_FAKE_VZENSE_DUMP", repo("hw-mocks/dumps/upstairs.mcap"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let out = bin()
        .args(["listen", "--service", "polar", "--json", "--count", "3", "--timeout-s", "20", "--prefix", &prefix])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(text.lines().count(), 3, "three polar frames from the fake cameras: {text}");
    let first: serde_json::Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
    assert_eq!(first["width"], 1224, "{first}");
    let t0 = Instant::now();
    assert!(Command::new("kill").args(["-TERM", &daemon.id().to_string()]).status().unwrap().success());
    let status = loop {
        if let Some(s) = daemon.try_wait().unwrap() {
            break s;
        }
        assert!(t0.elapsed() < Duration::from_secs(3), "no exit after SIGTERM");
        std::thread::sleep(Duration::from_millis(10));
    };
    assert_eq!(status.code(), Some(0));
    assert!(t0.elapsed() < Duration::from_secs(1), "exit took {:?}", t0.elapsed());
}
