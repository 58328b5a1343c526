//! Levenberg–Marquardt (the `levenberg-marquardt` crate) on block-structured
//! problems: global parameters touch every residual block, local parameters
//! only their own block (a view). The Jacobian is numeric (central
//! differences), evaluated block by block so local columns cost one view each.

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt, TerminationReason};
use nalgebra::{DMatrix, DVector, Dyn, Owned};

/// Residuals of one block given the global and that block's local parameters.
pub(crate) type BlockFn<'a> = dyn Fn(usize, &[f64], &[f64], &mut [f64]) + 'a;

pub(crate) struct BlockProblem<'a> {
    pub n_global: usize,
    pub n_local: usize,
    /// Residual rows per block.
    pub rows: Vec<usize>,
    pub f: &'a BlockFn<'a>,
    x: DVector<f64>,
    offsets: Vec<usize>,
}

impl<'a> BlockProblem<'a> {
    pub fn new(n_global: usize, n_local: usize, rows: Vec<usize>, f: &'a BlockFn<'a>, x0: Vec<f64>) -> Self {
        let mut offsets = Vec::with_capacity(rows.len() + 1);
        let mut acc = 0;
        for r in &rows {
            offsets.push(acc);
            acc += r;
        }
        offsets.push(acc);
        BlockProblem { n_global, n_local, rows, f, x: DVector::from_vec(x0), offsets }
    }

    fn m(&self) -> usize {
        self.offsets.last().copied().unwrap_or(0)
    }

    fn split<'x>(&self, x: &'x [f64], k: usize) -> (&'x [f64], &'x [f64]) {
        let g = &x[..self.n_global];
        let s = self.n_global + k * self.n_local;
        (g, &x[s..s + self.n_local])
    }

    fn eval_block(&self, x: &[f64], k: usize, out: &mut [f64]) {
        let (g, l) = self.split(x, k);
        (self.f)(k, g, l, out);
    }

    pub fn residual_vec(&self, x: &[f64]) -> Vec<f64> {
        let mut r = vec![0.0; self.m()];
        for k in 0..self.rows.len() {
            self.eval_block(x, k, &mut r[self.offsets[k]..self.offsets[k + 1]]);
        }
        r
    }
}

fn step(v: f64) -> f64 {
    1e-6 * v.abs().max(1e-2)
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for BlockProblem<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, x: &DVector<f64>) {
        self.x.copy_from(x);
    }

    fn params(&self) -> DVector<f64> {
        self.x.clone()
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        let r = self.residual_vec(self.x.as_slice());
        r.iter().all(|v| v.is_finite()).then(|| DVector::from_vec(r))
    }

    fn jacobian(&self) -> Option<DMatrix<f64>> {
        let n = self.x.len();
        let mut jac = DMatrix::zeros(self.m(), n);
        let mut x = self.x.as_slice().to_vec();
        let max_rows = self.rows.iter().copied().max().unwrap_or(0);
        let (mut rp, mut rm) = (vec![0.0; max_rows], vec![0.0; max_rows]);
        for k in 0..self.rows.len() {
            let rows = self.rows[k];
            let o = self.offsets[k];
            let local0 = self.n_global + k * self.n_local;
            let cols = (0..self.n_global).chain(local0..local0 + self.n_local);
            for j in cols {
                let x0 = x[j];
                let h = step(x0);
                x[j] = x0 + h;
                self.eval_block(&x, k, &mut rp[..rows]);
                x[j] = x0 - h;
                self.eval_block(&x, k, &mut rm[..rows]);
                x[j] = x0;
                for i in 0..rows {
                    jac[(o + i, j)] = (rp[i] - rm[i]) / (2.0 * h);
                }
            }
        }
        jac.iter().all(|v| v.is_finite()).then_some(jac)
    }
}

/// Minimises; returns the parameters and the final RMS residual.
pub(crate) fn minimize(p: BlockProblem<'_>) -> Result<(Vec<f64>, f64), String> {
    let m = p.m().max(1);
    let (p, report) = LevenbergMarquardt::new().with_patience(200).minimize(p);
    match report.termination {
        TerminationReason::Converged { .. }
        | TerminationReason::LostPatience
        | TerminationReason::NoImprovementPossible(_) => {}
        other => return Err(format!("Levenberg-Marquardt stopped: {other:?}")),
    }
    let x = p.params().as_slice().to_vec();
    let r = p.residual_vec(&x);
    let rms = (r.iter().map(|v| v * v).sum::<f64>() / m as f64).sqrt();
    if !rms.is_finite() {
        return Err("non-finite residuals".into());
    }
    Ok((x, rms))
}
