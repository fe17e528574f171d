//! What a person meets in the experiment, put to a simulated subject before any learning: a
//! consistent over-assisting schedule (adapted, and met for the first time), the paper's
//! exploratory pressures, and a torque step that measures the arm's undelayed stiffness.
//! Each probe returns its figures; the validation tests hold them to their targets and
//! `mtpilco exo validate` prints them over the drawn subjects.

use crate::emg::EMG_RATE_HZ;
use crate::scenarios::experiment::InitialPressures;
use crate::scenarios::scenario::{ScenarioConfig, TaskSpec};
use crate::trial::reference::reference;
use crate::trial::task::ExoTask;
use crate::trial::{CONTROL_PERIOD, STEPS};
use crate::user::pam::{self, PamState};
use crate::user::params::ExoParams;
use crate::user::physiology::{capacities, passive_torque};
use crate::user::plant::{TorquePulse, TrialLog, ValveStage};
use crate::user::sim::ExoSim;
use mtpilco_core::Result;
use mtpilco_core::error::{Checked, Validate};
use mtpilco_core::system::{Controller, System};
use nalgebra::DVector;
use rand::SeedableRng;
use rand::rngs::StdRng;
use serde::Serialize;

/// Triceps excitation a schedule may need on the reference before a probe uses it: a person
/// can hold 0.6 of maximal excitation through a 2 s motion; more is a strength test.
pub const FEASIBLE_EXCITATION: f64 = 0.6;

/// The over-assisting probe's share of the task's own demand.
pub const OVER_ASSISTANCE: f64 = 1.5;

/// A pressure schedule (MPa, one per control period), the same every trial.
#[derive(Clone, Debug, Serialize)]
pub struct Schedule {
    pub name: String,
    pub pressures: Vec<f64>,
}

impl Schedule {
    /// The schedule as a controller.
    pub fn controller(&self) -> impl Controller + use<> {
        let p = self.pressures.clone();
        move |k: usize, _: &DVector<f64>| DVector::from_element(1, p[k.min(p.len() - 1)])
    }
}

/// Torque the motion of `task` needs from user and muscle together at time t (gravity,
/// inertia, damping, less the passive tissues), on the reference.
pub fn demand(params: &ExoParams, task: ExoTask, t: f64) -> f64 {
    let (q, qd, qdd) = reference(&params.reference, task.amplitude_rad, t);
    task.inertia(params) * qdd + params.body.damping * qd + task.gravity(params, q) - passive_torque(&params.body, q)
}

/// In each control period the pressure that carries `fraction` of the torque `task` needs
/// where that pressure arrives: the middle of the period plus the valve's delay and filling
/// time constant (a period-constant pressure set for the middle of the period itself still
/// pushes, late, while the demand falls: in the descent that took triceps excitation 0.7–0.9
/// at 1.5× the demand), within [0, `cap`] MPa.
pub fn demand_schedule(params: &ExoParams, task: ExoTask, fraction: f64, cap: f64) -> Vec<f64> {
    let lag = params.pam.valve_delay + params.pam.tau_fill;
    (0..STEPS)
        .map(|k| {
            let t = ((k as f64 + 0.5) * CONTROL_PERIOD + lag).min(STEPS as f64 * CONTROL_PERIOD);
            let q = reference(&params.reference, task.amplitude_rad, t).0;
            // The torque per MPa above the dead pressure (the force is linear in pressure).
            let per_mpa = pam::torque(&params.pam, &params.body, 1.0 + params.pam.dead_pressure, q, 0.0);
            let u = if per_mpa > 1e-9 {
                params.pam.dead_pressure + fraction * demand(params, task, t).max(0.0) / per_mpa
            } else {
                0.0
            };
            u.clamp(0.0, cap)
        })
        .collect()
}

/// The probes of a scenario: `OVER_ASSISTANCE` × the demand on each training task, and the
/// heaviest training task's schedule (its whole demand under its cap η·u_max) on the
/// lightest task (the paper's single-task failure). Each with the task it is met on, brought
/// [`within_reach`] of the subject `params`.
pub fn over_assisting_probes(config: &ScenarioConfig, params: &ExoParams) -> Vec<(TaskSpec, Schedule)> {
    let cap = params.safety.pressure_limit;
    let mut probes: Vec<(TaskSpec, Schedule)> = config
        .train
        .iter()
        .map(|t| {
            let pressures = demand_schedule(params, t.exo_task(), OVER_ASSISTANCE, cap);
            (t.clone(), Schedule { name: format!("{OVER_ASSISTANCE}× the demand of {}", t.name), pressures })
        })
        .collect();
    let by_eta = |a: &&TaskSpec, b: &&TaskSpec| a.eta.total_cmp(&b.eta);
    let heavy = config.train.iter().max_by(by_eta);
    let light = config.train.iter().chain(&config.test).min_by(by_eta);
    if let (Some(heavy), Some(light)) = (heavy, light)
        && heavy.eta > light.eta
    {
        let pressures = demand_schedule(params, heavy.exo_task(), 1.0, heavy.eta * config.u_max);
        probes.push((
            light.clone(),
            Schedule { name: format!("the schedule of {} on {}", heavy.name, light.name), pressures },
        ));
    }
    probes
        .into_iter()
        .map(|(task, s)| {
            let s = within_reach(params, task.exo_task(), s);
            (task, s)
        })
        .collect()
}

/// The largest triceps excitation the user needs at any instant of `task` to follow the
/// reference exactly under `schedule`, and that instant (s): the pressure through the
/// supervisor's slew, the valve and the muscle's filling, its torque on the reference, the
/// excess over the demand carried by the triceps above the baseline co-contraction, as the
/// user's allocation does.
pub fn needed_triceps_excitation(params: &ExoParams, task: ExoTask, schedule: &Schedule) -> (f64, f64) {
    let dt = params.dt_sim;
    let per_period = (CONTROL_PERIOD / dt).round() as usize;
    let mut valve = ValveStage::new(params.safety.pressure_limit, params.safety.slew_limit, dt);
    let mut muscle = PamState::vented((params.pam.valve_delay / dt).round() as usize);
    let mut worst = (0.0f64, 0.0);
    for i in 0..STEPS * per_period {
        let t = i as f64 * dt;
        muscle.step(&params.pam, valve.step(schedule.pressures[i / per_period]), dt);
        let (q, qd, _) = reference(&params.reference, task.amplitude_rad, t);
        let excess = pam::torque(&params.pam, &params.body, muscle.pressure, q, qd) - demand(params, task, t);
        let (cap_b, cap_t) = capacities(&params.muscles, q, qd);
        // The baseline co-contraction's own net torque, c·(cap_b − cap_t), is the triceps' to
        // balance too (in the descent the eccentric biceps is the stronger).
        let c = params.controller.cocontraction;
        let need = c + (excess + c * (cap_b - cap_t)).max(0.0) / cap_t.max(1e-6);
        if need > worst.0 {
            worst = (need, t);
        }
    }
    worst
}

/// `schedule` lowered where no person could follow it: while the triceps excitation needed
/// on `task` exceeds [`FEASIBLE_EXCITATION`], the pressures of the period at the worst instant
/// and of the one before (whose pressure is still arriving) drop by 3 %.
pub fn within_reach(params: &ExoParams, task: ExoTask, mut schedule: Schedule) -> Schedule {
    for _ in 0..500 {
        let (need, t) = needed_triceps_excitation(params, task, &schedule);
        if need <= FEASIBLE_EXCITATION {
            break;
        }
        let k = ((t / CONTROL_PERIOD) as usize).min(STEPS - 1);
        for j in k.saturating_sub(1)..=k {
            schedule.pressures[j] *= 0.97;
        }
    }
    schedule
}

/// Mean biceps and triceps %MVC of a trial (states x_1 … x_T).
fn mean_emg_pct(states: &[Vec<f64>]) -> (f64, f64) {
    let n = (states.len() - 1).max(1) as f64;
    let b = states[1..].iter().map(|x| x[2]).sum::<f64>() * 100.0 / n;
    let t = states[1..].iter().map(|x| x[3]).sum::<f64>() * 100.0 / n;
    (b, t)
}

/// Co-contraction of a trial: the mean over its EMG samples of the smaller envelope (%MVC).
fn cocontraction_pct(log: &TrialLog) -> f64 {
    let n = log.biceps.len().max(1) as f64;
    100.0 * log.biceps.iter().zip(&log.triceps).map(|(b, t)| b.min(*t)).sum::<f64>() / n
}

/// A subject adapted to an over-assisting schedule: its test repetitions after the scenario's
/// familiarization trials, against the same subject without assistance (same noise).
#[derive(Clone, Debug, Serialize)]
pub struct Adapted {
    /// Largest tracking error over the repetitions (% of the shown excursion).
    pub max_error_pct: f64,
    /// Mean %MVC over the repetitions, assisted and unassisted.
    pub biceps_pct: f64,
    pub triceps_pct: f64,
    pub unassisted_biceps_pct: f64,
    pub unassisted_triceps_pct: f64,
    /// Largest triceps activation in any repetition.
    pub max_triceps_activation: f64,
}

/// [`Adapted`] for one subject meeting `schedule` on `task`.
pub fn adapted(
    config: &ScenarioConfig,
    params: &Checked<ExoParams>,
    task: &TaskSpec,
    schedule: &Schedule,
    seed: u64,
) -> Result<Adapted> {
    let mut with = ExoSim::new(params.clone(), task.exo_task(), seed)?;
    let mut alone = with.clone();
    let mut strategy = schedule.controller();
    let mut none = |_: usize, _: &DVector<f64>| DVector::from_element(1, 0.0);
    let mut out = Adapted {
        max_error_pct: 0.0,
        biceps_pct: 0.0,
        triceps_pct: 0.0,
        unassisted_biceps_pct: 0.0,
        unassisted_triceps_pct: 0.0,
        max_triceps_activation: 0.0,
    };
    let reps = config.test_repetitions as f64;
    for trial in 0..config.familiarization_trials + config.test_repetitions {
        let noise = seed.wrapping_mul(1000).wrapping_add(trial as u64);
        let a = with.run_trial(&mut strategy, STEPS, &mut StdRng::seed_from_u64(noise))?;
        let b = alone.run_trial(&mut none, STEPS, &mut StdRng::seed_from_u64(noise))?;
        if trial < config.familiarization_trials {
            continue;
        }
        let log = with.last_log.as_ref().expect("a trial leaves its log");
        out.max_error_pct = out.max_error_pct.max(log.max_tracking_error_pct(with.excursion()));
        out.max_triceps_activation = log.activation.iter().map(|a| a[1]).fold(out.max_triceps_activation, f64::max);
        let ((bb, tt), (b0, t0)) = (mean_emg_pct(&a.states), mean_emg_pct(&b.states));
        out.biceps_pct += bb / reps;
        out.triceps_pct += tt / reps;
        out.unassisted_biceps_pct += b0 / reps;
        out.unassisted_triceps_pct += t0 / reps;
    }
    Ok(out)
}

/// A naive subject meeting `schedule` on `task` trial after trial: each trial's largest
/// tracking error (% of the shown excursion) and co-contraction (%MVC).
#[derive(Clone, Debug, Serialize)]
pub struct FirstMeetings {
    pub max_error_pct: Vec<f64>,
    pub cocontraction_pct: Vec<f64>,
}

impl FirstMeetings {
    /// The adapted co-contraction: the mean of the last three trials.
    pub fn adapted_cocontraction(&self) -> f64 {
        let c = &self.cocontraction_pct;
        let n = c.len().clamp(1, 3);
        c[c.len() - n..].iter().sum::<f64>() / n as f64
    }
}

/// [`FirstMeetings`] over `trials` trials of one fresh subject.
pub fn first_meetings(
    params: &Checked<ExoParams>,
    task: &TaskSpec,
    schedule: &Schedule,
    trials: usize,
    seed: u64,
) -> Result<FirstMeetings> {
    let mut sim = ExoSim::new(params.clone(), task.exo_task(), seed)?;
    let mut strategy = schedule.controller();
    let mut out = FirstMeetings { max_error_pct: vec![], cocontraction_pct: vec![] };
    for trial in 0..trials {
        let noise = seed.wrapping_mul(1000).wrapping_add(trial as u64);
        sim.run_trial(&mut strategy, STEPS, &mut StdRng::seed_from_u64(noise))?;
        let log = sim.last_log.as_ref().expect("a trial leaves its log");
        out.max_error_pct.push(log.max_tracking_error_pct(sim.excursion()));
        out.cocontraction_pct.push(cocontraction_pct(log));
    }
    Ok(out)
}

/// The largest tracking error (% of the shown excursion) of each of a fresh subject's initial
/// trials on `task` under the scenario's exploration (the paper's: u ~ N(η·A·sin(0.5πt), sd²)).
pub fn exploration_errors(
    config: &ScenarioConfig,
    params: &Checked<ExoParams>,
    task: &TaskSpec,
    seed: u64,
) -> Result<Vec<f64>> {
    let mut sim = ExoSim::new(params.clone(), task.exo_task(), seed)?;
    let mut rng = StdRng::seed_from_u64(seed ^ 0xe8b1);
    let e = &config.exploration;
    (0..config.initial_trials)
        .map(|trial| {
            let mut explore = InitialPressures {
                amplitude: task.eta * e.amplitude,
                sd: e.sd,
                correlation: e.correlation,
                rng: StdRng::seed_from_u64(seed.wrapping_mul(64).wrapping_add(trial as u64)),
                noise: 0.0,
            };
            sim.run_trial(&mut explore, STEPS, &mut rng)?;
            Ok(sim.last_log.as_ref().expect("a trial leaves its log").max_tracking_error_pct(sim.excursion()))
        })
        .collect()
}

/// The arm's stiffness measured by a torque step, against the model's.
#[derive(Clone, Debug, Serialize)]
pub struct Stiffness {
    /// Fitted from the displacement over the first `STIFFNESS_WINDOW` s (N·m/rad).
    pub measured: f64,
    /// κ(τ_b + τ_t) at the step's onset (N·m/rad).
    pub predicted: f64,
    /// Displacement after the window (rad).
    pub displacement: f64,
}

/// How long after a step the displacement is read: within it no feedback has reached the
/// muscles' force (reflex 30–50 ms plus the electromechanical delay).
pub const STIFFNESS_WINDOW: f64 = 0.06;

/// A `torque` N·m flexing step of 0.2 s at the top of the motion of `task` (unassisted, the
/// subject's baseline co-contraction set to `cocontraction`): the stiffness that explains the
/// first 60 ms of the displacement against the same trial without the step, by least squares
/// on J·ẍ + B·ẋ + K·x = τ (J the arm's inertia; K and B fitted), and κ(τ_b + τ_t) then.
pub fn torque_step(params: &ExoParams, task: ExoTask, cocontraction: f64, torque: f64) -> Result<Stiffness> {
    let mut p = params.clone();
    p.controller.cocontraction = cocontraction;
    let p = p.checked()?;
    let start = p.reference.rise_s;
    let log = |pulse: Option<TorquePulse>| -> Result<TrialLog> {
        let mut sim = ExoSim::new(p.clone(), task, 1)?;
        let mut none = |_: usize, _: &DVector<f64>| DVector::from_element(1, 0.0);
        sim.step_probe = pulse;
        sim.run_trial(&mut none, STEPS, &mut StdRng::seed_from_u64(7))?;
        Ok(sim.last_log.take().expect("a trial leaves its log"))
    };
    let base = log(None)?;
    let pushed = log(Some(TorquePulse { start, duration: 0.2, torque }))?;
    let dt = 1.0 / EMG_RATE_HZ;
    let i0 = base.t.iter().position(|t| *t >= start - 1e-9).expect("the step falls inside the trial");
    let n = (STIFFNESS_WINDOW / dt).round() as usize;
    let x: Vec<f64> = (0..=n + 1).map(|j| pushed.q[i0 + j] - base.q[i0 + j]).collect();
    let inertia = task.inertia(&p);
    // Rows j = 1 … n: central differences for ẋ and ẍ.
    let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for j in 1..=n {
        let v = (x[j + 1] - x[j - 1]) / (2.0 * dt);
        let acc = (x[j + 1] - 2.0 * x[j] + x[j - 1]) / (dt * dt);
        let rhs = torque - inertia * acc;
        a11 += x[j] * x[j];
        a12 += x[j] * v;
        a22 += v * v;
        b1 += x[j] * rhs;
        b2 += v * rhs;
    }
    let det = a11 * a22 - a12 * a12;
    let measured = (b1 * a22 - b2 * a12) / det;
    let [tau_b, tau_t] = base.muscle_torque[i0];
    let predicted = p.muscles.short_range_stiffness * (tau_b + tau_t);
    Ok(Stiffness { measured, predicted, displacement: x[n] })
}
