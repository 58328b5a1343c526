//! Horizontal and vertical surfaces, as the paper splits them: each normal is
//! classed by its angle to "up", same-class neighbours closer than a
//! depth-relative distance grow into clusters (Euclidean clustering on the
//! organised grid: 4-neighbours, so O(N) with no KD-tree), and each cluster
//! gets a least-squares plane refit on its inliers.

use super::cloud::Cloud;
use super::{dot, sub, Moments, V3};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentOptions {
    /// A normal within this angle of up is horizontal (tread, floor).
    pub horizontal_deg: f32,
    /// A normal within this angle of perpendicular to up is vertical (riser, wall).
    pub vertical_deg: f32,
    /// Neighbours join a cluster when their distance along the pixel's normal
    /// is below max(this, `neighbour_rel`·z): the test follows a plane even at
    /// grazing angles, where neighbouring rows are far apart.
    pub neighbour_mm: f32,
    pub neighbour_rel: f32,
    /// ...and when they are closer than `max_gap_rel`·z in 3D (holes and
    /// occlusions split surfaces).
    pub max_gap_rel: f32,
    /// Smaller clusters are dropped (noise, flying pixels).
    pub min_points: usize,
    /// Points farther than this from their cluster's first plane fit are
    /// left out of the refit.
    pub inlier_mm: f32,
}

impl Default for SegmentOptions {
    fn default() -> Self {
        SegmentOptions {
            horizontal_deg: 15.0,
            vertical_deg: 15.0,
            neighbour_mm: 12.0,
            neighbour_rel: 0.01,
            max_gap_rel: 0.15,
            min_points: 150,
            inlier_mm: 15.0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PlaneKind {
    Horizontal,
    Vertical,
}

/// One fitted surface.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Plane {
    pub kind: PlaneKind,
    /// Unit normal facing the camera; the plane is n·p = offset_mm.
    pub normal: V3,
    pub offset_mm: f32,
    pub centroid: V3,
    pub points: usize,
    /// RMS distance of the inliers (points within `inlier_mm` of the first fit) to the plane.
    pub rms_mm: f32,
    /// The centroid's height along up (camera at 0).
    pub height_mm: f32,
}

/// The result of one frame; reused between frames.
#[derive(Debug, Clone, Default)]
pub struct Segmentation {
    /// Per pixel: 0 none, k + 1 for `planes[k]`.
    pub labels: Vec<u16>,
    pub planes: Vec<Plane>,
    /// L1, L2 and L of the paper's eq. 3: points in vertical and horizontal
    /// clusters, and valid points.
    pub vertical_points: usize,
    pub horizontal_points: usize,
    pub valid_points: usize,
}

/// Scratch space for one image size.
#[derive(Debug, Clone)]
pub struct Segmenter {
    width: usize,
    height: usize,
    class: Vec<u8>,
    stack: Vec<u32>,
    members: Vec<u32>,
}

const CLASS_NONE: u8 = 0;
const CLASS_H: u8 = 1;
const CLASS_V: u8 = 2;
/// At most this many planes per frame (labels are u16; the step model needs few).
pub const MAX_PLANES: usize = 256;

impl Segmenter {
    pub fn new(width: usize, height: usize) -> Segmenter {
        let n = width * height;
        Segmenter {
            width,
            height,
            class: vec![CLASS_NONE; n],
            stack: Vec::with_capacity(n),
            members: Vec::with_capacity(n),
        }
    }

    /// Segments `cloud` with its `normals` (NaN where none) given `up`.
    pub fn run(&mut self, cloud: &Cloud, normals: &[V3], up: V3, opts: &SegmentOptions, out: &mut Segmentation) {
        let (w, h) = (self.width, self.height);
        let n = w * h;
        out.labels.clear();
        out.labels.resize(n, 0);
        out.planes.clear();
        out.vertical_points = 0;
        out.horizontal_points = 0;
        out.valid_points = cloud.points.iter().filter(|p| Cloud::is_valid(**p)).count();
        if cloud.points.len() != n || normals.len() != n {
            return;
        }
        let cos_h = opts.horizontal_deg.to_radians().cos();
        let sin_v = opts.vertical_deg.to_radians().sin();
        for (c, nv) in self.class.iter_mut().zip(normals) {
            *c = if !nv[0].is_finite() {
                CLASS_NONE
            } else {
                let a = dot(*nv, up).abs();
                if a >= cos_h {
                    CLASS_H
                } else if a <= sin_v {
                    CLASS_V
                } else {
                    CLASS_NONE
                }
            };
        }
        for seed in 0..n {
            if self.class[seed] == CLASS_NONE || out.labels[seed] != 0 || out.planes.len() >= MAX_PLANES {
                continue;
            }
            let kind = self.class[seed];
            let label = (out.planes.len() + 1) as u16;
            self.members.clear();
            self.stack.clear();
            self.stack.push(seed as u32);
            out.labels[seed] = label;
            // The cluster's moments as it grows: its first plane fit.
            let mut all = Moments::default();
            while let Some(i) = self.stack.pop() {
                let i = i as usize;
                self.members.push(i as u32);
                let p = cloud.points[i];
                all.add(p);
                let ni = normals[i];
                let limit = opts.neighbour_mm.max(opts.neighbour_rel * p[2]);
                let gap2 = (opts.max_gap_rel * p[2]).powi(2);
                let (r, c) = (i / w, i % w);
                let mut visit = |j: usize| {
                    if self.class[j] != kind || out.labels[j] != 0 {
                        return;
                    }
                    let d = sub(cloud.points[j], p);
                    if dot(ni, d).abs() < limit && dot(d, d) < gap2 {
                        out.labels[j] = label;
                        self.stack.push(j as u32);
                    }
                };
                if c > 0 {
                    visit(i - 1);
                }
                if c + 1 < w {
                    visit(i + 1);
                }
                if r > 0 {
                    visit(i - w);
                }
                if r + 1 < h {
                    visit(i + w);
                }
            }
            let plane = if self.members.len() >= opts.min_points {
                fit_plane(cloud, &self.members, &all, up, opts.inlier_mm)
            } else {
                None
            };
            match plane {
                Some(mut pl) => {
                    pl.kind = if kind == CLASS_H { PlaneKind::Horizontal } else { PlaneKind::Vertical };
                    match pl.kind {
                        PlaneKind::Horizontal => out.horizontal_points += self.members.len(),
                        PlaneKind::Vertical => out.vertical_points += self.members.len(),
                    }
                    out.planes.push(pl);
                }
                None => {
                    // Too small or degenerate: unlabel, and keep it from seeding again.
                    for &m in &self.members {
                        out.labels[m as usize] = 0;
                        self.class[m as usize] = CLASS_NONE;
                    }
                }
            }
        }
    }

    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }
}

/// A plane n·p = d from moments, n facing the camera, and its residual
/// variance (the scatter's smallest eigenvalue per point).
fn plane_of(m: &Moments) -> Option<(V3, f32, V3, f64)> {
    if m.count() < 3 {
        return None;
    }
    let c = m.centroid();
    let (mut n, var) = m.normal_and_variance()?;
    if dot(n, c) > 0.0 {
        n = [-n[0], -n[1], -n[2]];
    }
    Some((n, dot(n, c), c, var))
}

/// Least-squares plane of `members` (whose moments are `all`), refit on the
/// points within `inlier_mm` of the first fit.
fn fit_plane(cloud: &Cloud, members: &[u32], all: &Moments, up: V3, inlier_mm: f32) -> Option<Plane> {
    let (n0, d0, _, _) = plane_of(all)?;
    let mut inliers = Moments::default();
    for &i in members {
        let p = cloud.points[i as usize];
        if (dot(n0, p) - d0).abs() <= inlier_mm {
            inliers.add(p);
        }
    }
    let (n, d, c, var) = plane_of(&inliers)?;
    Some(Plane {
        kind: PlaneKind::Horizontal,
        normal: n,
        offset_mm: d,
        centroid: c,
        points: inliers.count(),
        rms_mm: var.max(0.0).sqrt() as f32,
        height_mm: dot(c, up),
    })
}

#[cfg(test)]
mod tests {
    use super::super::normals::{NormalEstimator, NormalOptions};
    use super::*;

    /// Two treads and a riser between them, seen by a pinhole camera looking
    /// along +Z with Y down: tread A at y = 600 (z < 1500), riser at z = 1500,
    /// tread B at y = 430 (z > 1500).
    fn step_cloud(w: usize, h: usize) -> Cloud {
        let mut c = Cloud::new(w, h);
        for r in 0..h {
            for col in 0..w {
                let ray = [(col as f32 - w as f32 / 2.0) / 150.0, (r as f32 - h as f32 / 3.0) / 150.0, 1.0];
                let mut best: Option<f32> = None;
                let mut consider = |t: f32, ok: &dyn Fn(V3) -> bool| {
                    if t > 0.0 && ok([ray[0] * t, ray[1] * t, t]) && best.is_none_or(|b| t < b) {
                        best = Some(t);
                    }
                };
                if ray[1] > 0.0 {
                    consider(600.0 / ray[1], &|p| p[2] < 1500.0);
                    consider(430.0 / ray[1], &|p| (1500.0..2600.0).contains(&p[2]));
                }
                consider(1500.0, &|p| p[1] >= 430.0 && p[1] <= 600.0);
                if let Some(t) = best {
                    c.points[r * w + col] = [ray[0] * t, ray[1] * t, t];
                }
            }
        }
        c
    }

    #[test]
    fn treads_and_the_riser_become_planes_of_the_right_kind_and_height() {
        let (w, h) = (160, 120);
        let cloud = step_cloud(w, h);
        let mut normals = vec![[0.0; 3]; w * h];
        NormalEstimator::new(w, h).compute(&cloud, &NormalOptions::default(), &mut normals);
        let up = [0.0, -1.0, 0.0];
        let mut seg = Segmentation::default();
        Segmenter::new(w, h).run(&cloud, &normals, up, &SegmentOptions::default(), &mut seg);
        let horiz: Vec<&Plane> = seg.planes.iter().filter(|p| p.kind == PlaneKind::Horizontal).collect();
        let vert: Vec<&Plane> = seg.planes.iter().filter(|p| p.kind == PlaneKind::Vertical).collect();
        assert_eq!(horiz.len(), 2, "{:?}", seg.planes);
        assert_eq!(vert.len(), 1, "{:?}", seg.planes);
        let mut heights: Vec<f32> = horiz.iter().map(|p| p.height_mm).collect();
        heights.sort_by(f32::total_cmp);
        // Heights along up (−Y): tread A at −600, tread B at −430: a 170 mm riser.
        assert!((heights[0] + 600.0).abs() < 1.0 && (heights[1] + 430.0).abs() < 1.0, "{heights:?}");
        assert!((vert[0].offset_mm.abs() - 1500.0).abs() < 1.0, "{:?}", vert[0]);
        assert!(seg.planes.iter().all(|p| p.rms_mm < 0.5));
        assert_eq!(seg.vertical_points + seg.horizontal_points, seg.labels.iter().filter(|l| **l != 0).count());
    }

    #[test]
    fn an_empty_or_mismatched_frame_gives_no_planes() {
        let cloud = Cloud::new(40, 30);
        let normals = vec![[f32::NAN; 3]; 40 * 30];
        let mut seg = Segmentation::default();
        let mut s = Segmenter::new(40, 30);
        s.run(&cloud, &normals, [0.0, -1.0, 0.0], &SegmentOptions::default(), &mut seg);
        assert!(seg.planes.is_empty() && seg.valid_points == 0);
        s.run(&cloud, &normals[..10], [0.0, -1.0, 0.0], &SegmentOptions::default(), &mut seg);
        assert!(seg.planes.is_empty());
    }
}
