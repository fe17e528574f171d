//! The long-term cost J(θ) = Σ_{t=1..H} E[c(x_t)] of one task, and the multi-task objective
//! J(θ) = (1/M) Σ_m J_m(θ), with analytic gradients by the chain rule carried forward.

use crate::cost::Cost;
use crate::dynamics::DynamicsModel;
use crate::error::{Error, Result, check_dim};
use crate::policy::{Policy, TaskParametrization};
use crate::propagate::{GaussianState, StateLayout, propagate_step};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

/// One training task as the objective sees it: its dynamics model and task parameter.
pub struct TaskModel<'a> {
    /// Name used in errors.
    pub name: String,
    pub dynamics: &'a dyn DynamicsModel,
    /// The task parameter η.
    pub eta: DVector<f64>,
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

/// J_m(θ) and dJ_m/dθ for one task.
pub fn task_value(setting: &Setting, task: &TaskModel, policy: &dyn Policy, gradient: bool) -> Result<TaskValue> {
    let d = setting.m0.len();
    check_dim(
        &format!("task {}: initial state covariance", task.name),
        d,
        setting.s0.nrows(),
    )?;
    check_dim(
        &format!("task {}: cost state dimension", task.name),
        d,
        setting.cost.state_dim(),
    )?;
    let p = if gradient { policy.num_params() } else { 0 };
    let control = |m: &DVector<f64>, s: &DMatrix<f64>| {
        let mut out = setting.parametrization.moments(policy, &task.eta, m, s)?;
        if !gradient {
            out.params = None;
        }
        Ok(out)
    };
    let mut x = GaussianState::fixed(setting.m0.clone(), setting.s0.clone(), p);
    let mut value = 0.0;
    let mut grad = DVector::zeros(p);
    let mut pred = Prediction {
        means: Vec::new(),
        covs: Vec::new(),
        costs: Vec::new(),
    };
    for t in 0..setting.horizon {
        x = propagate_step(&x, setting.layout, task.dynamics, &control).map_err(|e| match e {
            Error::Singular { what } => Error::Singular {
                what: format!("task {}, step {}: {what}", task.name, t + 1),
            },
            other => other,
        })?;
        if let Some(i) = x.mean.iter().chain(x.cov.iter()).position(|v| !v.is_finite()) {
            return Err(Error::NotFinite {
                what: format!("task {}: predicted state moment {i} at step {}", task.name, t + 1),
            });
        }
        let c = setting.cost.expected(&x.mean, &x.cov);
        value += c.value;
        if gradient {
            grad += &x.tmean * &c.d_m + &x.tcov * DVector::from_column_slice(c.d_s.as_slice());
        }
        pred.means.push(x.mean.clone());
        pred.covs.push(x.cov.clone());
        pred.costs.push(c.value);
    }
    Ok(TaskValue {
        value,
        gradient: grad,
        prediction: pred,
    })
}

/// The multi-task objective: mean value and gradient over tasks, evaluated in parallel.
pub fn multitask_value(
    setting: &Setting,
    tasks: &[TaskModel],
    policy: &dyn Policy,
    gradient: bool,
) -> Result<(f64, DVector<f64>, Vec<TaskValue>)> {
    if tasks.is_empty() {
        return Err(Error::Invalid {
            what: "multi-task objective".into(),
            reason: "needs at least one task".into(),
        });
    }
    let per: Vec<TaskValue> = tasks
        .par_iter()
        .map(|t| task_value(setting, t, policy, gradient))
        .collect::<Result<_>>()?;
    let m = per.len() as f64;
    let value = per.iter().map(|t| t.value).sum::<f64>() / m;
    let mut grad = DVector::zeros(per[0].gradient.len());
    for t in &per {
        grad += &t.gradient;
    }
    grad /= m;
    Ok((value, grad, per))
}
