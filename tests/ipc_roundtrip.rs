//! Real iceoryx2 between real processes.
//!
//! The test binary re-executes itself (`current_exe()` with `STAIRSENSE_IPC_CHILD`
//! set, running only `child_entry`) to act as a subscriber (`stairsense::listen::run`)
//! or as a publisher in a separate process; the Python subscriber
//! `examples/python/listen.py` runs from the repository's `.venv`.
//! Every test uses its own service prefix, so parallel tests never share services.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::{BufRead, BufReader, Write};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc::{sync_channel, Receiver};
use std::time::{Duration, Instant};

use serde_json::Value;
use stairsense::ipc::{IpcConfig, IpcPublishers};
use stairsense::listen::{self, ListenOptions, Service};
use stairsense::polar::planes::Products;
use stairsense_msgs::*;

const CHILD_ENV: &str = "STAIRSENSE_IPC_CHILD";
const W: usize = 64;
const H: usize = 48;
const LONG: Duration = Duration::from_secs(30);
/// Largest recon ROI of the test config.
const RECON_MAX_W: usize = 48;
const RECON_MAX_H: usize = 32;

fn unique_prefix(test: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!("sstest/{}/{}/{}/", std::process::id(), test, N.fetch_add(1, Ordering::Relaxed))
}

fn test_config(prefix: &str) -> IpcConfig {
    IpcConfig {
        prefix: prefix.to_owned(),
        node_name: "stairsense-test".to_owned(),
        max_width: W,
        max_height: H,
        // Deep enough that no subscriber loses a sample in these tests.
        polar_buffer: 32,
        subscriber_buffer: 32,
        history: 0,
        recon_max_width: RECON_MAX_W,
        recon_max_height: RECON_MAX_H,
        recon_buffer: 32,
        ..IpcConfig::default()
    }
}

/// Synthetic products whose values depend on `seq` and the pixel index.
fn products(seq: u64) -> Products {
    let mut p = Products::new(W, H);
    for i in 0..W * H {
        p.intensity[i] = (seq as f32) * 10.0 + (i % 251) as f32 * 0.25;
        p.dop[i] = ((i as u64 + seq) % 100) as f32 / 100.0;
        p.aop[i] = ((i as u64 * 7 + seq) % 314) as f32 / 100.0;
    }
    p
}

fn expected_polar(seq: u64) -> (u32, [f64; 3]) {
    let p = products(seq);
    let mut all = Vec::with_capacity(3 * W * H);
    all.extend_from_slice(&p.intensity);
    all.extend_from_slice(&p.dop);
    all.extend_from_slice(&p.aop);
    let mean = |v: &[f32]| v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64;
    (listen::crc32_f32(&all), [mean(&p.intensity), mean(&p.dop), mean(&p.aop)])
}

fn polar_header(seq: u64) -> PolarHeader {
    PolarHeader { seq, capture_ns: monotonic_ns(), layout_deg: [90, 45, 135, 0], stream: 0, ..PolarHeader::ZERO }
}

fn stairs_msg(seq: u64) -> StairsMsg {
    let mut m = StairsMsg { seq, capture_ns: monotonic_ns(), ..StairsMsg::ZERO };
    m.verdict = VERDICT_UPSTAIRS;
    m.verdict_confidence = 0.75;
    m.stable_frames = seq as u32;
    m.step_count = 3;
    m.flags = STAIRS_FLAG_GEOMETRY_VALID | STAIRS_FLAG_FROM_DEPTH;
    for (k, s) in m.steps.iter_mut().take(3).enumerate() {
        s.riser_mm = 170.0 + k as f32;
        s.tread_mm = 280.0 + seq as f32;
        s.edge_distance_horizontal_mm = 1000.0 + 280.0 * k as f32;
        s.edge_left_mm = [-400.0, 300.0, 1000.0 + k as f32];
        s.edge_right_mm = [400.0, 300.0, 1000.0 + k as f32];
    }
    m
}

/// A recon header and depth map for `seq`: the ROI size, status, reason and
/// TOF use vary with `seq`; seq 5 is an empty ROI with no reconstruction.
/// The map has NaN and 0 holes (0 becomes NaN on publishing).
fn recon_input(seq: u64) -> (ReconHeader, Vec<f32>) {
    let (w, h) = if seq == 5 { (0, 0) } else { (16 + (seq % 5) as usize * 8, 8 + (seq % 4) as usize * 8) };
    let (status, reason, flags) = match seq % 3 {
        0 => (RECON_STATUS_OK, RECON_REASON_NONE, 0),
        1 => (RECON_STATUS_DEGRADED, RECON_REASON_NO_TOF, ReconHeader::reason_flag(RECON_REASON_LOW_DOP)),
        _ => (RECON_STATUS_DEGRADED, RECON_REASON_NO_STEREO, 0),
    };
    let (status, reason) = if seq == 5 { (RECON_STATUS_NONE, RECON_REASON_NO_REFERENCE) } else { (status, reason) };
    let mut hdr = ReconHeader {
        status,
        reason,
        reason_flags: flags,
        seq,
        polar_seq: 100 + 3 * seq,
        tof_seq: if seq.is_multiple_of(2) { 7000 + seq } else { RECON_SEQ_NONE },
        capture_ns: 1_000_000 + seq,
        image_width: 1224,
        image_height: 1024,
        roi_col0: 300 + seq as u32,
        roi_row0: 200 + 2 * seq as u32,
        width: w as u32,
        height: h as u32,
        fx: 1401.25,
        fy: 1399.5,
        cx: 611.75 + seq as f64 * 0.125,
        cy: 512.5,
        distortion: [-0.125, 0.0625, 0.001, -0.002, 0.0],
        stereo_coverage: 0.25 + seq as f32 / 64.0,
        // Fields the publisher overwrites: garbage here must not come through.
        valid_count: 999,
        valid_fraction: 2.0,
        depth_min_mm: -1.0,
        depth_max_mm: -1.0,
        depth_mean_mm: -1.0,
        _reserved1: 77,
        ..ReconHeader::ZERO
    };
    if hdr.has_tof() {
        // The depth stage's flight of that TOF frame, refined (`ReconHeader::stairs`).
        let st = &mut hdr.stairs;
        st.seq = hdr.polar_seq;
        st.capture_ns = hdr.capture_ns;
        st.verdict = VERDICT_UPSTAIRS;
        st.step_count = 2;
        st.flags = STAIRS_FLAG_GEOMETRY_VALID | STAIRS_FLAG_FROM_DEPTH | STAIRS_FLAG_REFINED_BY_POLARIZATION;
        for (k, s) in st.steps.iter_mut().take(2).enumerate() {
            s.riser_mm = 170.0 + k as f32;
            s.edge_distance_horizontal_mm = 1500.25 + 300.0 * k as f32 + seq as f32;
            s.edge_distance_vertical_mm = 950.5 - 170.0 * k as f32;
            s.flags =
                STEP_FLAG_EDGE_SEEN | if k == 0 { STEP_FLAG_NOSING_REFINED | STEP_FLAG_HEIGHT_REFINED } else { 0 };
        }
    }
    hdr.stage_start_ns[RECON_STAGE_STEREO] = 10 + seq;
    hdr.stage_end_ns[RECON_STAGE_STEREO] = 20 + seq;
    hdr.stage_start_ns[RECON_STAGE_RECONSTRUCTION] = 30 + seq;
    hdr.stage_end_ns[RECON_STAGE_RECONSTRUCTION] = 40 + seq;
    let depth = (0..w * h)
        .map(|i| match (i % 11, i % 13) {
            (0, _) => f32::NAN,
            (_, 0) => 0.0,
            _ => 800.0 + i as f32 * 0.5 + seq as f32 * 10.0,
        })
        .collect();
    (hdr, depth)
}

/// What a subscriber must receive for `recon_input(seq)`: the payload with
/// holes as NaN, its CRC-32, and its stats (computed here independently).
fn expected_recon(seq: u64) -> (Vec<f32>, u32, u32, f32, f32, f64) {
    let (_, depth) = recon_input(seq);
    let out: Vec<f32> = depth.iter().map(|&z| if z.is_finite() && z > 0.0 { z } else { f32::NAN }).collect();
    let valid: Vec<f32> = out.iter().copied().filter(|z| !z.is_nan()).collect();
    let min = valid.iter().copied().fold(f32::INFINITY, f32::min);
    let max = valid.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mean = valid.iter().map(|&z| z as f64).sum::<f64>() / valid.len() as f64;
    let crc = listen::crc32_f32(&out);
    (out, crc, valid.len() as u32, min, max, mean)
}

/// Checks one JSON line of a recon sample (from `stairsense listen` or listen.py) against `recon_input(seq)`.
fn check_recon_line(who: &str, v: &Value, seq: u64) {
    let (h, _) = recon_input(seq);
    let (out, crc, valid, min, max, mean) = expected_recon(seq);
    let f32_of = |key: &str| v[key].as_f64().unwrap_or_else(|| panic!("{who}: {key} in {v}")) as f32;
    assert_eq!(v["seq"], seq, "{who}: {v}");
    assert_eq!(v["version"], MSG_VERSION, "{who}: {v}");
    assert_eq!(v["polar_seq"], h.polar_seq, "{who}: {v}");
    if h.has_tof() {
        assert_eq!(v["tof_seq"], h.tof_seq, "{who}: {v}");
    } else {
        assert!(v["tof_seq"].is_null(), "{who}: {v}");
    }
    assert_eq!(v["capture_ns"], h.capture_ns, "{who}: {v}");
    let st = &v["stairs"];
    assert_eq!(st["refined"], h.has_tof(), "{who}: {v}");
    assert_eq!(st["step_count"], h.stairs.step_count, "{who}: {v}");
    assert_eq!(st["flags"], h.stairs.flags, "{who}: {v}");
    for (k, s) in h.stairs.steps().iter().enumerate() {
        let got = &st["steps"][k];
        assert_eq!(got["flags"], s.flags, "{who}: step {k} in {v}");
        assert_eq!(
            got["edge_distance_horizontal_mm"].as_f64().unwrap() as f32,
            s.edge_distance_horizontal_mm,
            "{who}: {v}"
        );
        assert_eq!(
            got["edge_distance_vertical_mm"].as_f64().unwrap() as f32,
            s.edge_distance_vertical_mm,
            "{who}: {v}"
        );
        assert_eq!(got["riser_mm"].as_f64().unwrap() as f32, s.riser_mm, "{who}: {v}");
    }
    assert_eq!(v["status"], ReconHeader::status_name(h.status), "{who}: {v}");
    assert_eq!(v["status_code"], h.status, "{who}: {v}");
    assert_eq!(v["reason"], ReconHeader::reason_name(h.reason), "{who}: {v}");
    assert_eq!(v["reason_flags"], h.reason_flags | ReconHeader::reason_flag(h.reason), "{who}: {v}");
    for (key, want) in [
        ("image_width", h.image_width),
        ("image_height", h.image_height),
        ("roi_col0", h.roi_col0),
        ("roi_row0", h.roi_row0),
        ("width", h.width),
        ("height", h.height),
    ] {
        assert_eq!(v[key], want, "{who}: {key} in {v}");
    }
    for (key, want) in [("fx", h.fx), ("fy", h.fy), ("cx", h.cx), ("cy", h.cy)] {
        assert_eq!(v[key].as_f64().unwrap(), want, "{who}: {key} in {v}");
    }
    let dist: Vec<f64> = v["distortion"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    assert_eq!(dist, h.distortion.to_vec(), "{who}: {v}");
    for st in [RECON_STAGE_STEREO, RECON_STAGE_RECONSTRUCTION] {
        assert_eq!(v["stage_start_ns"][st], h.stage_start_ns[st], "{who}: {v}");
        assert_eq!(v["stage_end_ns"][st], h.stage_end_ns[st], "{who}: {v}");
    }
    let publish_ns = v["publish_ns"].as_u64().unwrap();
    let pub_start = v["stage_start_ns"][RECON_STAGE_PUBLISH].as_u64().unwrap();
    assert_eq!(v["stage_end_ns"][RECON_STAGE_PUBLISH], publish_ns, "{who}: {v}");
    assert!(pub_start > 0 && pub_start <= publish_ns, "{who}: {v}");
    assert_eq!(f32_of("stereo_coverage"), h.stereo_coverage, "{who}: {v}");
    // Payload: element count, exact bytes, and the header stats the publisher computed.
    assert_eq!(v["elements"], out.len(), "{who}: {v}");
    assert_eq!(v["crc32"], crc, "{who}: {v}");
    assert_eq!(v["valid_count"], valid, "{who}: {v}");
    assert_eq!(v["payload_valid_count"], valid, "{who}: {v}");
    if valid == 0 {
        assert_eq!(f32_of("valid_fraction"), 0.0, "{who}: {v}");
        for key in ["depth_min_mm", "depth_max_mm", "depth_mean_mm"] {
            assert!(v[key].is_null(), "{who}: {key} in {v}");
        }
    } else {
        assert_eq!(f32_of("valid_fraction"), (valid as f64 / out.len() as f64) as f32, "{who}: {v}");
        assert_eq!(f32_of("depth_min_mm"), min, "{who}: {v}");
        assert_eq!(f32_of("depth_max_mm"), max, "{who}: {v}");
        assert_eq!(f32_of("depth_mean_mm"), mean as f32, "{who}: {v}");
        assert_eq!(f32_of("payload_min_mm"), min, "{who}: {v}");
        assert_eq!(f32_of("payload_max_mm"), max, "{who}: {v}");
        assert!((v["payload_mean_mm"].as_f64().unwrap() - mean).abs() < 1e-3, "{who}: {v}");
    }
    assert_eq!(v["gap"], 0, "{who}: {v}");
    assert!(v["latency_us"].as_f64().unwrap() >= 0.0, "{who}: {v}");
}

// ------------------------------------------------------------ child processes

/// Entry point of the child processes; a no-op in a normal test run.
#[test]
fn child_entry() {
    let Ok(role) = std::env::var(CHILD_ENV) else { return };
    let env = |k: &str| std::env::var(k).unwrap_or_default();
    let code = match role.as_str() {
        "listen" => {
            let opts = ListenOptions {
                prefix: env("SS_PREFIX"),
                service: env("SS_SERVICE").parse().unwrap(),
                count: env("SS_COUNT").parse().ok(),
                json: true,
                timeout: Duration::from_millis(env("SS_TIMEOUT_MS").parse().unwrap()),
                checksum: true,
            };
            let stdout = std::io::stdout();
            let mut out = stdout.lock();
            let summary = listen::run(&opts, &mut out).unwrap();
            writeln!(out, "{}", serde_json::json!({ "summary": summary })).unwrap();
            out.flush().unwrap();
            0
        }
        "publish" => {
            // Publishes polar + stairs every 10 ms until killed.
            let cfg = test_config(&env("SS_PREFIX"));
            let pubs = IpcPublishers::new(&cfg).unwrap();
            println!("{}", serde_json::json!({ "ready": true }));
            let frames: Vec<Products> = (0..4).map(products).collect();
            let mut seq = 0u64;
            loop {
                pubs.publish_polar(&polar_header(seq), &frames[(seq % 4) as usize]).unwrap();
                pubs.publish_stairs(&stairs_msg(seq)).unwrap();
                seq += 1;
                std::thread::sleep(Duration::from_millis(10));
            }
        }
        other => panic!("unknown child role {other}"),
    };
    std::process::exit(code);
}

struct Proc {
    child: Child,
    lines: Receiver<String>,
    seen: Vec<Value>,
}

impl Proc {
    fn spawn(mut cmd: Command) -> Proc {
        let mut child = cmd.stdout(Stdio::piped()).stderr(Stdio::inherit()).spawn().unwrap();
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = sync_channel(100_000);
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Proc { child, lines: rx, seen: Vec::new() }
    }

    fn rust(role: &str, envs: &[(&str, String)]) -> Proc {
        let mut cmd = Command::new(std::env::current_exe().unwrap());
        cmd.args(["child_entry", "--exact", "--nocapture", "--test-threads=1"]).env(CHILD_ENV, role);
        for (k, v) in envs {
            cmd.env(k, v);
        }
        Proc::spawn(cmd)
    }

    fn rust_listener(prefix: &str, service: &str, count: Option<u64>, timeout: Duration) -> Proc {
        Proc::rust(
            "listen",
            &[
                ("SS_PREFIX", prefix.to_owned()),
                ("SS_SERVICE", service.to_owned()),
                ("SS_COUNT", count.map(|c| c.to_string()).unwrap_or_default()),
                ("SS_TIMEOUT_MS", timeout.as_millis().to_string()),
            ],
        )
    }

    /// Waits until the JSON lines seen so far satisfy `pred`.
    fn wait_for(&mut self, what: &str, timeout: Duration, pred: impl Fn(&[Value]) -> bool) {
        let deadline = Instant::now() + timeout;
        while !pred(&self.seen) {
            let left = deadline.saturating_duration_since(Instant::now());
            assert!(!left.is_zero(), "timed out waiting for {what}; got {:#?}", self.seen);
            if let Ok(line) = self.lines.recv_timeout(left.min(Duration::from_millis(100))) {
                if let Some(v) = parse_line(&line) {
                    self.seen.push(v);
                }
            }
        }
    }

    /// Waits for the process to exit and collects the rest of its output.
    fn finish(mut self, timeout: Duration) -> (i32, Vec<Value>) {
        let deadline = Instant::now() + timeout;
        let status = loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                break s;
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                panic!("child did not exit in {timeout:?}; output so far {:#?}", self.seen);
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        // The reader thread ends at EOF.
        while let Ok(line) = self.lines.recv_timeout(Duration::from_secs(5)) {
            if let Some(v) = parse_line(&line) {
                self.seen.push(v);
            }
        }
        (status.code().unwrap_or(-1), std::mem::take(&mut self.seen))
    }

    fn sigkill(&mut self) {
        self.child.kill().unwrap(); // SIGKILL
        self.child.wait().unwrap(); // reaped: its node is now detectably dead
    }

    fn signal(&self, sig: &str) {
        let ok = Command::new("kill").args([sig, &self.child.id().to_string()]).status().unwrap().success();
        assert!(ok);
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        // Never leave a child behind (a failed assertion unwinds through here).
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// A JSON line of a child. libtest prints "test child_entry ... " without a
/// newline before the child's first line, so the object may start mid-line.
fn parse_line(line: &str) -> Option<Value> {
    let start = line.find('{')?;
    serde_json::from_str(&line[start..]).ok()
}

fn samples<'a>(lines: &'a [Value], service: &str) -> Vec<&'a Value> {
    lines.iter().filter(|v| v["service"] == service).collect()
}

fn wait_until(what: &str, timeout: Duration, mut cond: impl FnMut() -> bool) {
    let deadline = Instant::now() + timeout;
    while !cond() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn python() -> Option<std::path::PathBuf> {
    let py = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    let ok = py.exists()
        && Command::new(&py).args(["-c", "import iceoryx2"]).output().map(|o| o.status.success()).unwrap_or(false);
    if ok {
        return Some(py);
    }
    // CI installs it (scripts/requirements.txt): never skip silently there.
    assert!(
        std::env::var("CI").as_deref() != Ok("true"),
        "CI=true but .venv/bin/python with the iceoryx2 module is missing (pip install -r scripts/requirements.txt)"
    );
    println!("SKIPPED the Python subscriber: .venv/bin/python or its iceoryx2 module is missing (pip install iceoryx2==0.10.0)");
    None
}

fn python_listener(py: &std::path::Path, prefix: &str, service: &str, count: u64) -> Proc {
    let mut cmd = Command::new(py);
    cmd.arg(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/python/listen.py"))
        .args(["--prefix", prefix, "--service", service, "--count", &count.to_string()])
        .args(["--json", "--checksum", "--timeout", "20"]);
    Proc::spawn(cmd)
}

// ------------------------------------------------------------ the tests

fn check_polar_line(v: &Value, seq: u64) {
    let (crc, means) = expected_polar(seq);
    assert_eq!(v["seq"], seq, "{v}");
    assert_eq!(v["width"], W as u64, "{v}");
    assert_eq!(v["height"], H as u64, "{v}");
    assert_eq!(v["planes"], 3, "{v}");
    assert_eq!(v["elements"], (3 * W * H) as u64, "{v}");
    assert_eq!(v["crc32"], crc as u64, "payload checksum of seq {seq}: {v}");
    assert_eq!(v["layout_deg"], serde_json::json!([90, 45, 135, 0]), "{v}");
    for (k, key) in ["mean_intensity", "mean_dop", "mean_aop"].into_iter().enumerate() {
        let got = v[key].as_f64().unwrap();
        assert!((got - means[k]).abs() <= 1e-6 * means[k].abs().max(1.0), "{key} {got} vs {} in {v}", means[k]);
    }
    assert_eq!(v["gap"], 0, "{v}");
    assert!(v["latency_us"].as_f64().unwrap() >= 0.0);
}

fn check_stairs_line(v: &Value, seq: u64) {
    let m = stairs_msg(seq);
    assert_eq!(v["seq"], seq, "{v}");
    assert_eq!(v["verdict"], "upstairs", "{v}");
    assert_eq!(v["step_count"], 3, "{v}");
    assert_eq!(v["stable_frames"], seq, "{v}");
    assert_eq!(v["flags"], (STAIRS_FLAG_GEOMETRY_VALID | STAIRS_FLAG_FROM_DEPTH) as u64, "{v}");
    let steps = v["steps"].as_array().unwrap();
    assert_eq!(steps.len(), 3);
    for (k, s) in steps.iter().enumerate() {
        assert_eq!(s["riser_mm"].as_f64().unwrap(), m.steps[k].riser_mm as f64, "{v}");
        assert_eq!(s["tread_mm"].as_f64().unwrap(), m.steps[k].tread_mm as f64, "{v}");
        assert_eq!(s["edge_left_mm"][2].as_f64().unwrap(), m.steps[k].edge_left_mm[2] as f64, "{v}");
    }
}

/// N polar frames and N stairs messages, seq 0..N, to a Rust and a Python
/// subscriber process: each gets every sample, in order, with the published values.
#[test]
fn roundtrip_to_rust_and_python_subscribers() {
    const N: u64 = 20;
    let prefix = unique_prefix("roundtrip");
    let pubs = IpcPublishers::new(&test_config(&prefix)).unwrap();
    let py = python();

    // N polar and N stairs samples, then one health sample.
    let rust = Proc::rust_listener(&prefix, "all", Some(2 * N + 1), LONG);
    let pyproc = py.as_ref().map(|py| python_listener(py, &prefix, "all", 2 * N + 1));
    let subs = 1 + pyproc.is_some() as usize;
    wait_until("subscribers to connect", LONG, || {
        let c = pubs.connections();
        c.polar_subscribers == subs
            && c.stairs_subscribers == subs
            && c.health_subscribers == subs
            && c.listeners == subs
    });

    let frames: Vec<Products> = (0..N).map(products).collect();
    for seq in 0..N {
        let p = pubs.publish_polar(&polar_header(seq), &frames[seq as usize]).unwrap();
        assert_eq!(p.subscribers, subs);
        let s = pubs.publish_stairs(&stairs_msg(seq)).unwrap();
        assert_eq!(s.subscribers, subs);
        std::thread::sleep(Duration::from_millis(5));
    }
    let mut health = HealthMsg { seq: 3, detector: DETECTOR_FAILED, ..HealthMsg::ZERO };
    (health.recon, health.recon_status, health.recon_reason) =
        (RECON_STATE_ON, RECON_STATUS_DEGRADED, RECON_REASON_NO_RIGHT_CAMERA);
    pubs.publish_health(&health).unwrap();

    let mut outputs = vec![("rust", rust.finish(LONG))];
    if let Some(p) = pyproc {
        outputs.push(("python", p.finish(LONG)));
    }
    for (who, (code, lines)) in &outputs {
        assert_eq!(*code, 0, "{who} subscriber exit status; output {lines:#?}");
        let polar = samples(lines, "polar");
        let stairs = samples(lines, "stairs");
        let seqs = |v: &[&Value]| v.iter().map(|x| x["seq"].as_u64().unwrap_or(u64::MAX)).collect::<Vec<_>>();
        assert_eq!(polar.len() as u64, N, "{who}: polar samples {:?}, stairs {:?}", seqs(&polar), seqs(&stairs));
        assert_eq!(stairs.len() as u64, N, "{who}: stairs samples");
        for (seq, v) in polar.iter().enumerate() {
            check_polar_line(v, seq as u64);
        }
        for (seq, v) in stairs.iter().enumerate() {
            check_stairs_line(v, seq as u64);
        }
        let health = samples(lines, "health");
        assert_eq!(health.len(), 1, "{who}: health samples");
        assert_eq!(health[0]["detector"], "failed", "{who}: {}", health[0]);
        let want = serde_json::json!({"state": "on", "status": "degraded", "reason": "no_right_camera"});
        assert_eq!(health[0]["recon"], want, "{who}: {}", health[0]);
        let summary = lines.iter().find(|v| v.get("summary").is_some()).unwrap();
        assert_eq!(summary["summary"]["stop"], "count", "{who}: {summary}");
        assert_eq!(summary["summary"]["polar"]["gaps"], 0, "{who}: {summary}");
        if *who == "python" {
            for v in &polar {
                assert_eq!(v["errors"], serde_json::json!([]), "{v}");
                // Document what the binding reports as payload().len(): the known bug (bytes).
                let reported = v["payload_len_reported"].as_u64().unwrap();
                assert!(reported == (3 * W * H) as u64 || reported == (3 * W * H * 4) as u64);
            }
        }
    }
}

/// `recon` end to end, as the daemon runs it: one `ThreadsafePublishers`
/// shared (`Arc`) by a recon thread and a thread publishing `stairs` at the
/// same time, a Rust subscriber process (`stairsense listen`'s `run`) and a
/// Python one (`listen.py`). Each gets every recon sample in seq order with
/// the exact header fields and payload bytes (CRC-32), ROIs of varying size,
/// NaN and 0 holes, and an empty ROI.
#[test]
fn recon_roundtrip_to_rust_and_python_subscribers() {
    const N: u64 = 12;
    let prefix = unique_prefix("recon");
    let pubs = std::sync::Arc::new(stairsense::ipc::ThreadsafePublishers::new(&test_config(&prefix)).unwrap());
    assert_eq!(pubs.recon_max_size(), (RECON_MAX_W, RECON_MAX_H));
    let py = python();
    let rust = Proc::rust_listener(&prefix, "recon", Some(N), LONG);
    let pyproc = py.as_ref().map(|py| python_listener(py, &prefix, "recon", N));
    let subs = 1 + pyproc.is_some() as usize;
    wait_until("recon subscribers to connect", LONG, || {
        let c = pubs.connections();
        c.recon_subscribers == subs && c.listeners == subs
    });
    let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stairs_thread = {
        let (pubs, done) = (pubs.clone(), done.clone());
        std::thread::spawn(move || {
            let mut seq = 0;
            while !done.load(Ordering::Relaxed) {
                pubs.publish_stairs(&stairs_msg(seq)).unwrap();
                seq += 1;
                std::thread::sleep(Duration::from_millis(1));
            }
            seq
        })
    };
    let recon_thread = {
        let pubs = pubs.clone();
        std::thread::spawn(move || {
            let inputs: Vec<_> = (0..N).map(recon_input).collect();
            for (i, (hdr, depth)) in inputs.iter().enumerate() {
                let p = pubs.publish_recon(hdr, depth).unwrap();
                assert_eq!(p.subscribers, subs, "seq {i}");
                // The wake-up goes out after the sample: a subscriber that has
                // all N samples may already have left before the last one's.
                if i + 1 < inputs.len() {
                    assert_eq!(p.listeners, subs, "seq {i}");
                } else {
                    assert!(p.listeners <= subs, "seq {i}: {} listeners", p.listeners);
                }
                std::thread::sleep(Duration::from_millis(5));
            }
        })
    };
    recon_thread.join().unwrap();
    done.store(true, Ordering::Relaxed);
    assert!(stairs_thread.join().unwrap() > 0, "stairs was published concurrently");

    let mut outputs = vec![("rust", rust.finish(LONG))];
    if let Some(p) = pyproc {
        outputs.push(("python", p.finish(LONG)));
    }
    drop(pubs);
    for (who, (code, lines)) in &outputs {
        assert_eq!(*code, 0, "{who} subscriber exit status; output {lines:#?}");
        let recon = samples(lines, "recon");
        let seqs: Vec<u64> = recon.iter().map(|v| v["seq"].as_u64().unwrap_or(u64::MAX)).collect();
        assert_eq!(seqs, (0..N).collect::<Vec<_>>(), "{who}: every sample, in order");
        for (seq, v) in recon.iter().enumerate() {
            check_recon_line(who, v, seq as u64);
        }
        if *who == "python" {
            for v in &recon {
                assert_eq!(v["errors"], serde_json::json!([]), "{v}");
            }
        }
        let summary = lines.iter().find(|v| v.get("summary").is_some()).unwrap();
        assert_eq!(summary["summary"]["stop"], "count", "{who}: {summary}");
        assert_eq!(summary["summary"]["recon"]["gaps"], 0, "{who}: {summary}");
    }
}

/// A too-large ROI, a depth map of the wrong length and unknown codes are
/// typed errors; nothing is sent or notified for them, and the publisher
/// goes on publishing afterwards.
#[test]
fn recon_rejects_bad_input_without_sending() {
    let prefix = unique_prefix("reconbad");
    let pubs = IpcPublishers::new(&test_config(&prefix)).unwrap();
    let node = iceoryx2::prelude::NodeBuilder::new()
        .signal_handling_mode(iceoryx2::prelude::SignalHandlingMode::Disabled)
        .create::<iceoryx2::prelude::ipc::Service>()
        .unwrap();
    let name = |s: &str| iceoryx2::prelude::ServiceName::new(&service_name(&prefix, s)).unwrap();
    let svc = node
        .service_builder(&name(SERVICE_RECON))
        .publish_subscribe::<[f32]>()
        .user_header::<ReconHeader>()
        .open()
        .unwrap();
    let sub = svc.subscriber_builder().create().unwrap();
    let events = node.service_builder(&name(SERVICE_EVENTS)).event().open().unwrap();
    let listener = events.listener_builder().create().unwrap();

    let (w, h) = (RECON_MAX_W as u32, RECON_MAX_H as u32);
    let too_wide = ReconHeader { width: w + 1, height: 1, ..ReconHeader::ZERO };
    let err = pubs.publish_recon(&too_wide, &vec![1000.0; (w + 1) as usize]).unwrap_err();
    assert!(
        matches!(err, stairsense::ipc::IpcError::ReconTooLarge { width, height: 1, max_width, max_height }
            if width == RECON_MAX_W + 1 && max_width == RECON_MAX_W && max_height == RECON_MAX_H),
        "{err}"
    );
    let too_high = ReconHeader { width: 1, height: h + 1, ..ReconHeader::ZERO };
    let err = pubs.publish_recon(&too_high, &vec![1000.0; (h + 1) as usize]).unwrap_err();
    assert!(matches!(err, stairsense::ipc::IpcError::ReconTooLarge { .. }), "{err}");
    // A realistic 600×500 ROI against the small test maximum: an error, not a panic.
    let big = ReconHeader { width: 600, height: 500, ..ReconHeader::ZERO };
    let err = pubs.publish_recon(&big, &vec![1000.0; 600 * 500]).unwrap_err();
    assert!(matches!(err, stairsense::ipc::IpcError::ReconTooLarge { .. }), "{err}");
    let short = ReconHeader { width: 4, height: 4, ..ReconHeader::ZERO };
    let err = pubs.publish_recon(&short, &[1000.0; 15]).unwrap_err();
    assert!(matches!(err, stairsense::ipc::IpcError::ReconBadLength { width: 4, height: 4, len: 15 }), "{err}");
    let bad_status = ReconHeader { status: 3, ..short };
    let err = pubs.publish_recon(&bad_status, &[1000.0; 16]).unwrap_err();
    assert!(matches!(err, stairsense::ipc::IpcError::ReconBadCode { status: 3, .. }), "{err}");
    let bad_reason = ReconHeader { reason: RECON_REASON_MAX + 1, ..short };
    let err = pubs.publish_recon(&bad_reason, &[1000.0; 16]).unwrap_err();
    assert!(matches!(err, stairsense::ipc::IpcError::ReconBadCode { .. }), "{err}");

    assert!(sub.receive().unwrap().is_none(), "nothing was sent for the rejected calls");
    let mut ids = Vec::new();
    listener.try_wait(|e| ids.push(e.id.as_value())).unwrap();
    assert!(ids.is_empty(), "no event for the rejected calls: {ids:?}");

    // The largest allowed ROI still goes through.
    let ok = ReconHeader { seq: 1, status: RECON_STATUS_OK, width: w, height: h, ..ReconHeader::ZERO };
    let depth: Vec<f32> = (0..w * h).map(|i| 500.0 + i as f32).collect();
    assert_eq!(pubs.publish_recon(&ok, &depth).unwrap().subscribers, 1);
    let sample = sub.receive().unwrap().unwrap();
    assert_eq!(sample.user_header().seq, 1);
    assert_eq!(sample.user_header().valid_count, w * h);
    assert_eq!(sample.user_header().valid_fraction, 1.0);
    assert_eq!(sample.payload(), &depth[..]);
    listener.try_wait(|e| ids.push(e.id.as_value())).unwrap();
    assert_eq!(ids, vec![EVENT_RECON]);
}

/// The Python ctypes mirrors have the Rust layout (size, alignment, offsets).
#[test]
fn python_mirrors_match_rust_layout() {
    let Some(py) = python() else { return };
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/python/listen.py");
    let out = Command::new(py).arg(script).arg("--layout").output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    macro_rules! check {
        ($t:ty, $name:expr, [$($f:ident),*]) => {{
            let e = &v[$name];
            assert_eq!(e["size"], std::mem::size_of::<$t>() as u64, "{} size", $name);
            assert_eq!(e["align"], std::mem::align_of::<$t>() as u64, "{} align", $name);
            let mut n = 0;
            $( assert_eq!(e["offsets"][stringify!($f)], std::mem::offset_of!($t, $f) as u64, "{}.{}", $name, stringify!($f)); n += 1; )*
            assert_eq!(e["offsets"].as_object().unwrap().len(), n, "{} field count", $name);
        }};
    }
    check!(
        PolarHeader,
        TYPE_NAME_POLAR_HEADER,
        [
            version,
            planes,
            seq,
            capture_ns,
            publish_ns,
            width,
            height,
            layout_deg,
            stream,
            _reserved0,
            stage_start_ns,
            stage_end_ns
        ]
    );
    check!(
        StairStep,
        "stairsense/v3/StairStep",
        [
            riser_mm,
            tread_mm,
            edge_distance_horizontal_mm,
            edge_distance_vertical_mm,
            edge_left_mm,
            edge_right_mm,
            foot_horizontal_mm,
            foot_vertical_mm,
            flags
        ]
    );
    check!(
        StairsMsg,
        TYPE_NAME_STAIRS_MSG,
        [
            version,
            verdict,
            step_count,
            reason,
            raw_verdict,
            seq,
            capture_ns,
            publish_ns,
            verdict_confidence,
            stable_frames,
            yaw_deg,
            width_mm,
            confidence,
            flags,
            steps
        ]
    );
    check!(
        SensorHealth,
        "stairsense/v3/SensorHealth",
        [present, state, _reserved0, fps, delivered, dropped, incomplete, timeouts, reconnects]
    );
    check!(StageHealth, "stairsense/v3/StageHealth", [name, p50_us, p99_us, max_us, _reserved0, frames, drops]);
    check!(
        HealthMsg,
        TYPE_NAME_HEALTH_MSG,
        [
            version,
            stage_count,
            seq,
            uptime_ns,
            publish_ns,
            last_error_ns,
            sensors,
            stages,
            last_error,
            detector,
            recon,
            recon_status,
            recon_reason,
            _reserved1
        ]
    );
    check!(
        ReconHeader,
        TYPE_NAME_RECON_HEADER,
        [
            version,
            status,
            reason,
            _reserved0,
            reason_flags,
            valid_count,
            seq,
            polar_seq,
            tof_seq,
            capture_ns,
            publish_ns,
            stage_start_ns,
            stage_end_ns,
            image_width,
            image_height,
            roi_col0,
            roi_row0,
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            distortion,
            valid_fraction,
            stereo_coverage,
            depth_min_mm,
            depth_max_mm,
            depth_mean_mm,
            _reserved1,
            stairs
        ]
    );
    assert_eq!(v.as_object().unwrap().len(), 7, "one mirror per type: {v}");
}

/// A subscriber SIGKILLed mid-stream: the publisher keeps publishing without
/// error, and a new subscriber receives.
#[test]
fn subscriber_killed_mid_stream() {
    let prefix = unique_prefix("killsub");
    let pubs = IpcPublishers::new(&test_config(&prefix)).unwrap();
    let frames: Vec<Products> = (0..4).map(products).collect();
    let mut first = Proc::rust_listener(&prefix, "polar", None, LONG);
    wait_until("first subscriber", LONG, || pubs.connections().polar_subscribers == 1);

    let mut seq = 0u64;
    let publish = |n: u64, seq: &mut u64| {
        for _ in 0..n {
            pubs.publish_polar(&polar_header(*seq), &frames[(*seq % 4) as usize]).unwrap();
            *seq += 1;
            std::thread::sleep(Duration::from_millis(5));
        }
    };
    publish(5, &mut seq);
    first.wait_for("5 polar samples", LONG, |l| samples(l, "polar").len() >= 5);
    first.sigkill();

    // The dead subscriber's queue fills up; safe overflow: the publisher never blocks or fails.
    publish(100, &mut seq);

    let second = Proc::rust_listener(&prefix, "polar", Some(5), LONG);
    // The new node cleans the dead one up on creation: only the live subscriber stays.
    wait_until("second subscriber (and the dead one cleaned up)", LONG, || {
        pubs.cleanup_dead_nodes(Duration::from_millis(10));
        pubs.connections().polar_subscribers == 1 && pubs.connections().listeners == 1
    });
    let from = seq;
    publish(5, &mut seq);
    let (code, lines) = second.finish(LONG);
    assert_eq!(code, 0, "{lines:#?}");
    let polar = samples(&lines, "polar");
    assert_eq!(polar.len(), 5);
    for (k, v) in polar.iter().enumerate() {
        assert_eq!(v["seq"], from + k as u64, "{v}");
        assert_eq!(v["crc32"], expected_polar((from + k as u64) % 4).0 as u64, "{v}");
    }
}

/// The publisher process SIGKILLed; a new publisher with the same prefix
/// reclaims the services (dead-node cleanup) and the subscriber resumes.
#[test]
fn publisher_killed_and_replaced() {
    let prefix = unique_prefix("killpub");
    let mut publisher = Proc::rust("publish", &[("SS_PREFIX", prefix.clone())]);
    publisher.wait_for("publisher ready", LONG, |l| l.iter().any(|v| v["ready"] == true));

    let mut sub = Proc::rust_listener(&prefix, "all", None, LONG);
    sub.wait_for("stairs from the first publisher", LONG, |l| samples(l, "stairs").len() >= 5);
    publisher.sigkill();

    // Same prefix, same QoS: open_or_create finds the services (the subscriber
    // keeps them alive), removes the dead node and its ports, and attaches.
    let pubs = IpcPublishers::new(&test_config(&prefix)).unwrap();
    let frames: Vec<Products> = (0..4).map(products).collect();
    wait_until("dead publisher cleaned up", LONG, || {
        pubs.cleanup_dead_nodes(Duration::from_millis(10));
        pubs.connections().stairs_subscribers == 1
    });
    for k in 0..10u64 {
        let seq = 1000 + k;
        pubs.publish_polar(&polar_header(seq), &frames[(seq % 4) as usize]).unwrap();
        let s = pubs.publish_stairs(&stairs_msg(seq)).unwrap();
        assert_eq!(s.subscribers, 1, "the surviving subscriber is connected to the new publisher");
        std::thread::sleep(Duration::from_millis(10));
    }
    sub.wait_for("stairs from the new publisher", LONG, |l| {
        samples(l, "stairs").iter().filter(|v| v["seq"].as_u64().unwrap() >= 1000).count() >= 10
    });
    // SIGTERM: the listener stops cleanly and reports.
    sub.signal("-TERM");
    let (code, lines) = sub.finish(LONG);
    assert_eq!(code, 0, "{lines:#?}");
    let new: Vec<u64> =
        samples(&lines, "stairs").iter().map(|v| v["seq"].as_u64().unwrap()).filter(|&s| s >= 1000).collect();
    assert_eq!(new, (1000..1010).collect::<Vec<_>>());
    let polar_new = samples(&lines, "polar").iter().filter(|v| v["seq"].as_u64().unwrap() >= 1000).count();
    assert_eq!(polar_new, 10);
    let summary = &lines.iter().find(|v| v.get("summary").is_some()).unwrap()["summary"];
    assert_eq!(summary["stop"], "signal", "{summary}");
    assert!(summary["stairs"]["gaps"].as_u64().unwrap() >= 1, "seq jumped to 1000: {summary}");
    assert!(lines.iter().any(|v| v["event"] == "publisher_dead"), "dead-notifier event seen: {lines:#?}");
}

/// Without the services, `run` gives up after the timeout with a clear error.
#[test]
fn listen_without_daemon_times_out() {
    let opts = ListenOptions {
        prefix: unique_prefix("nodaemon"),
        service: Service::Stairs,
        count: Some(1),
        json: true,
        timeout: Duration::from_millis(300),
        checksum: false,
    };
    let mut out = Vec::new();
    let t = Instant::now();
    let err = listen::run(&opts, &mut out).unwrap_err();
    assert!(matches!(err, listen::ListenError::NoService { .. }), "{err}");
    assert!(t.elapsed() < Duration::from_secs(5));
}

/// Text output, and `health` end to end (listener on another thread of this process).
#[test]
fn listen_text_output_all_services() {
    let prefix = unique_prefix("text");
    let pubs = IpcPublishers::new(&test_config(&prefix)).unwrap();
    let p = prefix.clone();
    let listener = std::thread::spawn(move || {
        let opts = ListenOptions {
            prefix: p,
            service: Service::All,
            count: Some(4),
            json: false,
            timeout: LONG,
            checksum: true,
        };
        let mut out = Vec::new();
        let summary = listen::run(&opts, &mut out).unwrap();
        (summary, String::from_utf8(out).unwrap())
    });
    wait_until("listener", LONG, || {
        let c = pubs.connections();
        c.polar_subscribers == 1 && c.health_subscribers == 1 && c.recon_subscribers == 1 && c.listeners == 1
    });
    let mut health = HealthMsg { seq: 7, uptime_ns: 2_500_000_000, ..HealthMsg::ZERO };
    health.sensors[SENSOR_POL_LEFT].present = 1;
    health.sensors[SENSOR_POL_LEFT].state = SENSOR_STREAMING;
    health.sensors[SENSOR_POL_LEFT].fps = 30.0;
    health.sensors[SENSOR_TOF_DEPTH].present = 1;
    health.sensors[SENSOR_TOF_DEPTH].state = SENSOR_RECONNECTING;
    health.set_last_error("tof_depth: device disconnected", 5);
    (health.recon, health.recon_status, health.recon_reason) =
        (RECON_STATE_ON, RECON_STATUS_DEGRADED, RECON_REASON_NO_TOF);
    pubs.publish_health(&health).unwrap();
    pubs.publish_stairs(&stairs_msg(3)).unwrap();
    pubs.publish_polar(&polar_header(9), &products(9)).unwrap();
    let (recon, depth) = recon_input(4); // degraded / no_tof, 48x8
    pubs.publish_recon(&recon, &depth).unwrap();
    let (summary, text) = listener.join().unwrap();
    assert_eq!(summary.stop, listen::StopReason::Count);
    assert_eq!(
        (summary.polar.received, summary.stairs.received, summary.health.received, summary.recon.received),
        (1, 1, 1, 1)
    );
    let r = text.lines().find(|l| l.starts_with("recon")).unwrap_or_else(|| panic!("{text}"));
    let (_, crc, valid, min, max, _) = expected_recon(4);
    assert!(r.contains("seq      4 polar_seq    112 degraded/no_tof"), "{r}");
    assert!(r.contains("roi 304,208 48x8"), "{r}");
    assert!(r.contains(&format!("valid {:>5.1}%", (valid as f64 / (48.0 * 8.0)) as f32 * 100.0)), "{r}");
    assert!(r.contains(&format!("depth {min:.0}..{max:.0} mm")), "{r}");
    assert!(r.contains(&format!("crc32 {crc:08x}")), "{r}");
    let line = |prefix: &str| text.lines().find(|l| l.starts_with(prefix)).unwrap_or_else(|| panic!("{text}"));
    let h = line("health");
    assert!(h.contains("seq      7") && h.contains("pol_left streaming 30.0 fps"), "{h}");
    assert!(h.contains("tof_depth reconnecting") && h.contains("last error: tof_depth: device disconnected"), "{h}");
    assert!(h.contains("recon on degraded/no_tof"), "{h}");
    let s = line("stairs");
    assert!(s.contains("upstairs") && s.contains("steps  3") && s.contains("riser 170 mm"), "{s}");
    let p = line("polar");
    assert!(p.contains("64x48 planes 3"), "{p}");
    assert!(p.contains(&format!("crc32 {:08x}", expected_polar(9).0)), "{p}");
}

/// `ThreadsafePublishers` (ipc_threadsafe) moves to another thread and reaches
/// an `ipc` subscriber: the variant is per process, not per service.
#[test]
fn threadsafe_publishers_move_between_threads() {
    let prefix = unique_prefix("threadsafe");
    let pubs = stairsense::ipc::ThreadsafePublishers::new(&test_config(&prefix)).unwrap();
    let p = prefix.clone();
    let listener = std::thread::spawn(move || {
        let opts = ListenOptions {
            prefix: p,
            service: Service::Stairs,
            count: Some(3),
            json: true,
            timeout: LONG,
            checksum: false,
        };
        let mut out = Vec::new();
        listen::run(&opts, &mut out).unwrap()
    });
    let publisher = std::thread::spawn(move || {
        wait_until("listener", LONG, || pubs.connections().stairs_subscribers == 1);
        for seq in 0..3 {
            assert_eq!(pubs.publish_stairs(&stairs_msg(seq)).unwrap().subscribers, 1);
        }
    });
    publisher.join().unwrap();
    let summary = listener.join().unwrap();
    assert_eq!(summary.stairs.received, 3);
    assert_eq!((summary.stairs.first_seq, summary.stairs.last_seq, summary.stairs.gaps), (Some(0), Some(2), 0));
}

/// Samples sent with no wake-up at all (a raw publisher on `stairs`, no
/// notifier) still reach a Rust and a Python subscriber, well within their
/// 20–30 s timeouts: both wait in 200 ms slices and drain after each, so a
/// missed notification (iceoryx2 does not retry a notifier's failed
/// connection to a new listener) leaves no sample unread.
#[test]
fn subscribers_drain_without_wake_ups() {
    const N: u64 = 3;
    let prefix = unique_prefix("nowake");
    let pubs = IpcPublishers::new(&test_config(&prefix)).unwrap();
    let py = python();
    let rust = Proc::rust_listener(&prefix, "stairs", Some(N), LONG);
    let pyproc = py.as_ref().map(|py| python_listener(py, &prefix, "stairs", N));
    let subs = 1 + pyproc.is_some() as usize;
    wait_until("stairs subscribers to connect", LONG, || pubs.connections().stairs_subscribers == subs);
    let node = iceoryx2::prelude::NodeBuilder::new()
        .signal_handling_mode(iceoryx2::prelude::SignalHandlingMode::Disabled)
        .create::<iceoryx2::prelude::ipc::Service>()
        .unwrap();
    let name = iceoryx2::prelude::ServiceName::new(&service_name(&prefix, SERVICE_STAIRS)).unwrap();
    let svc = node.service_builder(&name).publish_subscribe::<StairsMsg>().open().unwrap();
    let raw = svc.publisher_builder().create().unwrap();
    let t0 = Instant::now();
    for seq in 0..N {
        let mut m = stairs_msg(seq);
        m.version = MSG_VERSION;
        m.publish_ns = monotonic_ns();
        raw.send_copy(m).unwrap();
    }
    let mut outputs = vec![("rust", rust.finish(LONG))];
    if let Some(p) = pyproc {
        outputs.push(("python", p.finish(LONG)));
    }
    let took = t0.elapsed();
    for (who, (code, lines)) in &outputs {
        assert_eq!(*code, 0, "{who} subscriber exit status; output {lines:#?}");
        let seqs: Vec<u64> = samples(lines, "stairs").iter().map(|v| v["seq"].as_u64().unwrap_or(u64::MAX)).collect();
        assert_eq!(seqs, (0..N).collect::<Vec<_>>(), "{who}: every sample, in order");
    }
    // Woken by no event, they would sit until their timeouts (20 s, 30 s).
    assert!(took < Duration::from_secs(10), "the subscribers took {took:?}");
    drop(pubs);
}
