//! The layout self-check on synthetic mosaics with known answers.

use stairsense::polar::layout_check::{check_layout, LayoutVerdict};
use stairsense::polar::stokes::intensities;
use stairsense::polar::RawView;
use stairsense_drivers::layout::Angle;
use stairsense_drivers::{MosaicLayout, PixelFormat};

const W: usize = 256;
const H: usize = 192;

/// A diffuse-looking disk: brighter than the background, DoP rising to the
/// rim, AoP radial (the normal's azimuth, from +x towards +y = image down).
/// `polarized = false` gives the same intensities with DoP 0.
fn disk_scene(polarized: bool) -> impl Fn(usize, usize) -> [f32; 4] {
    move |y, x| {
        let (dx, dy) = (x as f32 - W as f32 / 2.0, y as f32 - H as f32 / 2.0);
        let r = dx.hypot(dy) / 70.0;
        let (s0, dop) = if r < 1.0 { (3000.0, 0.05 + 0.3 * r * r) } else { (1000.0 + 3.0 * x as f32, 0.02) };
        let dop = if polarized { dop } else { 0.0 };
        let phi = dy.atan2(dx);
        intensities([s0, s0 * dop * (2.0 * phi).cos(), s0 * dop * (2.0 * phi).sin()])
    }
}

/// Mosaics `scene` with `cells[c]` = angle index at superpixel cell c, as Mono12.
fn mosaic(scene: &dyn Fn(usize, usize) -> [f32; 4], cells: [usize; 4]) -> Vec<u8> {
    let mut data = Vec::with_capacity(W * H * 2);
    for y in 0..H {
        for x in 0..W {
            let v = scene(y, x)[cells[((y & 1) << 1) | (x & 1)]].round().clamp(0.0, 4095.0) as u16;
            data.extend_from_slice(&v.to_le_bytes());
        }
    }
    data
}

fn cells(l: MosaicLayout) -> [usize; 4] {
    l.degrees().map(|d| Angle::from_degrees(d).map(|a| a.index()).unwrap_or(0))
}

#[test]
fn diffuse_disk_identifies_the_layout_up_to_what_is_identifiable() {
    let scene = disk_scene(true);
    for truth in MosaicLayout::all() {
        let data = mosaic(&scene, cells(truth));
        let view = RawView::new(&data, W as u32, H as u32, PixelFormat::Mono12, truth).unwrap();
        let r = check_layout(&view, truth).unwrap();
        assert!(r.residual_diag < 0.5 * r.residual_rows.min(r.residual_cols), "{truth}: {r:?}");
        assert_eq!(r.best, truth, "{truth}: scores {:?}", r.scores);
        assert_eq!(r.verdict, LayoutVerdict::Consistent, "{truth}: {r:?}");
        // Configured wrongly: a one-column ROI offset nobody accounted for.
        let wrong = truth.adjusted(false, false, 1, 0);
        let r = check_layout(&view, wrong).unwrap();
        assert_eq!(r.verdict, LayoutVerdict::Disagrees { estimated: truth }, "{truth}");
    }
}

#[test]
fn unpolarized_scene_is_inconclusive() {
    let data = mosaic(&disk_scene(false), cells(MosaicLayout::IMX250MZR));
    let view = RawView::new(&data, W as u32, H as u32, PixelFormat::Mono12, MosaicLayout::IMX250MZR).unwrap();
    let r = check_layout(&view, MosaicLayout::IMX250MZR).unwrap();
    assert!(matches!(r.verdict, LayoutVerdict::Inconclusive { .. }), "{r:?}");
}

#[test]
fn orthogonal_pairs_on_rows_are_caught() {
    // 0/90 on the top row, 45/135 on the bottom: no valid MosaicLayout.
    let data = mosaic(&disk_scene(true), [0, 2, 1, 3]);
    let view = RawView::new(&data, W as u32, H as u32, PixelFormat::Mono12, MosaicLayout::IMX250MZR).unwrap();
    let r = check_layout(&view, MosaicLayout::IMX250MZR).unwrap();
    assert_eq!(r.verdict, LayoutVerdict::NotOrthogonalDiagonals, "{r:?}");
}
