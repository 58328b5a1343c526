//! What the `detect` command reads: a pol_left frame of a dump (decoded
//! with the polar core's superpixel chain, as the daemon's products are), or
//! a PNG taken as the detector's grey image as it is.

use std::path::{Path, PathBuf};

use stairsense_drivers::dump::{DumpError, DumpReader, DumpRecord, FrameTruth};
use stairsense_drivers::StreamId;

use crate::polar::{self, Method, PolarConfig, PolarPipeline, RawView};

/// Why an input could not be read.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    #[error(transparent)]
    Dump(#[from] DumpError),
    #[error(transparent)]
    Polar(#[from] polar::PolarError),
    #[error("{path}: frame {frame} not found: the dump has {available} pol_left frames")]
    NoSuchFrame { path: PathBuf, frame: u64, available: u64 },
    #[error("{path}: {detail}")]
    Image { path: PathBuf, detail: String },
}

/// One frame's planes.
#[derive(Debug, Clone)]
pub enum FramePlanes {
    Polar { width: usize, height: usize, intensity: Vec<f32>, dop: Vec<f32>, max_code: f32 },
    Gray { width: usize, height: usize, gray: Vec<f32> },
}

impl FramePlanes {
    pub fn as_input(&self) -> super::PlaneInput<'_> {
        match self {
            FramePlanes::Polar { width, height, intensity, dop, max_code } => {
                super::PlaneInput::Polar { width: *width, height: *height, intensity, dop, max_code: *max_code }
            }
            FramePlanes::Gray { width, height, gray } => {
                super::PlaneInput::Gray { width: *width, height: *height, gray }
            }
        }
    }
}

/// A dump frame with its truth, if the dump has any.
#[derive(Debug, Clone)]
pub struct DumpFrame {
    pub planes: FramePlanes,
    pub truth: Option<FrameTruth>,
}

/// Decodes pol_left frame `frame` of an opened dump into superpixel products.
pub fn dump_frame(reader: &DumpReader, frame: u64) -> Result<DumpFrame, InputError> {
    let available = reader.info().streams.get(&StreamId::PolLeft).map_or(0, |s| s.frames);
    let mut index = 0u64;
    let mut found = None;
    let mut truth = None;
    let mut cur = reader.cursor();
    while let Some(rec) = cur.next() {
        match rec? {
            DumpRecord::Frame { meta, data } if meta.stream == StreamId::PolLeft => {
                if index == frame {
                    found = Some((meta, data.to_vec()));
                }
                index += 1;
            }
            DumpRecord::Truth(t) if t.frame == frame => truth = Some(t),
            _ => {}
        }
    }
    let (meta, data) = found.ok_or(InputError::NoSuchFrame { path: reader.path().to_path_buf(), frame, available })?;
    let raw = RawView::from_frame(&meta, &data)?;
    let mut cfg = PolarConfig::all(raw.width(), raw.height(), 1);
    (cfg.bilinear, cfg.newton, cfg.keep_angles) = (false, false, false);
    let mut pipe = PolarPipeline::new(cfg)?;
    let p = pipe.process(&raw, Method::Superpixel)?;
    let max_code = polar::raw::max_code(meta.pixel_format) as f32;
    Ok(DumpFrame {
        planes: FramePlanes::Polar {
            width: p.width,
            height: p.height,
            intensity: p.intensity.clone(),
            dop: p.dop.clone(),
            max_code,
        },
        truth,
    })
}

/// Reads a PNG (grey or colour, 8 or 16 bit) as a grey image in [0, 1].
pub fn png_gray(path: &Path) -> Result<FramePlanes, InputError> {
    let bad = |detail: String| InputError::Image { path: path.to_path_buf(), detail };
    let file = std::fs::File::open(path).map_err(|e| bad(e.to_string()))?;
    let mut dec = png::Decoder::new(std::io::BufReader::new(file));
    dec.set_transformations(png::Transformations::EXPAND);
    let mut r = dec.read_info().map_err(|e| bad(format!("not a PNG: {e}")))?;
    let mut buf = vec![0u8; r.output_buffer_size()];
    let info = r.next_frame(&mut buf).map_err(|e| bad(e.to_string()))?;
    let (w, h) = (info.width as usize, info.height as usize);
    let channels = info.color_type.samples();
    let sixteen = info.bit_depth == png::BitDepth::Sixteen;
    let bytes = if sixteen { 2 } else { 1 };
    let data = &buf[..info.buffer_size()];
    if w == 0 || h == 0 || data.len() != w * h * channels * bytes {
        return Err(bad(format!("unexpected PNG layout {w}x{h}, {channels} channels")));
    }
    let sample = |i: usize| -> f32 {
        if sixteen {
            u16::from_be_bytes([data[2 * i], data[2 * i + 1]]) as f32 / 65535.0
        } else {
            data[i] as f32 / 255.0
        }
    };
    // Grey: the first sample; colour: the mean of R, G, B (alpha ignored).
    let colour = channels >= 3;
    let gray = (0..w * h)
        .map(|p| {
            let b = p * channels;
            if colour {
                (sample(b) + sample(b + 1) + sample(b + 2)) / 3.0
            } else {
                sample(b)
            }
        })
        .collect();
    Ok(FramePlanes::Gray { width: w, height: h, gray })
}
