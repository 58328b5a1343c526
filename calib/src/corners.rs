//! Checkerboard corners: saddle points of the Hessian, a lattice grown from
//! a seed (each step checked for the X pattern of four squares), placement on
//! the board from the square colours and the board's visible edges (so partial
//! views are labelled correctly or rejected as ambiguous), and Förstner
//! sub-pixel refinement (the gradient-orthogonality fit of OpenCV's
//! cornerSubPix, with a window sized to the local square).

use std::collections::{HashMap, VecDeque};

use serde::{Deserialize, Serialize};

use crate::image::{gaussian, Image, ImageView};

/// The board: inner corners (OpenCV convention: `12x9` means 12 × 9 inner
/// corners, 13 × 10 squares) and the square size. Square (0, 0) — the one
/// before inner corner (0, 0) — is dark.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BoardSpec {
    pub inner_cols: usize,
    pub inner_rows: usize,
    pub square_mm: f64,
}

impl BoardSpec {
    pub fn corners(&self) -> usize {
        self.inner_cols * self.inner_rows
    }

    /// Board-frame position of inner corner (i, j), mm.
    pub fn object_point(&self, i: usize, j: usize) -> [f64; 3] {
        [i as f64 * self.square_mm, j as f64 * self.square_mm, 0.0]
    }

    /// Index of corner (i, j) in row-major order.
    pub fn index(&self, i: usize, j: usize) -> usize {
        j * self.inner_cols + i
    }
}

/// Detector settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CornerConfig {
    /// Smoothing before the Hessian, px.
    pub sigma_px: f64,
    /// Fewest corners a view may keep.
    pub min_corners: usize,
}

impl Default for CornerConfig {
    fn default() -> Self {
        CornerConfig { sigma_px: 1.2, min_corners: 12 }
    }
}

/// One labelled corner.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Corner {
    pub i: usize,
    pub j: usize,
    pub px: [f64; 2],
}

/// The corners found in one image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    pub corners: Vec<Corner>,
    /// Whether every inner corner was found.
    pub complete: bool,
}

/// Why no board was found.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CornerError {
    #[error("image size {width}x{height} does not match {len} pixels")]
    BadImage { width: usize, height: usize, len: usize },
    #[error("no checkerboard pattern (no X-junction with four alternating squares)")]
    NoPattern,
    #[error("only {found} corners in a grid, at least {need} needed")]
    TooFewCorners { found: usize, need: usize },
    #[error("the {found}-corner grid fits no placement on a {cols}x{rows} board")]
    NoPlacement { found: usize, cols: usize, rows: usize },
    #[error("partial view is ambiguous: the {found}-corner grid fits {placements} placements on the board")]
    Ambiguous { found: usize, placements: usize },
}

type V2 = [f64; 2];

#[inline]
fn add(a: V2, b: V2) -> V2 {
    [a[0] + b[0], a[1] + b[1]]
}
#[inline]
fn sub(a: V2, b: V2) -> V2 {
    [a[0] - b[0], a[1] - b[1]]
}
#[inline]
fn scale(a: V2, s: f64) -> V2 {
    [a[0] * s, a[1] * s]
}
#[inline]
fn norm(a: V2) -> f64 {
    a[0].hypot(a[1])
}

struct Candidates {
    pts: Vec<V2>,
    cell: f64,
    grid: HashMap<(i64, i64), Vec<usize>>,
}

impl Candidates {
    fn new(pts: Vec<V2>, cell: f64) -> Self {
        let mut grid: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
        for (k, p) in pts.iter().enumerate() {
            grid.entry(((p[0] / cell) as i64, (p[1] / cell) as i64)).or_default().push(k);
        }
        Candidates { pts, cell, grid }
    }

    fn insert(&mut self, p: V2) {
        let k = self.pts.len();
        self.pts.push(p);
        self.grid.entry(((p[0] / self.cell) as i64, (p[1] / self.cell) as i64)).or_default().push(k);
    }

    /// Nearest candidate within `r` of `p` that `ok` accepts.
    fn nearest(&self, p: V2, r: f64, ok: impl Fn(usize) -> bool) -> Option<usize> {
        let (cx, cy) = ((p[0] / self.cell) as i64, (p[1] / self.cell) as i64);
        let span = (r / self.cell).ceil() as i64;
        let mut best: Option<(usize, f64)> = None;
        for gy in cy - span..=cy + span {
            for gx in cx - span..=cx + span {
                if let Some(list) = self.grid.get(&(gx, gy)) {
                    for &k in list {
                        let d = norm(sub(self.pts[k], p));
                        if d <= r && ok(k) && best.is_none_or(|(_, bd)| d < bd) {
                            best = Some((k, d));
                        }
                    }
                }
            }
        }
        best.map(|(k, _)| k)
    }

    /// The `k` nearest candidates of `p` (excluding index `skip`) within `r`.
    fn knn(&self, p: V2, k: usize, r: f64, skip: usize) -> Vec<usize> {
        let (cx, cy) = ((p[0] / self.cell) as i64, (p[1] / self.cell) as i64);
        let span = (r / self.cell).ceil() as i64;
        let mut all = Vec::new();
        for gy in cy - span..=cy + span {
            for gx in cx - span..=cx + span {
                if let Some(list) = self.grid.get(&(gx, gy)) {
                    for &q in list {
                        let d = norm(sub(self.pts[q], p));
                        if q != skip && d <= r && d > 1.5 {
                            all.push((q, d));
                        }
                    }
                }
            }
        }
        all.sort_by(|a, b| a.1.total_cmp(&b.1));
        all.into_iter().take(k).map(|(q, _)| q).collect()
    }
}

/// The X test: the four squares around `p` (basis u, v) alternate. Returns
/// the signed contrast (+: the (+u,+v) square is light) when they do.
fn x_test(img: &ImageView<'_>, p: V2, u: V2, v: V2, min_contrast: f32) -> Option<f32> {
    let sample = |a: f64, b: f64| {
        let mut acc = 0.0;
        for s in [0.4, 0.55] {
            let q = add(p, add(scale(u, a * s), scale(v, b * s)));
            acc += img.bilinear(q[0], q[1]);
        }
        acc / 2.0
    };
    let (pp, mm, pm, mp) = (sample(1.0, 1.0), sample(-1.0, -1.0), sample(1.0, -1.0), sample(-1.0, 1.0));
    let c = 0.25 * (pp + mm - pm - mp);
    if c.abs() < min_contrast || (pp - mm).abs() > c.abs() || (pm - mp).abs() > c.abs() {
        return None;
    }
    Some(c)
}

#[derive(Clone, Copy)]
struct Node {
    pos: V2,
    u: V2,
    v: V2,
}

struct Grid {
    nodes: HashMap<(i64, i64), Node>,
    contrast: f32,
    mid: f32,
}

fn grow(img: &ImageView<'_>, cands: &Candidates, seed: usize, min_contrast: f32) -> Option<Grid> {
    let s = cands.pts[seed];
    let near = cands.knn(s, 12, 200.0, seed);
    // The basis: the pair of near neighbours, 45–135° apart, that passes the X
    // test and whose lattice has the most candidates among the 8 neighbours
    // (side lobes of the saddle response also pass the X test, but have no lattice).
    let mut best: Option<(V2, V2, f32, (usize, f64))> = None;
    for (ai, &a) in near.iter().enumerate() {
        for &b in &near[ai + 1..] {
            let (u, v) = (sub(cands.pts[a], s), sub(cands.pts[b], s));
            let (lu, lv) = (norm(u), norm(v));
            let ratio = lu / lv;
            let cos = (u[0] * v[0] + u[1] * v[1]) / (lu * lv);
            if !(0.5..=2.0).contains(&ratio) || cos.abs() > std::f64::consts::FRAC_1_SQRT_2 || lu < 3.0 {
                continue;
            }
            if let Some(c) = x_test(img, s, u, v, min_contrast) {
                let r = 0.25 * lu.min(lv);
                let support = [
                    (1.0, 0.0),
                    (-1.0, 0.0),
                    (0.0, 1.0),
                    (0.0, -1.0),
                    (1.0, 1.0),
                    (1.0, -1.0),
                    (-1.0, 1.0),
                    (-1.0, -1.0),
                ]
                .iter()
                .filter(|(a, b)| cands.nearest(add(s, add(scale(u, *a), scale(v, *b))), r, |_| true).is_some())
                .count();
                let key = (support, lu + lv);
                if support >= 3 && best.is_none_or(|(_, _, _, k)| key.0 > k.0 || (key.0 == k.0 && key.1 < k.1)) {
                    best = Some((u, v, c, key));
                }
            }
        }
    }
    let (u0, v0, c0, _) = best?;
    let mut nodes: HashMap<(i64, i64), Node> = HashMap::new();
    let mut used = vec![false; cands.pts.len()];
    used[seed] = true;
    nodes.insert((0, 0), Node { pos: s, u: u0, v: v0 });
    let mut queue = VecDeque::from([(0i64, 0i64)]);
    while let Some((i, j)) = queue.pop_front() {
        let Some(node) = nodes.get(&(i, j)).copied() else { continue };
        for (di, dj) in [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)] {
            let key = (i + di, j + dj);
            if nodes.contains_key(&key) {
                continue;
            }
            let along = if di != 0 { scale(node.u, di as f64) } else { scale(node.v, dj as f64) };
            // Second order where the opposite neighbour exists (perspective).
            let step = match nodes.get(&(i - di, j - dj)) {
                Some(o) => sub(node.pos, o.pos),
                None => along,
            };
            let pred = add(node.pos, step);
            let r = 0.3 * norm(step);
            let Some(k) = cands.nearest(pred, r, |k| !used[k]) else { continue };
            let q = cands.pts[k];
            let found = sub(q, node.pos);
            let (nu, nv) = if di != 0 { (scale(found, di as f64), node.v) } else { (node.u, scale(found, dj as f64)) };
            let expected = if (key.0 + key.1).rem_euclid(2) == 0 { c0 } else { -c0 };
            match x_test(img, q, nu, nv, 0.25 * c0.abs()) {
                Some(c) if c.signum() == expected.signum() => {
                    used[k] = true;
                    nodes.insert(key, Node { pos: q, u: nu, v: nv });
                    queue.push_back(key);
                }
                _ => {}
            }
        }
    }
    // The mean of the light and dark squares, from the seed's four samples.
    let mid = {
        let q = |a: f64, b: f64| {
            let p = add(s, add(scale(u0, 0.5 * a), scale(v0, 0.5 * b)));
            img.bilinear(p[0], p[1])
        };
        0.25 * (q(1.0, 1.0) + q(-1.0, -1.0) + q(1.0, -1.0) + q(-1.0, 1.0))
    };
    Some(Grid { nodes, contrast: c0.abs(), mid })
}

/// Recomputes each node's basis from its neighbours (central where possible).
fn local_bases(nodes: &mut HashMap<(i64, i64), Node>) {
    let snapshot: HashMap<(i64, i64), V2> = nodes.iter().map(|(k, n)| (*k, n.pos)).collect();
    for ((i, j), n) in nodes.iter_mut() {
        let d = |a: Option<&V2>, b: Option<&V2>, fallback: V2| match (a, b) {
            (Some(p), Some(m)) => scale(sub(*p, *m), 0.5),
            (Some(p), None) => sub(*p, n.pos),
            (None, Some(m)) => sub(n.pos, *m),
            (None, None) => fallback,
        };
        n.u = d(snapshot.get(&(i + 1, *j)), snapshot.get(&(i - 1, *j)), n.u);
        n.v = d(snapshot.get(&(*i, j + 1)), snapshot.get(&(*i, j - 1)), n.v);
    }
}

fn percentile_range(img: &ImageView<'_>) -> f32 {
    let step = (img.data.len() / 20_000).max(1);
    let mut v: Vec<f32> = img.data.iter().step_by(step).copied().collect();
    v.sort_by(f32::total_cmp);
    let lo = v[v.len() * 2 / 100];
    let hi = v[(v.len() * 98 / 100).min(v.len() - 1)];
    hi - lo
}

/// Finds the board's inner corners in `img`.
pub fn detect_board(img: &ImageView<'_>, board: &BoardSpec, cfg: &CornerConfig) -> Result<Detection, CornerError> {
    if !img.is_valid() || img.width < 16 || img.height < 16 {
        return Err(CornerError::BadImage { width: img.width, height: img.height, len: img.data.len() });
    }
    let sm = gaussian(img, cfg.sigma_px);
    let sv = sm.view();
    let (w, h) = (img.width, img.height);
    let mut resp = vec![0f32; w * h];
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let c = sv.at(x, y);
            let ixx = sv.at(x + 1, y) - 2.0 * c + sv.at(x - 1, y);
            let iyy = sv.at(x, y + 1) - 2.0 * c + sv.at(x, y - 1);
            let ixy = 0.25 * (sv.at(x + 1, y + 1) - sv.at(x - 1, y + 1) - sv.at(x + 1, y - 1) + sv.at(x - 1, y - 1));
            resp[y * w + x] = (ixy * ixy - ixx * iyy).max(0.0);
        }
    }
    let max_r = resp.iter().copied().fold(0f32, f32::max);
    if max_r <= 0.0 {
        return Err(CornerError::NoPattern);
    }
    let thr = 0.01 * max_r;
    let nms = 3i64;
    let mut found: Vec<(f32, V2)> = Vec::new();
    for y in 4..h - 4 {
        for x in 4..w - 4 {
            let r = resp[y * w + x];
            if r < thr {
                continue;
            }
            let mut is_max = true;
            'win: for dy in -nms..=nms {
                for dx in -nms..=nms {
                    let q = resp[(y as i64 + dy) as usize * w + (x as i64 + dx) as usize];
                    if q > r || (q == r && (dy, dx) < (0, 0)) {
                        is_max = false;
                        break 'win;
                    }
                }
            }
            if is_max {
                found.push((r, [x as f64, y as f64]));
            }
        }
    }
    found.sort_by(|a, b| b.0.total_cmp(&a.0));
    found.truncate(20_000);
    // Consolidation: side lobes of one saddle converge to it under a small
    // Förstner step; merge candidates that meet (strongest first).
    let g_smooth = gradients(&sv);
    let mut order: Vec<V2> = Vec::with_capacity(found.len());
    let mut merged = Candidates::new(Vec::new(), 16.0);
    for (_, p) in &found {
        let q = match refine(&g_smooth, *p, 3) {
            Some(q) if norm(sub(q, *p)) <= 4.0 => q,
            _ => *p,
        };
        if merged.nearest(q, 2.0, |_| true).is_some() {
            continue;
        }
        merged.insert(q);
        order.push(q);
    }
    let cands = Candidates::new(order, 16.0);
    let min_contrast = 0.1 * percentile_range(&sv);
    let mut best: Option<Grid> = None;
    let mut tried_in: Vec<bool> = vec![false; cands.pts.len()];
    for seed in 0..cands.pts.len().min(40) {
        if tried_in[seed] {
            continue;
        }
        let Some(g) = grow(&sv, &cands, seed, min_contrast) else { continue };
        for n in g.nodes.values() {
            if let Some(k) = cands.nearest(n.pos, 0.5, |_| true) {
                tried_in[k] = true;
            }
        }
        if best.as_ref().is_none_or(|b| g.nodes.len() > b.nodes.len()) {
            let full = g.nodes.len() >= board.corners();
            best = Some(g);
            if full {
                break;
            }
        }
    }
    let Some(mut grid) = best else { return Err(CornerError::NoPattern) };
    if grid.nodes.len() < cfg.min_corners {
        return Err(CornerError::TooFewCorners { found: grid.nodes.len(), need: cfg.min_corners });
    }
    // Handedness: the board's (x, y) maps to the image without a mirror.
    let seed_node = grid.nodes.get(&(0, 0)).copied();
    if let Some(n) = seed_node {
        if n.u[0] * n.v[1] - n.u[1] * n.v[0] < 0.0 {
            grid.nodes =
                grid.nodes.into_iter().map(|((i, j), n)| ((j, i), Node { pos: n.pos, u: n.v, v: n.u })).collect();
        }
    }
    local_bases(&mut grid.nodes);
    let labelled = place(&sv, board, &grid)?;
    Ok(refine_all(img, &sv, board, labelled, cfg))
}

/// Places the grid on the board: every rotation and offset that keeps the
/// grid inside the board, puts each fully seen edge on the board's edge and
/// agrees with the square colours. Exactly one must remain.
fn place(img: &ImageView<'_>, board: &BoardSpec, grid: &Grid) -> Result<Vec<(usize, usize, Node)>, CornerError> {
    let nodes: Vec<((i64, i64), Node)> = grid.nodes.iter().map(|(k, n)| (*k, *n)).collect();
    let (mut imin, mut imax, mut jmin, mut jmax) = (i64::MAX, i64::MIN, i64::MAX, i64::MIN);
    for ((i, j), _) in &nodes {
        imin = imin.min(*i);
        imax = imax.max(*i);
        jmin = jmin.min(*j);
        jmax = jmax.max(*j);
    }
    // Which grid sides are the board's edge: the next row would be inside the
    // image, and one square further out is uniform margin, not squares.
    let (w, h) = (img.width as f64, img.height as f64);
    let side_observed = |on_side: &dyn Fn(i64, i64) -> bool, out: &dyn Fn(&Node) -> (V2, V2)| -> bool {
        let mut any = false;
        for ((i, j), n) in &nodes {
            if !on_side(*i, *j) {
                continue;
            }
            any = true;
            let (o, across) = out(n);
            // Two squares further (past the outer squares and the margin) must still be in the image.
            let beyond = add(n.pos, scale(o, 2.0));
            let m = 0.25 * norm(o) + 2.0;
            if beyond[0] < m || beyond[1] < m || beyond[0] > w - 1.0 - m || beyond[1] > h - 1.0 - m {
                return false;
            }
            let far = add(n.pos, scale(o, 1.5));
            let a = add(far, scale(across, 0.5));
            let b = sub(far, scale(across, 0.5));
            if (img.bilinear(a[0], a[1]) - img.bilinear(b[0], b[1])).abs() > 0.3 * 2.0 * grid.contrast {
                return false;
            }
        }
        any
    };
    let obs_imin = side_observed(&|i, _| i == imin, &|n| (scale(n.u, -1.0), n.v));
    let obs_imax = side_observed(&|i, _| i == imax, &|n| (n.u, n.v));
    let obs_jmin = side_observed(&|_, j| j == jmin, &|n| (scale(n.v, -1.0), n.u));
    let obs_jmax = side_observed(&|_, j| j == jmax, &|n| (n.v, n.u));
    let (nx, ny) = (board.inner_cols as i64, board.inner_rows as i64);
    let mut valid = Vec::new();
    for rot in 0..4 {
        // (i, j) → (a', b') and the image directions of board +a and +b.
        let map = |i: i64, j: i64| match rot {
            0 => (i, j),
            1 => (-j, i),
            2 => (-i, -j),
            _ => (j, -i),
        };
        let dirs = |n: &Node| match rot {
            0 => (n.u, n.v),
            1 => (scale(n.v, -1.0), n.u),
            2 => (scale(n.u, -1.0), scale(n.v, -1.0)),
            _ => (n.v, scale(n.u, -1.0)),
        };
        let (mut amin, mut amax, mut bmin, mut bmax) = (i64::MAX, i64::MIN, i64::MAX, i64::MIN);
        for ((i, j), _) in &nodes {
            let (a, b) = map(*i, *j);
            amin = amin.min(a);
            amax = amax.max(a);
            bmin = bmin.min(b);
            bmax = bmax.max(b);
        }
        let (wr, hr) = (amax - amin + 1, bmax - bmin + 1);
        if wr > nx || hr > ny {
            continue;
        }
        for a0 in 0..=(nx - wr) {
            for b0 in 0..=(ny - hr) {
                let to_board = |i: i64, j: i64| {
                    let (a, b) = map(i, j);
                    (a - amin + a0, b - bmin + b0)
                };
                // Observed sides must lie on the board's edge.
                let edge_ok = |obs: bool, i: i64, j: i64, along_i: bool| {
                    if !obs {
                        return true;
                    }
                    let (a, b) = to_board(i, j);
                    // The side's nodes share a or b; which one depends on the rotation.
                    let a_const = (rot % 2 == 0) == along_i;
                    if a_const {
                        a == 0 || a == nx - 1
                    } else {
                        b == 0 || b == ny - 1
                    }
                };
                let any_on = |f: &dyn Fn(i64, i64) -> bool| nodes.iter().find(|((i, j), _)| f(*i, *j)).map(|(k, _)| *k);
                let mut ok = true;
                if let Some((i, j)) = any_on(&|i, _| i == imin) {
                    ok &= edge_ok(obs_imin, i, j, true);
                }
                if let Some((i, j)) = any_on(&|i, _| i == imax) {
                    ok &= edge_ok(obs_imax, i, j, true);
                }
                if let Some((i, j)) = any_on(&|_, j| j == jmin) {
                    ok &= edge_ok(obs_jmin, i, j, false);
                }
                if let Some((i, j)) = any_on(&|_, j| j == jmax) {
                    ok &= edge_ok(obs_jmax, i, j, false);
                }
                if !ok {
                    continue;
                }
                // Colours: the square towards board (+a, +b) is dark when a + b is even.
                let mut agree = 0usize;
                for ((i, j), n) in &nodes {
                    let (a, b) = to_board(*i, *j);
                    let (da, db) = dirs(n);
                    let q = add(n.pos, scale(add(da, db), 0.5));
                    let dark = img.bilinear(q[0], q[1]) < grid.mid;
                    if dark == ((a + b) % 2 == 0) {
                        agree += 1;
                    }
                }
                if agree * 10 >= nodes.len() * 9 {
                    valid.push((rot, a0, b0, amin, bmin));
                }
            }
        }
    }
    match valid.len() {
        0 => Err(CornerError::NoPlacement { found: nodes.len(), cols: board.inner_cols, rows: board.inner_rows }),
        1 => {
            let (rot, a0, b0, amin, bmin) = valid[0];
            Ok(nodes
                .iter()
                .map(|((i, j), n)| {
                    let (a, b) = match rot {
                        0 => (*i, *j),
                        1 => (-*j, *i),
                        2 => (-*i, -*j),
                        _ => (*j, -*i),
                    };
                    ((a - amin + a0) as usize, (b - bmin + b0) as usize, *n)
                })
                .collect())
        }
        k => Err(CornerError::Ambiguous { found: nodes.len(), placements: k }),
    }
}

struct Gradients {
    gx: Image,
    gy: Image,
}

fn gradients(img: &ImageView<'_>) -> Gradients {
    let (w, h) = (img.width, img.height);
    let mut gx = vec![0f32; w * h];
    let mut gy = vec![0f32; w * h];
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            gx[y * w + x] = 0.5 * (img.at(x + 1, y) - img.at(x - 1, y));
            gy[y * w + x] = 0.5 * (img.at(x, y + 1) - img.at(x, y - 1));
        }
    }
    Gradients { gx: Image { width: w, height: h, data: gx }, gy: Image { width: w, height: h, data: gy } }
}

/// Förstner refinement: the point that every gradient in the window is
/// orthogonal to (q − p), Gaussian-weighted, iterated on a window centred at
/// the current estimate.
fn refine(g: &Gradients, p0: V2, half: usize) -> Option<V2> {
    let (gx, gy) = (g.gx.view(), g.gy.view());
    let hw = half as f64;
    let sw = 2.0 * (0.6 * hw).powi(2).max(1.0);
    let mut p = p0;
    for _ in 0..30 {
        let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for dy in -(half as i64)..=half as i64 {
            for dx in -(half as i64)..=half as i64 {
                let q = [p[0] + dx as f64, p[1] + dy as f64];
                if q[0] < 1.0 || q[1] < 1.0 || q[0] > (gx.width - 2) as f64 || q[1] > (gx.height - 2) as f64 {
                    return None;
                }
                let wgt = (-((dx * dx + dy * dy) as f64) / sw).exp();
                let ux = gx.bilinear(q[0], q[1]) as f64;
                let uy = gy.bilinear(q[0], q[1]) as f64;
                let (xx, xy, yy) = (ux * ux * wgt, ux * uy * wgt, uy * uy * wgt);
                a11 += xx;
                a12 += xy;
                a22 += yy;
                b1 += xx * q[0] + xy * q[1];
                b2 += xy * q[0] + yy * q[1];
            }
        }
        let det = a11 * a22 - a12 * a12;
        if det.abs() < 1e-12 * (a11 * a22).max(1e-30) {
            return None;
        }
        let np = [(a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det];
        let moved = norm(sub(np, p));
        p = np;
        if moved < 1e-3 {
            break;
        }
    }
    (norm(sub(p, p0)) <= hw.max(1.5)).then_some(p)
}

/// Sub-pixel corner by fitting an X-junction model to the raw pixels:
/// `b + a·tanh(d₁/s₁)·tanh(d₂/s₂)`, where d₁, d₂ are the signed distances to
/// the two edge lines through the corner (angles θ₁, θ₂) and s₁, s₂ their
/// blur, Gauss-weighted over a window inside the four squares
/// (Levenberg–Marquardt, analytic Jacobian). Gradient-based estimators
/// (Förstner, cornerSubPix) lock towards the pixel grid by up to ~0.15 px when
/// the edges are only 1–2 px wide and the squares under ~10 px, whatever the
/// blur kernel; a model of the junction sampled at the pixel centres has no
/// such preference (the profile's shape is symmetric about each edge).
/// `None` when the fit fails or wanders from `p0`; the caller keeps `p0`.
fn fit_junction(img: &ImageView<'_>, p0: V2, u: V2, v: V2, spacing: f64) -> Option<V2> {
    let r = ((0.5 * spacing).floor() as i64).clamp(2, 8);
    let (cx, cy) = (p0[0].round() as i64, p0[1].round() as i64);
    if cx - r < 0 || cy - r < 0 || cx + r >= img.width as i64 || cy + r >= img.height as i64 {
        return None;
    }
    let sw = 2.0 * (0.75 * r as f64).powi(2);
    let mut samples = Vec::with_capacity(((2 * r + 1) * (2 * r + 1)) as usize);
    for y in cy - r..=cy + r {
        for x in cx - r..=cx + r {
            let (qx, qy) = (x as f64, y as f64);
            let d2 = (qx - p0[0]).powi(2) + (qy - p0[1]).powi(2);
            samples.push((qx, qy, img.at(x as usize, y as usize) as f64, (-d2 / sw).exp()));
        }
    }
    // Parameters: px, py, θ₁, θ₂, s₁, s₂, a, b.
    let model = |k: &[f64; 8], qx: f64, qy: f64| -> (f64, [f64; 8]) {
        let (dx, dy) = (qx - k[0], qy - k[1]);
        let (s1, c1) = k[2].sin_cos();
        let (s2, c2) = k[3].sin_cos();
        let e1 = -s1 * dx + c1 * dy;
        let e2 = -s2 * dx + c2 * dy;
        let t1 = (e1 / k[4]).tanh();
        let t2 = (e2 / k[5]).tanh();
        let g1 = (1.0 - t1 * t1) / k[4];
        let g2 = (1.0 - t2 * t2) / k[5];
        let a = k[6];
        let m = k[7] + a * t1 * t2;
        let jac = [
            a * (g1 * s1 * t2 + t1 * g2 * s2),
            a * (-g1 * c1 * t2 - t1 * g2 * c2),
            a * g1 * (-c1 * dx - s1 * dy) * t2,
            a * t1 * g2 * (-c2 * dx - s2 * dy),
            -a * g1 * e1 / k[4] * t2,
            -a * t1 * g2 * e2 / k[5],
            t1 * t2,
            1.0,
        ];
        (m, jac)
    };
    // Edge line along u has its normal ⟂ u: θ₁ is u's angle, θ₂ is v's.
    let mut k = [p0[0], p0[1], u[1].atan2(u[0]), v[1].atan2(v[0]), 0.8, 0.8, 0.0, 0.0];
    // a, b by linear least squares at the starting geometry.
    {
        let (mut stt, mut st, mut s1, mut sti, mut si) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for &(qx, qy, val, w) in &samples {
            let mut kk = k;
            kk[6] = 1.0;
            let t = model(&kk, qx, qy).0;
            stt += w * t * t;
            st += w * t;
            s1 += w;
            sti += w * t * val;
            si += w * val;
        }
        let det = stt * s1 - st * st;
        if det.abs() < 1e-12 {
            return None;
        }
        k[6] = (sti * s1 - st * si) / det;
        k[7] = (stt * si - st * sti) / det;
    }
    // The optical image integrated over each pixel's area (4 × 4 points).
    let model = |k: &[f64; 8], qx: f64, qy: f64| -> (f64, [f64; 8]) {
        let (mut m, mut jac) = (0.0, [0.0; 8]);
        for oy in SUB_OFFSETS {
            for ox in SUB_OFFSETS {
                let (mi, ji) = model(k, qx + ox, qy + oy);
                m += mi;
                for (a, b) in jac.iter_mut().zip(ji) {
                    *a += b;
                }
            }
        }
        let n = (SUB_OFFSETS.len() * SUB_OFFSETS.len()) as f64;
        (m / n, jac.map(|v| v / n))
    };
    let cost =
        |k: &[f64; 8]| samples.iter().map(|&(qx, qy, val, w)| w * (model(k, qx, qy).0 - val).powi(2)).sum::<f64>();
    let mut c = cost(&k);
    let mut lambda = 1e-3;
    for _ in 0..60 {
        let mut jtj = nalgebra::SMatrix::<f64, 8, 8>::zeros();
        let mut jtr = nalgebra::SVector::<f64, 8>::zeros();
        for &(qx, qy, val, w) in &samples {
            let (m, jac) = model(&k, qx, qy);
            let jv = nalgebra::SVector::<f64, 8>::from_column_slice(&jac);
            jtj += w * jv * jv.transpose();
            jtr += w * (m - val) * jv;
        }
        let mut improved = false;
        for _ in 0..10 {
            let mut a = jtj;
            for d in 0..8 {
                a[(d, d)] += lambda * jtj[(d, d)].max(1e-12);
            }
            let Some(step) = a.cholesky().map(|ch| ch.solve(&jtr)) else {
                lambda *= 10.0;
                continue;
            };
            let mut nk = k;
            for (d, v) in nk.iter_mut().enumerate() {
                *v -= step[d];
            }
            if nk[4] <= 0.05 || nk[5] <= 0.05 {
                lambda *= 10.0;
                continue;
            }
            let nc = cost(&nk);
            if nc < c {
                let small_step = step[0].abs().max(step[1].abs()) < 1e-5;
                k = nk;
                c = nc;
                lambda = (lambda * 0.3).max(1e-9);
                improved = true;
                if small_step {
                    return accept(&k, p0);
                }
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    accept(&k, p0)
}

/// Sub-pixel sample offsets of the pixel-area integration in [`fit_junction`].
const SUB_OFFSETS: [f64; 4] = [-0.375, -0.125, 0.125, 0.375];

/// The fitted corner, when the fit stayed near the start with a sane blur.
fn accept(k: &[f64; 8], p0: V2) -> Option<V2> {
    let p = [k[0], k[1]];
    let blur_ok = (0.1..=4.0).contains(&k[4]) && (0.1..=4.0).contains(&k[5]);
    (blur_ok && norm(sub(p, p0)) <= 1.0 && p.iter().all(|v| v.is_finite())).then_some(p)
}

/// Removes corners that sit off the lattice of their neighbours (a spurious
/// saddle taken for a corner): the largest deviation from the neighbours'
/// prediction (central where both exist, else from the next two) first,
/// while it exceeds 0.15 of the square.
fn prune_off_lattice(corners: &mut Vec<Corner>, spacing: f64) {
    loop {
        let at: HashMap<(i64, i64), V2> = corners.iter().map(|c| ((c.i as i64, c.j as i64), c.px)).collect();
        let dev = |c: &Corner| -> f64 {
            let (i, j) = (c.i as i64, c.j as i64);
            let mut worst: f64 = 0.0;
            for (di, dj) in [(1i64, 0i64), (0, 1)] {
                let g = |k: i64| at.get(&(i + k * di, j + k * dj)).copied();
                let pred = match (g(-1), g(1), g(2), g(-2)) {
                    (Some(a), Some(b), _, _) => Some(scale(add(a, b), 0.5)),
                    (None, Some(b), Some(b2), _) => Some(sub(scale(b, 2.0), b2)),
                    (Some(a), None, _, Some(a2)) => Some(sub(scale(a, 2.0), a2)),
                    _ => None,
                };
                if let Some(p) = pred {
                    worst = worst.max(norm(sub(p, c.px)));
                }
            }
            worst
        };
        let Some((k, d)) = corners.iter().enumerate().map(|(k, c)| (k, dev(c))).max_by(|a, b| a.1.total_cmp(&b.1))
        else {
            return;
        };
        if d <= 0.15 * spacing {
            return;
        }
        corners.remove(k);
    }
}

/// Squares at least this large (px) are refined on the detection-smoothed
/// image (noise dominates); smaller ones on the raw image, because smoothing
/// comparable to the square moves the saddle under perspective.
const SMOOTH_REFINE_MIN_PX: f64 = 20.0;

fn refine_all(
    raw: &ImageView<'_>,
    smooth: &ImageView<'_>,
    board: &BoardSpec,
    nodes: Vec<(usize, usize, Node)>,
    _cfg: &CornerConfig,
) -> Detection {
    let spacing_of = |n: &Node| norm(n.u).min(norm(n.v));
    let median = {
        let mut s: Vec<f64> = nodes.iter().map(|(_, _, n)| spacing_of(n)).collect();
        s.sort_by(f64::total_cmp);
        s.get(s.len() / 2).copied().unwrap_or(0.0)
    };
    let small = median < SMOOTH_REFINE_MIN_PX;
    let g = gradients(if small { raw } else { smooth });
    let mut corners: Vec<Corner> = nodes
        .into_iter()
        .filter_map(|(i, j, n)| {
            let spacing = spacing_of(&n);
            let half = ((0.35 * spacing).floor() as usize).clamp(2, 10);
            let p = refine(&g, n.pos, half)?;
            // Small squares: the junction model fit, which does not lock to the pixel grid.
            let px = if small { fit_junction(raw, p, n.u, n.v, spacing).unwrap_or(p) } else { p };
            Some(Corner { i, j, px })
        })
        .collect();
    corners.sort_by_key(|c| board.index(c.i, c.j));
    corners.dedup_by_key(|c| board.index(c.i, c.j));
    prune_off_lattice(&mut corners, median);
    let complete = corners.len() == board.corners();
    Detection { corners, complete }
}
