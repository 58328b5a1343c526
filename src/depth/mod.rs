//! Stairs from depth (issue 6), the pure algorithms: TOF depth → organised
//! cloud in the polarization camera frame → O(N) normals → gravity →
//! horizontal/vertical segmentation with plane fits → the paper's verdict
//! rules. No I/O, and no allocation per frame once the buffers are sized.
//! `stage` chains them on one frame; `model` fits the flight.

pub mod bench;
pub mod cloud;
pub mod gravity;
pub mod message;
pub mod model;
pub mod normals;
pub mod refine;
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

/// First and second moments of a point set: a plane fit in one pass over
/// the points (f64: mm coordinates, tens of thousands of points).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Moments {
    n: f64,
    s: [f64; 3],
    /// xx, xy, xz, yy, yz, zz.
    ss: [f64; 6],
}

impl Moments {
    #[inline]
    pub(crate) fn add(&mut self, p: V3) {
        let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
        self.n += 1.0;
        self.s[0] += x;
        self.s[1] += y;
        self.s[2] += z;
        self.ss[0] += x * x;
        self.ss[1] += x * y;
        self.ss[2] += x * z;
        self.ss[3] += y * y;
        self.ss[4] += y * z;
        self.ss[5] += z * z;
    }

    pub(crate) fn count(&self) -> usize {
        self.n as usize
    }

    pub(crate) fn centroid(&self) -> V3 {
        let k = self.n.max(1.0);
        [(self.s[0] / k) as f32, (self.s[1] / k) as f32, (self.s[2] / k) as f32]
    }

    /// The scatter about the centroid, Σ (p − c)(p − c)ᵀ.
    pub(crate) fn scatter(&self) -> nalgebra::Matrix3<f64> {
        let k = self.n.max(1.0);
        let c = [self.s[0] / k, self.s[1] / k, self.s[2] / k];
        let q = &self.ss;
        let m = [[q[0], q[1], q[2]], [q[1], q[3], q[4]], [q[2], q[4], q[5]]];
        nalgebra::Matrix3::from_fn(|i, j| m[i][j] - k * c[i] * c[j])
    }

    /// The least-squares plane's unit normal (the scatter's smallest axis)
    /// and the mean squared distance of the points to that plane.
    pub(crate) fn normal_and_variance(&self) -> Option<(V3, f64)> {
        let eig = nalgebra::SymmetricEigen::new(self.scatter());
        let i = eig.eigenvalues.imin();
        let v = eig.eigenvectors.column(i);
        let n = unit([v[0] as f32, v[1] as f32, v[2] as f32])?;
        Some((n, eig.eigenvalues[i] / self.n.max(1.0)))
    }
}
