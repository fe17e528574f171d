//! One TOML file describes a whole experiment: the problem (a plugin's system, tasks, state
//! layout, cost and policy initialization, named by `type = "…"`), the session's budgets and
//! seed, and the optimizer. A durable runner executes it in a folder: the config as run, every
//! trial as it ends, a checkpoint after each iteration, a log line per iteration and the final
//! policy; started again on the same folder it continues from the checkpoint.

use crate::cost::Cost;
use crate::error::{Checked, Error, Result, check_dim};
use crate::learn::checkpoint::Checkpoint;
use crate::learn::components::{CostConfig, PolicyConfig};
use crate::learn::exploration::Exploration;
use crate::learn::observer::{Observer, Tee, TrialWriter};
use crate::learn::session::{IterationHealth, IterationReport, Learner, initial_trials};
use crate::learn::settings::{LearningSettings, SessionConfig};
use crate::learn::task::LearningTask;
use crate::model::CheckedModelLearner;
use crate::optim::CheckedOptimizer;
use crate::policy::{LearnablePolicy, Policy, TaskParametrization};
use crate::rollout::propagate::StateLayout;
use crate::system::Controller;
use nalgebra::{DMatrix, DVector};
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A learning problem contributed by a plugin: everything but the session's budgets.
#[typetag::serde(tag = "type")]
pub trait Problem: Send + Sync + std::fmt::Debug {
    /// Refuses bad settings; errors name the field as `problem.<field>`.
    fn validate(&self) -> Result<()>;
    /// How the state enters the policy and the dynamics model.
    fn layout(&self) -> StateLayout;
    /// The cost every task is scored with.
    fn cost(&self) -> Result<Box<dyn Cost>>;
    /// How the task parameter enters the policy.
    fn parametrization(&self) -> Box<dyn TaskParametrization>;
    /// The training tasks, without trials.
    fn tasks(&self) -> Result<Vec<LearningTask>>;
    /// The exploratory controller of the initial trials of task `k` (an error when the
    /// problem cannot say how to explore, e.g. a plugin whose bounds cannot be read).
    fn explore(&self, k: usize, rng: StdRng) -> Result<Box<dyn Controller>>;
    /// The policy learning starts from, given the initial trials of every task (a
    /// `[policy]` table builds another from it: it fixes the inputs and the bounds).
    fn initial_policy(&self, tasks: &[LearningTask], seed: u64) -> Result<Box<dyn LearnablePolicy>>;
    /// A policy drawn afresh with `seed`, for the restarts that start over
    /// (`[session] fresh_restarts`). By default `initial_policy` with that seed; a problem
    /// whose initial policy has a seed of its own draws with this one instead.
    fn fresh_policy(&self, tasks: &[LearningTask], seed: u64) -> Result<Box<dyn LearnablePolicy>> {
        self.initial_policy(tasks, seed)
    }
    /// The start distribution of the predictions, given the initial trials.
    fn start(&self, tasks: &[LearningTask]) -> (DVector<f64>, DMatrix<f64>);
    /// Task `k` with another task parameter (an unseen task), for evaluation. By default the
    /// same system and cost with η replaced; a problem whose tasks differ by more (the target
    /// its cost measures, say) builds the whole task.
    fn task_with(&self, k: usize, eta: &DVector<f64>) -> Result<LearningTask> {
        let mut tasks = self.tasks()?;
        let n = tasks.len();
        if k >= n {
            return Err(field("--task", task_out_of_range(k, n)));
        }
        let mut task = tasks.swap_remove(k);
        task.eta = eta.clone();
        Ok(task)
    }
}

impl crate::error::Validate for Box<dyn Problem> {
    fn validate(&self) -> Result<()> {
        Problem::validate(self.as_ref())
    }
}

/// `problem`, checked: the only way an experiment takes one.
pub fn checked_problem(problem: impl Problem + 'static) -> Result<Checked<Box<dyn Problem>>> {
    let boxed: Box<dyn Problem> = Box::new(problem);
    crate::error::Validate::checked(boxed)
}

/// The mean and covariance of the start states of the tasks' trials (plus 1e-6 on the
/// diagonal): the start distribution of a problem that learns it from its initial trials.
pub fn start_distribution(tasks: &[LearningTask]) -> (DVector<f64>, DMatrix<f64>) {
    let x0: Vec<DVector<f64>> = tasks.iter().flat_map(|t| t.trials.iter().map(|tr| tr.state(0))).collect();
    let (n, d) = (x0.len() as f64, x0[0].len());
    let m = x0.iter().fold(DVector::zeros(d), |a, x| a + x) / n;
    let s = x0.iter().fold(DMatrix::zeros(d, d), |a, x| a + (x - &m) * (x - &m).transpose()) / n;
    (m, s + DMatrix::identity(d, d) * 1e-6)
}

/// Every state of every trial of the tasks, in task and trial order: where basis functions
/// and the spread of an initial policy come from.
pub fn visited_states(tasks: &[LearningTask]) -> Vec<DVector<f64>> {
    tasks
        .iter()
        .flat_map(|t| t.trials.iter().flat_map(|tr| tr.states.iter()))
        .map(|x| DVector::from_column_slice(x))
        .collect()
}

/// A whole experiment. `[cost]`, `[policy]` and `[parametrization]`, when present, replace
/// the problem's own choice (a task with a cost of its own keeps it).
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Experiment {
    /// Each component is checked on its own when read (and whenever changed); what depends on
    /// several of them (state sizes, the exploration's controls) by [`Experiment::validate`].
    pub problem: Checked<Box<dyn Problem>>,
    pub session: Checked<SessionConfig>,
    /// The policy optimizer (`[optimizer]`; L-BFGS by default).
    #[serde(default = "crate::optim::default_optimizer")]
    pub optimizer: CheckedOptimizer,
    /// How each task's dynamics model is fitted (`[model]`; a GP by default).
    #[serde(default = "crate::model::default_model")]
    pub model: CheckedModelLearner,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cost: Option<Box<dyn CostConfig>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub policy: Option<Checked<Box<dyn PolicyConfig>>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub parametrization: Option<Box<dyn TaskParametrization>>,
    /// The initial trials' controls (`[exploration]`), instead of the problem's own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exploration: Option<Box<dyn Exploration>>,
}

/// A copy of a typetag component, through its serialized form (they are not `Clone`).
fn copy<T>(component: &T, what: &str) -> Result<Box<T>>
where
    T: Serialize + ?Sized,
    Box<T>: serde::de::DeserializeOwned,
{
    serde_json::to_value(component).and_then(serde_json::from_value).map_err(|e| field(what, e.to_string()))
}

fn field(path: &str, reason: String) -> Error {
    Error::Invalid { what: path.to_string(), reason }
}

/// Why task index `k` (counted from 0, as `--task` takes it) is not one of `n` tasks.
fn task_out_of_range(k: usize, n: usize) -> String {
    match n {
        0 => format!("{k}: the experiment has no tasks"),
        1 => format!("{k}: the experiment has one task, --task 0"),
        _ => format!("{k}: the experiment has {n} tasks, --task 0 to {}", n - 1),
    }
}

impl Experiment {
    /// Parses and validates an experiment; errors name the file and the field.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let e: Self = toml::from_str(text).map_err(|e| field(origin, with_problem_field(text, e.to_string())))?;
        e.validate()?;
        Ok(e)
    }

    /// The cost the session's tasks are scored with: the `[cost]` table's, else the problem's.
    pub fn cost(&self) -> Result<Box<dyn Cost>> {
        match &self.cost {
            Some(c) => {
                let tasks = self.problem.tasks()?;
                let first = tasks.first().ok_or_else(|| field("problem", "has no tasks".into()))?;
                c.build(first.system.state_dim())
            }
            None => self.problem.cost(),
        }
    }

    /// How η enters the policy: the `[parametrization]` table's (a copy), else the problem's.
    pub fn parametrization(&self) -> Result<Box<dyn TaskParametrization>> {
        match &self.parametrization {
            Some(p) => copy(p.as_ref(), "parametrization"),
            None => Ok(self.problem.parametrization()),
        }
    }

    /// The experiment as TOML (what a session writes back as it ran).
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| field("experiment", e.to_string()))
    }

    /// Refuses components that do not fit together (each was checked on its own when read).
    pub fn validate(&self) -> Result<()> {
        let cost = self.cost()?;
        let par = self.parametrization()?;
        let state_inputs = self.problem.layout().policy_inputs.len();
        for t in self.problem.tasks()? {
            par.base_input_dim(state_inputs, t.eta.len()).map_err(|e| match e {
                Error::Invalid { what, reason } => field(&what, format!("task {}: {reason}", t.name)),
                other => other,
            })?;
            if let Some(e) = &self.exploration {
                e.validate(t.system.control_dim())?;
            }
            if t.system.state_dim() != cost.state_dim() {
                return Err(field(
                    &format!("problem: task {}", t.name),
                    format!(
                        "its system's state has {} entries, the cost expects {}",
                        t.system.state_dim(),
                        cost.state_dim()
                    ),
                ));
            }
        }
        Ok(())
    }

    fn settings(&self) -> Result<LearningSettings> {
        Ok(LearningSettings {
            session: self.session.clone(),
            optimizer: self.optimizer.clone(),
            model: self.model.clone(),
        })
    }
}

/// typetag and serde's internally tagged enums buffer the `[problem]` and `[optimizer]`
/// tables before handing them to the named type, so a wrong value there is reported without
/// its key. Finds the key by parsing without each key in turn: the key whose removal turns the
/// error into a missing field (or no error) is the culprit.
fn with_problem_field(text: &str, reason: String) -> String {
    blame_field(text, reason, |t| toml::from_str::<Experiment>(t).map(drop).map_err(|e| e.to_string()))
}

/// Names the key of a component table that `reason` (the error `parse` gave for `text`) is
/// about, when it can be told: a key whose removal makes the text parse (it has a default, and
/// its value was the fault), else the one required key whose value the reason quotes. Otherwise
/// the reason as it is: blaming a key that merely cannot be left out would mislead.
fn blame_field(text: &str, reason: String, parse: impl Fn(&str) -> std::result::Result<(), String>) -> String {
    // A missing field names itself.
    if reason.contains("missing field") {
        return reason;
    }
    let Ok(doc) = text.parse::<toml::Table>() else { return reason };
    for table in ["problem", "optimizer", "model", "cost", "policy", "parametrization", "exploration"] {
        let Some(entries) = doc.get(table).and_then(|p| p.as_table()) else { continue };
        if entries.keys().any(|k| reason.contains(&format!("`{k}`"))) {
            return reason;
        }
        let mut quoted = vec![];
        for (key, value) in entries.iter().filter(|(k, _)| *k != "type") {
            let mut trial = doc.clone();
            if let Some(t) = trial.get_mut(table).and_then(|p| p.as_table_mut()) {
                t.remove(key);
            }
            match parse(&trial.to_string()) {
                Ok(()) => return format!("{table}.{key}: {reason}"),
                Err(e) if e.contains(&format!("missing field `{key}`")) => {
                    // As an error message prints it: a float as Rust writes it (-2, not -2.0).
                    let shown = match value {
                        toml::Value::String(s) => s.clone(),
                        toml::Value::Float(v) => format!("{v}"),
                        other => other.to_string(),
                    };
                    if reason.contains(&shown) {
                        quoted.push(key);
                    }
                }
                Err(_) => {}
            }
        }
        if let [key] = quoted[..] {
            return format!("{table}.{key}: {reason}");
        }
    }
    reason
}

#[cfg(test)]
mod message_tests {
    use super::{blame_field, task_out_of_range};

    #[test]
    fn a_task_out_of_range_is_named_as_typed_with_the_range_there_is() {
        assert_eq!(task_out_of_range(3, 1), "3: the experiment has one task, --task 0");
        assert_eq!(task_out_of_range(4, 4), "4: the experiment has 4 tasks, --task 0 to 3");
    }

    /// A problem of two required fields, `basis_functions` and `stiffness`, the second within
    /// [0, 10000], and an optional `damping` within [0, 1].
    fn parse(text: &str) -> Result<(), String> {
        let doc: toml::Table = text.parse().map_err(|e: toml::de::Error| e.to_string())?;
        let p = doc["problem"].as_table().unwrap();
        for key in ["basis_functions", "stiffness"] {
            if !p.contains_key(key) {
                return Err(format!("missing field `{key}`"));
            }
        }
        let stiffness = p["stiffness"].as_float().or_else(|| p["stiffness"].as_integer().map(|i| i as f64)).unwrap();
        if !(0.0..=10000.0).contains(&stiffness) {
            return Err(format!("must be within [0, 10000], got {stiffness}"));
        }
        if p.get("damping").and_then(|d| d.as_float()).is_some_and(|d| !(0.0..=1.0).contains(&d)) {
            return Err("must be within [0, 1], got 3".into());
        }
        Ok(())
    }

    #[test]
    fn the_key_at_fault_is_named_and_no_other() {
        let text = "[problem]\ntype = \"spring\"\nbasis_functions = 20\nstiffness = -2\n";
        let blamed = blame_field(text, parse(text).unwrap_err(), parse);
        assert_eq!(blamed, "problem.stiffness: must be within [0, 10000], got -2", "{blamed}");
        // An optional key at fault: removing it makes the text parse.
        let text = "[problem]\ntype = \"spring\"\nbasis_functions = 20\nstiffness = 2.0\ndamping = 3.0\n";
        let blamed = blame_field(text, parse(text).unwrap_err(), parse);
        assert!(blamed.starts_with("problem.damping: "), "{blamed}");
        // When the reason quotes no key's value, no key is blamed.
        let text = "[problem]\ntype = \"spring\"\nbasis_functions = 20\nstiffness = 2.0\n";
        assert_eq!(blame_field(text, "something else".into(), parse), "something else");
    }
}

/// What a durable run wrote, for reports.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct IterationLog {
    pub iteration: usize,
    /// NaN when no optimization could start (written as `null`: JSON has no NaN).
    #[serde(deserialize_with = "nan_when_null")]
    pub predicted_cost: f64,
    pub trial_costs: Vec<f64>,
    pub evaluations: usize,
    /// Failed probes (with causes), failed restarts and the models' jitter (absent in logs
    /// written before they were recorded).
    #[serde(default)]
    pub health: IterationHealth,
}

/// A number, or NaN for the `null` serde_json writes for it.
fn nan_when_null<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// The files of a session folder.
pub const CONFIG_FILE: &str = "experiment.toml";
pub const LOG_FILE: &str = "iterations.jsonl";
pub const POLICY_FILE: &str = "policy.json";

/// Builds the learner of an experiment from its problem, after the initial trials or from the
/// folder's checkpoint: returns it with the iterations already done.
pub fn learner<'a>(
    exp: &'a Experiment,
    cost: &'a dyn Cost,
    parametrization: &'a dyn TaskParametrization,
    checkpoint: Option<&Checkpoint>,
    observer: &mut dyn Observer,
) -> Result<(Learner<'a, Box<dyn LearnablePolicy>>, usize)> {
    let mut tasks = exp.problem.tasks()?;
    let layout = exp.problem.layout();
    // The trials come first (the initial ones, or the checkpoint's): the policy's shape and
    // the start distribution come from them.
    match checkpoint {
        Some(c) => {
            for (task, saved) in tasks.iter_mut().zip(&c.tasks) {
                task.trials = saved.trials.clone();
            }
        }
        None => initial_trials(
            &mut tasks,
            cost,
            &exp.session,
            &mut |k, j, rng| match &exp.exploration {
                Some(e) => Ok(e.controller(j, rng)),
                None => exp.problem.explore(k, rng),
            },
            observer,
        )?,
    }
    let policy = session_policy(exp, &tasks, &layout, parametrization, None)?;
    let (m0, s0) = match checkpoint {
        Some(c) => (c.m0.clone(), c.s0.clone()),
        None => exp.problem.start(&tasks),
    };
    let mut l = Learner::new(exp.settings()?, layout.clone(), cost, parametrization, policy, tasks, m0, s0)?;
    l.set_fresh_policy(Box::new(move |tasks, seed| session_policy(exp, tasks, &layout, parametrization, Some(seed))));
    let done = match checkpoint {
        Some(c) => l.restore(c)?,
        None => 0,
    };
    Ok((l, done))
}

/// The policy learning starts from, once the initial trials exist: the problem's, or the
/// `[policy]` table's built on the inputs the trials visited. With `fresh`, one drawn afresh
/// for a restart (`[session] fresh_restarts`) with that seed. Refuses a problem's policy
/// whose inputs are not what the parametrization hands it (built for another
/// parametrization than the `[parametrization]` chosen).
fn session_policy(
    exp: &Experiment,
    tasks: &[LearningTask],
    layout: &StateLayout,
    parametrization: &dyn TaskParametrization,
    fresh: Option<u64>,
) -> Result<Box<dyn LearnablePolicy>> {
    let seed = fresh.unwrap_or(exp.session.seed);
    let own = match fresh {
        Some(seed) => exp.problem.fresh_policy(tasks, seed)?,
        None => exp.problem.initial_policy(tasks, seed)?,
    };
    for t in tasks {
        let want = parametrization.base_input_dim(layout.policy_inputs.len(), t.eta.len())?;
        if want != own.input_dim() {
            return Err(field(
                "parametrization",
                format!(
                    "hands the policy {want} inputs for task {}, the problem's policy takes {}",
                    t.name,
                    own.input_dim()
                ),
            ));
        }
    }
    let Some(config) = &exp.policy else { return Ok(own) };
    let visited: Vec<DVector<f64>> = tasks
        .iter()
        .flat_map(|t| {
            t.trials.iter().flat_map(|tr| tr.states.iter()).map(|x| {
                let x = crate::model::data::policy_input(layout, &DVector::from_column_slice(x));
                parametrization.base_input(&t.eta, &x)
            })
        })
        .collect();
    config.build(own.as_ref(), &visited, seed)
}

/// Writes `<dir>/experiment.toml`, refusing a folder that holds another experiment.
pub fn claim_folder(exp: &Experiment, dir: &Path) -> Result<()> {
    let text = exp.to_toml()?;
    let path = dir.join(CONFIG_FILE);
    let io = |e: std::io::Error| field(&path.display().to_string(), e.to_string());
    if let Ok(old) = std::fs::read_to_string(&path)
        && old != text
    {
        return Err(field(
            &format!("session folder {}", dir.display()),
            "holds another experiment (its experiment.toml differs); choose another folder".into(),
        ));
    }
    std::fs::create_dir_all(dir).map_err(io)?;
    crate::output::persist::write_durably(&path, text.as_bytes())
}

/// Runs an experiment in `dir`, durably; returns the final policy and the iteration reports of
/// this run (iterations done before a resume are in the log file).
pub fn run_durable(
    exp: &Experiment,
    dir: &Path,
    observer: &mut dyn Observer,
) -> Result<(Box<dyn LearnablePolicy>, Vec<IterationReport>)> {
    claim_folder(exp, dir)?;
    let cost = exp.cost()?;
    let parametrization = exp.parametrization()?;
    let mut writer = TrialWriter { dir: dir.join("trials"), export: true };
    let mut both = Tee { first: observer, second: &mut writer };
    let saved = Checkpoint::load(dir)?;
    let (mut l, done) = learner(exp, cost.as_ref(), parametrization.as_ref(), saved.as_ref(), &mut both)?;
    if saved.is_none() {
        l.checkpoint(0).save(dir)?;
    }
    let mut reports = vec![];
    for it in done..exp.session.iterations {
        let r = l.iterate(it, &mut both)?;
        let line = IterationLog {
            iteration: it,
            predicted_cost: r.predicted_cost,
            trial_costs: r.trial_costs.clone(),
            evaluations: r.evaluations,
            health: r.health.clone(),
        };
        append_line(&dir.join(LOG_FILE), &line)?;
        l.checkpoint(it + 1).save(dir)?;
        reports.push(r);
    }
    let text = serde_json::to_string(l.policy()).map_err(|e| field(POLICY_FILE, e.to_string()))?;
    crate::output::persist::write_durably(&dir.join(POLICY_FILE), text.as_bytes())?;
    Ok((l.into_policy(), reports))
}

fn append_line<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    use std::io::Write;
    let err = |e: String| field(&path.display().to_string(), e);
    let line = serde_json::to_string(value).map_err(|e| err(e.to_string()))?;
    let mut f = std::fs::OpenOptions::new().create(true).append(true).open(path).map_err(|e| err(e.to_string()))?;
    writeln!(f, "{line}").and_then(|_| f.sync_data()).map_err(|e| err(e.to_string()))
}

/// The iteration log of a session folder, the last line of each iteration winning (a resumed
/// iteration is logged again).
pub fn read_log(dir: &Path) -> Result<Vec<IterationLog>> {
    let path = dir.join(LOG_FILE);
    let text = match std::fs::read_to_string(&path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(e) => return Err(field(&path.display().to_string(), e.to_string())),
    };
    let mut by_iteration = std::collections::BTreeMap::new();
    for (n, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let entry: IterationLog = serde_json::from_str(line)
            .map_err(|e| field(&format!("{} line {}", path.display(), n + 1), e.to_string()))?;
        by_iteration.insert(entry.iteration, entry);
    }
    Ok(by_iteration.into_values().collect())
}

/// Reads the experiment of a session folder.
pub fn read_experiment(dir: &Path) -> Result<Experiment> {
    let path = dir.join(CONFIG_FILE);
    let text = std::fs::read_to_string(&path)
        .map_err(|e| field(&path.display().to_string(), format!("not a session folder: {e}")))?;
    Experiment::from_toml(&text, &path.display().to_string())
}

/// What [`evaluate`] ran: the task's name and task parameter, and each trial with its real cost.
#[derive(Debug)]
pub struct Evaluation {
    pub task: String,
    pub eta: DVector<f64>,
    pub runs: Vec<(crate::system::Trajectory, f64)>,
}

/// Runs `repetitions` real trials of the learned policy on task `k` of the experiment with
/// task parameter `eta` (the task's own when `None`); returns the trials and their real costs.
/// `observer` hears of each trial the moment it ends (a writer keeps it on disk).
pub fn evaluate(
    exp: &Experiment,
    policy: &dyn Policy,
    k: usize,
    eta: Option<&DVector<f64>>,
    repetitions: usize,
    seed: u64,
    observer: &mut dyn Observer,
) -> Result<Evaluation> {
    use rand::SeedableRng;
    let shared = exp.cost()?;
    let par = exp.parametrization()?;
    let layout = exp.problem.layout();
    let tasks = exp.problem.tasks()?;
    let own = tasks.get(k).ok_or_else(|| field("--task", task_out_of_range(k, tasks.len())))?;
    if let Some(e) = eta {
        check_dim(&format!("--eta (task parameters of task {})", own.name), own.eta.len(), e.len())?;
        if let Some(v) = e.iter().find(|v| !v.is_finite()) {
            return Err(field("--eta", format!("{v} is not a number")));
        }
    }
    let mut task = exp.problem.task_with(k, eta.unwrap_or(&own.eta))?;
    let eta = task.eta.clone();
    let cost = task.cost.take().unwrap_or(shared);
    let mut rng = StdRng::seed_from_u64(seed);
    let runs = (0..repetitions)
        .map(|i| {
            let mut ctrl =
                |_: usize, x: &DVector<f64>| par.act(policy, &eta, &crate::model::data::policy_input(&layout, x));
            let tr = task.system.run_trial(&mut ctrl, exp.session.trial_steps, &mut rng)?;
            observer.trial_done(&task.name, i, &tr)?;
            let c = tr.states[1..].iter().map(|x| cost.instant(&DVector::from_column_slice(x))).sum();
            Ok((tr, c))
        })
        .collect::<Result<_>>()?;
    Ok(Evaluation { task: task.name, eta, runs })
}
