//! Issue 6's acceptance, measured: `stairsense synth --tof-only` renders
//! upstairs, downstairs, flat, wall, ramp and curb dumps with seeds that
//! were never used for tuning (tuning used 7, 101–102 and 9001–9002), and the depth
//! stage is judged against their truth. Run with `--no-capture` for the table
//! that docs/PERFORMANCE.md records.

use std::path::{Path, PathBuf};
use std::process::Command;

use stairsense::depth::{DepthOptions, Verdict};
use stairsense::depth_eval::{correct, evaluate_dump, FrameEval, Summary};
use stairsense_drivers::dump::SceneLabel;

const SCENES: [&str; 6] = ["upstairs", "downstairs", "flat", "wall", "ramp", "curb"];
/// Fresh seeds: 3 per scene × 6 scenes × 30 TOF frames = 540 frames.
const SEEDS: [u64; 3] = [9101, 9102, 9103];

fn synth(dir: &Path, scene: &str, seed: u64) -> PathBuf {
    let out = dir.join(format!("{scene}-{seed}.mcap"));
    let st = Command::new(env!("CARGO_BIN_EXE_stairsense"))
        .args(["synth", "--scene", scene, "--frames", "60", "--tof-only", "--seed", &seed.to_string(), "-o"])
        .arg(&out)
        .status()
        .unwrap();
    assert!(st.success(), "synth {scene} {seed}");
    out
}

fn line(name: &str, s: &Summary) -> String {
    format!(
        "{name:12} frames {:3}  verdict raw {:5.1}% eq3 {:5.1}% stable {:5.1}% (unknown {:2}, held {:2})  \
         riser {:.1}/{:.1}  tread {:.1}/{:.1}  first edge {:.1}/{:.1}/{:.1}  yaw {:.2}/{:.2}/{:.2}  {:.1} ms",
        s.frames,
        100.0 * s.verdict_accuracy,
        100.0 * s.eq3_accuracy,
        100.0 * s.stable_accuracy,
        s.unsettled_frames,
        s.held_frames,
        s.riser_mm.mean_abs,
        s.riser_mm.p95_abs,
        s.tread_mm.mean_abs,
        s.tread_mm.p95_abs,
        s.first_edge_mm.mean_abs,
        s.first_edge_mm.p95_abs,
        s.first_edge_mm.max_abs,
        s.yaw_deg.mean_abs,
        s.yaw_deg.p95_abs,
        s.yaw_deg.max_abs,
        s.analyse_ms_mean,
    )
}

#[test]
fn depth_stage_meets_issue_6_on_fresh_seeds() {
    let dir = tempfile::tempdir().unwrap();
    let mut all: Vec<FrameEval> = Vec::new();
    println!("scene        (errors in mm and degrees: mean/p95[/max] of |error|, nosings 0.8–2.5 m ahead)");
    for scene in SCENES {
        let mut frames = Vec::new();
        let mut delays = [0.0f64; 3];
        for seed in SEEDS {
            let dump = synth(dir.path(), scene, seed);
            let f = evaluate_dump(&dump, DepthOptions::default()).unwrap();
            // Delay: TOF frames from the start until the verdict is first right.
            let first = |ok: &dyn Fn(&FrameEval) -> bool| f.iter().position(ok).unwrap_or(f.len()) as f64;
            delays[0] += first(&|e| correct(e.label, e.verdict));
            delays[1] += first(&|e| correct(e.label, e.eq3));
            delays[2] += first(&|e| e.stable.is_some_and(|v| correct(e.label, v)));
            frames.extend(f);
        }
        let n = SEEDS.len() as f64;
        println!("{}", line(scene, &Summary::of(&frames)));
        println!(
            "{:12} delay to the first right verdict, TOF frames: raw {:.1}, eq3 {:.1}, stable {:.1}",
            "",
            delays[0] / n,
            delays[1] / n,
            delays[2] / n
        );
        // Flat floor and ramps never give stairs, not even for one frame.
        if scene == "flat" || scene == "ramp" {
            for f in &frames {
                assert_eq!(f.verdict, Verdict::None, "{scene} TOF frame {}: {f:?}", f.seq);
                assert_ne!(f.stable, Some(Verdict::Upstairs), "{scene} frame {}", f.seq);
                assert_ne!(f.stable, Some(Verdict::Downstairs), "{scene} frame {}", f.seq);
            }
        }
        all.extend(frames);
    }
    let s = Summary::of(&all);
    println!("{}", line("all", &s));
    println!("{}", serde_json::to_string(&s).unwrap());
    assert!(s.frames >= 300, "{} frames", s.frames);
    assert!(all.iter().all(|f| f.label != SceneLabel::Target));
    assert!(s.stable_accuracy >= 0.99, "stable verdict accuracy {:.4}", s.stable_accuracy);
    assert!(s.riser_mm.n >= 100 && s.tread_mm.n >= 50, "too few steps measured: {s:?}");
    assert!(s.riser_mm.mean_abs <= 5.0 && s.riser_mm.p95_abs <= 10.0, "riser {:?}", s.riser_mm);
    assert!(s.tread_mm.mean_abs <= 5.0 && s.tread_mm.p95_abs <= 10.0, "tread {:?}", s.tread_mm);
    assert!(s.first_edge_mm.n >= 50 && s.first_edge_mm.p95_abs <= 20.0, "first edge {:?}", s.first_edge_mm);
    assert!(s.yaw_deg.p95_abs <= 2.0, "yaw {:?}", s.yaw_deg);
}
