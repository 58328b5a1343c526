//! Judges the depth stage on synthetic dumps: `cargo run --release --example
//! depth_eval -- [-v] DUMP...` prints per-dump and overall accuracy.

use stairsense::depth::DepthOptions;
use stairsense::depth_eval::{evaluate_dump, FrameEval, Summary};

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt().with_writer(std::io::stdout).init();
    let mut verbose = false;
    let mut all: Vec<FrameEval> = Vec::new();
    for arg in std::env::args().skip(1) {
        if arg == "-v" {
            verbose = true;
            continue;
        }
        let mut opts = DepthOptions::default();
        if std::env::var_os("DEPTH_FULL").is_some() {
            opts = DepthOptions {
                decimate: 1,
                normals: Default::default(),
                segment: Default::default(),
                levels: Default::default(),
                ..opts
            };
        }
        let frames = evaluate_dump(std::path::Path::new(&arg), opts)?;
        if verbose {
            for f in &frames {
                println!(
                    "{arg} {} {:?} {:?} eq3 {:?} {} yaw {:?} steps {:?}",
                    f.seq, f.label, f.verdict, f.eq3, f.reason, f.yaw_deg, f.steps
                );
                if std::env::var_os("DEPTH_EVAL_DEBUG").is_some() {
                    println!(
                        "   levels {:?} floor {:?} model {:?}",
                        f.levels_mm,
                        f.floor,
                        f.model.as_ref().map(|m| m
                            .steps
                            .iter()
                            .map(|s| (s.riser_mm, s.tread_mm, s.horizontal_mm, s.vertical_mm, s.edge_points))
                            .collect::<Vec<_>>())
                    );
                }
            }
        }
        println!("{arg}: {}", serde_json::to_string(&Summary::of(&frames))?);
        if std::env::var_os("DEPTH_TIMES").is_some() {
            let n = frames.len().max(1) as f64;
            let m = |f: fn(&stairsense::depth::DepthTimings) -> u32| {
                frames.iter().map(|x| f(&x.timings) as f64).sum::<f64>() / n / 1000.0
            };
            println!(
                "  ms: cloud {:.2} normals {:.2} up {:.2} segment {:.2} levels {:.2} model {:.2}",
                m(|t| t.cloud_us),
                m(|t| t.normals_us),
                m(|t| t.up_us),
                m(|t| t.segment_us),
                m(|t| t.levels_us),
                m(|t| t.model_us)
            );
        }
        all.extend(frames);
    }
    println!("ALL: {}", serde_json::to_string_pretty(&Summary::of(&all))?);
    Ok(())
}
