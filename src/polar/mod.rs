//! The polarization core: raw IMX250MZR-style mosaics to Stokes products,
//! zenith and normal candidates. Pure algorithms (no I/O outside `io`), no
//! allocation per frame after `PolarPipeline::new`.
//!
//! Conventions (FIELD-NOTES §3): s0 = (I0+I45+I90+I135)/2, s1 = I0−I90,
//! s2 = I45−I135, DoP = √(s1²+s2²)/s0 clamped to [0, 1], AoP = ½·atan2(s2, s1)
//! in [0, π), intensity = s0/2 (raw code scale; polanalyser's intensity is s0).
//!
//! Modules, one job each:
//! - `raw`: validated raw frame views; `unpack`: payload formats → u16
//! - `superpixel`, `bilinear`, `newton`: demosaic kernels fused with the
//!   Stokes products (`kernel`), run over row bands on `pool`
//! - `pipeline`: the reusable per-camera struct that owns all buffers
//! - `zenith`: diffuse DoP→zenith model, LUT, normal candidates
//! - `layout_check`: estimates the mosaic layout from a frame
//! - `measure`: PSNR and DoP/AoP error of a demosaic against truth
//! - `bench`: the `stairsense bench polar` entry point; `io`: PNG in, .npy out

pub mod bench;
pub mod bilinear;
pub mod error;
pub mod fastmath;
pub mod io;
pub(crate) mod kernel;
pub mod layout_check;
pub mod measure;
pub mod newton;
pub mod pipeline;
pub mod planes;
pub mod pool;
pub mod raw;
pub mod stokes;
pub mod superpixel;
pub mod unpack;
pub mod zenith;

pub use bench::{run_polar_bench, BenchOptions, BenchReport};
pub use bilinear::Rounding;
pub use error::PolarError;
pub use kernel::{limit_isa, simd_name, Isa};
pub use layout_check::{check_layout, LayoutReport, LayoutVerdict};
pub use measure::{measure_demosaic, DemosaicQuality};
pub use pipeline::{Method, PolarConfig, PolarPipeline};
pub use planes::{AnglePlanes, Products, Validity, MASK_DARK, MASK_SATURATED, MASK_SPECULAR};
pub use raw::{RawImage, RawView};
pub use zenith::{normal_candidates, zenith_closed_form, ZenithModel};
