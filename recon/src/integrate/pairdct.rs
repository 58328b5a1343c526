//! DCT-II and DCT-III of real rows two at a time through one complex FFT
//! (Makhoul's reordering, the second row in the imaginary part). rustdct's
//! convert-to-FFT path runs a complex FFT per real row, half of it on
//! zeros: packing two rows halves the FFT work of the Poisson solves.
//!
//! Conventions are rustdct's (unnormalised): DCT-II X_k = Σ x_n cos(π(n+½)k/N),
//! DCT-III x_n = X_0/2 + Σ_{k≥1} X_k cos(π(n+½)k/N), so DCT-III ∘ DCT-II = N/2.

use std::sync::Arc;

use rustfft::num_complex::Complex32;
use rustfft::{Fft, FftPlanner};

/// `dct2` or `dct3`: (rows a, b or None, scratch).
type PairFn = fn(&PairDct, &mut [f32], Option<&mut [f32]>, &mut [Complex32]);

/// One transform length's plans and twiddles (shared by every band).
pub struct PairDct {
    n: usize,
    fwd: Arc<dyn Fft<f32>>,
    inv: Arc<dyn Fft<f32>>,
    /// W_k = e^{−iπk/(2N)}.
    tw: Vec<Complex32>,
}

impl std::fmt::Debug for PairDct {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PairDct").field("n", &self.n).finish()
    }
}

impl PairDct {
    pub fn new(n: usize) -> Self {
        let mut planner = FftPlanner::new();
        let tw = (0..n)
            .map(|k| {
                let a = -std::f64::consts::PI * k as f64 / (2.0 * n as f64);
                Complex32::new(a.cos() as f32, a.sin() as f32)
            })
            .collect();
        PairDct { n, fwd: planner.plan_fft_forward(n), inv: planner.plan_fft_inverse(n), tw }
    }

    /// Complex scratch one band needs: the packed row plus the FFT's own.
    pub fn scratch_len(&self) -> usize {
        self.n + self.fwd.get_inplace_scratch_len().max(self.inv.get_inplace_scratch_len())
    }

    /// DCT-II of `a` and `b` in place (`b` may be None: one row alone).
    pub fn dct2(&self, a: &mut [f32], b: Option<&mut [f32]>, scratch: &mut [Complex32]) {
        let n = self.n;
        let (buf, fs) = scratch.split_at_mut(n);
        let (buf, a) = (&mut buf[..n], &mut a[..n]);
        let tw = &self.tw[..n];
        // v = even samples ascending, then odd samples descending.
        let half = n.div_ceil(2);
        match &b {
            Some(b) => {
                let b = &b[..n];
                for m in 0..half {
                    buf[m] = Complex32::new(a[2 * m], b[2 * m]);
                }
                for m in 0..n / 2 {
                    buf[n - 1 - m] = Complex32::new(a[2 * m + 1], b[2 * m + 1]);
                }
            }
            None => {
                for m in 0..half {
                    buf[m] = Complex32::new(a[2 * m], 0.0);
                }
                for m in 0..n / 2 {
                    buf[n - 1 - m] = Complex32::new(a[2 * m + 1], 0.0);
                }
            }
        }
        self.fwd.process_with_scratch(buf, &mut fs[..self.fwd.get_inplace_scratch_len()]);
        // Split the two real spectra: Va = (Z_k + Z*_{N−k})/2, Vb = (Z_k − Z*_{N−k})/(2i);
        // X_k = Re(W_k V_k) = Wr·Vr − Wi·Vi.
        match b {
            Some(b) => {
                let b = &mut b[..n];
                for k in 0..n {
                    let z = buf[k];
                    let c = buf[if k == 0 { 0 } else { n - k }];
                    // c is used conjugated: (cr, −ci).
                    let (var, vai) = (0.5 * (z.re + c.re), 0.5 * (z.im - c.im));
                    let (vbr, vbi) = (0.5 * (z.im + c.im), 0.5 * (c.re - z.re));
                    let w = tw[k];
                    a[k] = w.re * var - w.im * vai;
                    b[k] = w.re * vbr - w.im * vbi;
                }
            }
            None => {
                for k in 0..n {
                    let (z, w) = (buf[k], tw[k]);
                    a[k] = w.re * z.re - w.im * z.im;
                }
            }
        }
    }

    /// DCT-III of `a` and `b` in place (`b` may be None).
    pub fn dct3(&self, a: &mut [f32], b: Option<&mut [f32]>, scratch: &mut [Complex32]) {
        let n = self.n;
        let (buf, fs) = scratch.split_at_mut(n);
        let (buf, a) = (&mut buf[..n], &mut a[..n]);
        let tw = &self.tw[..n];
        // V_k = W*_k (X_k − i X_{N−k}) (X_N = 0) is the spectrum of the reordered
        // signal; the two rows' spectra are packed as Va + i·Vb.
        match &b {
            Some(b) => {
                let b = &b[..n];
                for k in 0..n {
                    let w = tw[k].conj();
                    let (ar, ai, br, bi) =
                        if k == 0 { (a[0], 0.0, b[0], 0.0) } else { (a[k], -a[n - k], b[k], -b[n - k]) };
                    let (va, vb) = (w * Complex32::new(ar, ai), w * Complex32::new(br, bi));
                    buf[k] = Complex32::new(va.re - vb.im, va.im + vb.re);
                }
            }
            None => {
                for k in 0..n {
                    let w = tw[k].conj();
                    let (ar, ai) = if k == 0 { (a[0], 0.0) } else { (a[k], -a[n - k]) };
                    buf[k] = w * Complex32::new(ar, ai);
                }
            }
        }
        self.inv.process_with_scratch(buf, &mut fs[..self.inv.get_inplace_scratch_len()]);
        // The unnormalised inverse gives N·v; rustdct's DCT-III is (N/2)·v.
        let half = n.div_ceil(2);
        match b {
            Some(b) => {
                let b = &mut b[..n];
                for m in 0..half {
                    a[2 * m] = 0.5 * buf[m].re;
                    b[2 * m] = 0.5 * buf[m].im;
                }
                for m in 0..n / 2 {
                    a[2 * m + 1] = 0.5 * buf[n - 1 - m].re;
                    b[2 * m + 1] = 0.5 * buf[n - 1 - m].im;
                }
            }
            None => {
                for m in 0..half {
                    a[2 * m] = 0.5 * buf[m].re;
                }
                for m in 0..n / 2 {
                    a[2 * m + 1] = 0.5 * buf[n - 1 - m].re;
                }
            }
        }
    }

    /// Every row of a row-major block (`rows × n`) in pairs.
    pub fn dct2_rows(&self, blk: &mut [f32], scratch: &mut [Complex32]) {
        self.rows(blk, scratch, Self::dct2);
    }
    pub fn dct3_rows(&self, blk: &mut [f32], scratch: &mut [Complex32]) {
        self.rows(blk, scratch, Self::dct3);
    }

    /// DCT-II, then `x · norm / (eig + lambda)` (0 where that divisor is not
    /// positive), then DCT-III, two rows at a time: each pair stays in cache
    /// through all three steps (`eig` has `blk`'s layout).
    pub fn filter_rows(&self, blk: &mut [f32], eig: &[f32], lambda: f32, norm: f32, scratch: &mut [Complex32]) {
        let n = self.n;
        let scale = |x: &mut [f32], e: &[f32]| {
            for (v, e) in x.iter_mut().zip(e) {
                let d = e + lambda;
                *v = if d > 0.0 { *v * norm / d } else { 0.0 };
            }
        };
        let mut pairs = blk.chunks_exact_mut(2 * n);
        let mut eigs = eig.chunks_exact(2 * n);
        for (pr, ep) in (&mut pairs).zip(&mut eigs) {
            let (a, b) = pr.split_at_mut(n);
            self.dct2(a, Some(&mut *b), scratch);
            scale(a, &ep[..n]);
            scale(b, &ep[n..]);
            self.dct3(a, Some(b), scratch);
        }
        let rest = pairs.into_remainder();
        if rest.len() == n {
            self.dct2(rest, None, scratch);
            scale(rest, eigs.remainder());
            self.dct3(rest, None, scratch);
        }
    }

    fn rows(&self, blk: &mut [f32], scratch: &mut [Complex32], f: PairFn) {
        let mut pairs = blk.chunks_exact_mut(2 * self.n);
        for pr in &mut pairs {
            let (a, b) = pr.split_at_mut(self.n);
            f(self, a, Some(b), scratch);
        }
        let rest = pairs.into_remainder();
        if rest.len() == self.n {
            f(self, rest, None, scratch);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rustdct::DctPlanner;

    fn rows(n: usize, count: usize) -> Vec<f32> {
        (0..n * count).map(|i| ((i * 7919) % 1013) as f32 / 101.3 - 5.0 + (i as f32 * 0.37).sin()).collect()
    }

    /// Both transforms against rustdct, for even and odd lengths and an odd
    /// number of rows (the last one alone).
    #[test]
    fn matches_rustdct() {
        for n in [2usize, 3, 5, 8, 17, 500, 600, 601] {
            let pd = PairDct::new(n);
            let mut sc = vec![Complex32::new(0.0, 0.0); pd.scratch_len()];
            let r = DctPlanner::new().plan_dct2(n);
            let mut rsc = vec![0.0f32; r.get_scratch_len()];
            let src = rows(n, 3);
            let scale = src.iter().fold(0.0f32, |m, v| m.max(v.abs())) * n as f32;
            for kind in [2, 3] {
                let mut ours = src.clone();
                let mut want = src.clone();
                if kind == 2 {
                    pd.dct2_rows(&mut ours, &mut sc);
                } else {
                    pd.dct3_rows(&mut ours, &mut sc);
                }
                for row in want.chunks_mut(n) {
                    if kind == 2 {
                        r.process_dct2_with_scratch(row, &mut rsc);
                    } else {
                        r.process_dct3_with_scratch(row, &mut rsc);
                    }
                }
                for (i, (o, w)) in ours.iter().zip(&want).enumerate() {
                    assert!((o - w).abs() <= 2e-6 * scale, "n {n} DCT-{kind} at {i}: {o} vs {w}");
                }
            }
        }
    }

    /// The fused filter against the three separate passes, bit for bit, on
    /// an odd number of rows (the last alone) and a zero divisor.
    #[test]
    fn filter_rows_matches_the_separate_passes() {
        let (n, count) = (500, 5);
        let pd = PairDct::new(n);
        let mut sc = vec![Complex32::new(0.0, 0.0); pd.scratch_len()];
        let src = rows(n, count);
        let eig: Vec<f32> = (0..n * count).map(|i| (i % 97) as f32 * 0.05).collect();
        let (lambda, norm) = (0.0, 4.0 / (n * count) as f32);
        let mut want = src.clone();
        pd.dct2_rows(&mut want, &mut sc);
        for (v, e) in want.iter_mut().zip(&eig) {
            let d = e + lambda;
            *v = if d > 0.0 { *v * norm / d } else { 0.0 };
        }
        pd.dct3_rows(&mut want, &mut sc);
        let mut got = src.clone();
        pd.filter_rows(&mut got, &eig, lambda, norm, &mut sc);
        assert_eq!(got, want);
    }

    /// DCT-III ∘ DCT-II = N/2 on paired rows.
    #[test]
    fn round_trip() {
        let n = 600;
        let pd = PairDct::new(n);
        let mut sc = vec![Complex32::new(0.0, 0.0); pd.scratch_len()];
        let src = rows(n, 4);
        let mut x = src.clone();
        pd.dct2_rows(&mut x, &mut sc);
        pd.dct3_rows(&mut x, &mut sc);
        for (o, s) in x.iter().zip(&src) {
            assert!((o * 2.0 / n as f32 - s).abs() < 1e-4, "{o} vs {s}");
        }
    }
}
