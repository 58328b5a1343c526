//! Stand-in for `stairsense bench polar FILE [--json]` until the CLI exists,
//! plus `--dump DIR` to write the bilinear/newton/superpixel planes as .npy
//! for scripts/polar_compare.py.
//!
//! cargo run --release --example polar_bench -- FILE [--json] [--iters N] [--threads N] [--dump DIR] [--no-newton] [--isa avx512|avx2|base]

use std::path::PathBuf;

use stairsense::polar::io::{load_png, write_npy_f32};
use stairsense::polar::{run_polar_bench, BenchOptions, Method, PolarConfig, PolarPipeline};
use stairsense_drivers::MosaicLayout;

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let mut file = PathBuf::from("../shared/data/imx250mzr/camera_IMX250MZR.png");
    let mut json = false;
    let mut dump: Option<PathBuf> = None;
    let mut opts = BenchOptions::default();
    while let Some(a) = args.next() {
        match a.as_str() {
            "--json" => json = true,
            "--no-newton" => opts.newton = false,
            "--iters" => opts.iterations = args.next().unwrap_or_default().parse()?,
            "--threads" => opts.threads = args.next().unwrap_or_default().parse()?,
            "--dump" => dump = args.next().map(PathBuf::from),
            // Cap the kernels' instruction set (A/B timing of the clones).
            "--isa" => match args.next().as_deref() {
                Some("avx2") => stairsense::polar::limit_isa(stairsense::polar::Isa::Avx2),
                Some("base") => stairsense::polar::limit_isa(stairsense::polar::Isa::Base),
                _ => stairsense::polar::limit_isa(stairsense::polar::Isa::Avx512),
            },
            _ => file = PathBuf::from(a),
        }
    }
    let img = load_png(&file, MosaicLayout::IMX250MZR)?;
    let raw = img.view()?;
    if let Some(dir) = dump {
        std::fs::create_dir_all(&dir)?;
        let mut p = PolarPipeline::new(PolarConfig::all(raw.width(), raw.height(), 1))?;
        for m in Method::ALL {
            let a = p.demosaic(&raw, m)?;
            let (w, h) = (a.width, a.height);
            for (k, deg) in [0, 45, 90, 135].iter().enumerate() {
                write_npy_f32(&dir.join(format!("{}_i{deg}.npy", m.name())), h, w, &a.planes[k])?;
            }
            if let Some((pr, _)) = p.last(m) {
                write_npy_f32(&dir.join(format!("{}_intensity.npy", m.name())), h, w, &pr.intensity)?;
                write_npy_f32(&dir.join(format!("{}_dop.npy", m.name())), h, w, &pr.dop)?;
                write_npy_f32(&dir.join(format!("{}_aop.npy", m.name())), h, w, &pr.aop)?;
            }
        }
    }
    let report = run_polar_bench(&raw, &opts)?;
    if json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print!("{report}");
    }
    Ok(())
}
