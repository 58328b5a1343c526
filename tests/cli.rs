//! The binary as users and systemd meet it.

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
    let d = std::env::temp_dir().join(format!("stairsense-cli-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

#[test]
fn a_config_error_exits_2_naming_the_key() {
    let cfg = tmp("bad.toml");
    std::fs::write(&cfg, "[pipeline]\npolar_threads = 0\n").unwrap();
    let out = bin().args(["run", "--config"]).arg(&cfg).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("pipeline.polar_threads") && err.contains("allowed: 1..=64"), "{err}");
}

#[test]
fn a_config_without_any_source_exits_2() {
    let cfg = tmp("empty.toml");
    std::fs::write(&cfg, "[pipeline]\npolar_threads = 1\n").unwrap();
    let out = bin().args(["run", "--config"]).arg(&cfg).output().unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("key `sensors`") && err.contains("no frame source"), "{err}");
}

#[test]
fn the_main_job_replays_a_committed_dump() {
    let out = bin().args(["replay", "--fast"]).arg(repo("hw-mocks/dumps/upstairs.mcap")).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("3 polarization frames through the pipeline"), "{text}");
    assert!(text.contains("scene (truth): upstairs"), "{text}");
    assert!(text.contains("mean DoP"), "{text}");
}

#[test]
fn the_demo_replay_finds_the_upstairs_and_their_steps() {
    // What scripts/demo.sh runs: the 0.1 s dump five times over.
    let args = ["replay", "--fast", "--no-publish", "--loop", "--max-frames", "35"];
    let out = bin().args(args).arg(repo("hw-mocks/dumps/upstairs.mcap")).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("upstairs") && text.contains("stairs verdict (stable, per frame)"), "{text}");
    assert!(text.contains("against the truth (upstairs)") && text.contains("(100.0 %)"), "{text}");
    assert!(text.contains("step 1: riser") && text.contains("mm ahead"), "{text}");
}

#[test]
fn inspect_draws_the_segmentation_and_the_edges() {
    let dir = tmp("inspect");
    let out = bin()
        .args(["inspect", "--frame", "1", "--out"])
        .arg(&dir)
        .arg(repo("hw-mocks/dumps/upstairs.mcap"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let png = dir.join("frame0001_segmentation.png");
    let meta = std::fs::metadata(&png).unwrap();
    assert!(meta.len() > 10_000, "{} bytes", meta.len());
}

#[test]
fn sigterm_exits_0_within_a_second() {
    let mut child = bin()
        .args(["replay", "--loop"])
        .arg(repo("hw-mocks/dumps/flat.mcap"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    assert!(child.try_wait().unwrap().is_none(), "a looping replay ended by itself");
    let t0 = Instant::now();
    let st = Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap();
    assert!(st.success());
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(t0.elapsed() < Duration::from_secs(3), "no exit 3 s after SIGTERM");
        std::thread::sleep(Duration::from_millis(10));
    };
    let took = t0.elapsed();
    assert_eq!(status.code(), Some(0));
    assert!(took < Duration::from_secs(1), "exit took {took:?}");
}

#[test]
fn replay_report_has_every_frame_with_truth() {
    let report = tmp("report.json");
    let out = bin()
        .args(["replay", "--fast", "--report"])
        .arg(&report)
        .arg(repo("hw-mocks/dumps/downstairs.mcap"))
        .output()
        .unwrap();
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    let frames = v["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 2);
    for (i, f) in frames.iter().enumerate() {
        assert_eq!(f["seq"], i as u64);
        assert_eq!(f["truth"]["label"], "downstairs");
        assert!(f["latency_us"].as_f64().unwrap() > 0.0);
        assert!(f["times"]["publish_end_ns"].as_u64().unwrap() >= f["times"]["acquired_ns"].as_u64().unwrap());
        // Two frames: too few for the stability filter, but the geometry is there.
        assert_eq!(f["stairs"]["verdict"], "unknown");
    }
    let with_steps: Vec<&serde_json::Value> =
        frames.iter().filter(|f| f["stairs"]["steps"].as_array().is_some_and(|s| !s.is_empty())).collect();
    assert!(!with_steps.is_empty(), "{frames:?}");
    for f in with_steps {
        assert_eq!(f["stairs"]["raw_verdict"], "downstairs");
        let s0 = &f["stairs"]["steps"][0];
        assert!(s0["riser_mm"].as_f64().unwrap() > 80.0 && s0["edge_distance_horizontal_mm"].as_f64().unwrap() > 500.0);
    }
    assert_eq!(v["summary"]["frames"], 2);
}

#[test]
fn synth_is_byte_deterministic_from_the_cli() {
    use sha2::Digest;
    let (a, b) = (tmp("a.mcap"), tmp("b.mcap"));
    for p in [&a, &b] {
        let st = bin()
            .args(["synth", "--scene", "curb", "--frames", "2", "--seed", "5", "--pixel-format", "mono12", "-o"])
            .arg(p)
            .status()
            .unwrap();
        assert!(st.success());
    }
    let h = |p: &PathBuf| sha2::Sha256::digest(std::fs::read(p).unwrap());
    assert_eq!(h(&a), h(&b));
}

#[test]
fn bad_inputs_are_clear_errors() {
    let junk = tmp("junk.mcap");
    std::fs::write(&junk, b"\x89MCAP0\r\ngarbage").unwrap();
    for args in [vec!["inspect"], vec!["replay", "--fast"]] {
        let out = bin().args(&args).arg(&junk).output().unwrap();
        assert_eq!(out.status.code(), Some(1));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("junk.mcap") && !err.contains("panicked"), "{err}");
    }
    let out = bin()
        .args(["replay", "--fast", "--faults", "explode@3"])
        .arg(repo("hw-mocks/dumps/flat.mcap"))
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown fault kind"));
    let out = bin().args(["synth", "--scene", "spiral", "-o"]).arg(tmp("x.mcap")).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("spiral"));
}
