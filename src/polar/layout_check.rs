//! Estimates the mosaic layout from a frame, so the daemon can warn when the
//! configured layout disagrees with the data.
//!
//! What a frame can tell (every `MosaicLayout` already has orthogonal
//! diagonals; the 8 of them differ by which diagonal is 0/90 and the order
//! within each diagonal):
//! 1. *Orthogonal pairs sit on the diagonals.* Orthogonal analysers sum to s0
//!    (I0+I90 = I45+I135), so pairing the cells into two sums leaves only
//!    noise for the right pairing and |s1 ± s2| for the wrong ones. Measured
//!    in flat regions (low s0 gradient) so that spatial offsets between cells
//!    do not masquerade as polarization. Needs polarized content; on
//!    unpolarized content all pairings agree and the check says so.
//! 2. *Which diagonal is 0/90 and the order within each.* The 8 layouts map
//!    the true AoP φ to φ+k·45° and/or −φ, so an unknown scene cannot decide
//!    alone. With a scene prior it can: at occluding contours of diffuse
//!    objects the AoP is perpendicular to the contour, i.e. parallel to the
//!    intensity gradient. The score (−1..1) is the DoP- and gradient-weighted
//!    mean of cos(2φ − 2ψ) over edges (ψ = gradient direction). What stays
//!    unidentifiable: (a) the angle sign convention (a mirrored layout plus
//!    the opposite convention scores the same; we fix φ from +x towards +y,
//!    image down, as in `zenith::normal_candidates`), and (b) diffuse vs
//!    specular: φ+90° (the 180°-rotated layout) flips the score's sign,
//!    exactly what specular-dominated edges do. So the prior only separates
//!    the 8 layouts into 4 pairs {L, L rotated 180°} plus a weak sign.
//!    Verify once with a polarizer sheet of known orientation.

use serde::{Deserialize, Serialize};
use stairsense_drivers::layout::Angle;
use stairsense_drivers::MosaicLayout;

use super::error::PolarError;
use super::raw::RawView;
use super::unpack::unpack_rows;

/// Outcome for the daemon.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "verdict")]
pub enum LayoutVerdict {
    /// Orthogonal diagonals confirmed and the edge prior clearly picks the
    /// configured layout.
    Consistent,
    /// Orthogonal diagonals confirmed; which of the 8 layouts it is cannot be
    /// told from this frame (the usual outcome: see the module docs). Not a
    /// reason to warn; verify once with a polarizer sheet.
    OrthogonalOnly,
    /// Orthogonal diagonals confirmed and the edge prior clearly picks
    /// another layout: warn (it rests on a scene prior, so say so).
    Disagrees { estimated: MosaicLayout },
    /// The orthogonal pairs are not on the diagonals: not the expected
    /// mosaic at all (binned, already demosaiced, wrong sensor): warn.
    NotOrthogonalDiagonals,
    /// Not enough polarized content or edges to decide.
    Inconclusive { reason: String },
}

/// Evidence behind the verdict.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LayoutReport {
    pub configured: MosaicLayout,
    pub verdict: LayoutVerdict,
    /// Mean |pair-sum difference| in flat regions for pairing the cells by
    /// diagonals, by rows, by columns (code units).
    pub residual_diag: f64,
    pub residual_rows: f64,
    pub residual_cols: f64,
    /// Mean DoP in the flat regions (the polarization signal check 1 needs).
    pub flat_dop: f64,
    /// Edge-alignment score of each of the 8 layouts (diffuse prior).
    pub scores: Vec<(MosaicLayout, f64)>,
    /// The best-scoring layout under the diffuse prior.
    pub best: MosaicLayout,
    /// Superpixels used as flat and as edges.
    pub flat_pixels: usize,
    pub edge_pixels: usize,
}

impl LayoutReport {
    /// A line for the daemon's log when the data contradicts the config;
    /// `None` when there is nothing to warn about.
    pub fn warning(&self) -> Option<String> {
        match &self.verdict {
            LayoutVerdict::Disagrees { estimated } => Some(format!(
                "mosaic layout: configured {}, but edge statistics point at {} (diffuse-contour prior; check ReverseX/Y, OffsetX/Y, or verify with a polarizer sheet)",
                self.configured, estimated
            )),
            LayoutVerdict::NotOrthogonalDiagonals => Some(format!(
                "mosaic layout: orthogonal analyser pairs are not on the diagonals (residual diag {:.2} vs rows {:.2} / cols {:.2}); is this a raw polarization mosaic?",
                self.residual_diag, self.residual_rows, self.residual_cols
            )),
            _ => None,
        }
    }
}

/// Minimum flat-region DoP for check 1 to mean anything.
const MIN_FLAT_DOP: f64 = 0.01;
/// Edge-prior score and margin over the runner-up needed to name a layout.
/// Measured: on the synthetic Upstairs scene the prior picks the true layout
/// (scores below these thresholds, though). On the two real frames in
/// shared/data it does not: the glossy camera body scores the true layout at
/// −0.093 and its 180° twin at +0.093 (specular edges flip the sign, as the
/// module docs predict), and the polarizer sheet, whose AoP has nothing to do
/// with its edges, scores a mirrored layout best (+0.199, true −0.128). So
/// only a much stronger signal may decide.
const MIN_SCORE: f64 = 0.3;
const MIN_MARGIN: f64 = 0.15;

/// Runs both checks on `raw` against `configured` (the view's own layout is
/// ignored). Allocates its working planes: a start-up check, not per frame.
pub fn check_layout(raw: &RawView<'_>, configured: MosaicLayout) -> Result<LayoutReport, PolarError> {
    let (w, h) = (raw.width(), raw.height());
    let (ow, oh) = (w / 2, h / 2);
    let mut cells: [Vec<f32>; 4] = std::array::from_fn(|_| vec![0.0; ow * oh]);
    let mut row = vec![0u16; 2 * w];
    for y in 0..oh {
        unpack_rows(raw, 2 * y, &mut row);
        let (r0, r1) = row.split_at(w);
        for x in 0..ow {
            let k = y * ow + x;
            cells[0][k] = f32::from(r0[2 * x]);
            cells[1][k] = f32::from(r0[2 * x + 1]);
            cells[2][k] = f32::from(r1[2 * x]);
            cells[3][k] = f32::from(r1[2 * x + 1]);
        }
    }
    let sum = |k: usize| -> f64 { cells.iter().map(|c| f64::from(c[k])).sum() };
    // Gradient of the superpixel sum, central differences, y down.
    let mut grad = Vec::with_capacity(ow * oh);
    for y in 1..oh.saturating_sub(1) {
        for x in 1..ow.saturating_sub(1) {
            let k = y * ow + x;
            let gx = sum(k + 1) - sum(k - 1);
            let gy = sum(k + ow) - sum(k - ow);
            grad.push((k, gx, gy, gx.abs() + gy.abs()));
        }
    }
    if grad.len() < 16 {
        return Err(PolarError::BadDimensions { width: w, height: h });
    }
    let mut mags: Vec<f64> = grad.iter().map(|g| g.3).collect();
    let q = |mags: &mut Vec<f64>, f: f64| -> f64 {
        let i = ((mags.len() - 1) as f64 * f) as usize;
        let (_, v, _) = mags.select_nth_unstable_by(i, |a, b| a.total_cmp(b));
        *v
    };
    let flat_th = q(&mut mags, 0.25);
    let edge_th = q(&mut mags, 0.90);

    // Check 1 on flat superpixels.
    let (mut rd, mut rr, mut rc, mut dop, mut nf) = (0.0, 0.0, 0.0, 0.0, 0usize);
    for &(k, _, _, m) in &grad {
        if m > flat_th {
            continue;
        }
        let p: [f64; 4] = std::array::from_fn(|c| f64::from(cells[c][k]));
        rd += (p[0] + p[3] - p[1] - p[2]).abs();
        rr += (p[0] + p[1] - p[2] - p[3]).abs();
        rc += (p[0] + p[2] - p[1] - p[3]).abs();
        let s0 = (p[0] + p[1] + p[2] + p[3]) * 0.5;
        if s0 > 0.0 {
            dop += ((p[0] - p[3]).powi(2) + (p[1] - p[2]).powi(2)).sqrt() / s0;
        }
        nf += 1;
    }
    let nfd = nf.max(1) as f64;
    let (rd, rr, rc, flat_dop) = (rd / nfd, rr / nfd, rc / nfd, dop / nfd);

    // Check 2 on edge superpixels.
    let layouts = MosaicLayout::all();
    let mut scores = Vec::with_capacity(layouts.len());
    let mut ne = 0usize;
    for l in &layouts {
        let c = |a: Angle| l.cell_of(a);
        let (c0, c45, c90, c135) = (c(Angle::A0), c(Angle::A45), c(Angle::A90), c(Angle::A135));
        let (mut num, mut den) = (0.0f64, 0.0f64);
        ne = 0;
        for &(k, gx, gy, m) in &grad {
            if m < edge_th || m <= 0.0 {
                continue;
            }
            let s1 = f64::from(cells[c0][k] - cells[c90][k]);
            let s2 = f64::from(cells[c45][k] - cells[c135][k]);
            num += s1 * (gx * gx - gy * gy) + s2 * 2.0 * gx * gy;
            den += (s1 * s1 + s2 * s2).sqrt() * (gx * gx + gy * gy);
            ne += 1;
        }
        scores.push((*l, if den > 0.0 { num / den } else { 0.0 }));
    }
    let mut ranked = scores.clone();
    ranked.sort_by(|a, b| b.1.total_cmp(&a.1));
    let best = ranked.first().map(|s| s.0).unwrap_or(configured);
    let best_score = ranked.first().map(|s| s.1).unwrap_or(0.0);
    let runner_up = ranked.get(1).map(|s| s.1).unwrap_or(0.0);

    let verdict = if flat_dop < MIN_FLAT_DOP && best_score.abs() < MIN_SCORE {
        LayoutVerdict::Inconclusive {
            reason: format!("too little polarized content (flat DoP {flat_dop:.4}, edge score {best_score:.3})"),
        }
    } else if flat_dop >= MIN_FLAT_DOP && rd > 0.8 * rr.min(rc) {
        LayoutVerdict::NotOrthogonalDiagonals
    } else if flat_dop < MIN_FLAT_DOP {
        LayoutVerdict::Inconclusive {
            reason: format!("too little polarized content in flat regions (DoP {flat_dop:.4})"),
        }
    } else if best_score < MIN_SCORE || best_score - runner_up < MIN_MARGIN {
        LayoutVerdict::OrthogonalOnly
    } else if best == configured {
        LayoutVerdict::Consistent
    } else {
        LayoutVerdict::Disagrees { estimated: best }
    };
    Ok(LayoutReport {
        configured,
        verdict,
        residual_diag: rd,
        residual_rows: rr,
        residual_cols: rc,
        flat_dop,
        scores,
        best,
        flat_pixels: nf,
        edge_pixels: ne,
    })
}
