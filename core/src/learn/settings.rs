//! What a learning session runs with: the `[session]` table's budgets and seed, the horizon
//! schedule, and the optimizer and model learner beside them. Checked once, when made: a
//! [`LearningSettings`] holds each as a [`Checked`] value, so the learner need not check again.

use crate::error::{Checked, Error, Result, Validate};
use crate::model::CheckedModelLearner;
use crate::optim::CheckedOptimizer;
use serde::{Deserialize, Serialize};

/// What a session runs with: its budgets and seed (the `[session]` table of an experiment,
/// the one type for them), the policy optimizer and the dynamics model's learner.
#[derive(Clone, Debug)]
pub struct LearningSettings {
    pub session: Checked<SessionConfig>,
    /// The policy optimizer and its budgets.
    pub optimizer: CheckedOptimizer,
    /// How each task's dynamics model is fitted.
    pub model: CheckedModelLearner,
}

impl Default for LearningSettings {
    fn default() -> Self {
        Self {
            session: SessionConfig::default().checked().expect("the default session is valid"),
            optimizer: crate::optim::default_optimizer(),
            model: crate::model::default_model(),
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

/// The session's budgets and seed: the `[session]` table, and what a
/// [`Learner`](crate::learn::session::Learner) runs with (inside [`LearningSettings`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SessionConfig {
    /// Trials per task with exploratory controls before learning.
    pub initial_trials: usize,
    /// Learning iterations (each: fit, optimize, one trial per task).
    pub iterations: usize,
    /// Control steps of a real trial.
    pub trial_steps: usize,
    /// Prediction horizon (steps); under a schedule, the horizon it grows to.
    pub horizon: usize,
    /// `{ start, step, grow_below }`: optimize on `start` steps first, grow by `step` each
    /// time the prediction's last step costs less than `grow_below`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub horizon_schedule: Option<HorizonSchedule>,
    /// Policy optimizations per iteration: one from the current θ, the others from θ
    /// perturbed; the best predicted cost wins.
    #[serde(default = "one")]
    pub restarts: usize,
    /// Standard deviation of the restart perturbation of θ.
    #[serde(default = "tenth")]
    pub restart_noise: f64,
    /// Further optimizations per iteration, each from a freshly initialized policy (the
    /// problem's `fresh_policy`, built by `[policy]` when given; [`Learner::set_fresh_policy`](crate::learn::session::Learner::set_fresh_policy)):
    /// a way out of an optimum the current θ is caught in, such as the cart-pole's spinning
    /// pole, which restarts from θ perturbed did not leave. The best predicted cost wins. Under
    /// a horizon schedule every optimization of the iteration draws the same ones.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub fresh_restarts: usize,
    /// Seed of every random choice of the session.
    pub seed: u64,
    /// One dynamics model for all tasks, fitted to all their data: for tasks whose dynamics
    /// are the same and that differ in what is wanted (multi-task policy search's targets),
    /// where one model per task (the paper: different loads) would learn the same thing apart.
    #[serde(default)]
    pub shared_model: bool,
    /// Inputs of the dynamics model beyond the state and the controls, known exactly at every
    /// step: `"task"` (the task parameter η; with `shared_model`, one model of all tasks that
    /// knows which it predicts) and `"step"` (the step index, a trial's phase). Empty: the
    /// problem's layout decides.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub model_context: Vec<crate::rollout::propagate::ModelContext>,
}

impl Default for SessionConfig {
    fn default() -> Self {
        Self {
            initial_trials: 1,
            iterations: 10,
            trial_steps: 40,
            horizon: 40,
            horizon_schedule: None,
            restarts: 1,
            restart_noise: 0.1,
            fresh_restarts: 0,
            seed: 1,
            shared_model: false,
            model_context: vec![],
        }
    }
}

impl Validate for SessionConfig {
    /// Refuses budgets out of range and a schedule that cannot reach the horizon; errors name
    /// the field as `session.<field>`.
    fn validate(&self) -> Result<()> {
        crate::error::counts_in_range(&self.count_ranges())?;
        if let Some(h) = &self.horizon_schedule {
            h.validate(self.horizon, "session.horizon_schedule")?;
        }
        if !(self.restart_noise >= 0.0 && self.restart_noise.is_finite()) {
            return Err(field("session.restart_noise", format!("must be ≥ 0, got {}", self.restart_noise)));
        }
        Ok(())
    }
}

impl SessionConfig {
    /// Every bounded count as (name, value, lowest, highest): what the validation
    /// checks and the book's configuration reference lists.
    pub fn count_ranges(&self) -> [(&'static str, usize, usize, usize); 6] {
        [
            ("session.initial_trials", self.initial_trials, 1, 100),
            ("session.iterations", self.iterations, 0, 1000),
            ("session.trial_steps", self.trial_steps, 1, 100_000),
            ("session.horizon", self.horizon, 1, 10_000),
            ("session.restarts", self.restarts, 1, 100),
            ("session.fresh_restarts", self.fresh_restarts, 0, 100),
        ]
    }
}

fn one() -> usize {
    1
}
fn is_zero(n: &usize) -> bool {
    *n == 0
}
fn tenth() -> f64 {
    0.1
}

fn field(path: &str, reason: String) -> Error {
    Error::Invalid { what: path.to_string(), reason }
}
