//! The daemon binary under process faults: a subscriber killed mid-stream,
//! and the daemon itself SIGKILLed and restarted.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_stairsense"))
}

fn dump() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("hw-mocks/dumps/flat.mcap")
}

fn daemon(prefix: &str) -> Child {
    bin()
        .args(["replay", "--loop", "--prefix", prefix])
        .arg(dump())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

/// A `listen` process on `stairs`; its JSON lines arrive on the channel.
fn listener(prefix: &str, count: u64) -> (Child, crossbeam_channel::Receiver<serde_json::Value>) {
    let mut c = bin()
        .args(["listen", "--service", "stairs", "--json", "--timeout-s", "15", "--prefix", prefix, "--count"])
        .arg(count.to_string())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let out = c.stdout.take().unwrap();
    let (tx, rx) = crossbeam_channel::bounded(4096);
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            if let Ok(v) = serde_json::from_str::<serde_json::Value>(&line) {
                if tx.send(v).is_err() {
                    break;
                }
            }
        }
    });
    (c, rx)
}

fn kill(c: &Child, sig: &str) {
    assert!(Command::new("kill").args([sig, &c.id().to_string()]).status().unwrap().success());
}

fn recv_n(rx: &crossbeam_channel::Receiver<serde_json::Value>, n: usize, limit: Duration) -> Vec<serde_json::Value> {
    let t0 = Instant::now();
    let mut v = Vec::new();
    while v.len() < n {
        let left =
            limit.checked_sub(t0.elapsed()).unwrap_or_else(|| panic!("only {} of {n} samples in {limit:?}", v.len()));
        match rx.recv_timeout(left) {
            Ok(x) if x["service"] == "stairs" => v.push(x),
            Ok(_) => {}
            Err(_) => panic!("only {} of {n} samples in {limit:?}", v.len()),
        }
    }
    v
}

fn stop(mut d: Child) {
    kill(&d, "-TERM");
    let t0 = Instant::now();
    let st = loop {
        if let Some(s) = d.try_wait().unwrap() {
            break s;
        }
        assert!(t0.elapsed() < Duration::from_secs(3), "daemon did not exit after SIGTERM");
        std::thread::sleep(Duration::from_millis(10));
    };
    assert_eq!(st.code(), Some(0));
}

#[test]
fn a_killed_subscriber_does_not_affect_the_daemon() {
    let prefix = format!("stairsense-dfk-{}/", std::process::id());
    let mut d = daemon(&prefix);
    let (mut l1, rx1) = listener(&prefix, 10_000);
    recv_n(&rx1, 5, Duration::from_secs(10));
    kill(&l1, "-KILL");
    let _ = l1.wait();
    std::thread::sleep(Duration::from_millis(500));
    assert!(d.try_wait().unwrap().is_none(), "the daemon died with its subscriber");
    let (mut l2, rx2) = listener(&prefix, 10);
    let got = recv_n(&rx2, 10, Duration::from_secs(10));
    let seqs: Vec<u64> = got.iter().map(|v| v["seq"].as_u64().unwrap()).collect();
    assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1), "{seqs:?}");
    assert!(l2.wait().unwrap().success());
    stop(d);
}

#[test]
fn a_sigkilled_daemon_restarts_and_subscribers_resume() {
    let prefix = format!("stairsense-dsk-{}/", std::process::id());
    let d1 = daemon(&prefix);
    let (mut l, rx) = listener(&prefix, 10_000);
    let before = recv_n(&rx, 5, Duration::from_secs(10));
    kill(&d1, "-KILL");
    let mut d1 = d1;
    let _ = d1.wait();
    let killed_ns = stairsense_msgs::monotonic_ns();
    // The restarted daemon reclaims the dead node's services under the same names,
    // and the subscriber that outlived the first daemon receives from the second.
    let d2 = daemon(&prefix);
    let t0 = Instant::now();
    let mut after = Vec::new();
    while after.len() < 5 {
        let v = recv_n(&rx, 1, Duration::from_secs(15).saturating_sub(t0.elapsed()).max(Duration::from_millis(1)));
        if v[0]["publish_ns"].as_u64().unwrap() > killed_ns {
            after.extend(v);
        }
    }
    // The flat dump never shows stairs, before or after the restart. (Which
    // of "unknown" and "none" a sample carries depends on how many frames the
    // daemon had seen when the listener joined: a loaded machine starts it late.)
    for v in before.iter().chain(&after) {
        assert!(v["verdict"] == "unknown" || v["verdict"] == "none", "{v}");
    }
    // The restarted daemon's samples arrive in order.
    let seqs: Vec<u64> = after.iter().map(|v| v["seq"].as_u64().unwrap()).collect();
    assert!(seqs.windows(2).all(|w| w[1] > w[0]), "{seqs:?}");
    kill(&l, "-TERM");
    let _ = l.wait();
    stop(d2);
}
