//! Acceptance (daemon issue): `stairsense replay` of a committed dump with
//! iceoryx2 publishing; separate-process subscribers in Rust (`stairsense
//! listen`) and Python (the PyPI binding) receive every published frame in seq
//! order, and the values they read equal the polarization core's output.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use stairsense::polar::{Method, PolarConfig, PolarPipeline, RawView};
use stairsense_drivers::dump::{DumpReader, DumpRecord};
use stairsense_drivers::StreamId;

fn repo(p: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// CRC-32 of intensity|DoP|AoP of every pol_left frame, as the core computes them.
fn expected_crcs(dump: &Path) -> Vec<u32> {
    let r = DumpReader::open(dump).unwrap();
    let mut cur = r.cursor();
    let mut out = Vec::new();
    let mut pipe: Option<PolarPipeline> = None;
    while let Some(rec) = cur.next() {
        if let DumpRecord::Frame { meta, data } = rec.unwrap() {
            if meta.stream != StreamId::PolLeft {
                continue;
            }
            let raw = RawView::from_frame(&meta, data).unwrap();
            let p = pipe.get_or_insert_with(|| {
                let mut c = PolarConfig::all(raw.width(), raw.height(), 1);
                c.bilinear = false;
                c.newton = false;
                c.keep_angles = false;
                PolarPipeline::new(c).unwrap()
            });
            let prod = p.process(&raw, Method::Superpixel).unwrap();
            let mut h = crc32fast::Hasher::new();
            for plane in [&prod.intensity, &prod.dop, &prod.aop] {
                for v in plane.iter() {
                    h.update(&v.to_le_bytes());
                }
            }
            out.push(h.finalize());
        }
    }
    out
}

fn python() -> Option<PathBuf> {
    let py = repo(".venv/bin/python");
    let ok = py.exists()
        && Command::new(&py)
            .args(["-c", "import iceoryx2"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
    ok.then_some(py)
}

fn wait(child: &mut Child, limit: Duration) -> std::process::Output {
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        assert!(t0.elapsed() < limit, "subscriber did not finish in {limit:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut out = String::new();
    use std::io::Read;
    child.stdout.take().unwrap().read_to_string(&mut out).unwrap();
    std::process::Output { status: child.wait().unwrap(), stdout: out.into_bytes(), stderr: Vec::new() }
}

/// (seq, crc32) of every polar sample a subscriber printed.
fn polar_lines(stdout: &[u8]) -> Vec<(u64, u32)> {
    String::from_utf8_lossy(stdout)
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["service"] == "polar")
        .map(|v| (v["seq"].as_u64().unwrap(), v["crc32"].as_u64().unwrap() as u32))
        .collect()
}

#[test]
fn rust_and_python_subscribers_get_every_frame_with_the_core_values() {
    let dump = repo("hw-mocks/dumps/upstairs.mcap");
    let expected = expected_crcs(&dump);
    assert_eq!(expected.len(), 3);
    let prefix = format!("stairsense-e2e-{}/", std::process::id());
    let count = "9";
    let mut subs = vec![(
        "rust",
        Command::new(env!("CARGO_BIN_EXE_stairsense"))
            .args([
                "listen",
                "--service",
                "polar",
                "--json",
                "--checksum",
                "--timeout-s",
                "20",
                "--count",
                count,
                "--prefix",
                &prefix,
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    )];
    match python() {
        Some(py) => subs.push((
            "python",
            Command::new(py)
                .arg(repo("examples/python/listen.py"))
                .args([
                    "--service",
                    "polar",
                    "--json",
                    "--checksum",
                    "--timeout",
                    "20",
                    "--count",
                    count,
                    "--prefix",
                    &prefix,
                ])
                .stdout(Stdio::piped())
                .stderr(Stdio::null())
                .spawn()
                .unwrap(),
        )),
        None if std::env::var_os("CI").is_some() => {
            panic!("CI must have .venv with the iceoryx2 binding (scripts/setup.sh)")
        }
        None => eprintln!("skipping the Python subscriber: no .venv with iceoryx2 (run scripts/setup.sh)"),
    }
    // The daemon, looping the dump until told to stop, at a fifth of the recorded
    // rate: a Python subscriber hashing 15 MB frames keeps up even on a loaded
    // 2-core CI machine (at full rate a slow subscriber loses the oldest, by design).
    let mut daemon = Command::new(env!("CARGO_BIN_EXE_stairsense"))
        .args(["replay", "--loop", "--speed", "0.2", "--prefix", &prefix])
        .arg(&dump)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let results: Vec<_> = subs.iter_mut().map(|(name, c)| (*name, wait(c, Duration::from_secs(30)))).collect();
    let _ = Command::new("kill").args(["-TERM", &daemon.id().to_string()]).status();
    let st = daemon.wait().unwrap();
    assert_eq!(st.code(), Some(0), "daemon exit");
    for (name, out) in results {
        assert!(out.status.success(), "{name} subscriber failed");
        let got = polar_lines(&out.stdout);
        assert_eq!(got.len(), 9, "{name}: {got:?}");
        // Every frame from the first one it saw, in order, none missing.
        for w in got.windows(2) {
            assert_eq!(w[1].0, w[0].0 + 1, "{name}: seq gap {:?}", w);
        }
        // Looping replays frame k of the dump as seq k, k+3, k+6, …
        for (seq, crc) in &got {
            assert_eq!(*crc, expected[(*seq % 3) as usize], "{name}: seq {seq} values differ from the core's");
        }
    }
}
