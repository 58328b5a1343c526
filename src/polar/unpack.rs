//! Unpacking raw payloads into u16 working data, row by row (so row bands can
//! run in parallel). Mono8 kernels read bytes directly and skip this stage.

use stairsense_drivers::PixelFormat;

use super::error::PolarError;
use super::raw::{max_code, RawView};

/// Unpacks the whole frame into `out` (`width*height` values).
pub fn unpack(raw: &RawView<'_>, out: &mut [u16]) -> Result<(), PolarError> {
    let n = raw.width() * raw.height();
    if out.len() != n {
        return Err(PolarError::OutputSize { expected: n, got: out.len() });
    }
    unpack_rows(raw, 0, out);
    Ok(())
}

/// Unpacks rows `row0..` into `out`, whose length (a multiple of the width)
/// says how many rows. Rows past the frame are left untouched.
pub fn unpack_rows(raw: &RawView<'_>, row0: usize, out: &mut [u16]) {
    let w = raw.width();
    let rb = raw.format().row_bytes(w as u32) as usize;
    let mask = max_code(raw.format());
    for (i, dst) in out.chunks_exact_mut(w).enumerate() {
        let r = row0 + i;
        let Some(src) = raw.data().get(r * rb..(r + 1) * rb) else {
            return;
        };
        unpack_row(raw.format(), src, dst, mask);
    }
}

/// One row. `src` is exactly one row of the payload; `mask` clears bits
/// above the format's depth (Mono10/12 promise zeros there, but a misconfigured
/// device must not push values past the saturation threshold).
#[inline]
pub fn unpack_row(format: PixelFormat, src: &[u8], dst: &mut [u16], mask: u16) {
    match format {
        PixelFormat::Mono8 => {
            for (d, s) in dst.iter_mut().zip(src) {
                *d = u16::from(*s);
            }
        }
        PixelFormat::Mono10 | PixelFormat::Mono12 | PixelFormat::Mono16 | PixelFormat::Coord3dC16 => {
            for (d, s) in dst.iter_mut().zip(src.chunks_exact(2)) {
                *d = u16::from_le_bytes([s[0], s[1]]) & mask;
            }
        }
        PixelFormat::Mono12Packed => {
            for (d, s) in dst.chunks_exact_mut(2).zip(src.chunks_exact(3)) {
                let (b0, b1, b2) = (u16::from(s[0]), u16::from(s[1]), u16::from(s[2]));
                d[0] = (b0 << 4) | (b1 & 0x0F);
                d[1] = (b2 << 4) | (b1 >> 4);
            }
        }
        PixelFormat::Mono12p => {
            for (d, s) in dst.chunks_exact_mut(2).zip(src.chunks_exact(3)) {
                let (b0, b1, b2) = (u16::from(s[0]), u16::from(s[1]), u16::from(s[2]));
                d[0] = b0 | ((b1 & 0x0F) << 8);
                d[1] = (b1 >> 4) | (b2 << 4);
            }
        }
    }
}

/// Packs 12-bit values as GigE Mono12Packed (for tests and mocks).
pub fn pack_mono12packed(px: &[u16]) -> Vec<u8> {
    let mut out = Vec::with_capacity(px.len() / 2 * 3);
    for p in px.chunks_exact(2) {
        let (p0, p1) = (p[0] & 0xFFF, p[1] & 0xFFF);
        out.push((p0 >> 4) as u8);
        out.push(((p0 & 0xF) | ((p1 & 0xF) << 4)) as u8);
        out.push((p1 >> 4) as u8);
    }
    out
}

/// Packs 12-bit values as GenICam Mono12p, LSB first (for tests and mocks).
pub fn pack_mono12p(px: &[u16]) -> Vec<u8> {
    let mut out = Vec::with_capacity(px.len() / 2 * 3);
    for p in px.chunks_exact(2) {
        let (p0, p1) = (p[0] & 0xFFF, p[1] & 0xFFF);
        out.push((p0 & 0xFF) as u8);
        out.push(((p0 >> 8) | ((p1 & 0xF) << 4)) as u8);
        out.push((p1 >> 4) as u8);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use stairsense_drivers::MosaicLayout;

    const L: MosaicLayout = MosaicLayout::IMX250MZR;

    fn view(data: &[u8], w: u32, h: u32, f: PixelFormat) -> Result<RawView<'_>, PolarError> {
        RawView::new(data, w, h, f, L)
    }

    fn pattern(n: usize, bits: u32) -> Vec<u16> {
        (0..n).map(|i| ((i * 2654435761usize) >> 7) as u16 & ((1u32 << bits) - 1) as u16).collect()
    }

    #[test]
    fn mono8() {
        let data: Vec<u8> = (0..24).map(|i| i as u8 * 10).collect();
        let mut out = vec![0u16; 24];
        unpack(&view(&data, 6, 4, PixelFormat::Mono8).unwrap(), &mut out).unwrap();
        assert_eq!(out, data.iter().map(|&b| u16::from(b)).collect::<Vec<_>>());
    }

    #[test]
    fn mono10_mono12_le() {
        for (f, bits) in [(PixelFormat::Mono10, 10), (PixelFormat::Mono12, 12), (PixelFormat::Mono16, 16)] {
            let px = pattern(32, bits);
            let data: Vec<u8> = px.iter().flat_map(|p| p.to_le_bytes()).collect();
            let mut out = vec![0u16; 32];
            unpack(&view(&data, 8, 4, f).unwrap(), &mut out).unwrap();
            assert_eq!(out, px, "{f}");
        }
        // Garbage above bit 11 is masked off.
        let data: Vec<u8> = [0xFFFFu16; 16].iter().flat_map(|p| p.to_le_bytes()).collect();
        let mut out = vec![0u16; 16];
        unpack(&view(&data, 4, 4, PixelFormat::Mono12).unwrap(), &mut out).unwrap();
        assert!(out.iter().all(|&v| v == 4095));
    }

    #[test]
    fn mono12packed_known_bytes() {
        // p0 = 0xABC, p1 = 0x123 -> 0xAB, 0x3C, 0x12
        let mut data = Vec::new();
        for _ in 0..8 {
            data.extend_from_slice(&[0xAB, 0x3C, 0x12]);
        }
        let mut out = vec![0u16; 16];
        unpack(&view(&data, 4, 4, PixelFormat::Mono12Packed).unwrap(), &mut out).unwrap();
        assert!(out.chunks(2).all(|p| p == [0xABC, 0x123]));
        let px = pattern(64, 12);
        let mut out = vec![0u16; 64];
        let packed = pack_mono12packed(&px);
        unpack(&view(&packed, 8, 8, PixelFormat::Mono12Packed).unwrap(), &mut out).unwrap();
        assert_eq!(out, px);
    }

    #[test]
    fn mono12p_known_bytes() {
        // p0 = 0xABC, p1 = 0x123 -> 0xBC, 0x3A, 0x12
        let mut data = Vec::new();
        for _ in 0..8 {
            data.extend_from_slice(&[0xBC, 0x3A, 0x12]);
        }
        let mut out = vec![0u16; 16];
        unpack(&view(&data, 4, 4, PixelFormat::Mono12p).unwrap(), &mut out).unwrap();
        assert!(out.chunks(2).all(|p| p == [0xABC, 0x123]));
        let px = pattern(64, 12);
        let mut out = vec![0u16; 64];
        let packed = pack_mono12p(&px);
        unpack(&view(&packed, 8, 8, PixelFormat::Mono12p).unwrap(), &mut out).unwrap();
        assert_eq!(out, px);
    }

    #[test]
    fn bad_input_is_an_error() {
        let d = vec![0u8; 16];
        assert!(matches!(
            view(&d[..15], 4, 4, PixelFormat::Mono8),
            Err(PolarError::PayloadSize { expected: 16, got: 15, .. })
        ));
        let long = vec![0u8; 17];
        assert!(matches!(view(&long, 4, 4, PixelFormat::Mono8), Err(PolarError::PayloadSize { .. })));
        assert!(matches!(view(&d, 5, 4, PixelFormat::Mono8), Err(PolarError::BadDimensions { .. })));
        assert!(matches!(view(&d, 4, 3, PixelFormat::Mono8), Err(PolarError::BadDimensions { .. })));
        assert!(matches!(view(&d, 2, 2, PixelFormat::Mono8), Err(PolarError::BadDimensions { .. })));
        assert!(matches!(view(&d, 0, 0, PixelFormat::Mono8), Err(PolarError::BadDimensions { .. })));
        assert!(matches!(view(&[0u8; 32], 4, 4, PixelFormat::Coord3dC16), Err(PolarError::UnsupportedFormat(_))));
        assert!(matches!(
            view(&[0u8; 23], 4, 4, PixelFormat::Mono12p),
            Err(PolarError::PayloadSize { expected: 24, .. })
        ));
        assert!(matches!(view(&[0u8; 25], 4, 4, PixelFormat::Mono12Packed), Err(PolarError::PayloadSize { .. })));
        assert!(matches!(view(&[0u8; 31], 4, 4, PixelFormat::Mono12), Err(PolarError::PayloadSize { .. })));
        let v = view(&d, 4, 4, PixelFormat::Mono8).unwrap();
        assert!(matches!(unpack(&v, &mut [0u16; 15]), Err(PolarError::OutputSize { .. })));
        // Huge declared sizes do not overflow.
        assert!(view(&d, u32::MAX - 1, u32::MAX - 1, PixelFormat::Mono16).is_err());
    }
}
