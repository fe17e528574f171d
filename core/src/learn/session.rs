//! The learning session of multi-task PILCO (single-task PILCO is one task): initial trials
//! with exploratory controls, then iterations of fitting one dynamics model per task,
//! optimizing the policy on the average long-term cost, and one trial per task with it.
//! Then evaluation of the learned policy on any task parameters without further learning.

use crate::cost::Cost;
use crate::error::{Error, Result, check_dim};
use crate::learn::checkpoint::{Checkpoint, TaskCheckpoint};
use crate::learn::observer::Observer;
use crate::learn::settings::{LearningSettings, SessionConfig};
use crate::learn::task::{LearningTask, file_safe};
use crate::model::FittedModel;
use crate::model::data::{policy_input, training_set};
use crate::optim::{Minimum, ProbeFailure};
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

/// Refuses tasks a session cannot learn on: none, a task whose system's state is not its
/// cost's, or two whose names give the same file name (one task's trials would overwrite
/// another's). Run before any trial, so that no interaction is spent on a session that
/// cannot go on.
pub fn check_tasks(tasks: &[LearningTask], cost: &dyn Cost) -> Result<()> {
    if tasks.is_empty() {
        return Err(Error::Invalid {
            what: "learning session: tasks".into(),
            reason: "needs at least one task".into(),
        });
    }
    for t in tasks {
        check_dim(
            &format!("task {}: state dimension of its system vs the cost", t.name),
            t.cost.as_deref().unwrap_or(cost).state_dim(),
            t.system.state_dim(),
        )?;
    }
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
    Ok(())
}

/// Makes an exploratory controller for task k's trial j from a generator of its own.
pub type Explore<'e> = dyn FnMut(usize, usize, StdRng) -> Result<Box<dyn Controller>> + 'e;

/// The initial trials of every task, before any policy exists: `session.initial_trials` per
/// task with the controllers `explore` makes, the noise from the session's seed (the same
/// numbers as [`Learner::initial_trials_with`]). Checks the tasks first.
pub fn initial_trials(
    tasks: &mut [LearningTask],
    cost: &dyn Cost,
    session: &SessionConfig,
    explore: &mut Explore<'_>,
    observer: &mut dyn Observer,
) -> Result<()> {
    check_tasks(tasks, cost)?;
    run_initial_trials(tasks, cost, session, &mut phase_rng(session.seed, 0), explore, observer)
}

fn run_initial_trials(
    tasks: &mut [LearningTask],
    cost: &dyn Cost,
    session: &SessionConfig,
    rng: &mut StdRng,
    explore: &mut Explore<'_>,
    observer: &mut dyn Observer,
) -> Result<()> {
    for (k, task) in tasks.iter_mut().enumerate() {
        for j in 0..session.initial_trials {
            let mut ctrl = explore(k, j, StdRng::seed_from_u64(rng.next_u64()))?;
            record_trial(task, cost, ctrl.as_mut(), session.trial_steps, rng, observer)?;
        }
    }
    Ok(())
}

/// Runs one trial of `task`, keeps it and tells the observer; returns its real cost.
fn record_trial(
    task: &mut LearningTask,
    cost: &dyn Cost,
    controller: &mut dyn Controller,
    steps: usize,
    rng: &mut StdRng,
    observer: &mut dyn Observer,
) -> Result<f64> {
    let trial = task.system.run_trial(controller, steps, rng)?;
    let scorer = task.cost.as_deref().unwrap_or(cost);
    let cost = trial.states[1..].iter().map(|x| scorer.instant(&DVector::from_column_slice(x))).sum();
    task.trials.push(trial);
    let index = task.trials.len() - 1;
    observer.trial_done(&task.name, index, &task.trials[index])?;
    Ok(cost)
}

/// A multi-task PILCO learner.
pub struct Learner<'a, P: Policy + Clone> {
    settings: LearningSettings,
    layout: StateLayout,
    cost: &'a dyn Cost,
    parametrization: &'a dyn TaskParametrization,
    policy: P,
    tasks: Vec<LearningTask>,
    /// Initial state distribution of the predictions.
    m0: DVector<f64>,
    s0: DMatrix<f64>,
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
        mut layout: StateLayout,
        cost: &'a dyn Cost,
        parametrization: &'a dyn TaskParametrization,
        policy: P,
        tasks: Vec<LearningTask>,
        m0: DVector<f64>,
        s0: DMatrix<f64>,
    ) -> Result<Self> {
        // The budgets were checked when the settings were made (a `Checked` session).
        check_tasks(&tasks, cost)?;
        check_dim("learning session: start mean m0 vs the cost's state", cost.state_dim(), m0.len())?;
        if !settings.session.model_context.is_empty() {
            layout.context = settings.session.model_context.clone();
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

    /// The policy as learned so far.
    pub fn policy(&self) -> &P {
        &self.policy
    }

    /// The policy, once the session is over.
    pub fn into_policy(self) -> P {
        self.policy
    }

    /// Replaces the policy (a new initialization, say); its parameters must be as many.
    pub fn set_policy(&mut self, policy: P) -> Result<()> {
        check_dim("learning session: parameters of the new policy", self.policy.num_params(), policy.num_params())?;
        self.policy = policy;
        Ok(())
    }

    /// The tasks, with their trials and models so far.
    pub fn tasks(&self) -> &[LearningTask] {
        &self.tasks
    }

    /// How the state enters the policy and the models.
    pub fn layout(&self) -> &StateLayout {
        &self.layout
    }

    /// How the task parameter enters the policy.
    pub fn parametrization(&self) -> &'a dyn TaskParametrization {
        self.parametrization
    }

    /// What the session runs with.
    pub fn settings(&self) -> &LearningSettings {
        &self.settings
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
    pub fn initial_trials_with(&mut self, explore: &mut Explore<'_>, observer: &mut dyn Observer) -> Result<()> {
        run_initial_trials(&mut self.tasks, self.cost, &self.settings.session, &mut self.rng, explore, observer)
    }

    /// Fits the dynamics model of every task to all its trials, or, with `shared_model`, one
    /// model to the trials of all tasks that every task then uses.
    pub fn fit_models(&mut self, observer: &mut dyn Observer) -> Result<()> {
        if self.settings.session.shared_model {
            // Each task's transitions, stacked: no copy of the trials.
            let sets = self
                .tasks
                .iter()
                .map(|t| training_set(&self.layout, &t.trials, t.eta.as_slice()))
                .collect::<Result<Vec<_>>>()?;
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
            let (x, y) = training_set(&self.layout, &task.trials, task.eta.as_slice())?;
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
        record_trial(&mut self.tasks[k], self.cost, &mut ctrl, steps, &mut self.rng, observer)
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
