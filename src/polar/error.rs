//! Typed errors of the polarization core. Bad input never panics: it ends here.

use stairsense_drivers::PixelFormat;

/// Why a frame or a configuration was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PolarError {
    #[error("payload is {got} bytes, but {width}x{height} {format} needs exactly {expected}")]
    PayloadSize { width: usize, height: usize, format: PixelFormat, expected: usize, got: usize },
    #[error("{width}x{height} is not a valid mosaic size (need even dimensions of at least 4x4)")]
    BadDimensions { width: usize, height: usize },
    #[error("pixel format {0} does not carry a polarizer mosaic")]
    UnsupportedFormat(PixelFormat),
    #[error("the frame has no mosaic layout (not a polarization stream)")]
    NoLayout,
    #[error("frame is {got_w}x{got_h}, but the pipeline was set up for {want_w}x{want_h}")]
    SizeMismatch { want_w: usize, want_h: usize, got_w: usize, got_h: usize },
    #[error("output buffer holds {got} elements, {expected} needed")]
    OutputSize { expected: usize, got: usize },
    #[error("refractive index {0} outside (1, 3]")]
    BadRefractiveIndex(f32),
    #[error("thread count must be at least 1")]
    NoThreads,
    #[error("could not start a worker thread: {0}")]
    Spawn(String),
    #[error("{0} is not enabled in the pipeline configuration")]
    NotConfigured(&'static str),
    #[error("{0}")]
    Io(String),
}
