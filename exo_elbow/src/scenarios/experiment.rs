//! Running a scenario: learning sessions of each method on the simulated user (every trial
//! written to disk as it ends), the choice of the best session, and the test repetitions of
//! every strategy on every task.
//!
//! Over 600 lines: the exoskeleton's learning problem (layout, cost, policy, exploration) and
//! the learning and testing of a strategy on it share one task and simulator set-up.

use crate::scenarios::scenario::{Method, ScenarioConfig, TaskSpec};
use crate::trial::CONTROL_PERIOD;
use crate::user::sim::ExoSim;
use mtpilco_core::cost::SaturatingCost;
use mtpilco_core::error::{Checked, Validate};
use mtpilco_core::learn::checkpoint::Checkpoint;
use mtpilco_core::learn::experiment::{Experiment, Problem, checked_problem, run_durable, start_distribution};
use mtpilco_core::learn::observer::{Observer, Silent};
use mtpilco_core::learn::settings::SessionConfig;
use mtpilco_core::learn::task::{LearningTask, file_safe};
use mtpilco_core::policy::{
    EtaScaling, LearnablePolicy, Policy, RbfPolicy, RbfPolicyData, ScaledTaskInput, TaskParametrization,
};
use mtpilco_core::rollout::propagate::StateLayout;
use mtpilco_core::system::{Controller, System, Trajectory, standard_normal};
use mtpilco_core::{Error, Result};
use nalgebra::{DMatrix, DVector};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The paper's EMG cost: c = 1 − exp(−(2E_b² + 4E_t²)/(2·0.5²)) on x = [q, q̇, E_b, E_t].
pub fn emg_cost() -> SaturatingCost {
    emg_cost_on(4)
}

/// The EMG cost on a state of `dim` ≥ 4 entries (the extra entries carry no weight).
pub fn emg_cost_on(dim: usize) -> SaturatingCost {
    let mut w = DVector::zeros(dim);
    w[2] = 2.0;
    w[3] = 4.0;
    SaturatingCost::new(DMatrix::from_diagonal(&w), 0.5, DVector::zeros(dim)).expect("a valid constant cost")
}

/// Every state dimension is a policy and dynamics input and is predicted as a difference.
pub fn exo_layout() -> StateLayout {
    StateLayout {
        angles: vec![],
        policy_inputs: vec![0, 1, 2, 3],
        dynamics_inputs: vec![0, 1, 2, 3],
        differences: vec![0, 1, 2, 3],
        control_copies: vec![],
        context: vec![],
    }
}

/// The paper's exploratory pressures: u_t ~ N(η·A·sin(0.5π t), sd²) at t = step·dt.
/// With `correlation` ρ > 0 the noise is AR(1) from step to step (same marginal sd): the
/// paper's exploration is white (ρ = 0).
pub struct InitialPressures {
    pub amplitude: f64,
    pub sd: f64,
    pub correlation: f64,
    pub rng: StdRng,
    pub noise: f64,
}

impl Controller for InitialPressures {
    fn control(&mut self, step: usize, _x: &DVector<f64>) -> DVector<f64> {
        let t = step as f64 * CONTROL_PERIOD;
        let mean = self.amplitude * (0.5 * std::f64::consts::PI * t).sin();
        let rho = if step == 0 { 0.0 } else { self.correlation };
        self.noise = rho * self.noise + (1.0 - rho * rho).sqrt() * standard_normal(&mut self.rng);
        DVector::from_element(1, mean + self.sd * self.noise)
    }
}

/// A learned strategy: the base policy (None for no assistance) and how it was learned.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Strategy {
    pub method: String,
    /// Strategy files written before policies were named by `type` hold an RBF policy.
    #[serde(deserialize_with = "mtpilco_core::policy::deserialize_optional_policy")]
    pub policy: Option<Box<dyn LearnablePolicy>>,
    /// Sum of the real costs of the learning trials of the chosen session.
    pub accumulated_cost: f64,
    /// Seconds of interaction the chosen session used.
    pub interaction_s: f64,
    /// Accumulated cost of every session, in order.
    pub session_costs: Vec<f64>,
    pub chosen_session: usize,
    /// The base policy also takes η as its last input (u = η·π̄([x; η])).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub eta_input: bool,
    /// Per session, per training task: the final model's answer to pressure against the
    /// simulator's.
    #[serde(default)]
    pub sensitivity: Vec<Vec<TaskSensitivity>>,
}

impl Strategy {
    /// A strategy named `method` that gives `policy` (none: no assistance), learned in no
    /// session (for tests, tools and the no-assistance row).
    pub fn fixed(method: &str, policy: Option<Box<dyn LearnablePolicy>>) -> Self {
        Self {
            method: method.to_string(),
            policy,
            accumulated_cost: 0.0,
            interaction_s: 0.0,
            session_costs: vec![],
            chosen_session: 0,
            eta_input: false,
            sensitivity: vec![],
        }
    }

    /// How η enters the policy.
    fn parametrization(&self) -> &'static dyn TaskParametrization {
        if self.eta_input { &ScaledTaskInput } else { &EtaScaling }
    }

    /// The pressure command for task parameter `eta` at state `x` ([q, q̇, E_b, E_t, …]).
    pub fn act(&self, eta: f64, x: &DVector<f64>) -> f64 {
        match &self.policy {
            Some(p) => self.parametrization().act(p, &DVector::from_element(1, eta), &x.rows(0, 4).into_owned())[0],
            None => 0.0,
        }
    }

    /// The strategy as a pressure controller with task parameter `eta`.
    pub fn controller(&self, eta: f64) -> impl Controller + '_ {
        move |_: usize, x: &DVector<f64>| DVector::from_element(1, self.act(eta, x))
    }
}

/// Centers at states seen in the initial trials, length scales from their spread, small
/// random targets: a strategy that starts near zero assistance where the data are.
fn initial_policy(
    tasks: &[LearningTask],
    n: usize,
    u_max: f64,
    eta_input: bool,
    rng: &mut StdRng,
) -> Result<RbfPolicy> {
    // Each state seen, with the task's η appended when the policy takes it.
    let states: Vec<Vec<f64>> = tasks
        .iter()
        .flat_map(|t| {
            t.trials.iter().flat_map(|tr| tr.states.iter()).map(move |x| {
                let mut v = x[..4].to_vec();
                if eta_input {
                    v.push(t.eta[0]);
                }
                v
            })
        })
        .collect();
    let d = if eta_input { 5 } else { 4 };
    let mean: Vec<f64> = (0..d).map(|k| states.iter().map(|x| x[k]).sum::<f64>() / states.len() as f64).collect();
    let sd: Vec<f64> = (0..d)
        .map(|k| (states.iter().map(|x| (x[k] - mean[k]).powi(2)).sum::<f64>() / states.len() as f64).sqrt().max(1e-3))
        .collect();
    let mut centers = DMatrix::zeros(n, d);
    for i in 0..n {
        let x = &states[rng.random_range(0..states.len())];
        for k in 0..d {
            centers[(i, k)] = x[k] + 0.05 * sd[k] * standard_normal(rng);
        }
    }
    let targets = DMatrix::from_fn(n, 1, |_, _| 0.1 * standard_normal(rng));
    let log_ell = DMatrix::from_fn(d, 1, |k, _| sd[k].ln());
    RbfPolicy::new(RbfPolicyData {
        log_ell,
        centers,
        targets,
        u_max: DVector::from_element(1, u_max),
        squash: Default::default(),
    })
}

/// A seed for (method, session) derived from the scenario's seed.
fn derived_seed(seed: u64, tag: u64, index: u64) -> u64 {
    let mut z = seed ^ tag.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ index.wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z ^ (z >> 31)
}

fn method_tag(method: &Method) -> u64 {
    match method {
        Method::MultiTask => 1,
        Method::SingleTask(k) => 2 + *k as u64,
        Method::NoAssistance => 1000,
        Method::MultiTaskEtaInformed => 1001,
        Method::MultiTaskSharedEtaModel => 1002,
        Method::MultiTaskPhaseInput => 1003,
    }
}

/// The simulator of a task for the scenario's user (the same MVC calibration everywhere).
pub fn task_sim(config: &ScenarioConfig, task: &TaskSpec) -> Result<ExoSim> {
    ExoSim::new(config.user_params()?, task.exo_task(), config.seed)
}

/// A device to learn on instead of the simulator: its driver (shared by the tasks: one wearer,
/// one exoskeleton) and the MVC values recorded on it.
#[derive(Clone)]
pub struct DeviceBinding {
    pub driver: crate::host::system::SharedDriver,
    pub mvc: [f64; 2],
    /// Where trials the supervisor interrupts are kept.
    pub trial_dir: Option<PathBuf>,
    /// Faults and lost links: learn from incomplete trials, reconnect, who clears.
    pub recovery: crate::host::system::Recovery,
    /// Seconds of "get ready" the subject is shown before each trial arms (0: none).
    pub countdown: f64,
}

impl std::fmt::Debug for DeviceBinding {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DeviceBinding").field("mvc", &self.mvc).finish_non_exhaustive()
    }
}

/// One method's learning problem in a scenario: its training tasks, each with the task
/// parameter the strategy is given (the task's η for multi-task, 1 for single-task).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ExoProblem {
    /// Checked when read (and when made from a checked scenario).
    pub scenario: Checked<ScenarioConfig>,
    /// Indices into `scenario.train`.
    pub training: Vec<usize>,
    /// Task parameter given to the strategy on each training task.
    pub etas: Vec<f64>,
    /// The base policy also takes η as an input (u = η·π̄([x; η])).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub eta_input: bool,
    /// Learn on this device rather than the simulator (bound at run time, never written).
    #[serde(skip)]
    pub device: Option<DeviceBinding>,
}

impl ExoProblem {
    /// The problem of `method` in `config` (no assistance has none).
    pub fn of(config: &Checked<ScenarioConfig>, method: &Method) -> Self {
        let training = method.training_tasks(config);
        let etas = training.iter().map(|&k| method.eta(&config.train[k])).collect();
        Self { scenario: config.clone(), training, etas, eta_input: method.eta_input(), device: None }
    }
}

#[typetag::serde(name = "exo-elbow")]
impl Problem for ExoProblem {
    fn validate(&self) -> Result<()> {
        if self.training.is_empty() || self.training.len() != self.etas.len() {
            return Err(Error::Invalid {
                what: "problem.training".into(),
                reason: "needs at least one training task and one η per task".into(),
            });
        }
        if let Some(k) = self.training.iter().find(|&&k| k >= self.scenario.train.len()) {
            return Err(Error::Invalid {
                what: "problem.training".into(),
                reason: format!("task {k} does not exist ({} training tasks)", self.scenario.train.len()),
            });
        }
        Ok(())
    }
    fn layout(&self) -> StateLayout {
        let mut layout = exo_layout();
        if self.scenario.model_previous_pressure {
            // x = [q, q̇, E_b, E_t, u_{t−1}]: the last command is part of the state, copied
            // from the control by the propagation (the EMG answers a pressure a period late).
            layout.dynamics_inputs.push(4);
            layout.control_copies.push(4);
        }
        if self.scenario.model_emg_levels {
            layout.differences.retain(|&d| d < 2);
        }
        layout
    }
    fn cost(&self) -> Result<Box<dyn mtpilco_core::cost::Cost>> {
        Ok(Box::new(emg_cost_on(if self.scenario.model_previous_pressure { 5 } else { 4 })))
    }
    fn parametrization(&self) -> Box<dyn TaskParametrization> {
        if self.eta_input { Box::new(ScaledTaskInput) } else { Box::new(EtaScaling) }
    }
    fn tasks(&self) -> Result<Vec<LearningTask>> {
        self.training
            .iter()
            .zip(&self.etas)
            .map(|(&k, &eta)| {
                let spec = &self.scenario.train[k];
                let eta = DVector::from_element(1, eta);
                let previous = self.scenario.model_previous_pressure;
                if let Some(d) = &self.device {
                    let mut system = crate::host::system::DeviceSystem::new(
                        d.driver.clone(),
                        &spec.name,
                        spec.exo_task(),
                        d.mvc,
                        previous,
                    );
                    system.trial_dir = d.trial_dir.clone();
                    system.reference = self.scenario.user_params()?.reference.clone();
                    system.start_angle = Some(system.reference.start_rad);
                    system.countdown = d.countdown;
                    system.recovery = d.recovery.clone();
                    return Ok(LearningTask::new(spec.name.clone(), eta, Box::new(system)));
                }
                let mut sim = task_sim(&self.scenario, spec)?;
                sim.previous_control_in_state = previous;
                Ok(LearningTask::new(spec.name.clone(), eta, Box::new(sim)))
            })
            .collect()
    }
    fn explore(&self, k: usize, rng: StdRng) -> Result<Box<dyn Controller>> {
        let e = &self.scenario.exploration;
        // The exploratory pressures use the task's own η, whatever the strategy is given.
        let amplitude = self.scenario.train[self.training[k]].eta * e.amplitude;
        Ok(Box::new(InitialPressures { amplitude, sd: e.sd, correlation: e.correlation, rng, noise: 0.0 }))
    }
    fn initial_policy(&self, tasks: &[LearningTask], seed: u64) -> Result<Box<dyn LearnablePolicy>> {
        let mut rng = StdRng::seed_from_u64(seed ^ 0x706f_6c69_6379);
        Ok(Box::new(initial_policy(
            tasks,
            self.scenario.basis_functions,
            self.scenario.u_max,
            self.eta_input,
            &mut rng,
        )?))
    }
    fn start(&self, tasks: &[LearningTask]) -> (DVector<f64>, DMatrix<f64>) {
        start_distribution(tasks)
    }
}

/// Session `session` of `method` as an experiment (its own seed, the scenario's budgets).
pub fn session_experiment(config: &Checked<ScenarioConfig>, method: &Method, session: usize) -> Result<Experiment> {
    session_experiment_on(config, method, session, None)
}

/// [`session_experiment`] on a device (`None`: the simulator).
pub fn session_experiment_on(
    config: &Checked<ScenarioConfig>,
    method: &Method,
    session: usize,
    device: Option<DeviceBinding>,
) -> Result<Experiment> {
    Ok(Experiment {
        problem: checked_problem(ExoProblem { device, ..ExoProblem::of(config, method) })?,
        session: SessionConfig {
            initial_trials: config.initial_trials,
            iterations: config.learning_trials,
            trial_steps: config.horizon_steps,
            horizon: config.horizon_steps,
            horizon_schedule: None,
            restarts: config.restarts,
            restart_noise: 0.1,
            fresh_restarts: config.fresh_restarts,
            seed: derived_seed(config.seed, method_tag(method), session as u64),
            shared_model: method.models().0,
            model_context: method.models().1,
        }
        .checked()?,
        optimizer: config.optimizer.clone(),
        model: mtpilco_core::model::default_model(),
        cost: None,
        policy: None,
        parametrization: None,
        exploration: None,
    })
}

/// What one learning session gives.
#[derive(Clone, Debug)]
pub struct SessionOutcome {
    pub policy: Box<dyn LearnablePolicy>,
    /// The real cost of the learning trials (those after the initial ones).
    pub accumulated_cost: f64,
    /// Seconds of interaction.
    pub interaction_s: f64,
    /// Per training task, the model fitted to all the session's trials against the simulator
    /// (does the model know what pressure does?).
    pub sensitivity: Vec<TaskSensitivity>,
}

/// A session's model of one task against the simulator's answer to pressure (+0.1 MPa).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TaskSensitivity {
    pub task: String,
    #[serde(flatten)]
    pub response: crate::scenarios::sensitivity::ControlSensitivity,
}

/// One learning session of a method. With `dir`, it is durable (the generic runner: the
/// experiment as run, every trial as it ends, a checkpoint after each iteration, the policy):
/// started again on the same folder it continues from its checkpoint and ends exactly as if it
/// had never stopped.
pub fn learn_session(
    config: &Checked<ScenarioConfig>,
    method: &Method,
    session: usize,
    dir: Option<&Path>,
    observer: &mut dyn Observer,
) -> Result<SessionOutcome> {
    learn_session_on(config, method, session, dir, observer, None)
}

/// [`learn_session`] on a device (`None`: the simulator): the same session code, trial by
/// trial. On a device the models are not compared with the simulator.
pub fn learn_session_on(
    config: &Checked<ScenarioConfig>,
    method: &Method,
    session: usize,
    dir: Option<&Path>,
    observer: &mut dyn Observer,
    device: Option<DeviceBinding>,
) -> Result<SessionOutcome> {
    let on_device = device.is_some();
    let exp = session_experiment_on(config, method, session, device)?;
    let cost = exp.cost()?;
    let par = exp.parametrization()?;
    let (policy, mut learner) = match dir {
        Some(d) => {
            let (policy, _) = run_durable(&exp, d, observer)?;
            let c = Checkpoint::load(d)?.ok_or_else(|| Error::Invalid {
                what: format!("session {}", d.display()),
                reason: "finished without a checkpoint".into(),
            })?;
            let (l, _) =
                mtpilco_core::learn::experiment::learner(&exp, cost.as_ref(), par.as_ref(), Some(&c), observer)?;
            (policy, l)
        }
        None => {
            let (mut l, _) =
                mtpilco_core::learn::experiment::learner(&exp, cost.as_ref(), par.as_ref(), None, observer)?;
            for it in 0..config.learning_trials {
                l.iterate(it, observer)?;
            }
            (l.policy().clone(), l)
        }
    };
    let interaction = learner.tasks().iter().flat_map(|t| &t.trials).map(|t| t.duration()).sum();
    let accumulated = learner
        .tasks()
        .iter()
        .flat_map(|t| t.trials.iter().skip(config.initial_trials))
        .flat_map(|tr| tr.states[1..].iter())
        .map(|x| cost.instant(&DVector::from_column_slice(x)))
        .sum();
    // The models fitted to every trial of the session, against the simulator.
    let mut sensitivity = vec![];
    if on_device {
        return Ok(SessionOutcome { policy, accumulated_cost: accumulated, interaction_s: interaction, sensitivity });
    }
    learner.fit_models(&mut Silent)?;
    for task in learner.tasks() {
        let spec = config.train.iter().find(|t| t.name == task.name).ok_or_else(|| Error::Invalid {
            what: format!("session of {}", method.name(config)),
            reason: format!("task {} is not a training task", task.name),
        })?;
        if let Some(gp) = task.model.as_ref().and_then(|m| m.as_gp()) {
            let response = crate::scenarios::sensitivity::control_sensitivity(
                config,
                spec,
                gp,
                learner.layout(),
                task.eta.as_slice(),
                0.1,
            )?;
            sensitivity.push(TaskSensitivity { task: task.name.clone(), response });
        }
    }
    Ok(SessionOutcome { policy, accumulated_cost: accumulated, interaction_s: interaction, sensitivity })
}

/// Learns a method's strategy: `config.sessions` sessions (in parallel), keeping the one with
/// the lowest accumulated cost. Trials are written under `out/<method>/session-<s>/`.
pub fn learn_strategy(config: &Checked<ScenarioConfig>, method: &Method, out: Option<&Path>) -> Result<Strategy> {
    use rayon::prelude::*;
    let name = method.name(config);
    if *method == Method::NoAssistance {
        return Ok(Strategy::fixed(&name, None));
    }
    let folder = |s: usize| -> Option<PathBuf> { out.map(|o| o.join(file_safe(&name)).join(format!("session-{s}"))) };
    let sessions: Vec<SessionOutcome> = (0..config.sessions)
        .into_par_iter()
        .map(|s| learn_session(config, method, s, folder(s).as_deref(), &mut Silent))
        .collect::<Result<_>>()?;
    let costs: Vec<f64> = sessions.iter().map(|s| s.accumulated_cost).collect();
    let chosen = (0..costs.len()).min_by(|&a, &b| costs[a].total_cmp(&costs[b])).expect("at least one session");
    let best = &sessions[chosen];
    Ok(Strategy {
        method: name,
        policy: Some(best.policy.clone()),
        accumulated_cost: best.accumulated_cost,
        interaction_s: best.interaction_s,
        session_costs: costs,
        chosen_session: chosen,
        eta_input: method.eta_input(),
        sensitivity: sessions.into_iter().map(|s| s.sensitivity).collect(),
    })
}

/// The test of one strategy on one task.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TaskTest {
    /// Mean %MVC of each repetition (over the states after each control).
    pub biceps_pct: Vec<f64>,
    pub triceps_pct: Vec<f64>,
    /// Largest tracking error over the repetitions (% of the shown excursion).
    pub max_tracking_error_pct: f64,
    /// Real cost of each repetition.
    pub costs: Vec<f64>,
    /// The repetitions' trajectories and fine logs (for plots).
    pub trials: Vec<Trajectory>,
    pub logs: Vec<crate::user::plant::TrialLog>,
}

/// Runs `familiarization` unrecorded trials and then `repetitions` test trials of a strategy
/// with task parameter `eta` on `sim` (the noise from `seed`).
pub fn test_strategy(
    strategy: &Strategy,
    eta: f64,
    sim: &mut ExoSim,
    steps: usize,
    familiarization: usize,
    repetitions: usize,
    seed: u64,
) -> Result<TaskTest> {
    test_controller(&mut strategy.controller(eta), sim, steps, familiarization, repetitions, seed)
}

/// Tests `ctrl` on task `index` of `config.all_tasks()` with the scenario's budgets and its
/// noise seed for that task: the measurement behind the %MVC table and `exo frontier`.
pub fn test_on_task(
    config: &ScenarioConfig,
    spec: &TaskSpec,
    index: usize,
    ctrl: &mut dyn Controller,
) -> Result<TaskTest> {
    test_on_sim(config, task_sim(config, spec)?, index, ctrl)
}

/// [`test_on_task`] on `sim`, a fresh simulator of that task (a clone of one built once saves
/// its MVC calibration when many controllers are measured).
pub fn test_on_sim(
    config: &ScenarioConfig,
    mut sim: ExoSim,
    index: usize,
    ctrl: &mut dyn Controller,
) -> Result<TaskTest> {
    let (steps, familiarization, repetitions) =
        (config.horizon_steps, config.familiarization_trials, config.test_repetitions);
    test_controller(ctrl, &mut sim, steps, familiarization, repetitions, test_seed(config, index))
}

/// [`test_strategy`] for any pressure controller: the one measurement behind every %MVC
/// figure, so that strategies and schedules meet the same user and the same noise.
pub fn test_controller(
    ctrl: &mut dyn Controller,
    sim: &mut ExoSim,
    steps: usize,
    familiarization: usize,
    repetitions: usize,
    seed: u64,
) -> Result<TaskTest> {
    let cost = emg_cost();
    let mut rng = StdRng::seed_from_u64(seed);
    for _ in 0..familiarization {
        sim.run_trial(ctrl, steps, &mut rng)?;
    }
    let mut t = TaskTest {
        biceps_pct: vec![],
        triceps_pct: vec![],
        max_tracking_error_pct: 0.0,
        costs: vec![],
        trials: vec![],
        logs: vec![],
    };
    for _ in 0..repetitions {
        let trial = sim.run_trial(ctrl, steps, &mut rng)?;
        let after = &trial.states[1..];
        let n = after.len().max(1) as f64;
        t.biceps_pct.push(100.0 * after.iter().map(|x| x[2]).sum::<f64>() / n);
        t.triceps_pct.push(100.0 * after.iter().map(|x| x[3]).sum::<f64>() / n);
        t.costs
            .push(after.iter().map(|x| mtpilco_core::cost::Cost::instant(&cost, &DVector::from_column_slice(x))).sum());
        let log = sim.last_log.clone().ok_or_else(|| Error::Invalid {
            what: "exo simulator".into(),
            reason: "ran a trial without a log".into(),
        })?;
        t.max_tracking_error_pct = t.max_tracking_error_pct.max(log.max_tracking_error_pct(sim.excursion()));
        t.trials.push(trial);
        t.logs.push(log);
    }
    Ok(t)
}

/// The seed of the test noise of task `index`: the same for every method, so that the
/// strategies meet the same noise (common random numbers).
pub fn test_seed(config: &ScenarioConfig, index: usize) -> u64 {
    derived_seed(config.seed, 7777, index as u64)
}

/// Checks that a learned strategy's policy expects the exoskeleton's state.
pub fn check_strategy(strategy: &Strategy) -> Result<()> {
    let inputs = if strategy.eta_input { 5 } else { 4 };
    if let Some(p) = &strategy.policy
        && (p.input_dim() != inputs || p.control_dim() != 1)
    {
        return Err(Error::Invalid {
            what: format!("strategy {}", strategy.method),
            reason: format!(
                "its policy takes {} inputs and gives {} controls; the exoskeleton needs {inputs} and 1",
                p.input_dim(),
                p.control_dim()
            ),
        });
    }
    Ok(())
}
