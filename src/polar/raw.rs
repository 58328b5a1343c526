//! A raw mosaic frame as bytes plus the geometry needed to read it.
//!
//! Validation happens once, here, so the kernels can index without checks
//! that could fail: a `RawView` always has a payload of exactly the declared
//! size, even dimensions of at least 4×4, and a mosaic-capable format.

use stairsense_drivers::{FrameMeta, MosaicLayout, PixelFormat};

use super::error::PolarError;

/// Formats that can carry a polarizer mosaic (Coord3D_C16 is TOF depth).
pub fn is_mosaic_format(f: PixelFormat) -> bool {
    !matches!(f, PixelFormat::Coord3dC16)
}

/// A borrowed, validated raw mosaic.
#[derive(Debug, Clone, Copy)]
pub struct RawView<'a> {
    data: &'a [u8],
    width: usize,
    height: usize,
    format: PixelFormat,
    layout: MosaicLayout,
}

impl<'a> RawView<'a> {
    /// Checks format, size and payload length; never panics.
    pub fn new(
        data: &'a [u8],
        width: u32,
        height: u32,
        format: PixelFormat,
        layout: MosaicLayout,
    ) -> Result<Self, PolarError> {
        let (w, h) = (width as usize, height as usize);
        if !is_mosaic_format(format) {
            return Err(PolarError::UnsupportedFormat(format));
        }
        if w < 4 || h < 4 || w % 2 != 0 || h % 2 != 0 {
            return Err(PolarError::BadDimensions { width: w, height: h });
        }
        let expected = format.payload_len(width, height).ok_or(PolarError::BadDimensions { width: w, height: h })?;
        if data.len() != expected {
            return Err(PolarError::PayloadSize { width: w, height: h, format, expected, got: data.len() });
        }
        Ok(RawView { data, width: w, height: h, format, layout })
    }

    /// A view of a driver frame; the layout comes from the frame's metadata.
    pub fn from_frame(meta: &FrameMeta, data: &'a [u8]) -> Result<Self, PolarError> {
        let layout = meta.layout.ok_or(PolarError::NoLayout)?;
        RawView::new(data, meta.width, meta.height, meta.pixel_format, layout)
    }

    pub fn data(&self) -> &'a [u8] {
        self.data
    }
    pub fn width(&self) -> usize {
        self.width
    }
    pub fn height(&self) -> usize {
        self.height
    }
    pub fn format(&self) -> PixelFormat {
        self.format
    }
    pub fn layout(&self) -> MosaicLayout {
        self.layout
    }
    /// Largest code value the format can hold (255 for Mono8, 4095 for 12 bit).
    pub fn max_value(&self) -> u16 {
        max_code(self.format)
    }
}

/// Largest code of a format's significant bits.
pub fn max_code(format: PixelFormat) -> u16 {
    ((1u32 << format.significant_bits()) - 1) as u16
}

/// An owned raw mosaic (e.g. loaded from a PNG for the bench).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawImage {
    pub data: Vec<u8>,
    pub width: u32,
    pub height: u32,
    pub format: PixelFormat,
    pub layout: MosaicLayout,
}

impl RawImage {
    /// Validates and borrows.
    pub fn view(&self) -> Result<RawView<'_>, PolarError> {
        RawView::new(&self.data, self.width, self.height, self.format, self.layout)
    }
}
