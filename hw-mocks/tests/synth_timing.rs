//! Timing of the renderer and of a whole 30-frame full-resolution dump (run by hand:
//! `cargo test -p stairsense-hw-mocks --release --test synth_timing -- --ignored --nocapture`).
//! `SYNTH_PREVIEW=dir` also writes preview images (PGM) of every scene.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::Write;
use std::time::Instant;

use stairsense_drivers::PixelFormat;
use stairsense_hw_mocks::synth::{
    synthesize, PolEye, PolRenderer, PolTruth, Scene, SceneModel, SynthConfig, TofRenderer,
};

/// Process CPU time (user + system), seconds, from /proc/self/stat.
fn cpu_s() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let rest = s.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let t = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (t(11) + t(12)) / 100.0
}

fn pgm(path: &std::path::Path, w: usize, h: usize, px: &[u8]) {
    let mut f = std::fs::File::create(path).unwrap();
    write!(f, "P5\n{w} {h}\n255\n").unwrap();
    f.write_all(px).unwrap();
}

#[test]
#[ignore = "timing; run by hand in release"]
fn thirty_frame_dump_timing() {
    let dir = std::env::temp_dir().join(format!("synth-timing-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = SynthConfig { scene: Scene::Upstairs, seed: 3, ..SynthConfig::default() };
    let model = SceneModel::build(&cfg).unwrap();
    let pol = PolRenderer::new(&model, PolEye::Left).unwrap();
    let mut raw = vec![0u8; pol.raw_len()];
    for _ in 0..3 {
        let (t, c) = (Instant::now(), cpu_s());
        for k in 0..5 {
            pol.render(k, &mut raw, None, None).unwrap();
        }
        println!("pol frame: {:.1} ms wall, {:.1} ms cpu", t.elapsed().as_secs_f64() * 200.0, (cpu_s() - c) * 200.0);
    }
    let mut truth = PolTruth::new(pol.width(), pol.height());
    let t = Instant::now();
    pol.render(3, &mut raw, Some(&mut truth), None).unwrap();
    println!("pol frame + truth: {:.1} ms", t.elapsed().as_secs_f64() * 1e3);
    let t = Instant::now();
    let e = pol.visible_edges(3);
    println!("edges: {:.1} ms ({} segments)", t.elapsed().as_secs_f64() * 1e3, e.len());
    let tof = TofRenderer::new(&model);
    let (mut d, mut ir) = (vec![0u16; tof.pixels()], vec![0u16; tof.pixels()]);
    let t = Instant::now();
    tof.render(2, &mut d, &mut ir, None).unwrap();
    println!("tof frame: {:.1} ms", t.elapsed().as_secs_f64() * 1e3);
    for (scene, fmt) in [(Scene::Upstairs, PixelFormat::Mono8), (Scene::Upstairs, PixelFormat::Mono12)] {
        let cfg = SynthConfig { scene, pixel_format: fmt, seed: 3, ..SynthConfig::default() };
        let path = dir.join(format!("{}-{}.mcap", scene.name(), fmt.name()));
        let (t, c) = (Instant::now(), cpu_s());
        let r = synthesize(&cfg, &path).unwrap();
        println!("{scene} {fmt}: {:.2} s wall, {:.2} s cpu, report {:?}", t.elapsed().as_secs_f64(), cpu_s() - c, r);
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
#[ignore = "writes preview images; run by hand"]
fn previews() {
    let Ok(dir) = std::env::var("SYNTH_PREVIEW") else { return };
    let dir = std::path::PathBuf::from(dir);
    std::fs::create_dir_all(&dir).unwrap();
    for scene in Scene::ALL {
        let cfg = SynthConfig { scene, seed: 5, ..SynthConfig::default() };
        let model = SceneModel::build(&cfg).unwrap();
        let pol = PolRenderer::new(&model, PolEye::Left).unwrap();
        let mut raw = vec![0u8; pol.raw_len()];
        let mut truth = PolTruth::new(pol.width(), pol.height());
        let k: u32 = std::env::var("SYNTH_FRAME").ok().and_then(|v| v.parse().ok()).unwrap_or(15).min(cfg.frames - 1);
        let st = pol.render(k, &mut raw, Some(&mut truth), None).unwrap();
        let (w, h) = (pol.width() as usize, pol.height() as usize);
        // Half-size previews: raw (mosaic), s0, DoP ×4, AoP.
        let half = |f: &dyn Fn(usize) -> f32| -> Vec<u8> {
            let mut out = vec![0u8; (w / 2) * (h / 2)];
            for r in 0..h / 2 {
                for c in 0..w / 2 {
                    out[r * (w / 2) + c] = f((2 * r) * w + 2 * c).clamp(0.0, 255.0) as u8;
                }
            }
            out
        };
        let mut img = half(&|i| raw[i] as f32);
        let (hw, hh) = (w / 2, h / 2);
        let mut plot = |x: f64, y: f64, v: u8| {
            let (c, r) = ((x / 2.0).round() as i64, (y / 2.0).round() as i64);
            if c >= 0 && r >= 0 && (c as usize) < hw && (r as usize) < hh {
                img[r as usize * hw + c as usize] = v;
            }
        };
        for e in pol.visible_edges(k) {
            for s in 0..=400 {
                let f = s as f64 / 400.0;
                plot(e[0][0] + f * (e[1][0] - e[0][0]), e[0][1] + f * (e[1][1] - e[0][1]), 255);
            }
        }
        if let Some(b) = st.stair_bbox_px {
            for s in 0..=400 {
                let f = s as f64 / 400.0;
                plot(b[0] + f * (b[2] - b[0]), b[1], 0);
                plot(b[0] + f * (b[2] - b[0]), b[3], 0);
                plot(b[0], b[1] + f * (b[3] - b[1]), 0);
                plot(b[2], b[1] + f * (b[3] - b[1]), 0);
            }
        }
        pgm(&dir.join(format!("{scene}_raw.pgm")), w / 2, h / 2, &img);
        pgm(&dir.join(format!("{scene}_dop.pgm")), w / 2, h / 2, &half(&|i| truth.dop[i] * 255.0 * 4.0));
        pgm(
            &dir.join(format!("{scene}_aop.pgm")),
            w / 2,
            h / 2,
            &half(&|i| truth.aop[i] / std::f32::consts::PI * 255.0),
        );
        let tof = TofRenderer::new(&model);
        let (mut d, mut ir) = (vec![0u16; tof.pixels()], vec![0u16; tof.pixels()]);
        tof.render(7.min(model.tof_frames() - 1), &mut d, &mut ir, None).unwrap();
        let dd: Vec<u8> = d.iter().map(|&v| (v as f32 / 5000.0 * 255.0).min(255.0) as u8).collect();
        let ii: Vec<u8> = ir.iter().map(|&v| (v as f32 / 4.0).min(255.0) as u8).collect();
        pgm(&dir.join(format!("{scene}_tofdepth.pgm")), 640, 480, &dd);
        pgm(&dir.join(format!("{scene}_tofir.pgm")), 640, 480, &ii);
        println!(
            "{scene}: bbox {:?} stair px {} sat {} edges {:?}",
            st.stair_bbox_px,
            st.stair_pixels,
            st.saturated_pixels,
            pol.visible_edges(k)
        );
    }
}

#[test]
#[ignore = "timing; run by hand in release"]
fn writer_only_timing() {
    use stairsense_drivers::dump::DumpWriter;
    use stairsense_drivers::StreamId;
    let dir = std::env::temp_dir().join(format!("synth-wtiming-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for fmt in [PixelFormat::Mono8, PixelFormat::Mono12] {
        let cfg = SynthConfig { scene: Scene::Upstairs, seed: 3, pixel_format: fmt, ..SynthConfig::default() };
        let model = SceneModel::build(&cfg).unwrap();
        let pol = PolRenderer::new(&model, PolEye::Left).unwrap();
        let mut raw = vec![0u8; pol.raw_len()];
        pol.render(3, &mut raw, None, None).unwrap();
        let path = dir.join("w.mcap");
        let t = Instant::now();
        let mut w = DumpWriter::create(&path, model.rig(), Some(model.scene_truth())).unwrap();
        for k in 0..30 {
            w.write_frame(&model.pol_meta(StreamId::PolLeft, k), &raw).unwrap();
        }
        w.finish().unwrap();
        println!(
            "{fmt}: writer only {:.2} s, {} bytes",
            t.elapsed().as_secs_f64(),
            std::fs::metadata(&path).unwrap().len()
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
#[ignore = "profiling; run by hand in release (e.g. under perf stat)"]
fn five_pol_frames() {
    let cfg = SynthConfig { scene: Scene::Upstairs, seed: 3, ..SynthConfig::default() };
    let model = SceneModel::build(&cfg).unwrap();
    let pol = PolRenderer::new(&model, PolEye::Left).unwrap();
    let mut raw = vec![0u8; pol.raw_len()];
    for k in 0..5 {
        pol.render(k, &mut raw, None, None).unwrap();
    }
}
