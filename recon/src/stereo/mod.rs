//! Stereo depth from the two polarization cameras' intensity images
//! (issue 8, the binocular depth the paper's eq. 19 corrects the azimuth
//! against).
//!
//! Pipeline: rectification from the rig calibration (Fusiello-style common
//! orientation, LUTs built once) → census transform → semi-global matching
//! (4 or 8 paths, P2 adapted to the intensity gradient) → winner-take-all
//! with sub-pixel refinement, uniqueness ratio, left–right check and a
//! small-region filter → depth (z, mm), hole mask and optional normals in the
//! left camera's *original* pixel grid, restricted to an ROI.
//!
//! Matching runs at `1/downscale` of the angle-image resolution (default ½):
//! the reconstruction only needs stereo coarse enough to pick the azimuth sign
//! and to fill holes; the ½ grid cuts the work about 8× against full
//! resolution (¼ of the pixels, ½ of the disparities).
//!
//! Use: `Rectification::new(left, right, right_from_left, 2)` once per rig,
//! `StereoMatcher::new(rect, params, max_roi_w, max_roi_h, max_disparities)`
//! and `StereoDepth::new(max_roi_w, max_roi_h)` once, then per frame
//! `matcher.compute_into(left_plane, right_plane, roi, range, &mut depth)`
//! with `range = matcher.disparity_range(near_mm, far_mm)?`, or better
//! `matcher.tof_disparity_range(tof_near_mm, tof_far_mm, 0.15)?` from the
//! ROI's TOF depth band (the census, SGM and WTA costs are proportional to
//! the disparity count, padded to a multiple of 16). `compute_into` allocates nothing when called from inside a rayon
//! pool (`ThreadPool::install`); called from outside, rayon's own global
//! queue allocates a block every 63 injected jobs.

mod cost;
mod depth;
mod filter;
mod matcher;
mod rectify;
mod sgm;

pub use depth::StereoDepth;
pub use matcher::{RectDisparity, StereoMatcher, StereoStats};
pub use rectify::{Rectification, RectifiedPinhole};

use nalgebra::Vector3;

/// A pinhole camera with Brown–Conrady distortion (OpenCV order k1, k2, p1,
/// p2, k3); x right, y down, z forward, pixel centres at integer coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pinhole {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub distortion: [f64; 5],
}

impl Pinhole {
    /// Applies the distortion to a normalised point (x/z, y/z).
    pub fn distort(&self, x: f64, y: f64) -> [f64; 2] {
        let [k1, k2, p1, p2, k3] = self.distortion;
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        [
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        ]
    }

    /// Removes the distortion from a normalised point (Gauss–Newton on the
    /// forward model: fixed-point iteration diverges for strong barrel lenses).
    pub fn undistort(&self, xd: f64, yd: f64) -> [f64; 2] {
        if self.distortion == [0.0; 5] {
            return [xd, yd];
        }
        let (mut x, mut y) = (xd, yd);
        for _ in 0..30 {
            let [fx, fy] = self.distort(x, y);
            let (ex, ey) = (fx - xd, fy - yd);
            if ex.abs() < 1e-14 && ey.abs() < 1e-14 {
                break;
            }
            // Numerical Jacobian: distortion is smooth and this runs once per LUT entry.
            let h = 1e-7;
            let [ax, ay] = self.distort(x + h, y);
            let [bx, by] = self.distort(x, y + h);
            let (j00, j10, j01, j11) = ((ax - fx) / h, (ay - fy) / h, (bx - fx) / h, (by - fy) / h);
            let det = j00 * j11 - j01 * j10;
            if det.abs() < 1e-12 {
                break;
            }
            x -= (j11 * ex - j01 * ey) / det;
            y -= (-j10 * ex + j00 * ey) / det;
        }
        [x, y]
    }

    /// Projects a camera-frame point (mm) to distorted pixel coordinates.
    pub fn project_px(&self, p: &Vector3<f64>) -> Option<[f64; 2]> {
        if p.z <= 0.0 {
            return None;
        }
        let [xd, yd] = self.distort(p.x / p.z, p.y / p.z);
        Some([self.fx * xd + self.cx, self.fy * yd + self.cy])
    }

    /// The undistorted ray (z = 1) through pixel (u, v).
    pub fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        let [x, y] = self.undistort((u - self.cx) / self.fx, (v - self.cy) / self.fy);
        Vector3::new(x, y, 1.0)
    }

    fn check(&self, which: &'static str) -> Result<(), StereoError> {
        let ok = self.width >= 8
            && self.height >= 8
            && self.fx.is_finite()
            && self.fy.is_finite()
            && self.fx > 0.0
            && self.fy > 0.0
            && self.cx.is_finite()
            && self.cy.is_finite()
            && self.distortion.iter().all(|k| k.is_finite());
        if ok {
            Ok(())
        } else {
            Err(StereoError::BadCamera(which))
        }
    }
}

/// A rectangle of the left camera's original image, pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Roi {
    pub x: u32,
    pub y: u32,
    pub width: u32,
    pub height: u32,
}

impl Roi {
    pub fn len(&self) -> usize {
        self.width as usize * self.height as usize
    }

    pub fn is_empty(&self) -> bool {
        self.width == 0 || self.height == 0
    }
}

/// The disparity search range on the matching grid, `min_px..=max_px`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DisparityRange {
    pub min_px: u32,
    pub max_px: u32,
}

impl DisparityRange {
    pub fn count(&self) -> usize {
        (self.max_px - self.min_px + 1) as usize
    }
}

/// How many SGM aggregation paths.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SgmPaths {
    /// Horizontal and vertical.
    Four,
    /// Plus the four diagonals.
    Eight,
}

/// How the integer disparity is refined.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Subpixel {
    Parabola,
    /// Symmetric V fit: less biased towards integers for census costs.
    Equiangular,
}

/// Matching parameters; `Default` is what meets the budget on the synth rig.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StereoParams {
    /// Box blur (matching-grid pixels) before the census: 0 = none. Noise
    /// otherwise decides the census bits on weakly textured surfaces.
    pub prefilter_radius_px: u32,
    /// Census window radius: 2 (5×5) or 3 (7×7).
    pub census_radius: u32,
    /// SGM penalty for a ±1 disparity change between neighbours.
    pub p1: u16,
    /// SGM penalty for a larger jump, before the gradient adaptation.
    pub p2: u16,
    /// P2 / (1 + |ΔI| / (this × intensity range)): jumps are cheaper across edges.
    pub p2_gradient_frac: f32,
    pub paths: SgmPaths,
    pub subpixel: Subpixel,
    /// Radius of the box of raw census costs the sub-pixel fit uses (0: the
    /// aggregated SGM costs, which P1 biases towards integer disparities).
    pub subpixel_radius_px: u32,
    /// The second-best aggregated cost (|Δd| > 1) must exceed the best by this many percent.
    pub uniqueness_percent: u32,
    /// Left–right agreement, matching-grid pixels.
    pub lr_max_diff_px: u32,
    /// Connected regions (|Δd| ≤ `speckle_max_diff_px`) smaller than this are holes.
    pub min_region_px: u32,
    pub speckle_max_diff_px: f32,
    /// Extra matching-grid pixels around the ROI so that SGM paths have run in.
    pub aggregation_margin_px: u32,
    /// Radius (original pixels) of the point averaging behind the normals; 0: no normals.
    pub normals_radius_px: u32,
}

impl Default for StereoParams {
    fn default() -> Self {
        StereoParams {
            prefilter_radius_px: 0,
            census_radius: 3,
            p1: 8,
            p2: 96,
            p2_gradient_frac: 0.05,
            paths: SgmPaths::Eight,
            subpixel: Subpixel::Equiangular,
            subpixel_radius_px: 2,
            uniqueness_percent: 5,
            lr_max_diff_px: 1,
            min_region_px: 60,
            speckle_max_diff_px: 1.0,
            aggregation_margin_px: 12,
            normals_radius_px: 8,
        }
    }
}

/// Why stereo could not run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StereoError {
    #[error("camera model {0} is invalid (size, focal length or distortion)")]
    BadCamera(&'static str),
    #[error("the stereo baseline is degenerate ({baseline_mm} mm)")]
    BadBaseline { baseline_mm: f64 },
    #[error("downscale must be 1..=4, got {0}")]
    BadDownscale(u32),
    #[error("parameter {0} is out of range")]
    BadParameter(&'static str),
    #[error("plane {name} holds {got} values, expected {expected}")]
    PlaneSize { name: &'static str, expected: usize, got: usize },
    #[error("ROI {roi:?} is empty or outside the {width}×{height} image")]
    RoiOutOfBounds { roi: Roi, width: u32, height: u32 },
    #[error("ROI {roi:?} needs a larger matcher than it was built for")]
    RoiTooLarge { roi: Roi },
    #[error("depth range {near_mm}..{far_mm} mm gives no disparity")]
    EmptyDisparityRange { near_mm: f64, far_mm: f64 },
    #[error("disparity range {min_px}..={max_px} needs at least 3 disparities")]
    BadDisparityRange { min_px: u32, max_px: u32 },
    #[error("disparity range {min_px}..={max_px} exceeds the matcher's {capacity}")]
    DisparityRangeTooLarge { min_px: u32, max_px: u32, capacity: u32 },
}
