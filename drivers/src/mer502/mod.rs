//! Daheng MER-502 polarization camera (IMX250MZR, USB3 Vision) through
//! libaravis 0.8 and GenICam. The same code drives any GenICam camera that
//! Aravis opens — the in-process fake device and the GigE Vision simulator
//! included — which is how it is tested without hardware.
//!
//! Threading: Aravis objects are not `Send`, so one named acquisition thread
//! opens, configures and streams the camera; the [`Mer502Source`] handle
//! talks to it through a bounded channel and atomics only.

pub mod options;

#[cfg(feature = "aravis")]
mod acq;
#[cfg(feature = "aravis")]
mod discovery;
#[cfg(feature = "aravis")]
mod setup;
#[cfg(feature = "aravis")]
mod source;

#[cfg(feature = "aravis")]
pub use discovery::{list_cameras, CameraInfo};
#[cfg(feature = "aravis")]
pub use setup::{enable_fake_interface, AppliedSettings, CameraOpener};
#[cfg(feature = "aravis")]
pub use source::Mer502Source;

pub use options::{Mer502Options, OptionsError, Roi, TriggerMode};

/// Why the camera could not be found, opened or configured.
#[derive(Debug, thiserror::Error)]
pub enum Mer502Error {
    #[error("invalid MER-502 options: {0}")]
    Options(#[from] OptionsError),
    #[error("no camera matches {wanted}; cameras found: {found}")]
    NotFound { wanted: String, found: String },
    #[error("{device}: {operation} failed: {detail}")]
    Aravis { device: String, operation: String, detail: String },
    #[error("{device}: pixel format {wanted} is not offered; the device offers {offered}")]
    PixelFormat { device: String, wanted: String, offered: String },
    #[error("{device}: ROI {roi:?} does not fit the {sensor_width}x{sensor_height} sensor")]
    RoiOutside { device: String, roi: Roi, sensor_width: u32, sensor_height: u32 },
    #[error("{device}: read back {feature} = {got} after setting {wanted}")]
    ReadBack { device: String, feature: &'static str, wanted: String, got: String },
    #[error("{device}: the device reports pixel format 0x{pfnc:08X}, which stairsense cannot decode")]
    UnknownFormat { device: String, pfnc: u32 },
}
