//! Camera-facing layer of stairsense: the driver trait, pooled frame buffers,
//! pixel formats and mosaic layouts, the rig model, and the MCAP dump format
//! (the recorder and the player are devices too, so the format lives here).

pub mod clock;
pub mod dump;
pub mod frame;
pub mod layout;
pub mod mer502;
pub mod monitor;
pub mod pixel;
pub mod pool;
pub mod rig;
pub mod source;
#[cfg(feature = "v4l2")]
pub mod v4l2;
pub mod vzense;

pub use frame::{Frame, FrameError, FrameMeta, StreamId};
pub use layout::MosaicLayout;
pub use pixel::PixelFormat;
pub use pool::{BufferPool, PooledBuf};
pub use rig::{CameraModel, Rig, Transform};
pub use source::{FrameSource, SourceError, SourceState};
