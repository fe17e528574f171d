//! The simulated user + exoskeleton as a [`System`]: each trial's plant ([`TrialPlant`], the
//! body, muscles, tracking controller and PAM stepped tick by tick) run through the host loop
//! behind the safety supervisor, the MVC calibration, and what the user carries from trial to
//! trial (the expected assistance, adopted as it proves consistent, and the V-rule's added
//! excitation). State every control period: x = [q, q̇, E_b, E_t].

use crate::emg::{Butterworth2, EMG_RATE_HZ, mvc_from_recording};
use crate::host::trial_loop::host_trial;
use crate::safety::supervisor::{ArmPermit, SafetySupervisor};
use crate::trial::reference::shown_excursion;
use crate::trial::task::ExoTask;
use crate::trial::{CONTROL_PERIOD, PRE_ROLL};
use crate::user::pam::PamState;
use crate::user::params::ExoParams;
use crate::user::physiology::activation_step;
use crate::user::plant::{
    History, TorquePulse, TrialLog, TrialPlant, ValveStage, delay_steps, emg_sample, emg_stride, ou_step, tick_steps,
};
use crate::user::simulated_device::SimulatedDevice;
use mtpilco_core::Result;
use mtpilco_core::error::Checked;
use mtpilco_core::system::{Controller, System, Trajectory, standard_normal};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// What the user carries from one trial to the next.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct UserMemory {
    /// Expected assistance torque at each integration step of a trial (N·m).
    pub assist: Vec<f64>,
    /// The excitation the user adds to each muscle's command at each integration step of a
    /// trial, [biceps, triceps]: the V-rule's memory of where the arm was stretched (see
    /// [`crate::user::params::UserController::v_rule_stretch`]).
    #[serde(default)]
    pub excitation: Vec<[f64; 2]>,
    /// The assistance torque felt in the last trial, at each integration step (N·m): what the
    /// next trial's assistance is compared with to judge its consistency.
    #[serde(default)]
    pub last_felt: Vec<f64>,
    /// The adaptation rate applied after the last trial.
    #[serde(default)]
    pub last_rate: f64,
    /// How consistent the assistance of recent trials was (0 = variable or none, 1 = the same
    /// trial after trial): the user's sensitivity to what it felt. See
    /// [`crate::user::params::UserController::assist_memory`].
    #[serde(default)]
    pub consistency: f64,
}

impl UserMemory {
    /// The V-rule's added excitation, both muscles, averaged over the trial: the co-contraction
    /// the user carries into the next trial.
    pub fn added_excitation(&self) -> f64 {
        let n = self.excitation.len().max(1) as f64;
        self.excitation.iter().map(|e| e[0] + e[1]).sum::<f64>() / n
    }
}

/// User + exoskeleton simulator for one task.
#[derive(Clone, Debug)]
pub struct ExoSim {
    pub params: ExoParams,
    pub task: ExoTask,
    /// MVC values of the biceps and triceps channels (raw envelope units).
    pub mvc: [f64; 2],
    pub memory: UserMemory,
    pub last_log: Option<TrialLog>,
    /// Append the previous pressure command to the state (x = [q, q̇, E_b, E_t, u_{t−1}]): the
    /// EMG of a period barely responds to that period's pressure (EMG filter and reflex lags),
    /// so a dynamics model needs the last command to see what pressure does.
    pub previous_control_in_state: bool,
    /// A torque pulse applied to the arm in every trial (validation probes only).
    pub step_probe: Option<TorquePulse>,
}

impl ExoSim {
    /// A simulator of `task` with validated `params`; the MVC calibration (3 s maximal
    /// isometric contractions of each muscle at 90°) draws its noise from `calibration_seed`.
    pub fn new(params: Checked<ExoParams>, task: ExoTask, calibration_seed: u64) -> Result<Self> {
        let params = params.into_inner();
        task.validate(&params, "task")?;
        let mvc = calibrate_mvc(&params, calibration_seed)?;
        Ok(Self {
            params,
            task,
            mvc,
            memory: UserMemory::default(),
            last_log: None,
            previous_control_in_state: false,
            step_probe: None,
        })
    }

    /// The excursion of the reference shown for this task (rad).
    pub fn excursion(&self) -> f64 {
        shown_excursion(&self.params.reference, self.task.amplitude_rad)
    }

    /// Moment of inertia of forearm, exo link and load about the elbow (kg·m²).
    pub fn inertia(&self) -> f64 {
        self.task.inertia(&self.params)
    }

    /// Gravity torque (N·m) at angle q.
    pub fn gravity(&self, q: f64) -> f64 {
        self.task.gravity(&self.params, q)
    }
}

/// How consistent the assistance `felt` in a trial was with that of the trial before
/// (`previous`, empty for a user who has felt none: the user's prior is no assistance), in
/// [0, 1]. See [`crate::user::params::UserController::assist_rate`].
pub fn consistency(c: &crate::user::params::UserController, felt: &[f64], previous: &[f64]) -> f64 {
    let prev = |i: usize| previous.get(i).copied().unwrap_or(0.0);
    let change: f64 = felt.iter().enumerate().map(|(i, o)| (o - prev(i)).powi(2)).sum();
    let size: f64 = felt.iter().map(|o| o * o).sum::<f64>() + (0..felt.len()).map(|i| prev(i).powi(2)).sum::<f64>();
    // Without assistance in either trial there is nothing to adapt to.
    let rho = if size > 1e-9 { change / size } else { 0.0 };
    (-(rho / c.assist_consistency).powi(2)).exp()
}

/// The user's consistency memory after a trial whose own consistency was `latest`, and the
/// rate at which that trial's assistance is adopted: `assist_rate` times the memory.
pub fn adaptation_rate(c: &crate::user::params::UserController, memory: f64, latest: f64) -> (f64, f64) {
    let memory = memory + c.assist_memory * (latest - memory);
    (c.assist_rate * memory, memory)
}

/// Runs one muscle at maximal excitation for 3 s and processes its EMG: the MVC value.
fn calibrate_mvc(params: &ExoParams, seed: u64) -> Result<[f64; 2]> {
    let mut rng = StdRng::seed_from_u64(seed);
    let window = (CONTROL_PERIOD * EMG_RATE_HZ).round() as usize;
    let mut out = [0.0; 2];
    for value in &mut out {
        // Read at the wire's resolution (1 nV), as a device reports it.
        let raw: Vec<f64> = isometric_emg(params, &|_| 1.0, 3.0, 0.0, &mut rng)
            .into_iter()
            .map(|x| crate::wire::protocol::emg_from_wire(crate::wire::protocol::emg_to_wire(x)))
            .collect();
        *value = mvc_from_recording(&raw, EMG_RATE_HZ, window)?;
    }
    Ok(out)
}

/// The raw EMG (250 Hz) of one muscle held isometric for `seconds` under the excitation
/// `excitation(t)`, with motor noise of coefficient of variation `motor_noise` on it (held
/// for each EMG sample, as in a trial), starting at rest co-contraction.
pub fn isometric_emg(
    params: &ExoParams,
    excitation: &dyn Fn(f64) -> f64,
    seconds: f64,
    motor_noise: f64,
    rng: &mut StdRng,
) -> Vec<f64> {
    let stride = emg_stride(params);
    let mut a = params.controller.cocontraction;
    let mut drift = 0.0;
    let mut noise = 0.0;
    let n = (seconds / params.dt_sim) as usize;
    let mut raw = Vec::with_capacity(n / stride + 1);
    for i in 0..n {
        if i % stride == 0 {
            noise = standard_normal(rng);
        }
        let e = (excitation(i as f64 * params.dt_sim) * (1.0 + motor_noise * noise)).clamp(0.0, 1.0);
        a = activation_step(&params.muscles, a, e, params.dt_sim);
        if i % stride == 0 {
            drift = ou_step(drift, params.emg.drift_tau, stride as f64 * params.dt_sim, rng);
            raw.push(emg_sample(params, a, drift, rng));
        }
    }
    raw
}

impl ExoSim {
    /// Starts a trial of `steps` control periods whose noise comes from `noise_seed`: the plant
    /// first runs `PRE_ROLL` seconds at rest ([`TrialPlant::pre_roll_ticks`]), then the trial.
    pub fn begin_trial(&mut self, steps: usize, noise_seed: u64) -> Result<TrialPlant> {
        let p = self.params.clone();
        let dt = p.dt_sim;
        let stride = emg_stride(&p);
        if !tick_steps(&p).is_multiple_of(stride) || tick_steps(&p) / stride != crate::wire::protocol::BATCH_SAMPLES {
            return Err(mtpilco_core::Error::Invalid {
                what: "user_params.dt_sim".into(),
                reason: format!("{dt} s does not give 5 EMG samples of 4 ms per 20 ms tick"),
            });
        }
        let n_trial = steps * delay_steps(CONTROL_PERIOD, dt);
        if self.memory.assist.len() != n_trial {
            self.memory.assist.resize(n_trial, 0.0);
        }
        if self.memory.excitation.len() != n_trial {
            self.memory.excitation.resize(n_trial, [0.0; 2]);
        }
        let mut rng = StdRng::seed_from_u64(noise_seed);
        let start = p.reference.start_rad;
        let c0 = p.controller.cocontraction;
        let act = [c0, c0];
        let (d_vis, d_ref) = (delay_steps(p.controller.visual_delay, dt), delay_steps(p.controller.reflex_delay, dt));
        let mut velocity_filter = Butterworth2::low_pass(p.exo.velocity_cutoff_hz, 1.0 / dt);
        velocity_filter.settle(0.0);
        let drift = [standard_normal(&mut rng), standard_normal(&mut rng)];
        let task = self.task.as_marked();
        Ok(TrialPlant {
            inertia: task.inertia(&p),
            n_pre: delay_steps(PRE_ROLL, dt),
            n_trial,
            stride,
            d_vis,
            d_ref,
            d_lead: delay_steps(p.controller.anticipation, dt),
            q: start,
            qd: 0.0,
            c0,
            act,
            act_hist: VecDeque::from(vec![act; delay_steps(p.muscles.em_delay, dt) + 1]),
            hist: History::new(d_vis.max(d_ref), [start, 0.0, start, 0.0, 0.0]),
            pam: PamState::vented(delay_steps(p.pam.valve_delay, dt)),
            valve: ValveStage::new(p.safety.pressure_limit, p.safety.slew_limit, dt),
            velocity_filter,
            qd_measured: 0.0,
            probe: self.step_probe,
            last_unexpected: 0.0,
            unpredictability: 0.0,
            drift,
            noise: [0.0; 2],
            observed_assist: vec![0.0; n_trial],
            stretch: vec![0.0; n_trial],
            added: self.memory.excitation.clone(),
            log: TrialLog::default(),
            i: 0,
            rng,
            p,
            task,
            expected: self.memory.assist.clone(),
        })
    }
}

/// The end of a trial belongs to the user: what it carries to the next one.
impl TrialPlant {
    /// Ends the trial: the user adapts, and the simulator keeps the fine log, with the
    /// envelopes the host computed (`biceps`, `triceps`, one per EMG sample of the trial).
    pub fn finish(self, sim: &mut ExoSim, biceps: Vec<f64>, triceps: Vec<f64>) {
        let p = &self.p;
        // Trial-to-trial adaptation: the expected assistance moves toward what was felt, as
        // fast as the felt assistance was consistent with the previous trial's; tracking
        // errors raise co-contraction, which decays when tracking is good.
        let memory = &mut sim.memory;
        let latest = consistency(&p.controller, &self.observed_assist, &memory.last_felt);
        let (rate, sensitivity) = adaptation_rate(&p.controller, memory.consistency, latest);
        memory.consistency = sensitivity;
        for (e, o) in memory.assist.iter_mut().zip(&self.observed_assist) {
            *e += rate * (o - *e);
        }
        memory.last_felt = self.observed_assist;
        memory.last_rate = rate;
        let c = &p.controller;
        for (added, &stretch) in memory.excitation.iter_mut().zip(&self.stretch) {
            // The biceps is stretched by `stretch`, the triceps by its opposite.
            for (e, eps) in added.iter_mut().zip([stretch, -stretch]) {
                *e = (c.v_rule_retention * *e + c.v_rule_stretch * eps.max(0.0)
                    - c.v_rule_shortening * (-eps).max(0.0)
                    - c.v_rule_decay)
                    .max(0.0);
            }
        }
        let mut log = self.log;
        log.biceps = biceps;
        log.triceps = triceps;
        sim.last_log = Some(log);
    }
}

impl System for ExoSim {
    fn state_dim(&self) -> usize {
        if self.previous_control_in_state { 5 } else { 4 }
    }
    fn control_dim(&self) -> usize {
        1
    }
    fn dt(&self) -> f64 {
        CONTROL_PERIOD
    }

    fn memory(&self) -> Option<serde_json::Value> {
        serde_json::to_value(&self.memory).ok()
    }

    fn restore_memory(&mut self, memory: &serde_json::Value) -> Result<()> {
        self.memory = serde_json::from_value(memory.clone()).map_err(|e| mtpilco_core::Error::Invalid {
            what: "checkpoint: simulated user's memory".into(),
            reason: e.to_string(),
        })?;
        Ok(())
    }

    fn run_trial(&mut self, controller: &mut dyn Controller, steps: usize, rng: &mut StdRng) -> Result<Trajectory> {
        // The trial's noise has a seed of its own, drawn from the session's generator: what a
        // device emulator receives in the trial's mark, so both paths meet the same noise.
        // (Before the device path, the noise was drawn from the session's generator directly;
        // the validation figures were re-measured after the change, book: Validation.)
        let noise_seed = rng.random::<u64>();
        let mvc = self.mvc;
        let with_previous = self.previous_control_in_state;
        let limits = self.params.supervisor_limits()?;
        let mut plant = self.begin_trial(steps, noise_seed)?;
        let mut supervisor = SafetySupervisor::new(limits, EMG_RATE_HZ);
        supervisor.configured(0);
        // No device to test: the simulator's permit.
        supervisor.activate(&ArmPermit { passed: true, config_crc: 0, epoch: supervisor.epoch() }).map_err(|e| {
            mtpilco_core::Error::Invalid { what: "exo simulator's supervisor".into(), reason: e.to_string() }
        })?;
        let mut device = SimulatedDevice { plant: &mut plant, supervisor, now: 0.0 };
        let trial = host_trial(&mut device, controller, steps, mvc, with_previous)?;
        plant.finish(self, trial.biceps, trial.triceps);
        if let Some(f) = trial.interrupted {
            return Err(mtpilco_core::Error::Invalid {
                what: "exo simulator's safety supervisor".into(),
                reason: format!("stopped the trial at {:.2} s: {f}", trial.stopped_at),
            });
        }
        Ok(trial.trajectory)
    }
}
