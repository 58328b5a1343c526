//! The reusable per-camera pipeline: validates a frame, unpacks it if needed,
//! and runs one demosaic chain into preallocated planes on a fixed thread pool.
//! Everything is allocated in `new`; `process` allocates nothing.

use serde::{Deserialize, Serialize};
use stairsense_drivers::{MosaicLayout, PixelFormat};

use super::bilinear::{bilinear_band, Rounding};
use super::error::PolarError;
use super::kernel::{rows_per_band, split_bands, Band, Px, MAX_BANDS};
use super::newton::{eps_for, newton_band, orth_rows, pad_rows, PAD};
use super::planes::{AnglePlanes, Products, Validity};
use super::pool::BandPool;
use super::raw::{max_code, RawView};
use super::superpixel::superpixel_band;
use super::unpack::unpack_rows;

/// A demosaic method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// 2×2 cells → half resolution, no interpolation.
    Superpixel,
    /// Full resolution, bit-exact with polanalyser/OpenCV (by default).
    Bilinear,
    /// Full resolution, edge-aware Newton polynomial (see `newton`).
    Newton,
}

impl Method {
    pub const ALL: [Method; 3] = [Method::Superpixel, Method::Bilinear, Method::Newton];
    pub fn name(self) -> &'static str {
        match self {
            Method::Superpixel => "superpixel",
            Method::Bilinear => "bilinear",
            Method::Newton => "newton",
        }
    }
}

/// Which buffers to set up (each method's planes cost memory).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PolarConfig {
    pub width: usize,
    pub height: usize,
    /// Threads including the caller's (≥ 1).
    pub threads: usize,
    pub superpixel: bool,
    pub bilinear: bool,
    pub newton: bool,
    /// Also keep the four angle images of each enabled method.
    pub keep_angles: bool,
    pub rounding: Rounding,
    /// `None`: thresholds from each frame's bit depth.
    pub validity: Option<Validity>,
}

impl PolarConfig {
    /// Everything enabled, for `width`×`height` frames on `threads` threads.
    pub fn all(width: usize, height: usize, threads: usize) -> Self {
        PolarConfig {
            width,
            height,
            threads,
            superpixel: true,
            bilinear: true,
            newton: true,
            keep_angles: true,
            rounding: Rounding::OpenCv,
            validity: None,
        }
    }
}

/// Per-method outputs.
#[derive(Debug)]
struct Outputs {
    products: Products,
    angles: Option<AnglePlanes>,
}

impl Outputs {
    fn new(w: usize, h: usize, angles: bool) -> Self {
        Outputs { products: Products::new(w, h), angles: angles.then(|| AnglePlanes::new(w, h)) }
    }
}

/// The pipeline for one camera.
#[derive(Debug)]
pub struct PolarPipeline {
    cfg: PolarConfig,
    pool: BandPool,
    unpacked: Vec<u16>,
    pad: Vec<f32>,
    orth: Vec<f32>,
    sp: Option<Outputs>,
    bil: Option<Outputs>,
    nt: Option<Outputs>,
}

impl PolarPipeline {
    pub fn new(cfg: PolarConfig) -> Result<Self, PolarError> {
        let (w, h) = (cfg.width, cfg.height);
        if w < 4 || h < 4 || w % 2 != 0 || h % 2 != 0 {
            return Err(PolarError::BadDimensions { width: w, height: h });
        }
        let pool = BandPool::new(cfg.threads)?;
        let nt = cfg.newton;
        Ok(PolarPipeline {
            cfg,
            pool,
            unpacked: vec![0; w * h],
            pad: if nt { vec![0.0; (w + 2 * PAD) * (h + 2 * PAD)] } else { Vec::new() },
            orth: if nt { vec![0.0; (w + 2) * (h + 2)] } else { Vec::new() },
            sp: cfg.superpixel.then(|| Outputs::new(w / 2, h / 2, cfg.keep_angles)),
            bil: cfg.bilinear.then(|| Outputs::new(w, h, cfg.keep_angles)),
            nt: nt.then(|| Outputs::new(w, h, cfg.keep_angles)),
        })
    }

    pub fn config(&self) -> &PolarConfig {
        &self.cfg
    }
    pub fn threads(&self) -> usize {
        self.pool.threads()
    }

    /// Runs `method` on `raw`; returns its products.
    pub fn process(&mut self, raw: &RawView<'_>, method: Method) -> Result<&Products, PolarError> {
        self.run(raw, method)?;
        let o = self.outputs(method).ok_or(PolarError::NotConfigured(method.name()))?;
        Ok(&o.products)
    }

    /// Runs `method`; returns its angle images (needs `keep_angles`).
    pub fn demosaic(&mut self, raw: &RawView<'_>, method: Method) -> Result<&AnglePlanes, PolarError> {
        if !self.cfg.keep_angles {
            return Err(PolarError::NotConfigured("keep_angles"));
        }
        self.run(raw, method)?;
        self.outputs(method).and_then(|o| o.angles.as_ref()).ok_or(PolarError::NotConfigured(method.name()))
    }

    /// Products and angles of the last run of `method`.
    pub fn last(&self, method: Method) -> Option<(&Products, Option<&AnglePlanes>)> {
        self.outputs(method).map(|o| (&o.products, o.angles.as_ref()))
    }

    fn outputs(&self, m: Method) -> Option<&Outputs> {
        match m {
            Method::Superpixel => self.sp.as_ref(),
            Method::Bilinear => self.bil.as_ref(),
            Method::Newton => self.nt.as_ref(),
        }
    }

    fn run(&mut self, raw: &RawView<'_>, method: Method) -> Result<(), PolarError> {
        let (w, h) = (raw.width(), raw.height());
        if (w, h) != (self.cfg.width, self.cfg.height) {
            return Err(PolarError::SizeMismatch {
                want_w: self.cfg.width,
                want_h: self.cfg.height,
                got_w: w,
                got_h: h,
            });
        }
        let v = self.cfg.validity.unwrap_or_else(|| Validity::for_bits(raw.format().significant_bits()));
        let cells = cells_of(raw.layout());
        let maxv = f32::from(max_code(raw.format()));
        if raw.format() == PixelFormat::Mono8 {
            self.dispatch(raw.data(), w, h, method, cells, &v, maxv)
        } else {
            let rpb = rows_per_band(h, self.pool.threads());
            let mut jobs: [Option<(usize, &mut [u16])>; MAX_BANDS] = {
                let mut it = self.unpacked.chunks_mut(rpb * w).enumerate();
                std::array::from_fn(|_| it.next().map(|(b, s)| (b * rpb, s)))
            };
            self.pool.for_each(&mut jobs, &|j| {
                if let Some((y0, s)) = j.as_mut() {
                    unpack_rows(raw, *y0, s);
                }
            });
            let src = std::mem::take(&mut self.unpacked);
            let r = self.dispatch(&src, w, h, method, cells, &v, maxv);
            self.unpacked = src;
            r
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn dispatch<P: Px>(
        &mut self,
        src: &[P],
        w: usize,
        h: usize,
        method: Method,
        cells: [usize; 4],
        v: &Validity,
        maxv: f32,
    ) -> Result<(), PolarError> {
        let threads = self.pool.threads();
        let round = self.cfg.rounding;
        match method {
            Method::Superpixel => {
                let o = self.sp.as_mut().ok_or(PolarError::NotConfigured("superpixel"))?;
                let mut bands = split_bands(&mut o.products, o.angles.as_mut(), rows_per_band(h / 2, threads));
                self.pool.for_each(&mut bands, &|b: &mut Option<Band<'_>>| {
                    if let Some(b) = b.as_mut() {
                        superpixel_band(src, w, cells, v, b);
                    }
                });
            }
            Method::Bilinear => {
                let o = self.bil.as_mut().ok_or(PolarError::NotConfigured("bilinear"))?;
                let mut bands = split_bands(&mut o.products, o.angles.as_mut(), rows_per_band(h, threads));
                self.pool.for_each(&mut bands, &|b: &mut Option<Band<'_>>| {
                    if let Some(b) = b.as_mut() {
                        bilinear_band(src, w, h, cells, round, v, b);
                    }
                });
            }
            Method::Newton => {
                let o = self.nt.as_mut().ok_or(PolarError::NotConfigured("newton"))?;
                let (pw, ph) = (w + 2 * PAD, h + 2 * PAD);
                let rpb = rows_per_band(ph, threads);
                let mut jobs: [Option<(usize, &mut [f32])>; MAX_BANDS] = {
                    let mut it = self.pad.chunks_mut(rpb * pw).enumerate();
                    std::array::from_fn(|_| it.next().map(|(b, s)| (b * rpb, s)))
                };
                self.pool.for_each(&mut jobs, &|j| {
                    if let Some((y0, s)) = j.as_mut() {
                        pad_rows(src, w, h, *y0, s);
                    }
                });
                let eps = eps_for(maxv);
                let pad = &self.pad;
                let (ow, oh) = (w + 2, h + 2);
                let rpb = rows_per_band(oh, threads);
                let mut jobs: [Option<(usize, &mut [f32])>; MAX_BANDS] = {
                    let mut it = self.orth.chunks_mut(rpb * ow).enumerate();
                    std::array::from_fn(|_| it.next().map(|(b, s)| (b * rpb, s)))
                };
                self.pool.for_each(&mut jobs, &|j| {
                    if let Some((y0, s)) = j.as_mut() {
                        orth_rows(pad, w, h, eps, *y0, s);
                    }
                });
                let orth = &self.orth;
                let mut bands = split_bands(&mut o.products, o.angles.as_mut(), rows_per_band(h, threads));
                self.pool.for_each(&mut bands, &|b: &mut Option<Band<'_>>| {
                    if let Some(b) = b.as_mut() {
                        newton_band(pad, orth, w, cells, eps, maxv, v, b);
                    }
                });
            }
        }
        Ok(())
    }
}

/// `cells[a]`: the superpixel cell holding angle index a (0, 45, 90, 135).
pub fn cells_of(layout: MosaicLayout) -> [usize; 4] {
    stairsense_drivers::layout::Angle::ALL.map(|a| layout.cell_of(a))
}
