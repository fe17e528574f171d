//! The paper's experiments as validated configs: training and test tasks with their task
//! parameters, the learning budgets, and the methods compared (multi-task, single-task on
//! each training task, no assistance).

use crate::trial::task::ExoTask;
use crate::user::params::{ExoParams, in_range, invalid};
use mtpilco_core::error::{Checked, Validate};
use mtpilco_core::optim::{CheckedOptimizer, Lbfgs, checked_optimizer};
use mtpilco_core::rollout::propagate::ModelContext;
use mtpilco_core::{Error, Result};
use serde::{Deserialize, Serialize};

/// Which task setting the task parameter η stands for (it decides which of `load_kg` and
/// `amplitude_rad` the results report).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TaskVariable {
    Load,
    Amplitude,
}

/// One task of a scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskSpec {
    pub name: String,
    pub load_kg: f64,
    pub amplitude_rad: f64,
    /// The task parameter η given to the strategy.
    pub eta: f64,
}

impl TaskSpec {
    pub fn exo_task(&self) -> ExoTask {
        ExoTask { load_kg: self.load_kg, amplitude_rad: self.amplitude_rad }
    }

    /// Refuses an η outside [0, 10] or whose cap η·u_max exceeds the pressure limit, and a
    /// task the user cannot do; errors name the field under `what`.
    pub fn validate(&self, params: &ExoParams, u_max: f64, what: &str) -> Result<()> {
        if self.name.trim().is_empty() {
            return Err(invalid(&format!("{what}.name"), "must not be empty".into()));
        }
        in_range(&format!("{what}.eta"), self.eta, 0.0, 10.0)?;
        self.exo_task().validate(params, what)?;
        if self.eta * u_max > params.safety.pressure_limit {
            return Err(invalid(
                &format!("{what}.eta"),
                format!(
                    "η·u_max = {} MPa exceeds the pressure limit {} MPa",
                    self.eta * u_max,
                    params.safety.pressure_limit
                ),
            ));
        }
        Ok(())
    }
}

/// The exploratory pressures of the initial trials: u ~ N(η·A·sin(0.5π t), sd²).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Exploration {
    /// A (MPa).
    pub amplitude: f64,
    /// Standard deviation (MPa).
    pub sd: f64,
    /// Step-to-step correlation of the noise (0 = white, as in the paper).
    #[serde(default)]
    pub correlation: f64,
}

/// A whole experiment.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioConfig {
    pub name: String,
    pub task_variable: TaskVariable,
    /// The simulated user: a preset name (see [`crate::user::params::PRESETS`]).
    #[serde(default = "default_user")]
    pub user: String,
    /// Parameters replacing the preset entirely (a `[user_params]` table; absent fields keep
    /// their defaults).
    #[serde(default)]
    pub user_params: Option<Checked<ExoParams>>,
    /// u_max of π̄ = u_max·sin(·) (MPa).
    pub u_max: f64,
    pub exploration: Exploration,
    pub seed: u64,
    /// Learning sessions per method; the one with the lowest accumulated cost is tested.
    pub sessions: usize,
    pub initial_trials: usize,
    pub learning_trials: usize,
    /// Steps of every trial and of the prediction horizon (0.2 s each).
    pub horizon_steps: usize,
    pub basis_functions: usize,
    /// Unrecorded trials with a strategy before its test repetitions.
    pub familiarization_trials: usize,
    pub test_repetitions: usize,
    #[serde(default = "default_optimizer")]
    pub optimizer: CheckedOptimizer,
    #[serde(default = "one")]
    pub restarts: usize,
    /// Further optimizations per iteration from freshly drawn initial policies (the session's
    /// `fresh_restarts`).
    #[serde(default)]
    pub fresh_restarts: usize,
    /// Model the dynamics with the previous pressure command as an extra state entry (the
    /// policy and the cost still see [q, q̇, E_b, E_t] only). See [`crate::user::sim::ExoSim`].
    #[serde(default)]
    pub model_previous_pressure: bool,
    /// The dynamics model predicts the EMG envelopes E_b, E_t themselves rather than their
    /// change over a period (pilco-matlab's `plant.difi` without them): a filtered envelope
    /// returns to the movement's own level, where a change accumulates the model's noise from
    /// step to step. Off in the bundled scenarios, as in the paper (Δ_t = x_{t+1} − x_t for
    /// every entry): over ten seeds it did not change the outcome (book: "The model, the
    /// optimizer or the session?").
    #[serde(default)]
    pub model_emg_levels: bool,
    /// Methods beyond the paper, reported as extra rows after the paper's (none by default).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub extra_methods: Vec<ExtraMethod>,
    pub train: Vec<TaskSpec>,
    pub test: Vec<TaskSpec>,
}

/// A method beyond the paper's, named in a scenario's `extra_methods`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ExtraMethod {
    /// The multi-task strategy with η also among the base policy's inputs:
    /// u = η·π̄([x; η]) (η-scaled and η-informed).
    EtaInformed,
    /// The multi-task strategy learned on one dynamics model of all training tasks' data, η
    /// one of its inputs (Deisenroth, Englert, Peters & Fox 2014), instead of one model per
    /// task.
    SharedEtaModel,
    /// The multi-task strategy whose dynamics models also take the step index, the phase of
    /// the reference every trial shows.
    PhaseInput,
}

impl ExtraMethod {
    /// Every method beyond the paper, in the order of their rows.
    pub const ALL: [ExtraMethod; 3] = [ExtraMethod::EtaInformed, ExtraMethod::SharedEtaModel, ExtraMethod::PhaseInput];
}

fn default_user() -> String {
    "default".into()
}

fn one() -> usize {
    1
}

fn default_optimizer() -> CheckedOptimizer {
    checked_optimizer(Lbfgs { max_iters: 200, max_evaluations: 300, ..Default::default() })
        .expect("the scenarios' default optimizer is valid")
}

/// The bundled scenarios, by name.
pub const BUNDLED: [(&str, &str); 2] = [
    ("weights", include_str!("../../scenarios/weights.toml")),
    ("trajectories", include_str!("../../scenarios/trajectories.toml")),
];

impl ScenarioConfig {
    /// Cuts the budgets to what the diagnostics run in CI: one session, two initial trials,
    /// one learning iteration, a small policy and optimizer, two test repetitions. Apply it with
    /// [`Checked::change`].
    pub fn shorten(&mut self) {
        self.sessions = 1;
        self.initial_trials = 2;
        self.learning_trials = 1;
        self.basis_functions = 10;
        self.familiarization_trials = 1;
        self.test_repetitions = 2;
        self.optimizer =
            checked_optimizer(Lbfgs { max_iters: 10, max_evaluations: 15, memory: 5, ..Default::default() })
                .expect("the CI budget is valid");
    }

    /// A bundled scenario (`weights` or `trajectories`).
    pub fn bundled(name: &str) -> Result<Checked<Self>> {
        let (_, text) = BUNDLED.iter().find(|(n, _)| *n == name).ok_or_else(|| Error::Invalid {
            what: "scenario".into(),
            reason: format!("unknown scenario `{name}`; bundled: weights, trajectories"),
        })?;
        Self::from_toml(text, &format!("bundled scenario {name}"))
    }

    /// A bundled scenario by name, or a scenario file by its path (ending in `.toml`).
    pub fn bundled_or_file(name: &str) -> Result<Checked<Self>> {
        if !name.ends_with(".toml") {
            return Self::bundled(name);
        }
        let text =
            std::fs::read_to_string(name).map_err(|e| Error::Invalid { what: name.into(), reason: e.to_string() })?;
        Self::from_toml(&text, name)
    }

    /// Parses and validates a config; errors name the field.
    pub fn from_toml(text: &str, origin: &str) -> Result<Checked<Self>> {
        let table: toml::Table =
            toml::from_str(text).map_err(|e| Error::Invalid { what: origin.to_string(), reason: e.to_string() })?;
        if let Some(toml::Value::Table(user)) = table.get("user_params") {
            crate::user::params::refuse_renamed_fields(user, &format!("{origin}: user_params"))?;
        }
        // Parsed again as the config, so that an error keeps its line and column.
        let c: Self =
            toml::from_str(text).map_err(|e| Error::Invalid { what: origin.to_string(), reason: e.to_string() })?;
        c.checked()
    }

    /// The simulated user's parameters.
    pub fn user_params(&self) -> Result<Checked<ExoParams>> {
        match &self.user_params {
            Some(p) => Ok(p.clone()),
            None => ExoParams::preset(&self.user),
        }
    }

    /// Every bounded field as (name, value, lowest, highest): what [`Validate::validate`]
    /// checks and the book's configuration reference lists (counts as whole numbers).
    pub fn ranges(&self) -> Vec<(&'static str, f64, f64, f64)> {
        let count = |n: usize| n as f64;
        vec![
            ("u_max", self.u_max, 1e-3, 0.8),
            ("exploration.amplitude", self.exploration.amplitude, 0.0, 0.8),
            ("exploration.sd", self.exploration.sd, 0.0, 0.8),
            ("exploration.correlation", self.exploration.correlation, 0.0, 0.99),
            ("sessions", count(self.sessions), 1.0, 20.0),
            ("initial_trials", count(self.initial_trials), 1.0, 50.0),
            ("learning_trials", count(self.learning_trials), 0.0, 50.0),
            ("horizon_steps", count(self.horizon_steps), 1.0, 100.0),
            ("basis_functions", count(self.basis_functions), 1.0, 1000.0),
            ("familiarization_trials", count(self.familiarization_trials), 0.0, 20.0),
            ("test_repetitions", count(self.test_repetitions), 1.0, 100.0),
            ("restarts", count(self.restarts), 1.0, 20.0),
            ("fresh_restarts", count(self.fresh_restarts), 0.0, 20.0),
        ]
    }

    /// Every task the strategies are tested on: the training tasks, then the test tasks.
    pub fn all_tasks(&self) -> Vec<(TaskSpec, bool)> {
        self.train.iter().map(|t| (t.clone(), true)).chain(self.test.iter().map(|t| (t.clone(), false))).collect()
    }

    /// The methods compared: multi-task, single-task on each training task, no assistance,
    /// then the extra methods beyond the paper.
    pub fn methods(&self) -> Vec<Method> {
        let mut m = vec![Method::MultiTask];
        m.extend((0..self.train.len()).map(Method::SingleTask));
        m.push(Method::NoAssistance);
        m.extend(self.extra_methods.iter().map(|e| match e {
            ExtraMethod::EtaInformed => Method::MultiTaskEtaInformed,
            ExtraMethod::SharedEtaModel => Method::MultiTaskSharedEtaModel,
            ExtraMethod::PhaseInput => Method::MultiTaskPhaseInput,
        }));
        m
    }
}

impl Validate for ScenarioConfig {
    /// Refuses out-of-range values and tasks the simulated user cannot do.
    fn validate(&self) -> Result<()> {
        let params = self.user_params()?;
        for (field, value, lo, hi) in self.ranges() {
            in_range(field, value, lo, hi)?;
        }
        if self.train.is_empty() {
            return Err(invalid("train", "needs at least one training task".into()));
        }
        for (list, tasks) in [("train", &self.train), ("test", &self.test)] {
            for (i, t) in tasks.iter().enumerate() {
                t.validate(&params, self.u_max, &format!("{list}[{i}] ({})", t.name))?;
            }
        }
        // Names become file names (strategies, session folders): distinct after that too.
        let mut names: Vec<(String, &str)> = self
            .train
            .iter()
            .chain(&self.test)
            .map(|t| (mtpilco_core::learn::task::file_safe(&t.name), t.name.as_str()))
            .collect();
        names.sort_unstable();
        if let Some(w) = names.windows(2).find(|w| w[0].0 == w[1].0) {
            let reason = if w[0].1 == w[1].1 {
                format!("task name `{}` is used twice", w[0].1)
            } else {
                format!("task names `{}` and `{}` give the same file name `{}`", w[0].1, w[1].1, w[0].0)
            };
            return Err(invalid("test", reason));
        }
        Ok(())
    }
}

/// A way to obtain an assistive strategy.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// One strategy learned on all training tasks with their η (the paper's method).
    MultiTask,
    /// A strategy learned on training task k alone; it ignores η (η = 1) except in the
    /// exploratory pressures, as in the paper.
    SingleTask(usize),
    /// u = 0 (the baseline the paper lacks).
    NoAssistance,
    /// Beyond the paper: the multi-task strategy with η also a policy input.
    MultiTaskEtaInformed,
    /// Beyond the paper: the multi-task strategy on one dynamics model of all tasks, η among
    /// its inputs.
    MultiTaskSharedEtaModel,
    /// Beyond the paper: the multi-task strategy with the step index among its models' inputs.
    MultiTaskPhaseInput,
}

/// The names of the methods every report sorts by: the paper's method, its baseline, and the
/// mark of a method beyond the paper (reported beside the paper's, counted apart).
pub const MULTI_TASK: &str = "multi-task";
pub const NO_ASSISTANCE: &str = "no-assistance";
pub const BEYOND_THE_PAPER: &str = "(beyond the paper)";

/// Whether `method` is one of the paper's learned strategies (multi-task or single-task), the
/// ones the paper's comparison is made among.
pub fn is_paper_learned(method: &str) -> bool {
    method != NO_ASSISTANCE && !method.ends_with(BEYOND_THE_PAPER)
}

impl Method {
    /// The name in reports: "multi-task", "single-task `<task>`", "no-assistance".
    pub fn name(&self, config: &ScenarioConfig) -> String {
        match self {
            Method::MultiTask => MULTI_TASK.into(),
            Method::SingleTask(k) => format!("single-task {}", config.train[*k].name),
            Method::NoAssistance => NO_ASSISTANCE.into(),
            Method::MultiTaskEtaInformed => format!("multi-task eta-informed {BEYOND_THE_PAPER}"),
            Method::MultiTaskSharedEtaModel => format!("multi-task shared η-model {BEYOND_THE_PAPER}"),
            Method::MultiTaskPhaseInput => format!("multi-task phase input {BEYOND_THE_PAPER}"),
        }
    }

    /// The training tasks it learns on.
    pub fn training_tasks(&self, config: &ScenarioConfig) -> Vec<usize> {
        match self {
            Method::MultiTask
            | Method::MultiTaskEtaInformed
            | Method::MultiTaskSharedEtaModel
            | Method::MultiTaskPhaseInput => (0..config.train.len()).collect(),
            Method::SingleTask(k) => vec![*k],
            Method::NoAssistance => vec![],
        }
    }

    /// Whether its base policy takes η as an input besides the state.
    pub fn eta_input(&self) -> bool {
        *self == Method::MultiTaskEtaInformed
    }

    /// Whether its tasks share one dynamics model, and the inputs its models take beyond the
    /// state and the pressure.
    pub fn models(&self) -> (bool, Vec<ModelContext>) {
        match self {
            Method::MultiTaskSharedEtaModel => (true, vec![ModelContext::Task]),
            Method::MultiTaskPhaseInput => (false, vec![ModelContext::Step]),
            _ => (false, vec![]),
        }
    }

    /// The task parameter the strategy is given on a task.
    pub fn eta(&self, task: &TaskSpec) -> f64 {
        match self {
            Method::MultiTask
            | Method::MultiTaskEtaInformed
            | Method::MultiTaskSharedEtaModel
            | Method::MultiTaskPhaseInput => task.eta,
            Method::SingleTask(_) | Method::NoAssistance => 1.0,
        }
    }
}
