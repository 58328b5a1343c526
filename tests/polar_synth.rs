//! Demosaic quality and the layout check against the synthetic renderer's
//! noise-free truth (`stairsense_hw_mocks::synth`).

use stairsense::polar::layout_check::{check_layout, LayoutVerdict};
use stairsense::polar::{measure_demosaic, Method, RawView};
use stairsense_drivers::{MosaicLayout, PixelFormat};
use stairsense_hw_mocks::synth::{PolEye, PolRenderer, PolTruth, Scene, SceneModel, SynthConfig};

fn render(scene: Scene, format: PixelFormat, noise: bool) -> (Vec<u8>, PolTruth) {
    let cfg = SynthConfig { scene, seed: 3, pixel_format: format, noise, frames: 2, ..SynthConfig::default() };
    let model = SceneModel::build(&cfg).unwrap_or_else(|e| panic!("{e}"));
    let pol = PolRenderer::new(&model, PolEye::Left).unwrap_or_else(|e| panic!("{e}"));
    let mut raw = vec![0u8; pol.raw_len()];
    let mut truth = PolTruth::new(pol.width(), pol.height());
    pol.render(0, &mut raw, Some(&mut truth), None).unwrap_or_else(|e| panic!("{e}"));
    (raw, truth)
}

#[test]
fn demosaic_quality_against_synthetic_truth() {
    for (scene, format, noise) in
        [(Scene::Upstairs, PixelFormat::Mono12, false), (Scene::Upstairs, PixelFormat::Mono8, true)]
    {
        let (raw, truth) = render(scene, format, noise);
        let view = RawView::new(&raw, truth.width, truth.height, format, MosaicLayout::IMX250MZR).unwrap();
        let tr: [&[f32]; 4] = std::array::from_fn(|a| truth.intensity[a].as_slice());
        let mut psnr = Vec::new();
        for m in Method::ALL {
            let q = measure_demosaic(&tr, &view, m, 4).unwrap();
            println!(
                "{scene:?} {format} noise {noise} {m:?}: PSNR {:.2} dB, DoP RMSE {:.4}, AoP MAE {:.2}° ({} px), false DoP {:.4}",
                q.psnr_mean_db, q.dop_rmse, q.aop_mae_deg, q.aop_pixels, q.false_dop_mean
            );
            psnr.push(q.psnr_mean_db);
        }
        assert!(psnr[1] > psnr[0], "bilinear beats superpixel");
        assert!(psnr[2] > psnr[1] - 0.5, "newton no worse than bilinear");
        let r = check_layout(&view, MosaicLayout::IMX250MZR).unwrap();
        println!(
            "  layout check: {:?}, best {}, diag {:.2} rows {:.2} cols {:.2}, flat DoP {:.4}",
            r.verdict, r.best, r.residual_diag, r.residual_rows, r.residual_cols, r.flat_dop
        );
        assert_ne!(r.verdict, LayoutVerdict::NotOrthogonalDiagonals);
        assert!(!matches!(r.verdict, LayoutVerdict::Disagrees { .. }), "{:?}", r.verdict);
    }
}
