//! Small camera types of our own, so the crate does not depend on `drivers`
//! (the root crate converts its `CameraModel` / `Transform`).

use crate::{check_len, ReconError};

/// A distortion-free pinhole camera (pixel units of the image the planes are in).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pinhole {
    pub width: usize,
    pub height: usize,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Pinhole {
    /// The normalised ray (x, y, 1) through pixel (col, row).
    #[inline]
    pub fn ray(&self, col: f64, row: f64) -> [f64; 3] {
        [(col - self.cx) / self.fx, (row - self.cy) / self.fy, 1.0]
    }

    /// Pixel (col, row) of a camera-frame point; None behind the camera.
    #[inline]
    pub fn project(&self, p: [f64; 3]) -> Option<[f64; 2]> {
        (p[2] > 1e-9).then(|| [self.fx * p[0] / p[2] + self.cx, self.fy * p[1] / p[2] + self.cy])
    }

    pub(crate) fn validate(&self) -> Result<(), ReconError> {
        for (name, v) in [("fx", self.fx), ("fy", self.fy)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ReconError::Parameter { name, value: v });
            }
        }
        for (name, v) in [("cx", self.cx), ("cy", self.cy)] {
            if !v.is_finite() {
                return Err(ReconError::Parameter { name, value: v });
            }
        }
        Ok(())
    }
}

/// A window of the polarization image (the stair ROI), in its pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Roi {
    pub col0: usize,
    pub row0: usize,
    pub width: usize,
    pub height: usize,
}

/// The smallest ROI side: the solvers and the Canny/normal stencils need a few pixels.
pub const ROI_MIN_SIDE: usize = 8;

impl Roi {
    pub fn len(&self) -> usize {
        self.width * self.height
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The window `margin` pixels wider on every side, its size kept fixed
    /// and its position clamped into a `width`×`height` image (shrunk to the
    /// image where it is larger): it always contains `self` when `self` lies
    /// in the image, off-centre near the image's edges.
    pub fn grown(&self, margin: usize, width: usize, height: usize) -> Roi {
        let size = |s: usize| s.saturating_add(2 * margin);
        self.grown_to(size(self.width), size(self.height), width, height)
    }

    /// The window of `w`×`h` (at least this one's size) centred on this
    /// one, shrunk to and clamped into a `width`×`height` image.
    pub fn grown_to(&self, w: usize, h: usize, width: usize, height: usize) -> Roi {
        let axis = |lo: usize, size: usize, grown: usize, extent: usize| {
            let s = grown.max(size).min(extent);
            (lo.saturating_sub((s - size.min(s)) / 2).min(extent - s), s)
        };
        let (col0, w) = axis(self.col0, self.width, w, width);
        let (row0, h) = axis(self.row0, self.height, h, height);
        Roi { col0, row0, width: w, height: h }
    }

    /// Where this window starts inside `outer` (column and row offsets);
    /// None where it does not lie wholly inside.
    pub fn offset_in(&self, outer: &Roi) -> Option<(usize, usize)> {
        let inside = self.col0 >= outer.col0
            && self.row0 >= outer.row0
            && self.col0 + self.width <= outer.col0 + outer.width
            && self.row0 + self.height <= outer.row0 + outer.height;
        inside.then(|| (self.col0 - outer.col0, self.row0 - outer.row0))
    }

    /// This window's rows cut out of `src`, a plane on `outer`'s grid, into `dst`.
    pub fn cut_into<T: Copy>(&self, outer: &Roi, src: &[T], dst: &mut [T]) -> Result<(), ReconError> {
        check_len("cut source", outer.len(), src.len())?;
        check_len("cut destination", self.len(), dst.len())?;
        let (ox, oy) = self.offset_in(outer).ok_or(ReconError::NotInside { inner: *self, outer: *outer })?;
        for (y, row) in dst.chunks_exact_mut(self.width).enumerate() {
            let b = (y + oy) * outer.width + ox;
            row.copy_from_slice(&src[b..b + self.width]);
        }
        Ok(())
    }

    /// Fails when the ROI is too small or leaves the camera's image.
    pub fn check_in(&self, cam: &Pinhole) -> Result<(), ReconError> {
        if self.width < ROI_MIN_SIDE || self.height < ROI_MIN_SIDE {
            return Err(ReconError::RoiTooSmall { width: self.width, height: self.height, min: ROI_MIN_SIDE });
        }
        let fits = self.col0.checked_add(self.width).is_some_and(|c| c <= cam.width)
            && self.row0.checked_add(self.height).is_some_and(|r| r <= cam.height);
        if fits {
            Ok(())
        } else {
            Err(ReconError::RoiOutside {
                col0: self.col0,
                row0: self.row0,
                width: self.width,
                height: self.height,
                image_width: cam.width,
                image_height: cam.height,
            })
        }
    }
}

/// A rigid transform `a_from_b`: p_a = R·p_b + t (mm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidTransform {
    pub rotation: [[f64; 3]; 3],
    pub translation_mm: [f64; 3],
}

impl RigidTransform {
    pub const IDENTITY: RigidTransform =
        RigidTransform { rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], translation_mm: [0.0; 3] };

    #[inline]
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let r = &self.rotation;
        let t = &self.translation_mm;
        [
            r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + t[0],
            r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + t[1],
            r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + t[2],
        ]
    }
}

/// The least n' ≥ n whose only prime factors are 2, 3 and 5: the DCTs'
/// FFTs are fastest there (a 632×532 window, 8·79 × 4·7·19, solved in
/// twice the time of 640×540).
pub fn fft_friendly(n: usize) -> usize {
    (n.max(1)..)
        .find(|&m| {
            let mut k = m;
            for p in [2, 3, 5] {
                while k % p == 0 {
                    k /= p;
                }
            }
            k == 1
        })
        .unwrap_or(n)
}

#[cfg(test)]
mod tests {
    use super::Roi;

    #[test]
    fn a_grown_window_keeps_its_size_inside_the_image() {
        let roi = Roi { col0: 100, row0: 50, width: 60, height: 40 };
        assert_eq!(roi.grown(16, 400, 300), Roi { col0: 84, row0: 34, width: 92, height: 72 });
        assert_eq!(roi.grown(0, 400, 300), roi);
        // At the image's corner it shifts in, the ROI off its centre.
        let corner = Roi { col0: 0, row0: 260, width: 60, height: 40 };
        assert_eq!(corner.grown(16, 400, 300), Roi { col0: 0, row0: 228, width: 92, height: 72 });
        // An odd growth puts the extra pixel after the ROI.
        assert_eq!(roi.grown_to(63, 40, 400, 300), Roi { col0: 99, row0: 50, width: 63, height: 40 });
        // Larger than the image: the whole image.
        assert_eq!(roi.grown(500, 400, 300), Roi { col0: 0, row0: 0, width: 400, height: 300 });
        for (c, r) in [(0, 0), (7, 3), (340, 260), (200, 100)] {
            let a = Roi { col0: c, row0: r, width: 60, height: 40 };
            let g = a.grown(16, 400, 300);
            assert!(g.col0 <= a.col0 && g.row0 <= a.row0, "{a:?} {g:?}");
            assert!(g.col0 + g.width >= a.col0 + a.width && g.row0 + g.height >= a.row0 + a.height);
            assert!(g.col0 + g.width <= 400 && g.row0 + g.height <= 300);
        }
    }

    #[test]
    fn a_window_is_cut_out_of_the_one_around_it() {
        let outer = Roi { col0: 10, row0: 20, width: 4, height: 3 };
        let inner = Roi { col0: 11, row0: 21, width: 2, height: 2 };
        assert_eq!(inner.offset_in(&outer), Some((1, 1)));
        let src: Vec<u32> = (0..12).collect();
        let mut dst = [0u32; 4];
        inner.cut_into(&outer, &src, &mut dst).unwrap();
        assert_eq!(dst, [5, 6, 9, 10]);
        let off = Roi { col0: 13, ..inner };
        assert_eq!(off.offset_in(&outer), None);
        assert!(matches!(off.cut_into(&outer, &src, &mut dst), Err(crate::ReconError::NotInside { .. })));
        assert!(matches!(inner.cut_into(&outer, &src[..5], &mut dst), Err(crate::ReconError::Size { .. })));
    }

    #[test]
    fn fft_friendly_sizes_have_only_small_factors() {
        assert_eq!(super::fft_friendly(632), 640);
        assert_eq!(super::fft_friendly(532), 540);
        assert_eq!(super::fft_friendly(600), 600);
        assert_eq!(super::fft_friendly(1), 1);
        assert_eq!(super::fft_friendly(0), 1);
        assert_eq!(super::fft_friendly(1223), 1250);
    }
}
