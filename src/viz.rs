//! Small raster helpers for pictures a person looks at: colour maps, line
//! drawing, PNG output. Not on the hot path.

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

/// Why a picture could not be written.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{path}: PNG encoding failed: {source}")]
    Png { path: String, source: png::EncodingError },
}

/// An 8-bit RGB image.
#[derive(Debug, Clone)]
pub struct Rgb {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

impl Rgb {
    pub fn from_gray(width: usize, height: usize, gray: &[u8]) -> Rgb {
        Rgb { width, height, data: gray.iter().flat_map(|g| [*g, *g, *g]).collect() }
    }

    pub fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            let i = 3 * (y as usize * self.width + x as usize);
            self.data[i..i + 3].copy_from_slice(&c);
        }
    }

    /// A line of `thickness` px from a to b (DDA).
    pub fn line(&mut self, a: [f64; 2], b: [f64; 2], c: [u8; 3], thickness: i64) {
        let steps = ((b[0] - a[0]).abs().max((b[1] - a[1]).abs()).ceil() as i64).clamp(1, 100_000);
        for s in 0..=steps {
            let t = s as f64 / steps as f64;
            let x = (a[0] + t * (b[0] - a[0])).round() as i64;
            let y = (a[1] + t * (b[1] - a[1])).round() as i64;
            for dy in -thickness / 2..=thickness / 2 {
                for dx in -thickness / 2..=thickness / 2 {
                    self.put(x + dx, y + dy, c);
                }
            }
        }
    }

    pub fn rect(&mut self, r: [f64; 4], c: [u8; 3], thickness: i64) {
        let [x0, y0, x1, y1] = r;
        self.line([x0, y0], [x1, y0], c, thickness);
        self.line([x1, y0], [x1, y1], c, thickness);
        self.line([x1, y1], [x0, y1], c, thickness);
        self.line([x0, y1], [x0, y0], c, thickness);
    }

    pub fn write_png(&self, path: &Path) -> Result<(), VizError> {
        write_png(path, self.width, self.height, png::ColorType::Rgb, &self.data)
    }
}

/// Writes 8-bit gray or RGB pixels as a PNG.
pub fn write_png(path: &Path, width: usize, height: usize, color: png::ColorType, data: &[u8]) -> Result<(), VizError> {
    let p = path.display().to_string();
    let file = File::create(path).map_err(|source| VizError::Io { path: p.clone(), source })?;
    let mut enc = png::Encoder::new(BufWriter::new(file), width as u32, height as u32);
    enc.set_color(color);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_compression(png::Compression::Fast);
    let mut w = enc.write_header().map_err(|source| VizError::Png { path: p.clone(), source })?;
    w.write_image_data(data).map_err(|source| VizError::Png { path: p, source })
}

/// The Turbo colour map (Mikhailov 2019), by its published polynomial fit.
pub fn turbo(t: f64) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0);
    let r =
        0.13572138 + t * (4.61539260 + t * (-42.66032258 + t * (132.13108234 + t * (-152.94239396 + t * 59.28637943))));
    let g = 0.09140261 + t * (2.19418839 + t * (4.84296658 + t * (-14.18503333 + t * (4.27729857 + t * 2.82956604))));
    let b =
        0.10667330 + t * (12.64194608 + t * (-60.58204836 + t * (110.36276771 + t * (-89.90310912 + t * 27.34824973))));
    [r, g, b].map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
}

/// Colour-maps u16 depth in mm over [near, far]; 0 (no return) is black.
pub fn depth_to_rgb(width: usize, height: usize, depth_mm: &[u16], near_mm: f64, far_mm: f64) -> Rgb {
    let mut data = Vec::with_capacity(width * height * 3);
    for &d in depth_mm.iter().take(width * height) {
        let c = if d == 0 { [0, 0, 0] } else { turbo((d as f64 - near_mm) / (far_mm - near_mm).max(1.0)) };
        data.extend_from_slice(&c);
    }
    data.resize(width * height * 3, 0);
    Rgb { width, height, data }
}

/// Scales values to 8 bits between the given percentiles of the finite data.
pub fn normalize_to_u8(values: &[f32], lo_pct: f64, hi_pct: f64) -> Vec<u8> {
    let mut v: Vec<f32> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return vec![0; values.len()];
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let at = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    let (lo, hi) = (at(lo_pct), at(hi_pct));
    let span = (hi - lo).max(f32::EPSILON);
    values
        .iter()
        .map(|x| if x.is_finite() { (((x - lo) / span).clamp(0.0, 1.0) * 255.0).round() as u8 } else { 0 })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn turbo_ends_and_lines_stay_in_bounds() {
        assert_eq!(turbo(0.0), [35, 23, 27]);
        let mut img = Rgb::from_gray(10, 10, &[0; 100]);
        img.line([-5.0, -5.0], [20.0, 20.0], [255, 0, 0], 3);
        assert_eq!(&img.data[0..3], &[255, 0, 0]);
    }
}
