//! The simulated user measured against targets fixed before any learning ran on it (issue
//! "a simulated user whose muscles answer the assistance"; model notes §9): how the EMG
//! depends on the applied pressures and on the user's expectation during exploration, how
//! fast a consistent strategy is adopted, tracking accuracy, EMG noise and lag, the answer to
//! an unexpected push, and over-assistance. Each function returns the figure; the tests hold
//! it to its target and `mtpilco exo validate` prints them all.
//!
//! Over 600 lines: one figure per target, each short; `exo validate` prints them in this order.

pub mod probes;

use crate::emg::{EMG_RATE_HZ, EmgPipeline};
use crate::scenarios::experiment::InitialPressures;
use crate::scenarios::scenario::{ScenarioConfig, TaskSpec};
use crate::trial::CONTROL_PERIOD;
use crate::trial::STEPS;
use crate::trial::reference::reference;
use crate::trial::task::ExoTask;
use crate::user::pam;
use crate::user::params::ExoParams;
use crate::user::physiology::emg_amplitude;
use crate::user::sim::{ExoSim, isometric_emg};
use mtpilco_core::Result;
use mtpilco_core::error::Checked;
use mtpilco_core::system::{Controller, System, Trajectory};
use nalgebra::{DMatrix, DVector};
use probes::{Schedule, demand, demand_schedule};
use rand::SeedableRng;
use rand::rngs::StdRng;
use serde::Serialize;

fn run(sim: &mut ExoSim, ctrl: &mut dyn Controller, rng: &mut StdRng) -> Result<Trajectory> {
    sim.run_trial(ctrl, STEPS, rng)
}

/// The same pressure (MPa) in every period.
pub fn constant(p: f64) -> impl Controller {
    move |_: usize, _: &DVector<f64>| DVector::from_element(1, p)
}

/// The user's expected assistance torque averaged over each control period (N·m).
fn expectation_per_period(sim: &ExoSim) -> Vec<f64> {
    let per = sim.memory.assist.len() / STEPS;
    (0..STEPS)
        .map(
            |k| {
                if per == 0 { 0.0 } else { sim.memory.assist[k * per..(k + 1) * per].iter().sum::<f64>() / per as f64 }
            },
        )
        .collect()
}

/// Sessions of initial trials the exploration regression pools: a population figure, not a
/// few sessions' luck.
pub const EXPECTATION_SESSIONS: usize = 100;

/// How the biceps EMG of the exploratory trials depends on what the model can see (the
/// applied pressures) and on what it cannot (the expectation the user carries over).
#[derive(Clone, Debug, Serialize)]
pub struct ExpectationWeight {
    /// Spread (sd) of the fitted contribution of u_t and u_{t−1} to E_b (%MVC).
    pub pressures_pct: f64,
    /// Spread of the fitted contribution of the expected assistance (%MVC).
    pub expectation_pct: f64,
    /// Spread of the fitted contribution of the co-contraction the user carries over from the
    /// tracking errors of earlier trials (the other hidden state; a regressor so that the
    /// expectation's weight is not confounded with it).
    pub carried_cocontraction_pct: f64,
    /// Data points (periods) in the fit.
    pub points: usize,
}

impl ExpectationWeight {
    /// The expectation's weight relative to the applied pressures'.
    pub fn ratio(&self) -> f64 {
        self.expectation_pct / self.pressures_pct
    }
}

/// Runs `sessions` fresh users through the scenario's initial trials on `task` (the paper's
/// white-noise exploration, the task's own η) and fits, by least squares with one intercept
/// per period, E_b of each period on the applied pressure of that period and of the one
/// before, on the expected assistance the user brought into the trial and on the
/// co-contraction carried over (the simulator knows both). The spread of each fitted part
/// says how much of the EMG each explains.
pub fn expectation_weight(
    config: &ScenarioConfig,
    task: &TaskSpec,
    sessions: usize,
    seed: u64,
) -> Result<ExpectationWeight> {
    let params = config.user_params()?;
    // Rows: E_b (%MVC), u_t, u_{t−1}, expectation (N·m), carried co-contraction; and the period.
    const COLS: usize = 5;
    let mut rows: Vec<[f64; COLS]> = vec![];
    let mut periods: Vec<usize> = vec![];
    for s in 0..sessions {
        let mut sim = ExoSim::new(params.clone(), task.exo_task(), config.seed)?;
        let mut rng = StdRng::seed_from_u64(seed.wrapping_add(1000 * s as u64));
        let e = &config.exploration;
        for trial in 0..config.initial_trials {
            let expected = expectation_per_period(&sim);
            let carried = sim.memory.added_excitation();
            let mut explore = InitialPressures {
                amplitude: task.eta * e.amplitude,
                sd: e.sd,
                correlation: e.correlation,
                rng: StdRng::seed_from_u64(seed ^ (7919 * (s * 64 + trial) as u64 + 1)),
                noise: 0.0,
            };
            let tr = run(&mut sim, &mut explore, &mut rng)?;
            for (k, expected) in expected.iter().enumerate().skip(1) {
                rows.push([100.0 * tr.states[k + 1][2], tr.controls[k][0], tr.controls[k - 1][0], *expected, carried]);
                periods.push(k);
            }
        }
    }
    // Remove each period's mean (the intercepts), then least squares on the four regressors.
    let mut centered = rows.clone();
    for k in 1..STEPS {
        let idx: Vec<usize> = (0..rows.len()).filter(|&i| periods[i] == k).collect();
        for c in 0..COLS {
            let mean = idx.iter().map(|&i| rows[i][c]).sum::<f64>() / idx.len().max(1) as f64;
            for &i in &idx {
                centered[i][c] = rows[i][c] - mean;
            }
        }
    }
    let n = centered.len();
    let x = DMatrix::from_fn(n, COLS - 1, |i, j| centered[i][j + 1]);
    let y = DVector::from_fn(n, |i, _| centered[i][0]);
    let xtx = x.transpose() * &x + DMatrix::identity(COLS - 1, COLS - 1) * 1e-12;
    let beta = xtx.cholesky().map(|c| c.solve(&(x.transpose() * &y))).ok_or_else(|| mtpilco_core::Error::Invalid {
        what: format!("expectation regression on {}", task.name),
        reason: "the regressors are collinear".into(),
    })?;
    let sd = |v: Vec<f64>| {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|a| (a - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
    };
    let pressures = sd((0..n).map(|i| beta[0] * centered[i][1] + beta[1] * centered[i][2]).collect());
    let expectation = sd((0..n).map(|i| beta[2] * centered[i][3]).collect());
    let carried = sd((0..n).map(|i| beta[3] * centered[i][4]).collect());
    Ok(ExpectationWeight {
        pressures_pct: pressures,
        expectation_pct: expectation,
        carried_cocontraction_pct: carried,
        points: n,
    })
}

/// A consistent, helpful strategy for the adaptation figures: [`demand_schedule`] (in each
/// control period the pressure that carries `fraction` of the demand where it arrives), within
/// [0, `cap`]. The same schedule every trial.
pub fn demand_share(params: &ExoParams, task: ExoTask, fraction: f64, cap: f64) -> impl Controller + use<> {
    Schedule { name: format!("{fraction} of the demand"), pressures: demand_schedule(params, task, fraction, cap) }
        .controller()
}

/// EMG cost saved on each of `trials` consecutive trials of one strategy met by a fresh user,
/// against the same user without assistance (same noise): the adaptation curve.
#[derive(Clone, Debug, Serialize)]
pub struct Familiarization {
    /// Saving of trial i (EMG cost of the trial without assistance minus with it).
    pub saving: Vec<f64>,
    /// Familiarization trials of the scenario.
    pub familiarization: usize,
}

impl Familiarization {
    /// The saving once adapted: the mean of the last three trials.
    pub fn adapted(&self) -> f64 {
        let n = self.saving.len();
        self.saving[n.saturating_sub(3)..].iter().sum::<f64>() / 3.0_f64.min(n as f64)
    }
    /// The share of the gain from first meeting to adapted that the first recorded trial
    /// (after the familiarization trials) has.
    pub fn share_after_familiarization(&self) -> f64 {
        let first = self.saving[0];
        (self.saving[self.familiarization] - first) / (self.adapted() - first)
    }
}

/// The adaptation curve on `task` with [`demand_share`] (60 % of the torque demand, under
/// the task's cap η·u_max), averaged over `users` fresh users.
pub fn familiarization(
    config: &ScenarioConfig,
    task: &TaskSpec,
    users: usize,
    trials: usize,
) -> Result<Familiarization> {
    let params = config.user_params()?;
    let cost = crate::scenarios::experiment::emg_cost();
    let trial_cost = |t: &Trajectory| -> f64 {
        t.states[1..]
            .iter()
            .map(|x| mtpilco_core::cost::Cost::instant(&cost, &DVector::from_column_slice(&x[..4])))
            .sum()
    };
    let mut saving = vec![0.0; trials];
    for u in 0..users {
        let mut assisted = ExoSim::new(params.clone(), task.exo_task(), config.seed)?;
        let mut alone = assisted.clone();
        let mut strategy = demand_share(&params, task.exo_task(), 0.6, task.eta * config.u_max);
        for (i, s) in saving.iter_mut().enumerate() {
            let seed = 31 * u as u64 + i as u64;
            let with = run(&mut assisted, &mut strategy, &mut StdRng::seed_from_u64(seed))?;
            let without = run(&mut alone, &mut constant(0.0), &mut StdRng::seed_from_u64(seed))?;
            *s += (trial_cost(&without) - trial_cost(&with)) / users as f64;
        }
    }
    Ok(Familiarization { saving, familiarization: config.familiarization_trials })
}

/// Largest tracking error (% of the shown excursion) of each of `users` fresh users without
/// assistance, over `trials` trials each.
pub fn unassisted_tracking_error(
    params: &Checked<ExoParams>,
    task: ExoTask,
    users: usize,
    trials: usize,
) -> Result<Vec<f64>> {
    (0..users)
        .map(|u| {
            let mut sim = ExoSim::new(params.clone(), task, u as u64 + 1)?;
            let mut rng = StdRng::seed_from_u64(100 + u as u64);
            let mut worst = 0.0f64;
            for _ in 0..trials {
                run(&mut sim, &mut constant(0.0), &mut rng)?;
                let log = sim.last_log.as_ref().expect("a trial leaves its log");
                worst = worst.max(log.max_tracking_error_pct(sim.excursion()));
            }
            Ok(worst)
        })
        .collect()
}

/// Largest tracking error (% of the shown excursion) of each of `users` fresh users assisted
/// by [`demand_share`] (`fraction` of the demand, within [0, `cap`] MPa) trial after trial,
/// over the scenario's test repetitions after its familiarization trials. With all of the
/// demand (under the task's cap η·u_max) good assistance keeps the error within the
/// unassisted band (model notes §3.4).
pub fn assisted_tracking_error(
    config: &ScenarioConfig,
    task: &TaskSpec,
    users: usize,
    fraction: f64,
    cap: f64,
) -> Result<Vec<f64>> {
    let params = config.user_params()?;
    (0..users)
        .map(|u| {
            let mut sim = ExoSim::new(params.clone(), task.exo_task(), u as u64 + 1)?;
            let mut strategy = demand_share(&params, task.exo_task(), fraction, cap);
            let mut rng = StdRng::seed_from_u64(200 + u as u64);
            let mut worst = 0.0f64;
            for trial in 0..config.familiarization_trials + config.test_repetitions {
                run(&mut sim, &mut strategy, &mut rng)?;
                if trial >= config.familiarization_trials {
                    let log = sim.last_log.as_ref().expect("a trial leaves its log");
                    worst = worst.max(log.max_tracking_error_pct(sim.excursion()));
                }
            }
            Ok(worst)
        })
        .collect()
}

/// Coefficient of variation of the processed EMG (the state's per-period means) of a muscle
/// held at constant excitation `excitation` for `seconds`, with the user's motor noise.
pub fn envelope_cv(params: &ExoParams, excitation: f64, seconds: f64, seed: u64) -> Result<f64> {
    let mut rng = StdRng::seed_from_u64(seed);
    let raw = isometric_emg(params, &|_| excitation, seconds + 2.0, params.controller.motor_noise, &mut rng);
    let window = (CONTROL_PERIOD * EMG_RATE_HZ).round() as usize;
    let mut pipe = EmgPipeline::new(EMG_RATE_HZ, window, vec![1.0])?;
    pipe.settle(&[emg_amplitude(&params.muscles, excitation) * (2.0 / std::f64::consts::PI).sqrt()]);
    let means: Vec<f64> = raw.iter().filter_map(|x| pipe.push(&[*x]).map(|e| e[0])).skip(10).collect();
    let m = means.iter().sum::<f64>() / means.len() as f64;
    let sd = (means.iter().map(|e| (e - m).powi(2)).sum::<f64>() / (means.len() - 1) as f64).sqrt();
    Ok(sd / m)
}

/// Delay (s) from a step of the excitation (from the rest co-contraction to `to`) to the half
/// rise of the processed envelope: the 2 Hz filter followed by the 0.2 s mean of a period
/// (as a moving mean, so the figure does not depend on where the step falls in a period).
/// Computed on the expected rectified amplitude, which the linear chain maps to the mean
/// envelope, so noise does not blur it.
pub fn envelope_delay(params: &ExoParams, to: f64) -> f64 {
    let dt = 1.0 / EMG_RATE_HZ;
    let window = (CONTROL_PERIOD * EMG_RATE_HZ).round() as usize;
    let rect = (2.0 / std::f64::consts::PI).sqrt();
    let rest = params.controller.cocontraction;
    let mut filter = crate::emg::Butterworth2::low_pass(crate::emg::CUTOFF_HZ, EMG_RATE_HZ);
    filter.settle(emg_amplitude(&params.muscles, rest) * rect);
    let (lo, hi) = (emg_amplitude(&params.muscles, rest) * rect, emg_amplitude(&params.muscles, to) * rect);
    let mut a = rest;
    let mut recent = std::collections::VecDeque::from(vec![lo; window]);
    let steps_per_sample = (dt / params.dt_sim).round() as usize;
    for i in 0..(2.0 * EMG_RATE_HZ) as usize {
        for _ in 0..steps_per_sample {
            a = crate::user::physiology::activation_step(&params.muscles, a, to, params.dt_sim);
        }
        let y = filter.step(emg_amplitude(&params.muscles, a) * rect);
        recent.pop_front();
        recent.push_back(y);
        let mean = recent.iter().sum::<f64>() / window as f64;
        if mean >= 0.5 * (lo + hi) {
            return (i + 1) as f64 * dt;
        }
    }
    f64::INFINITY
}

/// The biceps answer to an unexpected push: mean over `users` fresh users (same seeds with
/// and without) of the biceps %MVC of states x_2 … x_5 without minus with +`step` MPa held in
/// periods 1–4 (0.2–1.0 s, the rising phase).
pub fn unexpected_push(params: &Checked<ExoParams>, task: ExoTask, step: f64, users: usize) -> Result<Vec<f64>> {
    let mut drop = vec![0.0; 4];
    for u in 0..users {
        let trial = |p: f64| -> Result<Trajectory> {
            let mut sim = ExoSim::new(params.clone(), task, 1)?;
            let mut c =
                move |k: usize, _: &DVector<f64>| DVector::from_element(1, if (1..=4).contains(&k) { p } else { 0.0 });
            run(&mut sim, &mut c, &mut StdRng::seed_from_u64(500 + u as u64))
        };
        let (without, with) = (trial(0.0)?, trial(step)?);
        for (j, d) in drop.iter_mut().enumerate() {
            *d += 100.0 * (without.states[j + 2][2] - with.states[j + 2][2]) / users as f64;
        }
    }
    Ok(drop)
}

/// Mean biceps and triceps %MVC over the trial, adapted user (trials 2–4 of one strategy).
pub fn effort_with(
    params: &Checked<ExoParams>,
    task: ExoTask,
    ctrl: &mut dyn Controller,
    seed: u64,
) -> Result<(f64, f64)> {
    let mut sim = ExoSim::new(params.clone(), task, 1)?;
    let mut rng = StdRng::seed_from_u64(seed);
    let (mut b, mut t) = (0.0, 0.0);
    for trial in 0..4 {
        let tr = run(&mut sim, ctrl, &mut rng)?;
        if trial > 0 {
            b += tr.states[1..].iter().map(|x| x[2]).sum::<f64>() * 100.0 / (3.0 * STEPS as f64);
            t += tr.states[1..].iter().map(|x| x[3]).sum::<f64>() * 100.0 / (3.0 * STEPS as f64);
        }
    }
    Ok((b, t))
}

/// One row of the calibration table: a control period of a task's reference.
#[derive(Clone, Debug, Serialize)]
pub struct CalibrationRow {
    /// Time at the middle of the period (s).
    pub t: f64,
    pub q_ref: f64,
    /// Torque the motion needs from user and muscle together (gravity, inertia, damping), N·m.
    pub demand: f64,
    /// Torque the muscle gives at the task's cap η·u_max (on the reference, at rest velocity).
    pub deliverable: f64,
}

/// Demand against deliverable torque at the middle of each control period of `task` under
/// the pressure `pressure` (MPa).
pub fn calibration(params: &ExoParams, task: ExoTask, pressure: f64) -> Vec<CalibrationRow> {
    (0..STEPS)
        .map(|k| {
            let t = (k as f64 + 0.5) * CONTROL_PERIOD;
            let q = reference(&params.reference, task.amplitude_rad, t).0;
            CalibrationRow {
                t,
                q_ref: q,
                demand: demand(params, task, t),
                deliverable: pam::torque(&params.pam, &params.body, pressure, q, 0.0),
            }
        })
        .collect()
}

/// Subjects the population figures are taken over.
pub const SUBJECTS: u64 = 20;

/// The subjects 1 … `n` drawn about `user`.
pub fn subjects(user: &ExoParams, n: u64) -> Result<Vec<Checked<ExoParams>>> {
    (1..=n).map(|k| user.drawn(k)).collect()
}

/// The `q`-quantile (0–1) of `v` by the nearest rank.
pub fn quantile(v: &[f64], q: f64) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// The median of `v` (the upper one of an even count, a value of `v`).
pub fn median(v: &[f64]) -> f64 {
    quantile(v, 0.5)
}

/// Coefficient of variation (sample sd over mean).
pub fn coefficient_of_variation(v: &[f64]) -> f64 {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt() / m
}

/// The population's figures on a training task: each subject's unassisted largest tracking
/// error (over 3 trials), unassisted biceps %MVC (adapted, trials 2–4), and the largest
/// tracking errors of its exploratory trials.
#[derive(Clone, Debug, Serialize)]
pub struct PopulationTask {
    pub unassisted_error_pct: Vec<f64>,
    pub unassisted_biceps_pct: Vec<f64>,
    pub exploration_error_pct: Vec<f64>,
}

/// [`PopulationTask`] over `subjects` on `task`.
pub fn population_task(
    config: &ScenarioConfig,
    task: &TaskSpec,
    subjects: &[Checked<ExoParams>],
) -> Result<PopulationTask> {
    let mut out =
        PopulationTask { unassisted_error_pct: vec![], unassisted_biceps_pct: vec![], exploration_error_pct: vec![] };
    for (k, p) in subjects.iter().enumerate() {
        out.unassisted_error_pct.extend(unassisted_tracking_error(p, task.exo_task(), 1, 3)?);
        out.unassisted_biceps_pct.push(effort_with(p, task.exo_task(), &mut constant(0.0), 3)?.0);
        out.exploration_error_pct.extend(probes::exploration_errors(config, p, task, k as u64 + 1)?);
    }
    Ok(out)
}

/// One over-assisting probe over the subjects: the triceps excitation each needs on the
/// reference, each adapted subject's figures, and each naive subject's first ten meetings.
#[derive(Clone, Debug, Serialize)]
pub struct PopulationProbe {
    pub task: String,
    pub probe: String,
    pub needed_excitation: Vec<f64>,
    pub adapted: Vec<probes::Adapted>,
    pub first_meetings: Vec<probes::FirstMeetings>,
}

/// Trials of a naive subject's first meetings with a probe.
pub const MEETINGS: usize = 10;

/// Every over-assisting probe of `config` over `subjects` (each subject's own schedule).
pub fn population_probes(config: &ScenarioConfig, subjects: &[Checked<ExoParams>]) -> Result<Vec<PopulationProbe>> {
    let mut out: Vec<PopulationProbe> = vec![];
    for (k, p) in subjects.iter().enumerate() {
        for (i, (task, schedule)) in probes::over_assisting_probes(config, p).into_iter().enumerate() {
            if i == out.len() {
                out.push(PopulationProbe {
                    task: task.name.clone(),
                    probe: schedule.name.clone(),
                    needed_excitation: vec![],
                    adapted: vec![],
                    first_meetings: vec![],
                });
            }
            let o = &mut out[i];
            o.needed_excitation.push(probes::needed_triceps_excitation(p, task.exo_task(), &schedule).0);
            o.adapted.push(probes::adapted(config, p, &task, &schedule, k as u64 + 1)?);
            o.first_meetings.push(probes::first_meetings(p, &task, &schedule, MEETINGS, k as u64 + 1)?);
        }
    }
    Ok(out)
}

/// The torque step over the subjects on the unloaded arm of `task` (forearm and exoskeleton
/// only), at baseline co-contraction 0.04 and 0.2: (low, high) per subject.
pub fn population_stiffness(
    task: &TaskSpec,
    subjects: &[Checked<ExoParams>],
) -> Result<Vec<(probes::Stiffness, probes::Stiffness)>> {
    let unloaded = ExoTask { load_kg: 0.0, ..task.exo_task() };
    subjects
        .iter()
        .map(|p| Ok((probes::torque_step(p, unloaded, 0.04, 5.0)?, probes::torque_step(p, unloaded, 0.2, 5.0)?)))
        .collect()
}

/// The population's figures as text.
pub fn population_report(config: &ScenarioConfig, n: u64) -> Result<String> {
    use std::fmt::Write as _;
    let subjects = subjects(&*config.user_params()?, n)?;
    let range = |v: &[f64]| format!("median {:.1}, {:.1}–{:.1}", median(v), quantile(v, 0.0), quantile(v, 1.0));
    let mut s = format!("\nover {n} subjects drawn about the scenario's user\n");
    for t in &config.train {
        let f = population_task(config, t, &subjects)?;
        let _ = writeln!(s, "\n{} (η = {})", t.name, t.eta);
        let _ = writeln!(
            s,
            "  unassisted max tracking error (% of the shown excursion): {}",
            range(&f.unassisted_error_pct)
        );
        let _ = writeln!(
            s,
            "  unassisted biceps %MVC: {}; coefficient of variation {:.0} %",
            range(&f.unassisted_biceps_pct),
            100.0 * coefficient_of_variation(&f.unassisted_biceps_pct)
        );
        let e = &f.exploration_error_pct;
        let _ = writeln!(
            s,
            "  exploration, max tracking error of each initial trial (%): median {:.1}, 90th percentile {:.1}, worst {:.1}",
            median(e),
            quantile(e, 0.9),
            quantile(e, 1.0)
        );
    }
    for p in population_probes(config, &subjects)? {
        let _ = writeln!(s, "\nprobe: {} (on {})", p.probe, p.task);
        let _ = writeln!(
            s,
            "  triceps excitation needed on the reference: {} (feasible ≤ {})",
            range(&p.needed_excitation),
            probes::FEASIBLE_EXCITATION
        );
        let pick = |f: &dyn Fn(&probes::Adapted) -> f64| p.adapted.iter().map(f).collect::<Vec<_>>();
        let _ = writeln!(
            s,
            "  adapted: max tracking error {}; triceps over unassisted {} %MVC; biceps over unassisted {} %MVC; \
             largest triceps activation {}",
            range(&pick(&|a| a.max_error_pct)),
            range(&pick(&|a| a.triceps_pct - a.unassisted_triceps_pct)),
            range(&pick(&|a| a.biceps_pct - a.unassisted_biceps_pct)),
            range(&pick(&|a| a.max_triceps_activation)),
        );
        let per_trial = |f: &dyn Fn(&probes::FirstMeetings, usize) -> f64| -> String {
            (0..MEETINGS)
                .map(|i| {
                    let v: Vec<f64> = p.first_meetings.iter().map(|m| f(m, i)).collect();
                    format!("{:.1}/{:.1}", median(&v), quantile(&v, 1.0))
                })
                .collect::<Vec<_>>()
                .join(" ")
        };
        let _ = writeln!(
            s,
            "  naive subject, max tracking error per trial (median/worst): {}",
            per_trial(&|m, i| m.max_error_pct[i])
        );
        let _ = writeln!(
            s,
            "  naive subject, co-contraction above its adapted level per trial (%MVC, median/worst): {}",
            per_trial(&|m, i| m.cocontraction_pct[i] - m.adapted_cocontraction())
        );
    }
    if let Some(t) = config.train.first() {
        let steps = population_stiffness(t, &subjects)?;
        let ratio =
            |f: &dyn Fn(&(probes::Stiffness, probes::Stiffness)) -> f64| steps.iter().map(f).collect::<Vec<_>>();
        let _ = writeln!(
            s,
            "\n5 N·m step of 0.2 s at the top of {} (unloaded): measured over κ(τ_b + τ_t) at co-contraction 0.04 {}, at 0.2 {}; \
             stiffness at 0.2 over 0.04 {}",
            t.name,
            range(&ratio(&|(lo, _)| lo.measured / lo.predicted)),
            range(&ratio(&|(_, hi)| hi.measured / hi.predicted)),
            range(&ratio(&|(lo, hi)| hi.measured / lo.measured)),
        );
    }
    Ok(s)
}

/// Every validation figure of `config`'s training tasks, and the calibration table, as text:
/// the scenario's user, then the population of drawn subjects.
pub fn report(config: &Checked<ScenarioConfig>) -> Result<String> {
    use std::fmt::Write as _;
    let p = config.user_params()?;
    let mut s = format!("simulated user `{}` on scenario {}\n", config.user, config.name);
    for t in &config.train {
        let w = expectation_weight(config, t, EXPECTATION_SESSIONS, 1)?;
        let f = familiarization(config, t, 10, 10)?;
        let track = unassisted_tracking_error(&p, t.exo_task(), 10, 3)?;
        let push = unexpected_push(&p, t.exo_task(), 0.1, 20)?;
        let (b0, t0) = effort_with(&p, t.exo_task(), &mut constant(0.0), 3)?;
        let _ = writeln!(s, "\n{} (η = {})", t.name, t.eta);
        let _ = writeln!(
            s,
            "  exploration, E_b fit: spread of the applied pressures' part {:.2} %MVC, of the carried expectation {:.2} \
             (ratio {:.2}), of the carried co-contraction {:.2}; {} periods",
            w.pressures_pct,
            w.expectation_pct,
            w.ratio(),
            w.carried_cocontraction_pct,
            w.points
        );
        let curve: Vec<String> = f.saving.iter().map(|x| format!("{x:.2}")).collect();
        let _ = writeln!(
            s,
            "  EMG cost saved by one schedule, trials 1–{}: {} (adapted {:.2}; first recorded after {} familiarization trials: {:.2})",
            f.saving.len(),
            curve.join(" "),
            f.adapted(),
            f.familiarization,
            f.saving[f.familiarization]
        );
        let track: Vec<String> = track.iter().map(|x| format!("{x:.1}")).collect();
        let _ = writeln!(s, "  unassisted max tracking error per user (% of the amplitude): {}", track.join(" "));
        let fmt = |e: Vec<f64>| e.iter().map(|x| format!("{x:.1}")).collect::<Vec<_>>().join(" ");
        let _ = writeln!(
            s,
            "  max tracking error after {} familiarization trials, assisted by the whole demand: {}",
            config.familiarization_trials,
            fmt(assisted_tracking_error(config, t, 10, 1.0, t.eta * config.u_max)?),
        );
        let push: Vec<String> = push.iter().map(|x| format!("{x:.1}")).collect();
        let _ =
            writeln!(s, "  +0.1 MPa unexpected in periods 1–4: biceps lower by {} %MVC in x_2..x_5", push.join(" / "));
        let _ = writeln!(s, "  adapted user without assistance, biceps/triceps %MVC: {b0:.1}/{t0:.1}");
        let _ = writeln!(
            s,
            "  calibration at η·u_max = {:.2} MPa: period, q_ref, demand, deliverable (N·m)",
            t.eta * config.u_max
        );
        for (k, r) in calibration(&p, t.exo_task(), t.eta * config.u_max).iter().enumerate() {
            let _ = writeln!(s, "    {k}  {:.2}  {:6.1}  {:6.1}", r.q_ref, r.demand, r.deliverable);
        }
    }
    let cv: Vec<String> = [(0.1, 1), (0.25, 2), (0.4, 3)]
        .iter()
        .map(|&(e, seed)| envelope_cv(&p, e, 60.0, seed).map(|c| format!("{:.1} %", 100.0 * c)))
        .collect::<Result<_>>()?;
    let _ = writeln!(s, "\nprocessed EMG per period, CV at excitation 0.1 / 0.25 / 0.4: {}", cv.join(" / "));
    let _ = writeln!(
        s,
        "half-rise delay of the processed envelope after an excitation step: {:.3} s",
        envelope_delay(&p, 0.3)
    );
    s.push_str(&population_report(config, SUBJECTS)?);
    Ok(s)
}
