//! The learning session of multi-task PILCO (single-task PILCO is one task): initial trials
//! with exploratory controls, then iterations of fitting one dynamics model per task,
//! optimizing the policy on the average long-term cost, and one trial per task with it.
//! Then evaluation of the learned policy on any task parameters without further learning.

use crate::cost::Cost;
use crate::error::{Error, Result, check_dim};
use crate::learn::checkpoint::{Checkpoint, TaskCheckpoint};
use crate::model::data::{policy_input, training_set};
use crate::model::{FittedModel, GpLearner, ModelLearner};
use crate::optim::{Minimum, Optimizer, ProbeFailure};
use crate::policy::{Policy, TaskParametrization};
use crate::rollout::objective::{Setting, TaskModel, multitask_value};
use crate::rollout::propagate::StateLayout;
use crate::system::{Controller, System, Trajectory, UniformRandomControls, standard_normal};
use nalgebra::{DMatrix, DVector};
use rand::rngs::StdRng;
use rand::{RngCore, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// What a session runs with: its budgets and seed (the `[session]` table of an experiment,
/// the one type for them), the policy optimizer and the dynamics model's learner.
#[derive(Clone, Debug)]
pub struct LearningSettings {
    pub session: crate::learn::experiment::SessionConfig,
    /// The policy optimizer and its budgets.
    pub optimizer: Arc<dyn Optimizer>,
    /// How each task's dynamics model is fitted.
    pub model: Arc<dyn ModelLearner>,
}

impl Default for LearningSettings {
    fn default() -> Self {
        Self {
            session: Default::default(),
            optimizer: crate::optim::default_optimizer(),
            model: Arc::new(GpLearner::default()),
        }
    }
}

/// A horizon that starts short and grows, as PILCO's successors do for long tasks: over a
/// full horizon, a prediction that has not yet reached the goal spreads into a distribution
/// that says nothing about what follows, and the optimizer learns little from it. On a shorter
/// horizon it looks for the part it can predict (the swing-up); once the prediction's last
/// step is near the goal, the horizon grows (within the same iteration, from the policy just
/// found) so that the policy also learns to stay there.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HorizonSchedule {
    /// Horizon of the first optimization (steps).
    pub start: usize,
    /// Steps added each time the prediction's last step is cheap enough.
    pub step: usize,
    /// The expected cost of the prediction's last step (mean over the tasks) below which the
    /// horizon grows.
    pub grow_below: f64,
    /// Policy trials last the current horizon (at most `trial_steps`): no interaction is
    /// spent on what the policy was not optimized for. Initial trials keep `trial_steps`.
    #[serde(default)]
    pub trials_follow: bool,
}

impl HorizonSchedule {
    /// Refuses a schedule that cannot run up to `horizon`; errors name `<what>.<field>`.
    pub fn validate(&self, horizon: usize, what: &str) -> Result<()> {
        let bad = |field: &str, reason: String| Err(Error::Invalid { what: format!("{what}.{field}"), reason });
        if self.start == 0 || self.start > horizon {
            return bad("start", format!("must be in [1, {horizon}] (the horizon it grows to), got {}", self.start));
        }
        if self.step == 0 {
            return bad("step", "must be at least 1".into());
        }
        if !(self.grow_below > 0.0 && self.grow_below.is_finite()) {
            return bad("grow_below", format!("must be a positive cost, got {}", self.grow_below));
        }
        Ok(())
    }
}

/// A training task: its parameter η, the system that runs its trials, its data and model.
pub struct LearningTask {
    pub name: String,
    pub eta: DVector<f64>,
    pub system: Box<dyn System>,
    pub trials: Vec<Trajectory>,
    /// The fitted dynamics model (shared with the other tasks under `shared_model`).
    pub model: Option<Arc<dyn FittedModel>>,
    /// The task's own cost (e.g. another target); `None` uses the session's.
    pub cost: Option<Box<dyn Cost>>,
}

impl LearningTask {
    /// A task with no data yet, scored by the session's cost.
    pub fn new(name: impl Into<String>, eta: DVector<f64>, system: Box<dyn System>) -> Self {
        Self { name: name.into(), eta, system, trials: vec![], model: None, cost: None }
    }

    /// The same task scored by its own cost.
    pub fn with_cost(mut self, cost: Box<dyn Cost>) -> Self {
        self.cost = Some(cost);
        self
    }
}

/// Hooks into a session, all no-ops by default: progress bars, logs and files are observers.
pub trait Observer {
    /// A trial of `task` ended (the `index`-th of that task). Returning an error stops the
    /// session: use it to refuse to go on when a trial cannot be stored.
    fn trial_done(&mut self, _task: &str, _index: usize, _trial: &Trajectory) -> Result<()> {
        Ok(())
    }
    /// The dynamics model of `task` was fitted.
    fn model_fitted(&mut self, _task: &str, _model: &dyn FittedModel) {}
    /// A policy optimization (one restart of an iteration) ended: its best predicted cost,
    /// evaluations, why it stopped and the probes it could not evaluate.
    fn optimized(&mut self, _iteration: usize, _restart: usize, _minimum: &Minimum) {}
    /// A restart could not run at all (when none can, the session keeps its policy or stops:
    /// see [`Learner::optimize_policy`]).
    fn restart_failed(&mut self, _iteration: usize, _restart: usize, _error: &Error) {}
}

/// Passes every event to two observers (e.g. a progress display and a trial writer).
pub struct Tee<'a> {
    pub first: &'a mut dyn Observer,
    pub second: &'a mut dyn Observer,
}

impl Observer for Tee<'_> {
    fn trial_done(&mut self, task: &str, index: usize, trial: &Trajectory) -> Result<()> {
        self.second.trial_done(task, index, trial)?;
        self.first.trial_done(task, index, trial)
    }
    fn model_fitted(&mut self, task: &str, model: &dyn FittedModel) {
        self.first.model_fitted(task, model);
        self.second.model_fitted(task, model);
    }
    fn optimized(&mut self, iteration: usize, restart: usize, minimum: &Minimum) {
        self.first.optimized(iteration, restart, minimum);
        self.second.optimized(iteration, restart, minimum);
    }
    fn restart_failed(&mut self, iteration: usize, restart: usize, error: &Error) {
        self.first.restart_failed(iteration, restart, error);
        self.second.restart_failed(iteration, restart, error);
    }
}

/// The observer that does nothing.
pub struct Silent;
impl Observer for Silent {}

/// What one learning iteration did.
#[derive(Clone, Debug)]
pub struct IterationReport {
    /// Predicted average long-term cost of the chosen policy; NaN when no optimization could
    /// start and the policy stayed (the reason is in `health.warnings`).
    pub predicted_cost: f64,
    /// Real cost (sum of instantaneous costs) of the new trial of each task.
    pub trial_costs: Vec<f64>,
    /// Objective evaluations spent by the optimizer.
    pub evaluations: usize,
    /// What went wrong without stopping the iteration.
    pub health: IterationHealth,
}

/// The failures an iteration survived, so that a log shows them: probes the line searches
/// backed off from, restarts that could not run, the jitter the models needed.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct IterationHealth {
    pub failed_probes: usize,
    /// Their causes with counts, most frequent first.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub probe_failures: Vec<ProbeFailure>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub restart_errors: Vec<String>,
    /// The optimizations whose probes mostly failed, with their status.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
    /// The largest jitter (relative to the mean diagonal) a task model's fit needed.
    pub model_jitter: f64,
}

impl IterationHealth {
    fn add_minimum(&mut self, m: &Minimum) {
        self.failed_probes += m.failed_probes;
        for f in &m.probe_failures {
            crate::optim::count_failures(&mut self.probe_failures, &f.cause, f.count);
        }
    }
}

/// Draws a freshly initialized policy for the tasks (with their data) from a seed.
pub type FreshPolicy<'a, P> = Box<dyn Fn(&[LearningTask], u64) -> Result<P> + Send + Sync + 'a>;

/// A multi-task PILCO learner.
pub struct Learner<'a, P: Policy + Clone> {
    pub settings: LearningSettings,
    pub layout: StateLayout,
    pub cost: &'a dyn Cost,
    pub parametrization: &'a dyn TaskParametrization,
    pub policy: P,
    pub tasks: Vec<LearningTask>,
    /// Initial state distribution of the predictions.
    pub m0: DVector<f64>,
    pub s0: DMatrix<f64>,
    rng: StdRng,
    /// What warm-starts each task's next fit when it has no model (restored from a
    /// checkpoint).
    warm_start: Vec<Option<crate::model::WarmStart>>,
    /// The horizon the policy is optimized on now (grows under a schedule).
    horizon: usize,
    /// Where the fresh restarts come from.
    fresh_policy: Option<FreshPolicy<'a, P>>,
}

/// The generator of one phase of a session (0: initial trials, k + 1: iteration k), so that a
/// resumed session draws the same numbers as one run straight through.
fn phase_rng(seed: u64, phase: u64) -> StdRng {
    let mut z = seed ^ phase.wrapping_add(1).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    StdRng::seed_from_u64(z ^ (z >> 31))
}

impl<'a, P: Policy + Clone> Learner<'a, P> {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        settings: LearningSettings,
        layout: StateLayout,
        cost: &'a dyn Cost,
        parametrization: &'a dyn TaskParametrization,
        policy: P,
        tasks: Vec<LearningTask>,
        m0: DVector<f64>,
        s0: DMatrix<f64>,
    ) -> Result<Self> {
        // The budgets are checked here, whoever built them (a config or a plugin's code).
        settings.session.validate()?;
        if tasks.is_empty() {
            return Err(Error::Invalid {
                what: "learning session: tasks".into(),
                reason: "needs at least one task".into(),
            });
        }
        for t in &tasks {
            check_dim(
                &format!("task {}: state dimension of its system vs the cost", t.name),
                t.cost.as_deref().unwrap_or(cost).state_dim(),
                t.system.state_dim(),
            )?;
        }
        check_dim("learning session: start mean m0 vs the cost's state", cost.state_dim(), m0.len())?;
        // Trials are written to files named after their task: distinct names must stay
        // distinct as file names, or one task's trials would overwrite another's.
        for (i, a) in tasks.iter().enumerate() {
            if let Some(b) = tasks[..i].iter().find(|b| file_safe(&b.name) == file_safe(&a.name)) {
                return Err(Error::Invalid {
                    what: "learning session: tasks".into(),
                    reason: format!(
                        "task names `{}` and `{}` give the same file name `{}`",
                        b.name,
                        a.name,
                        file_safe(&a.name)
                    ),
                });
            }
        }
        let rng = phase_rng(settings.session.seed, 0);
        let warm_start = vec![None; tasks.len()];
        let horizon = settings.session.horizon_schedule.as_ref().map_or(settings.session.horizon, |h| h.start);
        Ok(Self {
            settings,
            layout,
            cost,
            parametrization,
            policy,
            tasks,
            m0,
            s0,
            rng,
            warm_start,
            horizon,
            fresh_policy: None,
        })
    }

    /// Sets how the fresh restarts (`settings.session.fresh_restarts`) draw their policies.
    pub fn set_fresh_policy(&mut self, draw: FreshPolicy<'a, P>) {
        self.fresh_policy = Some(draw);
    }

    /// Seconds of interaction used so far, over all tasks.
    pub fn interaction_seconds(&self) -> f64 {
        self.tasks.iter().flat_map(|t| t.trials.iter()).map(|t| t.duration()).sum()
    }

    /// Runs the initial trials of every task with uniformly random controls in [−u_max, u_max].
    pub fn initial_trials(&mut self, u_max: &DVector<f64>, observer: &mut dyn Observer) -> Result<()> {
        self.initial_trials_with(
            &mut |_, _, rng| Ok(Box::new(UniformRandomControls { u_max: u_max.clone(), rng })),
            observer,
        )
    }

    /// Runs the initial trials of every task with the exploratory controller that `explore`
    /// makes for task k and trial j from a generator seeded by the session.
    pub fn initial_trials_with(
        &mut self,
        explore: &mut dyn FnMut(usize, usize, StdRng) -> Result<Box<dyn Controller>>,
        observer: &mut dyn Observer,
    ) -> Result<()> {
        for k in 0..self.tasks.len() {
            for j in 0..self.settings.session.initial_trials {
                let mut ctrl = explore(k, j, StdRng::seed_from_u64(self.rng.next_u64()))?;
                self.record_trial(k, ctrl.as_mut(), self.settings.session.trial_steps, observer)?;
            }
        }
        Ok(())
    }

    fn record_trial(
        &mut self,
        k: usize,
        controller: &mut dyn Controller,
        steps: usize,
        observer: &mut dyn Observer,
    ) -> Result<f64> {
        let task = &mut self.tasks[k];
        let trial = task.system.run_trial(controller, steps, &mut self.rng)?;
        let scorer = task.cost.as_deref().unwrap_or(self.cost);
        let cost = trial.states[1..].iter().map(|x| scorer.instant(&DVector::from_column_slice(x))).sum();
        task.trials.push(trial);
        let index = task.trials.len() - 1;
        observer.trial_done(&task.name, index, &task.trials[index])?;
        Ok(cost)
    }

    /// Fits the dynamics model of every task to all its trials, or, with `shared_model`, one
    /// model to the trials of all tasks that every task then uses.
    pub fn fit_models(&mut self, observer: &mut dyn Observer) -> Result<()> {
        if self.settings.session.shared_model {
            // Each task's transitions, stacked: no copy of the trials.
            let sets = self.tasks.iter().map(|t| training_set(&self.layout, &t.trials)).collect::<Result<Vec<_>>>()?;
            let x = DMatrix::from_rows(&sets.iter().flat_map(|(x, _)| x.row_iter()).collect::<Vec<_>>());
            let y = DMatrix::from_rows(&sets.iter().flat_map(|(_, y)| y.row_iter()).collect::<Vec<_>>());
            let previous =
                self.tasks[0].model.as_ref().and_then(|m| m.warm_start()).or_else(|| self.warm_start[0].clone());
            let model: Arc<dyn FittedModel> =
                self.settings.model.fit(x, &y, previous.as_ref(), "shared dynamics of all tasks")?.into();
            for task in &mut self.tasks {
                observer.model_fitted(&task.name, model.as_ref());
                task.model = Some(model.clone());
            }
            return Ok(());
        }
        for (task, warm) in self.tasks.iter_mut().zip(&self.warm_start) {
            let (x, y) = training_set(&self.layout, &task.trials)?;
            let previous = task.model.as_ref().and_then(|m| m.warm_start()).or_else(|| warm.clone());
            let name = format!("task {} dynamics", task.name);
            let model = self.settings.model.fit(x, &y, previous.as_ref(), &name)?;
            observer.model_fitted(&task.name, model.as_ref());
            task.model = Some(model.into());
        }
        Ok(())
    }

    /// The predicted average long-term cost J(θ) and its gradient with the current models.
    pub fn objective(&self, policy: &P) -> Result<(f64, DVector<f64>)> {
        let setting = self.setting();
        let models = self.task_models()?;
        let (j, g, _) = multitask_value(&setting, &models, policy, true)?;
        Ok((j, g))
    }

    /// The predicted state distribution of every task over the horizon under `policy`
    /// (for plots of the prediction against real trials).
    pub fn predictions(&self, policy: &P) -> Result<Vec<crate::rollout::objective::Prediction>> {
        let (_, _, per) = multitask_value(&self.setting(), &self.task_models()?, policy, false)?;
        Ok(per.into_iter().map(|t| t.prediction).collect())
    }

    fn setting(&self) -> Setting<'_> {
        Setting {
            layout: &self.layout,
            cost: self.cost,
            parametrization: self.parametrization,
            m0: self.m0.clone(),
            s0: self.s0.clone(),
            horizon: self.horizon,
        }
    }

    /// The horizon the policy is optimized on now (steps).
    pub fn current_horizon(&self) -> usize {
        self.horizon
    }

    /// Under a horizon schedule, grows the horizon when the current policy's prediction ends
    /// cheaply enough; returns whether it grew.
    fn grow_horizon(&mut self) -> Result<bool> {
        let Some(schedule) = &self.settings.session.horizon_schedule else { return Ok(false) };
        if self.horizon >= self.settings.session.horizon {
            return Ok(false);
        }
        let (_, _, per) = multitask_value(&self.setting(), &self.task_models()?, &self.policy, false)?;
        let last = per.iter().map(|t| t.prediction.costs.last().copied().unwrap_or(f64::INFINITY)).sum::<f64>()
            / per.len() as f64;
        if last >= schedule.grow_below {
            return Ok(false);
        }
        self.horizon = (self.horizon + schedule.step).min(self.settings.session.horizon);
        Ok(true)
    }

    fn task_models(&self) -> Result<Vec<TaskModel<'_>>> {
        self.tasks
            .iter()
            .map(|t| {
                let model = t.model.as_ref().ok_or_else(|| Error::Invalid {
                    what: format!("task {}", t.name),
                    reason: "has no dynamics model yet (fit_models first)".into(),
                })?;
                let dynamics: &dyn crate::model::DynamicsModel = model.as_ref();
                Ok(TaskModel { name: t.name.clone(), dynamics, eta: t.eta.clone(), cost: t.cost.as_deref() })
            })
            .collect()
    }

    /// Optimizes θ on the average long-term cost (with restarts); returns the best predicted
    /// cost and the evaluations spent.
    pub fn optimize_policy(
        &mut self,
        iteration: usize,
        observer: &mut dyn Observer,
        health: &mut IterationHealth,
    ) -> Result<(f64, usize)> {
        let theta0 = self.policy.params();
        let noise = self.settings.session.restart_noise;
        let starts: Vec<Vec<f64>> = (0..self.settings.session.restarts.max(1))
            .map(|r| {
                if r == 0 {
                    theta0.as_slice().to_vec()
                } else {
                    theta0.iter().map(|v| v + noise * standard_normal(&mut self.rng)).collect()
                }
            })
            .collect();
        let starts = [starts, self.fresh_starts(iteration)?].concat();
        let setting = self.setting();
        let models = self.task_models()?;
        let base = self.policy.clone();
        let objective = |theta: &[f64]| {
            let mut p = base.clone();
            p.set_params(&DVector::from_column_slice(theta))?;
            let (v, g, _) = multitask_value(&setting, &models, &p, true)?;
            Ok((v, g.as_slice().to_vec()))
        };
        // The optimizations are independent: they run on all cores, and are taken in order.
        let optimizer = &self.settings.optimizer;
        let outcomes: Vec<Result<crate::optim::Minimum>> =
            starts.into_par_iter().map(|start| optimizer.minimize(&objective, start)).collect();
        let mut best: Option<(Vec<f64>, f64)> = None;
        let mut evaluations = 0;
        for (r, outcome) in outcomes.into_iter().enumerate() {
            match outcome {
                Ok(m) => {
                    evaluations += m.evaluations;
                    observer.optimized(iteration, r, &m);
                    health.add_minimum(&m);
                    if m.mostly_failed() {
                        health.warnings.push(format!("restart {r}: {}", m.status));
                    }
                    if best.as_ref().is_none_or(|(_, b)| m.value < *b) {
                        best = Some((m.x, m.value));
                    }
                }
                // A restart that cannot even start is skipped and reported.
                Err(e) => {
                    observer.restart_failed(iteration, r, &e);
                    health.restart_errors.push(format!("restart {r}: {e}"));
                }
            }
        }
        let Some((x, value)) = best else {
            // None could run. When the current policy's own prediction fails numerically under
            // the new models (a covariance rounded indefinite where the data leave no
            // uncertainty, say), the policy stays and its trials run: the next iteration's
            // models differ, and a session of a real robot does not end on a rounding error.
            // Anything else is an error.
            return match objective(theta0.as_slice()) {
                Err(e @ (Error::NotPsd { .. } | Error::NotFinite { .. } | Error::NotPositiveDefinite { .. })) => {
                    health.warnings.push(format!("no optimization could start ({e}): the policy is unchanged"));
                    Ok((f64::NAN, evaluations))
                }
                Err(e) => Err(e),
                Ok(_) => Err(Error::Optimizer(format!("no restart could run: {}", health.restart_errors.join("; ")))),
            };
        };
        self.policy.set_params(&DVector::from_vec(x))?;
        Ok((value, evaluations))
    }

    /// The parameters of the fresh restarts of `iteration`, each policy drawn with its own
    /// seed (from the session's seed, the iteration and the restart: a resumed session draws
    /// the same ones).
    fn fresh_starts(&self, iteration: usize) -> Result<Vec<Vec<f64>>> {
        let n = self.settings.session.fresh_restarts;
        if n == 0 {
            return Ok(vec![]);
        }
        let Some(draw) = &self.fresh_policy else {
            return Err(Error::Invalid {
                what: "learning session: fresh_restarts".into(),
                reason: format!("{n} fresh restarts asked for, but the session has no way to draw a fresh policy"),
            });
        };
        (0..n)
            .map(|r| {
                let seed =
                    phase_rng(self.settings.session.seed ^ 0xf4e5_4e57, (iteration * 1000 + r) as u64).next_u64();
                let theta = draw(&self.tasks, seed)?.params();
                check_dim("learning session: parameters of a fresh policy", self.policy.num_params(), theta.len())?;
                Ok(theta.as_slice().to_vec())
            })
            .collect()
    }

    /// One trial of task k with the current policy; returns its real cost.
    pub fn policy_trial(&mut self, k: usize, observer: &mut dyn Observer) -> Result<f64> {
        let policy = self.policy.clone();
        let (layout, eta, par) = (self.layout.clone(), self.tasks[k].eta.clone(), self.parametrization);
        let mut ctrl = |_: usize, x: &DVector<f64>| par.act(&policy, &eta, &policy_input(&layout, x));
        let steps = match &self.settings.session.horizon_schedule {
            Some(h) if h.trials_follow => self.horizon.min(self.settings.session.trial_steps),
            _ => self.settings.session.trial_steps,
        };
        self.record_trial(k, &mut ctrl, steps, observer)
    }

    /// One learning iteration: fit, optimize (again from the policy found, each time a
    /// horizon schedule grows the horizon), one trial per task.
    pub fn iterate(&mut self, iteration: usize, observer: &mut dyn Observer) -> Result<IterationReport> {
        self.rng = phase_rng(self.settings.session.seed, iteration as u64 + 1);
        self.fit_models(observer)?;
        let mut health = IterationHealth {
            model_jitter: self.tasks.iter().filter_map(|t| t.model.as_ref()).fold(0.0, |a, m| a.max(m.jitter())),
            ..Default::default()
        };
        let (mut predicted_cost, mut evaluations) = self.optimize_policy(iteration, observer, &mut health)?;
        while self.grow_horizon()? {
            let (value, spent) = self.optimize_policy(iteration, observer, &mut health)?;
            predicted_cost = value;
            evaluations += spent;
        }
        let trial_costs = (0..self.tasks.len()).map(|k| self.policy_trial(k, observer)).collect::<Result<_>>()?;
        Ok(IterationReport { predicted_cost, trial_costs, evaluations, health })
    }

    /// The state to save after `iterations_done` iterations.
    pub fn checkpoint(&self, iterations_done: usize) -> Checkpoint {
        Checkpoint {
            iterations_done,
            seed: self.settings.session.seed,
            policy_params: self.policy.params().as_slice().to_vec(),
            m0: self.m0.clone(),
            s0: self.s0.clone(),
            horizon: self.settings.session.horizon_schedule.as_ref().map(|_| self.horizon),
            tasks: self
                .tasks
                .iter()
                .zip(&self.warm_start)
                .map(|(t, warm)| TaskCheckpoint {
                    name: t.name.clone(),
                    trials: t.trials.clone(),
                    model_warm_start: t.model.as_ref().and_then(|m| m.warm_start()).or_else(|| warm.clone()),
                    system_memory: t.system.memory(),
                })
                .collect(),
        }
    }

    /// Continues from a checkpoint of the same session (same tasks and seed); returns the
    /// number of iterations it had done.
    pub fn restore(&mut self, c: &Checkpoint) -> Result<usize> {
        let names: Vec<&str> = self.tasks.iter().map(|t| t.name.as_str()).collect();
        let saved: Vec<&str> = c.tasks.iter().map(|t| t.name.as_str()).collect();
        if names != saved || c.seed != self.settings.session.seed {
            return Err(Error::Invalid {
                what: "checkpoint".into(),
                reason: format!(
                    "is of another session (tasks {saved:?}, seed {}; this session: tasks {names:?}, seed {})",
                    c.seed, self.settings.session.seed
                ),
            });
        }
        self.policy.set_params(&DVector::from_column_slice(&c.policy_params))?;
        if let Some(h) = c.horizon {
            if h == 0 || h > self.settings.session.horizon {
                return Err(Error::Invalid {
                    what: "checkpoint: horizon".into(),
                    reason: format!("{h} steps is not within this session's horizon {}", self.settings.session.horizon),
                });
            }
            self.horizon = h;
        }
        self.m0 = c.m0.clone();
        self.s0 = c.s0.clone();
        for ((task, warm), saved) in self.tasks.iter_mut().zip(&mut self.warm_start).zip(&c.tasks) {
            task.trials = saved.trials.clone();
            task.model = None;
            *warm = saved.model_warm_start.clone();
            if let Some(m) = &saved.system_memory {
                task.system.restore_memory(m)?;
            }
        }
        Ok(c.iterations_done)
    }

    /// The whole session: the initial trials, then `settings.session.iterations` iterations.
    pub fn run(&mut self, u_max: &DVector<f64>, observer: &mut dyn Observer) -> Result<Vec<IterationReport>> {
        self.initial_trials(u_max, observer)?;
        (0..self.settings.session.iterations).map(|it| self.iterate(it, observer)).collect()
    }

    /// Runs a trial of `system` with the learned policy and task parameter `eta` (no learning,
    /// nothing recorded in the session).
    pub fn evaluate(&mut self, system: &mut dyn System, eta: &DVector<f64>) -> Result<Trajectory> {
        let (policy, layout, par) = (&self.policy, &self.layout, self.parametrization);
        let mut ctrl = |_: usize, x: &DVector<f64>| par.act(policy, eta, &policy_input(layout, x));
        system.run_trial(&mut ctrl, self.settings.session.trial_steps, &mut self.rng)
    }
}

/// `name` with every character that is not safe in a file name (anything but letters,
/// digits, `-`, `_` and `.`) replaced by `_`: task names such as "2pi/3 rad" become paths.
pub fn file_safe(name: &str) -> String {
    name.chars().map(|c| if c.is_ascii_alphanumeric() || "-_.".contains(c) { c } else { '_' }).collect()
}

/// An observer that writes every trial to `<dir>/<task>-<index>.json` the moment it ends
/// (durably: a crash never leaves half a trial),
/// and with `export`, also as `.npy` arrays and CSV for other tools.
pub struct TrialWriter {
    pub dir: std::path::PathBuf,
    pub export: bool,
}

impl Observer for TrialWriter {
    fn trial_done(&mut self, task: &str, index: usize, trial: &Trajectory) -> Result<()> {
        let io = |e: std::io::Error| Error::Invalid {
            what: format!("trial {index} of task {task}"),
            reason: format!("could not be stored: {e}"),
        };
        std::fs::create_dir_all(&self.dir).map_err(io)?;
        let stem = format!("{}-{index:04}", file_safe(task));
        let path = self.dir.join(format!("{stem}.json"));
        let text = serde_json::to_string(trial)
            .map_err(|e| Error::Invalid { what: format!("trial {index} of task {task}"), reason: e.to_string() })?;
        crate::output::persist::write_durably(&path, text.as_bytes())?;
        if self.export {
            crate::output::export::write_trial_npy(&self.dir, &stem, trial)?;
            crate::output::export::write_trial_csv(&self.dir, &stem, trial)?;
        }
        Ok(())
    }
}
