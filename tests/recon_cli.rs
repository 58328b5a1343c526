//! The reconstruction stage through the binary: a synthetic stereo dump with
//! dense truth replayed losslessly, its `recon` entries in the report, and
//! the degraded paths (no right camera).

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_stairsense"))
}

fn synth(dir: &Path, name: &str, extra: &[&str]) -> PathBuf {
    let out = dir.join(name);
    let st = bin()
        .args(["synth", "--scene", "upstairs", "--frames", "12", "--seed", "31", "--dense-every", "3"])
        .args(extra)
        .arg("-o")
        .arg(&out)
        .status()
        .unwrap();
    assert!(st.success(), "synth {name}");
    out
}

fn replay(dump: &Path, report: &Path) -> (Value, String) {
    let out = bin().args(["replay", "--fast", "--no-publish", "--report"]).arg(report).arg(dump).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&std::fs::read(report).unwrap()).unwrap();
    (v, String::from_utf8_lossy(&out.stdout).into_owned())
}

/// The per-frame recon entries without their timings.
fn recon_entries(v: &Value) -> Vec<Value> {
    v["frames"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|f| f.get("recon").cloned())
        .map(|mut r| {
            let o = r.as_object_mut().unwrap();
            o.remove("stereo_us");
            o.remove("recon_us");
            r
        })
        .collect()
}

#[test]
fn a_stereo_dump_is_reconstructed_every_third_frame_with_its_error_against_truth() {
    let dir = tempfile::tempdir().unwrap();
    let dump = synth(dir.path(), "stereo.mcap", &["--right"]);
    let (v, text) = replay(&dump, &dir.path().join("a.json"));
    let r = &v["recon"];
    // 12 frames, every 3rd: 0, 3, 6, 9 (lossless replay waits for the stage).
    assert_eq!(r["frames"], 4, "{r}");
    assert_eq!(r["ok"], 3, "{r}");
    let entries = recon_entries(&v);
    let seqs: Vec<u64> = entries.iter().map(|e| e["polar_seq"].as_u64().unwrap()).collect();
    assert_eq!(seqs, [0, 3, 6, 9]);
    // Every one has its right frame, though the pairer holds a left frame
    // until its TOF partner is known and the next right frame comes first:
    // those with a TOF frame are ok, frame 0 (before any TOF) is stereo only.
    for e in &entries {
        assert!(e["stereo_coverage"].as_f64().unwrap() > 0.5, "{e}");
        let want = if e["tof_seq"].is_u64() { "ok" } else { "degraded" };
        assert_eq!(e["status"], want, "{e}");
    }
    for e in &entries {
        let status = e["status"].as_str().unwrap();
        let reason = e["reason"].as_str();
        match status {
            "ok" => {
                assert!(reason.is_none(), "{e}");
                assert!(e["stereo_coverage"].as_f64().unwrap() > 0.5, "{e}");
                assert!(e["valid_fraction"].as_f64().unwrap() > 0.95, "{e}");
                // Dense truth every 3rd frame: measured 3.0, 5.9 and 4.0 mm mean on these frames.
                let err = &e["recon_error_mm"];
                assert!(err["pixels"].as_u64().unwrap() > 200_000, "{e}");
                assert!(err["mean"].as_f64().unwrap() < 8.0, "{e}");
            }
            "degraded" | "none" => assert!(reason.is_some(), "{e}"),
            other => panic!("unexpected status {other}: {e}"),
        }
    }
    assert!(r["recon_error_mm"]["rmse"].as_f64().unwrap() > 0.0, "{r}");
    assert!(text.contains("reconstruction: 4 frames") && text.contains("against dense truth"), "{text}");
    // Health: the stage runs, and its latest result (frame 9) is ok.
    assert_eq!(v["summary"]["health"]["recon"], serde_json::json!({"state": 1, "status": 1, "reason": 0}));
    // Every right frame was taken by a left frame (none dropped unpaired).
    assert_eq!(v["summary"]["health"]["pairing"]["unpaired_right"], 0, "{}", v["summary"]["health"]["pairing"]);
    // Every reconstruction with a TOF frame refines that frame's flight (the
    // window covers the first nosing here), and moves it by little from the
    // depth stage's: its first nosing is within 30 mm of the depth stage's,
    // taken at the polarization frame's capture time (interpolated between
    // the TOF frames around it: the wearer walks ~1 m/s, 30 mm per TOF frame
    // of age, and the refined flight is measured at the polarization frame's time).
    let frames = v["frames"].as_array().unwrap();
    // (TOF capture, first nosing ahead, below) of every TOF frame the depth stage measured.
    let mut nosings: Vec<(u64, f64, f64)> = Vec::new();
    for f in frames.iter().filter(|f| f["tof_seq"].is_u64() && f["stairs"]["tof_seq"] == f["tof_seq"]) {
        if let Some(s) = f["stairs"]["steps"].as_array().and_then(|st| st.iter().find(|s| s["edge_seen"] == true)) {
            let t = f["tof_capture_ns"].as_u64().unwrap();
            let h = s["edge_distance_horizontal_mm"].as_f64().unwrap();
            nosings.push((t, h, s["edge_distance_vertical_mm"].as_f64().unwrap()));
        }
    }
    nosings.sort_by_key(|n| n.0);
    let at = |t: u64| -> (f64, f64) {
        let k = nosings.partition_point(|n| n.0 <= t).clamp(1, nosings.len() - 1);
        let (a, b) = (nosings[k - 1], nosings[k]);
        let w = (t as f64 - a.0 as f64) / (b.0 as f64 - a.0 as f64);
        (a.1 + w * (b.1 - a.1), a.2 + w * (b.2 - a.2))
    };
    assert!(nosings.len() >= 4, "{nosings:?}");
    let mut refined = 0;
    for e in entries.iter().filter(|e| e["tof_seq"].is_u64()) {
        assert!(e["refined_steps"].as_u64().unwrap() >= 1, "{e}");
        let edge = e["refined_first_edge_mm"].as_array().unwrap_or_else(|| panic!("{e}"));
        let (h, vv) = at(e["capture_ns"].as_u64().unwrap());
        let dh = edge[0].as_f64().unwrap() - h;
        let dv = edge[1].as_f64().unwrap() - vv;
        assert!(dh.abs() < 30.0 && dv.abs() < 30.0, "moved by {dh:.1}, {dv:.1} mm: {e}");
        refined += 1;
    }
    assert!(refined >= 3 && r["refined"].as_u64() == Some(refined), "{r}");
    assert!(text.contains("step geometry refined on 3 of them"), "{text}");
    // Deterministic: the same dump gives the same reconstructions.
    let (v2, _) = replay(&dump, &dir.path().join("b.json"));
    assert_eq!(recon_entries(&v2), entries);
}

#[test]
fn without_a_right_camera_the_surface_comes_from_tof_alone_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let dump = synth(dir.path(), "mono.mcap", &[]);
    let (v, _) = replay(&dump, &dir.path().join("m.json"));
    let entries = recon_entries(&v);
    assert_eq!(entries.len(), 4);
    let with_tof: Vec<&Value> = entries.iter().filter(|e| !e["tof_seq"].is_null()).collect();
    assert!(!with_tof.is_empty());
    for e in with_tof {
        assert_eq!(e["status"], "degraded", "{e}");
        assert_eq!(e["reason"], "no right camera: TOF only", "{e}");
        assert_eq!(e["stereo_coverage"], 0.0, "{e}");
        assert!(e["valid_fraction"].as_f64().unwrap() > 0.5, "{e}");
    }
    // Health says the same of the latest one: degraded, no right camera.
    assert_eq!(v["summary"]["health"]["recon"], serde_json::json!({"state": 1, "status": 2, "reason": 1}));
}
