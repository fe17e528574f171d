//! A sparse GP dynamics model (FITC) for tasks whose data outgrow the full GP: the posterior
//! is carried by m inducing inputs, so moment matching costs O(m²) per output pair whatever
//! the number n of training points. The same moment-matching code serves it: FITC's
//! predictive distribution has the full GP's form with the inducing inputs as support points,
//! β = Σ K_uf Λ⁻¹ y and K_uu⁻¹ − Σ in place of (K + sn²I)⁻¹, where
//! Σ = (K_uu + K_uf Λ⁻¹ K_fu)⁻¹ and Λ = diag(k_ff − Q_ff) + sn²I.

use super::fitc::{fitc_nlml, kuu_jittered};
use super::kernel::{SeHyper, se_kernel};
use super::train::{GpModel, TrainOptions, check_training_data};
use super::uncertain_jac::GpPosterior;
use crate::error::{Error, Result, check_dim};
use crate::math::linalg::{cholesky_inverse, cholesky_jitter_used};
use crate::optim::minimize_lbfgs;
use nalgebra::{DMatrix, DVector};

/// Settings of the sparse model.
#[derive(Clone, Debug)]
pub struct SparseOptions {
    /// Number of inducing inputs m.
    pub inducing: usize,
    /// Training of the hyperparameters (on the inducing subset of the data).
    pub train: TrainOptions,
    /// L-BFGS iterations placing the inducing inputs on the FITC marginal likelihood of all
    /// the data (0: they stay on the farthest-point subset).
    pub inducing_iters: u64,
}

impl Default for SparseOptions {
    fn default() -> Self {
        Self { inducing: 300, train: TrainOptions::default(), inducing_iters: 500 }
    }
}

/// A FITC sparse GP with one hyperparameter set per output.
#[derive(Clone, Debug)]
pub struct SparseGpModel {
    pub posterior: GpPosterior,
}

/// `m` rows of `x` spread over its range: greedy farthest-point selection (deterministic),
/// starting from the row nearest the mean, in the metric of the inputs' spreads.
pub fn farthest_points(x: &DMatrix<f64>, m: usize) -> Vec<usize> {
    let (n, d) = x.shape();
    let m = m.min(n);
    if m == 0 {
        return vec![];
    }
    let mean = DVector::from_fn(d, |k, _| x.column(k).mean());
    let scale = DVector::from_fn(d, |k, _| {
        let c = x.column(k);
        let v = c.iter().map(|v| (v - mean[k]).powi(2)).sum::<f64>() / n as f64;
        if v > 0.0 { 1.0 / v } else { 1.0 }
    });
    let dist = |i: usize, z: &DVector<f64>| (0..d).map(|k| (x[(i, k)] - z[k]).powi(2) * scale[k]).sum::<f64>();
    let first = (0..n).min_by(|&a, &b| dist(a, &mean).total_cmp(&dist(b, &mean))).expect("n > 0");
    let mut chosen = vec![first];
    let row = |i: usize| DVector::from_fn(d, |k, _| x[(i, k)]);
    let mut nearest: Vec<f64> = (0..n).map(|i| dist(i, &row(first))).collect();
    while chosen.len() < m {
        let next = (0..n).max_by(|&a, &b| nearest[a].total_cmp(&nearest[b])).expect("n > 0");
        chosen.push(next);
        let r = row(next);
        for (i, v) in nearest.iter_mut().enumerate() {
            *v = v.min(dist(i, &r));
        }
    }
    chosen
}

/// Inducing inputs (from `xu0`) minimizing the FITC NLML of the data at fixed
/// hyperparameters, by L-BFGS for at most `iters` iterations (the best point seen is kept).
pub fn place_inducing(
    x: &DMatrix<f64>,
    y: &DMatrix<f64>,
    xu0: DMatrix<f64>,
    loghyp: &DMatrix<f64>,
    iters: u64,
    name: &str,
) -> Result<DMatrix<f64>> {
    let (m, d) = xu0.shape();
    let f = |v: &[f64]| {
        let (value, grad) = fitc_nlml(x, y, &DMatrix::from_column_slice(m, d, v), loghyp, name)?;
        Ok((value, grad.as_slice().to_vec()))
    };
    let best = minimize_lbfgs(&f, xu0.as_slice().to_vec(), iters)?;
    Ok(DMatrix::from_vec(m, d, best.x))
}

impl SparseGpModel {
    /// Chooses the inducing inputs among the training inputs, trains the hyperparameters on
    /// that subset (a full GP there), moves the inducing inputs to a lower FITC marginal
    /// likelihood of all the data with those hyperparameters (as the original does), then
    /// solves FITC with all the data.
    pub fn fit(
        inputs: DMatrix<f64>,
        targets: &DMatrix<f64>,
        opts: &SparseOptions,
        name: &str,
        init: Option<&DMatrix<f64>>,
    ) -> Result<Self> {
        let idx = farthest_points(&inputs, opts.inducing);
        let pick = |m: &DMatrix<f64>| DMatrix::from_fn(idx.len(), m.ncols(), |r, c| m[(idx[r], c)]);
        let (xu, yu) = (pick(&inputs), pick(targets));
        let hyp = GpModel::fit_from(xu.clone(), &yu, &opts.train, name, init)?.posterior.loghyp;
        let xu = if opts.inducing_iters > 0 && idx.len() < inputs.nrows() {
            place_inducing(&inputs, targets, xu, &hyp, opts.inducing_iters, name)?
        } else {
            xu
        };
        Self::with_hyper(&inputs, targets, xu, hyp, name)
    }

    /// FITC with given inducing inputs `xu` (m×D) and log-hyperparameters ((D+2)×E).
    pub fn with_hyper(
        inputs: &DMatrix<f64>,
        targets: &DMatrix<f64>,
        xu: DMatrix<f64>,
        loghyp: DMatrix<f64>,
        name: &str,
    ) -> Result<Self> {
        check_training_data(inputs, targets, name)?;
        let (n, d) = inputs.shape();
        let m = xu.nrows();
        check_dim(&format!("{name}: inducing input dimension"), d, xu.ncols())?;
        let e = targets.ncols();
        let mut beta = DMatrix::zeros(m, e);
        let mut kinv = Vec::with_capacity(e);
        let mut jitter = 0.0f64;
        for a in 0..e {
            let h = SeHyper::from_log(&loghyp, a);
            let kuu = kuu_jittered(&xu, &h);
            let (luu, used_uu) = cholesky_jitter_used(&kuu, name, a)?;
            let kuf = se_kernel(&xu, inputs, &h.inv_ell2, h.sf2);
            let v = luu
                .l()
                .solve_lower_triangular(&kuf)
                .ok_or_else(|| Error::Singular { what: format!("{name}: output {a}: K_uu") })?;
            // Λ = diag(k_ff − Q_ff) + sn²
            let lam = DVector::from_fn(n, |i, _| (h.sf2 - v.column(i).norm_squared()).max(0.0) + h.sn2);
            let kuf_l = DMatrix::from_fn(m, n, |r, i| kuf[(r, i)] / lam[i]);
            let a_mat = &kuu + &kuf_l * kuf.transpose();
            let (la, used_a) = cholesky_jitter_used(&a_mat, name, a)?;
            jitter = jitter.max(used_uu).max(used_a);
            beta.set_column(a, &la.solve(&(&kuf_l * targets.column(a))));
            kinv.push(cholesky_inverse(&luu) - cholesky_inverse(&la));
        }
        Ok(Self { posterior: GpPosterior::from_solution(xu, beta, loghyp, kinv)?.with_jitter(jitter) })
    }
}
