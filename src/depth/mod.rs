//! Stairs from depth (issue 6), the pure algorithms: TOF depth → organised
//! cloud in the polarization camera frame → O(N) normals → gravity →
//! horizontal/vertical segmentation with plane fits → the paper's verdict
//! rules. No I/O, and no allocation per frame once the buffers are sized.
//!
//! Status: the building blocks, chained in `stage`, with their tests. The
//! step model, the pipeline stage and the accuracy measurements of issue 6
//! are not built yet.

pub mod bench;
pub mod cloud;
pub mod gravity;
pub mod message;
pub mod model;
pub mod normals;
pub mod segment;
pub mod stage;
pub mod steps;
pub mod verdict;

pub use cloud::{Cloud, CloudBuilder, CloudOptions, CloudStats, DepthSample};
pub use gravity::{estimate_up, Up};
pub use model::{ModelOptions, StairBounds, StairModel, Step};
pub use normals::{NormalEstimator, NormalOptions};
pub use segment::{Plane, PlaneKind, SegmentOptions, Segmentation, Segmenter};
pub use stage::{DepthAnalyzer, DepthOptions, DepthResult, DepthTimings, NoStairs, StabilityOptions};
pub use steps::{Level, LevelFinder, LevelOptions};
pub use verdict::{eq3_verdict, fuse_algorithm1, Eq3Thresholds, StableVerdict, Verdict};

/// A 3-vector, f32: the cloud's working precision (mm).
pub type V3 = [f32; 3];

#[inline]
pub(crate) fn dot(a: V3, b: V3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
pub(crate) fn cross(a: V3, b: V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

#[inline]
pub(crate) fn norm(a: V3) -> f32 {
    dot(a, a).sqrt()
}

#[inline]
pub(crate) fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// `a` scaled to unit length, or `None` when it has (almost) none.
#[inline]
pub(crate) fn unit(a: V3) -> Option<V3> {
    let n = norm(a);
    (n > 1e-12 && n.is_finite()).then(|| [a[0] / n, a[1] / n, a[2] / n])
}
