//! `mtpilco bench scaling`: how the time of J + dJ/dθ and of GP training grows with the work —
//! training points n, tasks M, basis functions N, horizon H — each varied alone from the
//! paper-size case of a golden `value.json`, with the fitted exponent of each (the slope of
//! log time on log size).

use crate::core::gp::{GpModel, GpPosterior, TrainOptions, Variant};
use crate::core::policy::{RbfPolicy, RbfPolicyData};
use crate::core::rollout::objective::{TaskModel, multitask_value};
use anyhow::{Context, Result};
use mtpilco_golden::{ObjectiveCase, load_objective_cases};
use nalgebra::{DMatrix, DVector};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

/// One swept quantity: its sizes, the median time at each, and the fitted exponents.
#[derive(Serialize)]
pub struct Sweep {
    pub what: &'static str,
    pub sizes: Vec<usize>,
    pub median_ms: Vec<f64>,
    /// Over all sizes (small sizes carry fixed costs, so this is below the asymptotic one).
    pub exponent: f64,
    /// Between the two largest sizes: the growth where the work dominates.
    pub exponent_largest: f64,
}

/// Median wall time (ms) of `f` over `runs` runs after one warm-up (none for a single run:
/// the long cases, whose first run is no slower).
fn median_ms(runs: usize, mut f: impl FnMut() -> Result<()>) -> Result<f64> {
    if runs > 1 {
        f()?;
    }
    let mut t = Vec::with_capacity(runs);
    for _ in 0..runs.max(1) {
        let t0 = Instant::now();
        f()?;
        t.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    Ok(mtpilco_core::math::stats::median(&mut t))
}

/// Least-squares slope of log t on log size.
fn exponent(sizes: &[usize], ms: &[f64]) -> f64 {
    let x: Vec<f64> = sizes.iter().map(|&s| (s as f64).ln()).collect();
    let y: Vec<f64> = ms.iter().map(|t| t.ln()).collect();
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let sxy: f64 = x.iter().zip(&y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let sxx: f64 = x.iter().map(|a| (a - mx).powi(2)).sum();
    sxy / sxx
}

/// `n` training inputs like the case's (its rows, jittered by a tenth of each input's spread),
/// with smooth targets: the timing depends on the sizes, not on the data.
fn inputs_like(base: &DMatrix<f64>, n: usize, rng: &mut StdRng) -> DMatrix<f64> {
    let (m, d) = base.shape();
    let sd: Vec<f64> = (0..d)
        .map(|k| {
            let c = base.column(k);
            let mean = c.mean();
            (c.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / m as f64).sqrt().max(1e-3)
        })
        .collect();
    DMatrix::from_fn(n, d, |i, k| base[(i % m, k)] + 0.1 * sd[k] * (rng.random::<f64>() - 0.5))
}

fn smooth_targets(x: &DMatrix<f64>, outputs: usize) -> DMatrix<f64> {
    DMatrix::from_fn(x.nrows(), outputs, |i, a| (1.3 * x[(i, a % x.ncols())]).sin() + 0.1 * x[(i, x.ncols() - 1)])
}

/// The case's dynamics model refitted on `n` inputs (same hyperparameters).
fn model_with(case: &ObjectiveCase, n: usize, rng: &mut StdRng) -> Result<GpPosterior> {
    let gp = &case.tasks[0].0;
    let x = inputs_like(&gp.inputs, n, rng);
    let y = smooth_targets(&x, gp.loghyp.ncols());
    Ok(GpPosterior::new(x, &y, gp.loghyp.clone(), Variant::Full, "scaling")?)
}

/// The case's policy with `n` basis functions (centers like its own).
fn policy_with(case: &ObjectiveCase, n: usize, rng: &mut StdRng) -> Result<RbfPolicy> {
    let data = case.policy.data();
    let centers = inputs_like(&data.centers, n, rng);
    let targets = DMatrix::from_fn(n, data.targets.ncols(), |_, _| 0.1 * (rng.random::<f64>() - 0.5));
    Ok(RbfPolicy::new(RbfPolicyData { centers, targets, ..data.clone() })?)
}

/// J + dJ/dθ of `tasks` copies of `model` (η = 1, 1.5, 0.5, …) under `policy`.
fn objective_ms(
    case: &ObjectiveCase,
    model: &GpPosterior,
    policy: &RbfPolicy,
    tasks: usize,
    horizon: usize,
    runs: usize,
) -> Result<f64> {
    let setting = case.setting(horizon);
    let tasks: Vec<TaskModel> = (0..tasks)
        .map(|k| TaskModel {
            name: format!("task {k}"),
            dynamics: model,
            eta: DVector::from_element(1, 1.0 + 0.5 * (k as f64) * if k % 2 == 0 { 1.0 } else { -1.0 }),
            cost: None,
        })
        .collect();
    median_ms(runs, || {
        std::hint::black_box(multitask_value(&setting, &tasks, policy, true)?);
        Ok(())
    })
}

/// All sweeps from the paper case of `file` (D = 4, E = 4, n = 100, N = 100, H = 10, M = 1).
/// `quick` keeps the three smallest sizes of each sweep (a check that the bench runs).
pub fn sweeps(file: &Path, runs: usize, quick: bool) -> Result<Vec<Sweep>> {
    let cases = load_objective_cases(file).with_context(|| format!("loading {}", file.display()))?;
    let case = cases.iter().find(|c| c.name.starts_with("paper")).context("the file has no paper-size case")?;
    let mut rng = StdRng::seed_from_u64(1);
    let base_model = case.tasks[0].0.clone();
    let mut out = vec![];
    let mut sweep =
        |what: &'static str, mut sizes: Vec<usize>, time: &mut dyn FnMut(usize) -> Result<f64>| -> Result<()> {
            if quick {
                sizes.truncate(3);
            }
            let median_ms = sizes.iter().map(|&s| time(s)).collect::<Result<Vec<_>>>()?;
            let k = sizes.len() - 2;
            let exponent_largest = exponent(&sizes[k..], &median_ms[k..]);
            out.push(Sweep { what, exponent: exponent(&sizes, &median_ms), exponent_largest, sizes, median_ms });
            Ok(())
        };
    sweep("J + dJ/dθ vs training points n (full GP)", vec![50, 100, 200, 400, 800], &mut |n| {
        let model = model_with(case, n, &mut StdRng::seed_from_u64(n as u64))?;
        objective_ms(case, &model, &case.policy, 1, case.horizon, runs)
    })?;
    sweep("J + dJ/dθ vs tasks M", vec![1, 2, 4, 8], &mut |m| {
        objective_ms(case, &base_model, &case.policy, m, case.horizon, runs)
    })?;
    sweep("J + dJ/dθ vs basis functions N", vec![10, 25, 50, 100, 200, 400], &mut |n| {
        let policy = policy_with(case, n, &mut rng)?;
        objective_ms(case, &base_model, &policy, 1, case.horizon, runs)
    })?;
    sweep("J + dJ/dθ vs horizon H", vec![5, 10, 20, 40], &mut |h| {
        objective_ms(case, &base_model, &case.policy, 1, h, runs)
    })?;
    sweep("GP training (4 outputs) vs training points n", vec![50, 100, 200, 400, 800], &mut |n| {
        let x = inputs_like(&base_model.inputs, n, &mut StdRng::seed_from_u64(n as u64));
        let y = smooth_targets(&x, 4);
        let opts = TrainOptions::default();
        median_ms(if n <= 200 { runs.min(3) } else { 1 }, || {
            std::hint::black_box(GpModel::fit(x.clone(), &y, &opts, "scaling")?);
            Ok(())
        })
    })?;
    Ok(out)
}

/// The sweeps as a table.
pub fn table(sweeps: &[Sweep]) -> String {
    let mut s = String::new();
    for w in sweeps {
        s += &format!(
            "{} — fitted exponent {:.2} (between the two largest sizes {:.2})\n",
            w.what, w.exponent, w.exponent_largest
        );
        for (size, ms) in w.sizes.iter().zip(&w.median_ms) {
            s += &format!("  {size:>6}  {ms:>10.2} ms\n");
        }
    }
    s
}
