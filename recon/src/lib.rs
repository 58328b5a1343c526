//! Issue 8: a metric surface of the staircase from polarization normals.
//!
//! Pure algorithms on preallocated planes (no I/O, no per-frame allocation in
//! steady state): stereo depth from the two polarization cameras, the azimuth
//! ambiguity resolved against stereo (eq. 19) and TOF (eq. 20), and the
//! corrected gradient field integrated to a surface. The daemon wires it in
//! `stairsense::recon`.
//!
//! Conventions: camera frame x right, y down, z forward (mm); normals face
//! the camera (n·ray < 0); planes are row-major over the ROI.

pub mod crease;
pub mod disambig;
pub mod geom;
pub mod gradnoise;
pub mod integrate;
pub mod nearest;
pub mod normals;
pub mod prior;
pub mod stereo;
pub mod surface;

pub use geom::{Pinhole, RigidTransform, Roi};

/// Why a reconstruction call was refused (never a panic).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReconError {
    #[error("{name}: expected {expected} elements, got {got}")]
    Size { name: &'static str, expected: usize, got: usize },
    #[error("ROI {width}x{height} at ({col0}, {row0}) does not fit a {image_width}x{image_height} image")]
    RoiOutside { col0: usize, row0: usize, width: usize, height: usize, image_width: usize, image_height: usize },
    #[error("window {inner:?} does not lie inside {outer:?}")]
    NotInside { inner: crate::geom::Roi, outer: crate::geom::Roi },
    #[error("ROI {width}x{height} too small (at least {min}x{min})")]
    RoiTooSmall { width: usize, height: usize, min: usize },
    #[error("bad parameter {name}: {value}")]
    Parameter { name: &'static str, value: f64 },
}

/// Checks a plane's length.
pub(crate) fn check_len(name: &'static str, expected: usize, got: usize) -> Result<(), ReconError> {
    if expected == got {
        Ok(())
    } else {
        Err(ReconError::Size { name, expected, got })
    }
}
