//! Hardware stand-ins: the dump player, synthetic scenes, fault injection,
//! and the generic conformance suite every frame source must pass.

pub mod alloc_probe;
#[cfg(feature = "aravis")]
pub mod aravis_fake;
pub mod conformance;
pub mod faults;
pub mod pattern;
pub mod replay;
pub mod synth;
