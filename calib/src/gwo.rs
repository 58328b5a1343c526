//! Grey wolf optimisers over a box: the plain GWO (Mirjalili 2014; seed paper
//! eqs. 5–12) and the paper's improved GWO (chaotic initialisation, dynamic
//! weights eq. 13, Lévy flight eqs. 14–16 with β = 1.5, greedy selection).
//! Seeded (ChaCha8), so a run is reproducible.
//!
//! Two readings of the printed equations, stated so they can be checked:
//! - Eq. 13 prints X = (X1² + X2² + X3²) / (3·ΣXi). For X1 = X2 = X3 = x it
//!   gives x/3, so the pack would shrink towards the origin every step. We
//!   read it as the weighted mean Σ wi·Xi with wi = Xi/ΣXj, i.e. ΣXi²/ΣXi
//!   (the factor 3 dropped), computed in coordinates normalised to [1, 2]
//!   per dimension so every Xi is positive and the weights are defined.
//! - Eq. 16 prints σu without the usual 1/β power of Mantegna's formula; its
//!   own value, σu = 0.58 for β = 1.5, is that printed form, so we use it
//!   (Mantegna's would be 0.697).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::Serialize;

/// Settings shared by both optimisers.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GwoConfig {
    pub wolves: usize,
    pub iterations: usize,
    pub seed: u64,
}

/// The Lévy exponent β of eq. 15.
pub const LEVY_BETA: f64 = 1.5;

/// σu of eq. 16 as printed (no 1/β power): 0.58 for β = 1.5.
pub fn levy_sigma_u(beta: f64) -> f64 {
    let num = gamma(1.0 + beta) * (beta * std::f64::consts::PI / 2.0).sin();
    let den = 2f64.powf((beta - 1.0) / 2.0) * gamma((1.0 + beta) / 2.0) * beta;
    num / den
}

/// Γ(x) for x > 0 (Lanczos, g = 7), enough for σu.
fn gamma(x: f64) -> f64 {
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        return std::f64::consts::PI / ((std::f64::consts::PI * x).sin() * gamma(1.0 - x));
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + 7.5;
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    (2.0 * std::f64::consts::PI).sqrt() * t.powf(x + 0.5) * (-t).exp() * a
}

/// What an optimiser returns.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GwoResult {
    pub best: Vec<f64>,
    pub fitness: f64,
    pub evaluations: usize,
    /// Best fitness after each iteration.
    pub history: Vec<f64>,
}

struct Leaders {
    x: [Vec<f64>; 3],
    f: [f64; 3],
}

impl Leaders {
    fn new(dim: usize) -> Self {
        Leaders { x: [vec![0.0; dim], vec![0.0; dim], vec![0.0; dim]], f: [f64::INFINITY; 3] }
    }

    fn offer(&mut self, x: &[f64], f: f64) {
        if f < self.f[0] {
            self.x.swap(1, 2);
            self.x.swap(0, 1);
            self.f = [f, self.f[0], self.f[1]];
            self.x[0].copy_from_slice(x);
        } else if f < self.f[1] {
            self.x.swap(1, 2);
            self.f = [self.f[0], f, self.f[1]];
            self.x[1].copy_from_slice(x);
        } else if f < self.f[2] {
            self.f[2] = f;
            self.x[2].copy_from_slice(x);
        }
    }
}

/// Eqs. 7–11: the three leader-guided candidates for one coordinate.
#[inline]
fn guided(rng: &mut ChaCha8Rng, a: f64, leaders: &Leaders, d: usize, xk: f64) -> [f64; 3] {
    let mut out = [0.0; 3];
    for (i, o) in out.iter_mut().enumerate() {
        let big_a = 2.0 * a * rng.gen::<f64>() - a;
        let c = 2.0 * rng.gen::<f64>();
        let dist = (c * leaders.x[i][d] - xk).abs();
        *o = leaders.x[i][d] - big_a * dist;
    }
    out
}

fn clamp(x: &mut [f64], lo: &[f64], hi: &[f64]) {
    for ((v, l), h) in x.iter_mut().zip(lo).zip(hi) {
        *v = v.clamp(*l, *h);
    }
}

/// Plain GWO: uniform initialisation, X(t+1) = mean of the three guided candidates (eq. 12).
pub fn gwo(
    f: &dyn Fn(&[f64]) -> f64,
    lo: &[f64],
    hi: &[f64],
    cfg: &GwoConfig,
    progress: &mut dyn FnMut(usize, usize),
) -> GwoResult {
    let dim = lo.len();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut pack: Vec<Vec<f64>> =
        (0..cfg.wolves).map(|_| (0..dim).map(|d| lo[d] + rng.gen::<f64>() * (hi[d] - lo[d])).collect()).collect();
    let mut leaders = Leaders::new(dim);
    let mut evals = 0;
    for x in &pack {
        leaders.offer(x, f(x));
        evals += 1;
    }
    let mut history = Vec::with_capacity(cfg.iterations);
    for t in 0..cfg.iterations {
        let a = 2.0 * (1.0 - t as f64 / cfg.iterations as f64);
        for x in pack.iter_mut() {
            for (d, xd) in x.iter_mut().enumerate() {
                let g = guided(&mut rng, a, &leaders, d, *xd);
                *xd = (g[0] + g[1] + g[2]) / 3.0;
            }
            clamp(x, lo, hi);
        }
        for x in &pack {
            leaders.offer(x, f(x));
            evals += 1;
        }
        history.push(leaders.f[0]);
        progress(t + 1, cfg.iterations);
    }
    GwoResult { best: leaders.x[0].clone(), fitness: leaders.f[0], evaluations: evals, history }
}

/// The improved GWO of the seed paper: logistic-map (chaotic) initialisation,
/// dynamic weights (eq. 13, read as above), a Lévy-flight candidate (eqs.
/// 14–16) and greedy selection of the better of the two for every wolf.
pub fn improved_gwo(
    f: &dyn Fn(&[f64]) -> f64,
    lo: &[f64],
    hi: &[f64],
    cfg: &GwoConfig,
    progress: &mut dyn FnMut(usize, usize),
) -> GwoResult {
    let dim = lo.len();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    // Work in z ∈ [1, 2]^dim: x = lo + (z − 1)(hi − lo).
    let to_x = |z: &[f64], out: &mut [f64]| {
        for d in 0..dim {
            out[d] = lo[d] + (z[d] - 1.0) * (hi[d] - lo[d]);
        }
    };
    let (zlo, zhi) = (vec![1.0; dim], vec![2.0; dim]);
    // Chaotic initialisation: the logistic map c ← 4c(1 − c), one orbit per dimension.
    let mut chaos: Vec<f64> = (0..dim).map(|_| rng.gen_range(0.05..0.95)).collect();
    let mut pack: Vec<Vec<f64>> = Vec::with_capacity(cfg.wolves);
    for _ in 0..cfg.wolves {
        let z: Vec<f64> = chaos
            .iter_mut()
            .map(|c| {
                *c = 4.0 * *c * (1.0 - *c);
                if !(1e-9..1.0 - 1e-9).contains(c) {
                    *c = 0.123_456_7;
                }
                1.0 + *c
            })
            .collect();
        pack.push(z);
    }
    let fz = |z: &[f64], buf: &mut Vec<f64>| {
        to_x(z, buf);
        f(buf)
    };
    let mut buf = vec![0.0; dim];
    let mut leaders = Leaders::new(dim);
    let mut evals = 0;
    for z in &pack {
        leaders.offer(z, fz(z, &mut buf));
        evals += 1;
    }
    let sigma_u = levy_sigma_u(LEVY_BETA);
    let mut history = Vec::with_capacity(cfg.iterations);
    let mut cand13 = vec![0.0; dim];
    let mut cand14 = vec![0.0; dim];
    let mut fit = vec![0.0; cfg.wolves];
    for t in 0..cfg.iterations {
        let a = 2.0 * (1.0 - t as f64 / cfg.iterations as f64);
        for (k, z) in pack.iter_mut().enumerate() {
            for d in 0..dim {
                let g = guided(&mut rng, a, &leaders, d, z[d]).map(|v| v.clamp(1.0, 2.0));
                // Eq. 13: weights proportional to the candidates themselves.
                cand13[d] = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]) / (g[0] + g[1] + g[2]);
                // Eqs. 14–15: a Lévy step from the wolf towards α.
                let u: f64 = rng.sample::<f64, _>(StandardNormal) * sigma_u;
                let v: f64 = rng.sample(StandardNormal);
                let lv = u / v.abs().max(1e-12).powf(1.0 / LEVY_BETA);
                cand14[d] = lv * (leaders.x[0][d] - z[d]) + z[d];
            }
            clamp(&mut cand13, &zlo, &zhi);
            clamp(&mut cand14, &zlo, &zhi);
            let f13 = fz(&cand13, &mut buf);
            let f14 = fz(&cand14, &mut buf);
            evals += 2;
            // Greedy: the better of the two becomes the wolf's position.
            if f13 <= f14 {
                z.copy_from_slice(&cand13);
                fit[k] = f13;
            } else {
                z.copy_from_slice(&cand14);
                fit[k] = f14;
            }
        }
        for (z, fv) in pack.iter().zip(&fit) {
            leaders.offer(z, *fv);
        }
        history.push(leaders.f[0]);
        progress(t + 1, cfg.iterations);
    }
    let mut best = vec![0.0; dim];
    to_x(&leaders.x[0], &mut best);
    GwoResult { best, fitness: leaders.f[0], evaluations: evals, history }
}
