//! The long-term cost J(θ) = Σ_{t=1..H} E[c(x_t)] of one task, and the multi-task objective
//! J(θ) = (1/M) Σ_m J_m(θ), with analytic gradients: the forward pass keeps each step's
//! Jacobians, one adjoint sweep pulls dJ back through the horizon, and the policy contracts
//! the control adjoints of all steps at once.

use crate::cost::Cost;
use crate::error::{Error, Result, check_dim};
use crate::math::moments::{Moments, ParamJacobians, VjpPoint};
use crate::model::DynamicsModel;
use crate::policy::{Policy, TaskParametrization};
use crate::rollout::propagate::{GaussianState, StateLayout, context_values, propagate_step};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use std::cell::RefCell;

/// One training task as the objective sees it: its dynamics model and task parameter.
pub struct TaskModel<'a> {
    /// Name used in errors.
    pub name: String,
    pub dynamics: &'a dyn DynamicsModel,
    /// The task parameter η.
    pub eta: DVector<f64>,
    /// The task's own cost, when tasks want different things (e.g. other targets); `None`
    /// uses the setting's.
    pub cost: Option<&'a dyn Cost>,
}

/// What is shared by every task of an objective.
pub struct Setting<'a> {
    pub layout: &'a StateLayout,
    pub cost: &'a dyn Cost,
    pub parametrization: &'a dyn TaskParametrization,
    /// Initial state distribution N(m0, S0).
    pub m0: DVector<f64>,
    pub s0: DMatrix<f64>,
    /// Prediction horizon H (steps).
    pub horizon: usize,
}

/// The predicted trajectory of one task.
#[derive(Clone, Debug)]
pub struct Prediction {
    /// Means of x_1..x_H.
    pub means: Vec<DVector<f64>>,
    /// Covariances of x_1..x_H.
    pub covs: Vec<DMatrix<f64>>,
    /// Expected cost at each step.
    pub costs: Vec<f64>,
}

/// Value and gradient of a task's long-term cost.
#[derive(Clone, Debug)]
pub struct TaskValue {
    pub value: f64,
    /// dJ/dθ (empty when not requested).
    pub gradient: DVector<f64>,
    pub prediction: Prediction,
}

/// How negative, relative to the largest variance, a predicted covariance's smallest
/// eigenvalue may be before it is an error: moment matching is PSD in exact arithmetic, and
/// rounding leaves eigenvalues of about 1e-16 of the largest; 1e-9 is far above rounding and
/// far below anything that would change a cost.
pub const PSD_TOLERANCE: f64 = 1e-9;

/// Refuses a predicted covariance whose smallest eigenvalue is below −PSD_TOLERANCE times its
/// largest variance, naming `what` (the task and step).
pub fn check_psd(what: &str, cov: &DMatrix<f64>) -> Result<()> {
    checked_psd(cov, || what.to_string())
}

/// [`check_psd`] that names the covariance only when it is refused (the prediction loop
/// checks every step and must not build a name each time).
fn checked_psd(cov: &DMatrix<f64>, what: impl FnOnce() -> String) -> Result<()> {
    let scale = cov.diagonal().iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let sym = (cov + cov.transpose()) * 0.5;
    let min_eig = sym.symmetric_eigenvalues().iter().fold(f64::INFINITY, |a, &v| a.min(v));
    if min_eig < -PSD_TOLERANCE * scale.max(f64::MIN_POSITIVE) {
        return Err(Error::NotPsd { what: what(), min_eig });
    }
    Ok(())
}

/// An error of a prediction step, named by its task and step.
fn at_step(e: Error, task: &str, step: usize) -> Error {
    match e {
        Error::Singular { what } => Error::Singular { what: format!("task {task}, step {step}: {what}") },
        Error::NotFinite { what } => Error::NotFinite { what: format!("task {task}, step {step}: {what}") },
        Error::Invalid { what, reason } => Error::Invalid { what: format!("task {task}, step {step}: {what}"), reason },
        other => other,
    }
}

/// J_m(θ) and dJ_m/dθ for one task.
///
/// The gradient is computed backward over the horizon (adjoint): the forward pass carries
/// tangents only w.r.t. the step's input moments and the policy's output moments (a few dozen
/// columns, whatever the number of policy parameters); the backward pass pulls the cost's
/// adjoint through each step and hands the policy one adjoint product per step.
pub fn task_value(setting: &Setting, task: &TaskModel, policy: &dyn Policy, gradient: bool) -> Result<TaskValue> {
    let d = setting.m0.len();
    let cost = task.cost.unwrap_or(setting.cost);
    check_dim(&format!("task {}: initial state covariance", task.name), d, setting.s0.nrows())?;
    check_dim(&format!("task {}: cost state dimension", task.name), d, cost.state_dim())?;
    let dp = setting.layout.policy_inputs.len();
    let f = policy.control_dim();
    // Tangent columns: [m (D); vec(s) (D²); policy outputs: mean (F), vec(cov) (F²), vec(cross) (dF)].
    let nu = f + f * f + dp * f;
    let k = if gradient { d + d * d + nu } else { 0 };
    let seeds = gradient.then(|| {
        let mut p = ParamJacobians::zeros(dp, f, nu);
        for i in 0..f {
            p.mean_p[(i, i)] = 1.0;
        }
        for i in 0..f * f {
            p.cov_p[(i, f + i)] = 1.0;
        }
        for i in 0..dp * f {
            p.cross_p[(i, f + f * f + i)] = 1.0;
        }
        p
    });
    let policy_input = RefCell::new(None);
    let control = |m: &DVector<f64>, s: &DMatrix<f64>| {
        let mut out = setting.parametrization.moments(policy, &task.eta, m, s, false)?;
        out.params = seeds.clone();
        *policy_input.borrow_mut() = Some((m.clone(), s.clone()));
        Ok(out)
    };
    let mut mean = setting.m0.clone();
    let mut cov = setting.s0.clone();
    let mut value = 0.0;
    let mut pred = Prediction { means: Vec::new(), covs: Vec::new(), costs: Vec::new() };
    // Per step: the tangents of x_{t+1} (K×D, K×D²), the cost adjoint, the policy input.
    let mut tape = Vec::with_capacity(if gradient { setting.horizon } else { 0 });
    for t in 0..setting.horizon {
        let mut x = GaussianState::fixed(mean, cov, k);
        if gradient {
            for a in 0..d {
                x.tmean[(a, a)] = 1.0;
            }
            for a in 0..d * d {
                x.tcov[(d + a, a)] = 1.0;
            }
        }
        let context = context_values(setting.layout, task.eta.as_slice(), t);
        let next = propagate_step(&x, setting.layout, task.dynamics, &control, &context)
            .map_err(|e| at_step(e, &task.name, t + 1))?;
        if let Some(i) = next.mean.iter().chain(next.cov.iter()).position(|v| !v.is_finite()) {
            return Err(Error::NotFinite {
                what: format!("task {}: predicted state moment {i} at step {}", task.name, t + 1),
            });
        }
        checked_psd(&next.cov, || format!("task {}: step {}", task.name, t + 1))?;
        let c = cost.expected(&next.mean, &next.cov).map_err(|e| at_step(e, &task.name, t + 1))?;
        value += c.value;
        pred.means.push(next.mean.clone());
        pred.covs.push(next.cov.clone());
        pred.costs.push(c.value);
        if gradient {
            let input = policy_input.borrow_mut().take().expect("the policy was evaluated");
            tape.push((next.tmean, next.tcov, c, input));
        }
        mean = next.mean;
        cov = next.cov;
    }
    let mut grad = DVector::zeros(0);
    if gradient {
        // Adjoint of (mean, vec(cov)) of x_{t+1}, pulled back one step at a time; each step
        // leaves the adjoints of its control moments, contracted with the policy at the end.
        let mut lam_m = DVector::zeros(d);
        let mut lam_s = DVector::zeros(d * d);
        let mut points = Vec::with_capacity(tape.len());
        for (tm, ts, c, (pm, ps)) in tape.into_iter().rev() {
            lam_m += &c.d_m;
            lam_s += DVector::from_column_slice(c.d_s.as_slice());
            // d(λ·x_{t+1}) w.r.t. every tangent column.
            let adj = &tm * &lam_m + &ts * &lam_s;
            let o = d + d * d;
            let bar = Moments {
                mean: adj.rows(o, f).into_owned(),
                cov: DMatrix::from_column_slice(f, f, adj.rows(o + f, f * f).as_slice()),
                cross: DMatrix::from_column_slice(dp, f, adj.rows(o + f + f * f, dp * f).as_slice()),
            };
            points.push(setting.parametrization.base_point(&task.eta, VjpPoint { m: pm, s: ps, bar }));
            lam_m = adj.rows(0, d).into_owned();
            lam_s = adj.rows(d, d * d).into_owned();
        }
        grad = policy.param_vjp_sum(&points)?;
    }
    Ok(TaskValue { value, gradient: grad, prediction: pred })
}

/// The multi-task objective: mean value and gradient over tasks, evaluated in parallel.
pub fn multitask_value(
    setting: &Setting,
    tasks: &[TaskModel],
    policy: &dyn Policy,
    gradient: bool,
) -> Result<(f64, DVector<f64>, Vec<TaskValue>)> {
    if tasks.is_empty() {
        return Err(Error::Invalid { what: "multi-task objective".into(), reason: "needs at least one task".into() });
    }
    let per: Vec<Result<TaskValue>> = tasks.par_iter().map(|t| task_value(setting, t, policy, gradient)).collect();
    // The first failing task in task order, not whichever thread failed first: a session's
    // report of a failed probe is the same on every run.
    let per: Vec<TaskValue> = per.into_iter().collect::<Result<_>>()?;
    let m = per.len() as f64;
    let value = per.iter().map(|t| t.value).sum::<f64>() / m;
    let mut grad = DVector::zeros(per[0].gradient.len());
    for t in &per {
        grad += &t.gradient;
    }
    grad /= m;
    Ok((value, grad, per))
}
