//! The detector's ROI (polarization products' pixels) in TOF pixels, for the
//! depth stage's `PixelRoi`. Both cameras look the same way (R ≈ I, a ~9 cm
//! offset), so the box is mapped through normalised image coordinates and
//! widened by a margin that covers the parallax at close range.

use stairsense_drivers::CameraModel;

use crate::depth::cloud::PixelRoi;

/// Maps `roi_px` (x0, y0, x1, y1 in the products' pixels, of a `pol_w`-wide
/// image of the `pol` camera) to TOF pixels, widened by `margin_frac` of the
/// TOF image size on each side and clipped. None when it is empty.
pub fn pol_roi_to_tof(
    roi_px: [f32; 4],
    pol: &CameraModel,
    pol_w: usize,
    tof: &CameraModel,
    margin_frac: f32,
) -> Option<PixelRoi> {
    // The products may be at another resolution than the camera model.
    let k = pol.width as f32 / pol_w.max(1) as f32;
    let to_tof = |u: f32, v: f32| {
        let x = (u * k - pol.cx as f32) / pol.fx as f32;
        let y = (v * k - pol.cy as f32) / pol.fy as f32;
        (tof.fx as f32 * x + tof.cx as f32, tof.fy as f32 * y + tof.cy as f32)
    };
    let (a, b) = (to_tof(roi_px[0], roi_px[1]), to_tof(roi_px[2], roi_px[3]));
    let (mx, my) = (margin_frac * tof.width as f32, margin_frac * tof.height as f32);
    let clip = |v: f32, hi: u32| v.clamp(0.0, hi as f32) as u32;
    let r = PixelRoi {
        col0: clip(a.0.min(b.0) - mx, tof.width),
        row0: clip(a.1.min(b.1) - my, tof.height),
        col1: clip(a.0.max(b.0) + mx, tof.width),
        row1: clip(a.1.max(b.1) + my, tof.height),
    };
    (r.col1 > r.col0 && r.row1 > r.row0).then_some(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam(w: u32, h: u32, f: f64) -> CameraModel {
        CameraModel { width: w, height: h, fx: f, fy: f, cx: w as f64 / 2.0, cy: h as f64 / 2.0, distortion: [0.0; 5] }
    }

    #[test]
    fn centre_maps_to_centre_and_clips() {
        let pol = cam(1224, 1024, 1846.0);
        let tof = cam(640, 480, 456.0);
        let r = pol_roi_to_tof([562.0, 462.0, 662.0, 562.0], &pol, 1224, &tof, 0.0).unwrap();
        assert!(r.col0 < 320 && r.col1 > 320 && r.row0 < 240 && r.row1 > 240, "{r:?}");
        // The whole pol image is a central part of the wider TOF view.
        let all = pol_roi_to_tof([0.0, 0.0, 1224.0, 1024.0], &pol, 1224, &tof, 0.0).unwrap();
        assert!(all.col0 > 0 && all.col1 < 640);
        let all = pol_roi_to_tof([0.0, 0.0, 1224.0, 1024.0], &pol, 1224, &tof, 0.5).unwrap();
        assert_eq!((all.col0, all.row0, all.col1, all.row1), (0, 0, 640, 480));
        assert!(pol_roi_to_tof([5.0, 5.0, 5.0, 9.0], &pol, 1224, &tof, 0.0).is_none());
    }
}
