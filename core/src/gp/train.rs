//! Training a multi-output GP dynamics model: one SE-ARD hyperparameter set per output,
//! maximizing the marginal likelihood with the original's penalty (hypCurb), by L-BFGS.

use super::nlml::{Curb, nlml_with_curb, nlml_with_curb_hessian};
use super::uncertain::Variant;
use super::uncertain_jac::GpPosterior;
use crate::error::{Error, Result, check_dim};
use crate::optim::{Lbfgs, Optimizer, evaluation_budget};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

/// Settings of GP training.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainOptions {
    /// L-BFGS iterations per output.
    pub max_iters: u64,
    /// Curb penalty: largest signal-to-noise ratio.
    pub snr: f64,
    /// Curb penalty: largest length scale relative to the input's spread.
    pub ls: f64,
    /// Smallest noise standard deviation allowed after training.
    pub noise_floor: f64,
    /// How the penalized NLML is minimized.
    pub method: TrainMethod,
}

impl Default for TrainOptions {
    fn default() -> Self {
        Self { max_iters: 150, snr: 1000.0, ls: 100.0, noise_floor: 1e-4, method: TrainMethod::LbfgsNewton }
    }
}

/// The optimizer of GP training. `lbfgs-newton`, the default, reaches the optimum `lbfgs`
/// reaches several times faster (58–90 ms against 475–832 ms on `bench_pieces`' data); `lbfgs`
/// runs the original's fixed budget. The figures are in the book's performance section.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrainMethod {
    /// L-BFGS for all `max_iters` iterations (the original's optimizer runs a fixed budget).
    Lbfgs,
    /// L-BFGS until an iteration gains less than 10⁻¹⁰ of |NLML| + 1, then Newton's method
    /// (analytic Hessian) to the optimum.
    #[default]
    LbfgsNewton,
}

/// Where `lbfgs-newton` hands over from L-BFGS to Newton (relative decrease per iteration).
const HANDOVER: f64 = 1e-10;

/// A trained GP dynamics model (moment matching with model uncertainty).
#[derive(Clone, Debug)]
pub struct GpModel {
    pub posterior: GpPosterior,
}

fn sample_std(v: impl Iterator<Item = f64> + Clone) -> f64 {
    let n = v.clone().count() as f64;
    let mean = v.clone().sum::<f64>() / n;
    (v.map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt()
}

/// Refuses a training set whose targets do not match its inputs, that has fewer than two
/// points, or that holds a non-finite value, naming the model.
pub(super) fn check_training_data(inputs: &DMatrix<f64>, targets: &DMatrix<f64>, name: &str) -> Result<()> {
    let n = inputs.nrows();
    check_dim(&format!("{name}: training targets rows"), n, targets.nrows())?;
    if n < 2 {
        return Err(Error::Invalid {
            what: format!("{name}: training set"),
            reason: format!("needs at least 2 points, has {n}"),
        });
    }
    if let Some(i) = inputs.iter().chain(targets.iter()).position(|v| !v.is_finite()) {
        return Err(Error::NotFinite { what: format!("{name}: training data entry {i}") });
    }
    Ok(())
}

/// Trains the hyperparameters of one output, starting from `init` (D+2 logs).
pub fn train_output(
    x: &DMatrix<f64>,
    y: &DVector<f64>,
    init: DVector<f64>,
    opts: &TrainOptions,
) -> Result<DVector<f64>> {
    Ok(train_output_scored(x, y, init, opts)?.0)
}

/// [`train_output`] with the penalized negative log marginal likelihood it reached.
fn train_output_scored(
    x: &DMatrix<f64>,
    y: &DVector<f64>,
    init: DVector<f64>,
    opts: &TrainOptions,
) -> Result<(DVector<f64>, f64)> {
    let d = x.ncols();
    let std = DVector::from_fn(d, |k, _| sample_std(x.column(k).iter().copied()).max(1e-12));
    let curb = Curb { snr: opts.snr, ls: opts.ls, std };
    let f = |h: &[f64]| {
        let (v, g) = nlml_with_curb(x, y, &DVector::from_column_slice(h), &curb)?;
        Ok((v, g.as_slice().to_vec()))
    };
    let newton_after = opts.method == TrainMethod::LbfgsNewton;
    let lbfgs = Lbfgs {
        max_iters: opts.max_iters,
        max_evaluations: evaluation_budget(opts.max_iters),
        relative_decrease: if newton_after { HANDOVER } else { 0.0 },
        ..Default::default()
    };
    let best = lbfgs.minimize(&f, init.as_slice().to_vec())?;
    let (mut h, value) = if newton_after {
        newton(x, y, &curb, DVector::from_vec(best.x), opts.max_iters)?
    } else {
        (DVector::from_vec(best.x), best.value)
    };
    h[d + 1] = h[d + 1].max(opts.noise_floor.ln());
    Ok((h, value))
}

/// Newton's method on the penalized NLML: the Hessian's eigenvalues taken by magnitude (and
/// floored), so every step descends, with a backtracking line search. Converges
/// quadratically near the optimum, so it stops there — within rounding of the optimum, the
/// same point for data that differ by a rounding — in a few tens of iterations where
/// L-BFGS creeps along the flat directions for hundreds.
fn newton(
    x: &DMatrix<f64>,
    y: &DVector<f64>,
    curb: &Curb,
    start: DVector<f64>,
    max_iters: u64,
) -> Result<(DVector<f64>, f64)> {
    let value = |h: &DVector<f64>| -> f64 {
        match super::nlml::nlml_generic(x, y, h, Some(curb)) {
            Ok(v) if v.is_finite() => v,
            _ => f64::INFINITY,
        }
    };
    let mut h = start;
    let (mut f, mut g, mut hess) = nlml_with_curb_hessian(x, y, &h, curb)?;
    if !f.is_finite() {
        return Err(Error::Optimizer("the objective is not finite at the starting point".into()));
    }
    // Full steps once the predicted decrease is this small (relative to |f| + 1): there
    // Newton converges quadratically, and taking the step whatever the NLML's rounding says
    // makes the result the optimum itself, not the first point the line search gave up at.
    const QUADRATIC: f64 = 1e-8;
    let mut full_steps = 0;
    for _ in 0..max_iters {
        let eig = nalgebra::SymmetricEigen::new(hess.clone());
        let largest = eig.eigenvalues.iter().fold(0.0f64, |a, l| a.max(l.abs()));
        let floor = (1e-10 * largest).max(1e-12);
        let coords = eig.eigenvectors.transpose() * &g;
        let step =
            -(&eig.eigenvectors * DVector::from_fn(g.len(), |k, _| coords[k] / eig.eigenvalues[k].abs().max(floor)));
        let decrement = -g.dot(&step);
        let positive = eig.eigenvalues.iter().all(|&l| l > floor);
        let next = if positive && decrement < QUADRATIC * (1.0 + f.abs()) {
            if full_steps == FULL_STEPS {
                break;
            }
            full_steps += 1;
            &h + &step
        } else {
            let mut t = 1.0;
            let mut accepted = None;
            for _ in 0..30 {
                let trial = &h + &step * t;
                if value(&trial) <= f - 1e-4 * t * decrement {
                    accepted = Some(trial);
                    break;
                }
                t *= 0.5;
            }
            match accepted {
                Some(next) => next,
                None => break,
            }
        };
        h = next;
        (f, g, hess) = nlml_with_curb_hessian(x, y, &h, curb)?;
    }
    Ok((h, f))
}

/// Full Newton steps taken in the quadratic region (two suffice from 10⁻⁸ of predicted
/// decrease; the third checks).
const FULL_STEPS: usize = 3;

/// The data-driven starting point: length scales at the inputs' spreads, signal at the
/// targets' spread, noise a tenth of it.
fn fresh_start(inputs: &DMatrix<f64>, y: &DVector<f64>) -> DVector<f64> {
    let d = inputs.ncols();
    let sy = sample_std(y.iter().copied()).max(1e-6);
    let mut h = DVector::zeros(d + 2);
    for k in 0..d {
        h[k] = sample_std(inputs.column(k).iter().copied()).max(1e-6).ln();
    }
    h[d] = sy.ln();
    h[d + 1] = (sy / 10.0).ln();
    h
}

impl GpModel {
    /// Fits one GP per column of `targets` to `inputs`. `name` names the model in errors.
    pub fn fit(inputs: DMatrix<f64>, targets: &DMatrix<f64>, opts: &TrainOptions, name: &str) -> Result<Self> {
        Self::fit_from(inputs, targets, opts, name, None)
    }

    /// Like [`GpModel::fit`], also starting the training from `init` ((D+2)×E
    /// log-hyperparameters, e.g. the previous model's, as the original does between trials).
    /// Both starts are trained and the lower penalized marginal likelihood wins: a warm start
    /// alone can stay in the optimum where an output is explained as noise (a length scale
    /// collapsed on one input), which then predicts the prior's variance everywhere.
    pub fn fit_from(
        inputs: DMatrix<f64>,
        targets: &DMatrix<f64>,
        opts: &TrainOptions,
        name: &str,
        init: Option<&DMatrix<f64>>,
    ) -> Result<Self> {
        check_training_data(&inputs, targets, name)?;
        let d = inputs.ncols();
        let e = targets.ncols();
        let mut loghyp = DMatrix::zeros(d + 2, e);
        // The outputs are independent problems.
        let columns: Vec<DVector<f64>> = (0..e)
            .into_par_iter()
            .map(|a| {
                let y = targets.column(a).into_owned();
                let named = |err| match err {
                    Error::Optimizer(m) => Error::Optimizer(format!("{name}: output {a}: {m}")),
                    other => other,
                };
                let fresh = train_output_scored(&inputs, &y, fresh_start(&inputs, &y), opts).map_err(named)?;
                let warm = match init {
                    Some(h) if h.shape() == (d + 2, e) => {
                        train_output_scored(&inputs, &y, h.column(a).into_owned(), opts).map_err(named)?
                    }
                    _ => return Ok(fresh.0),
                };
                Ok(if warm.1 <= fresh.1 { warm.0 } else { fresh.0 })
            })
            .collect::<Result<_>>()?;
        for (a, h) in columns.iter().enumerate() {
            loghyp.set_column(a, h);
        }
        Ok(Self { posterior: GpPosterior::new(inputs, targets, loghyp, Variant::Full, name)? })
    }
}
