//! Hardware stand-ins: the dump player, synthetic scenes, fault injection,
//! and the generic conformance suite every frame source must pass.

pub mod conformance;
pub mod faults;
pub mod pattern;
pub mod replay;
pub mod synth;
