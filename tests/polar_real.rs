//! The real IMX250MZR frames in ../shared/data/imx250mzr (skipped with a
//! message when that directory is absent): PNG loading, the layout
//! self-check, and demosaic quality with the superpixel images as truth.

use std::path::PathBuf;

use stairsense::polar::io::load_png;
use stairsense::polar::layout_check::{check_layout, LayoutVerdict};
use stairsense::polar::measure::{measure_demosaic, mosaic_from_truth};
use stairsense::polar::{Method, PolarConfig, PolarPipeline, RawImage};
use stairsense_drivers::MosaicLayout;

fn data_dir() -> Option<PathBuf> {
    let d = std::env::var_os("STAIRSENSE_IMX250MZR_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/imx250mzr"));
    if d.join("camera_IMX250MZR.png").exists() {
        Some(d)
    } else {
        println!("SKIP: real IMX250MZR frames not found in {} (set STAIRSENSE_IMX250MZR_DIR)", d.display());
        None
    }
}

fn frames() -> Vec<(String, RawImage)> {
    let Some(d) = data_dir() else {
        return Vec::new();
    };
    ["camera_IMX250MZR.png", "polarizer_IMX250MZR.png"]
        .iter()
        .map(|n| (n.to_string(), load_png(&d.join(n), MosaicLayout::IMX250MZR).unwrap_or_else(|e| panic!("{n}: {e}"))))
        .collect()
}

/// Crops `dx` columns and `dy` rows off the top-left: an odd ROI offset.
fn crop(img: &RawImage, dx: usize, dy: usize) -> RawImage {
    let (w, h) = (img.width as usize, img.height as usize);
    let (nw, nh) = (w - 2 * dx.div_ceil(2).max(dx), h - 2 * dy.div_ceil(2).max(dy));
    let (nw, nh) = (nw - nw % 2, nh - nh % 2);
    let mut data = Vec::with_capacity(nw * nh);
    for y in dy..dy + nh {
        data.extend_from_slice(&img.data[y * w + dx..y * w + dx + nw]);
    }
    RawImage {
        data,
        width: nw as u32,
        height: nh as u32,
        format: img.format,
        layout: img.layout.adjusted(false, false, dx as u32, dy as u32),
    }
}

#[test]
fn layout_self_check_on_real_frames() {
    for (name, img) in frames() {
        assert_eq!((img.width, img.height), (2448, 2048));
        let view = img.view().unwrap();
        let r = check_layout(&view, MosaicLayout::IMX250MZR).unwrap();
        println!("{name}: verdict {:?}", r.verdict);
        println!(
            "  residuals diag {:.3} rows {:.3} cols {:.3}, flat DoP {:.4} ({} flat, {} edge superpixels)",
            r.residual_diag, r.residual_rows, r.residual_cols, r.flat_dop, r.flat_pixels, r.edge_pixels
        );
        for (l, s) in &r.scores {
            println!("  edge score {l}: {s:+.4}");
        }
        // The real mosaic has its orthogonal pairs on the diagonals.
        assert!(r.residual_diag < r.residual_rows.min(r.residual_cols), "{name}");
        assert_ne!(r.verdict, LayoutVerdict::NotOrthogonalDiagonals, "{name}");
        // A one-column ROI offset swaps the superpixel's columns: the check
        // must not call the old layout consistent.
        let shifted = crop(&img, 1, 0);
        let rs = check_layout(&shifted.view().unwrap(), MosaicLayout::IMX250MZR).unwrap();
        println!("  shifted by one column: {:?}, best {}", rs.verdict, rs.best);
        assert_ne!(rs.verdict, LayoutVerdict::NotOrthogonalDiagonals);
        if r.verdict == LayoutVerdict::Consistent {
            assert_ne!(rs.verdict, LayoutVerdict::Consistent, "{name}: shift not detected");
        }
    }
}

#[test]
fn demosaic_quality_on_real_frames() {
    for (name, img) in frames() {
        let view = img.view().unwrap();
        let (w, h) = (view.width(), view.height());
        let mut p = PolarPipeline::new(PolarConfig::all(w, h, 2)).unwrap();
        let sp = p.demosaic(&view, Method::Superpixel).unwrap().clone();
        // Superpixel images as (co-sited) truth at 1224x1024, sampled through the mosaic again.
        let tr: [&[f32]; 4] = std::array::from_fn(|a| sp.planes[a].as_slice());
        let raw = mosaic_from_truth(&tr, sp.width, sp.height, img.layout, img.format).unwrap();
        for m in [Method::Bilinear, Method::Newton] {
            let q = measure_demosaic(&tr, &raw.view().unwrap(), m, 4).unwrap();
            println!(
                "{name} {m:?}: PSNR {:.2} dB ({:.1}/{:.1}/{:.1}/{:.1}), DoP RMSE {:.4}, AoP MAE {:.2}° over {} px, false DoP {:.4}",
                q.psnr_mean_db, q.psnr_db[0], q.psnr_db[1], q.psnr_db[2], q.psnr_db[3], q.dop_rmse, q.aop_mae_deg, q.aop_pixels, q.false_dop_mean
            );
            assert!(q.psnr_mean_db > 25.0);
        }
    }
}
