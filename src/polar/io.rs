//! File I/O kept out of the algorithm modules: raw PNG in, .npy out.

use std::io::Write;
use std::path::Path;

use stairsense_drivers::{MosaicLayout, PixelFormat};

use super::error::PolarError;
use super::raw::RawImage;

fn io_err(path: &Path, e: impl std::fmt::Display) -> PolarError {
    PolarError::Io(format!("{}: {e}", path.display()))
}

/// Loads a single-channel raw mosaic PNG: 8-bit → Mono8, 16-bit → Mono16
/// (PNG is big-endian; the payload becomes little-endian like a camera's).
pub fn load_png(path: &Path, layout: MosaicLayout) -> Result<RawImage, PolarError> {
    let bytes = std::fs::read(path).map_err(|e| io_err(path, e))?;
    decode_png(&bytes, layout).map_err(|e| io_err(path, e))
}

/// `load_png` from bytes in memory.
pub fn decode_png(bytes: &[u8], layout: MosaicLayout) -> Result<RawImage, PolarError> {
    let mut dec = png::Decoder::new(bytes);
    dec.set_transformations(png::Transformations::IDENTITY);
    let mut reader = dec.read_info().map_err(|e| PolarError::Io(e.to_string()))?;
    let mut buf = vec![0u8; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).map_err(|e| PolarError::Io(e.to_string()))?;
    if info.color_type != png::ColorType::Grayscale {
        return Err(PolarError::Io(format!(
            "raw mosaic PNG must be single-channel grayscale, not {:?}",
            info.color_type
        )));
    }
    let (w, h) = (info.width, info.height);
    buf.truncate(info.buffer_size());
    let (data, format) = match info.bit_depth {
        png::BitDepth::Eight => (buf, PixelFormat::Mono8),
        png::BitDepth::Sixteen => {
            let mut d = buf;
            for p in d.chunks_exact_mut(2) {
                p.swap(0, 1);
            }
            (d, PixelFormat::Mono16)
        }
        other => return Err(PolarError::Io(format!("unsupported PNG bit depth {other:?}"))),
    };
    let img = RawImage { data, width: w, height: h, format, layout };
    img.view()?;
    Ok(img)
}

/// Writes a C-order little-endian f32 array of shape (height, width) as .npy.
pub fn write_npy_f32(path: &Path, height: usize, width: usize, data: &[f32]) -> Result<(), PolarError> {
    if data.len() != height * width {
        return Err(PolarError::OutputSize { expected: height * width, got: data.len() });
    }
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({height}, {width}), }}");
    // Magic (6) + version (2) + header length (2) + header, padded to 64 with '\n' last.
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + data.len() * 4);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    let mut f = std::fs::File::create(path).map_err(|e| io_err(path, e))?;
    f.write_all(&out).map_err(|e| io_err(path, e))
}
