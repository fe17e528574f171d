//! The simulated user + exoskeleton as a [`System`]: rigid elbow and exo link with the
//! hand-held load, the user's two muscle groups driven by a tracking controller (internal
//! model with the expected assistance, delayed visual and reflex feedback, co-contraction)
//! that adapts from trial to trial, one PAM behind the safety supervisor, and surface EMG
//! through the paper's processing chain. State every control period: x = [q, q̇, E_b, E_t].

use crate::emg::{Butterworth2, EMG_RATE_HZ, EmgPipeline, mvc_from_recording};
use crate::pam::{self, PamState};
use crate::params::{ExoParams, in_range};
use crate::physiology::{activation_step, capacities, emg_amplitude, passive_torque};
use crate::reference::{reference, shown_excursion};
use crate::safety::Supervisor;
use mtpilco_core::Result;
use mtpilco_core::system::{Controller, System, Trajectory, standard_normal};
use nalgebra::DVector;
use rand::SeedableRng;
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Gravitational acceleration (m/s²).
const G: f64 = 9.81;
/// Control period of the assistive strategy (s).
pub const CONTROL_PERIOD: f64 = 0.2;
/// Rest before each trial, so that the EMG filters start settled (s).
const PRE_ROLL: f64 = 1.0;

/// What a trial asks of the user: the load in the hand and the amplitude of the reference.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExoTask {
    pub load_kg: f64,
    pub amplitude_rad: f64,
}

impl ExoTask {
    /// Moment of inertia of forearm, exo link and load about the elbow (kg·m²).
    pub fn inertia(&self, p: &ExoParams) -> f64 {
        p.body.forearm_inertia + p.exo.inertia + self.load_kg * p.body.load_radius_m.powi(2)
    }

    /// Gravity torque (N·m) at angle q.
    pub fn gravity(&self, p: &ExoParams, q: f64) -> f64 {
        let moment = p.body.forearm_mass_kg * p.body.forearm_com_m
            + p.exo.mass_kg * p.exo.com_m
            + self.load_kg * p.body.load_radius_m;
        G * q.sin() * moment
    }

    /// Refuses loads and amplitudes the simulated user cannot do.
    pub fn validate(&self, params: &ExoParams, what: &str) -> Result<()> {
        in_range(&format!("{what}.load_kg"), self.load_kg, 0.0, 10.0)?;
        let top = params.body.q_max - params.reference.start_rad;
        in_range(&format!("{what}.amplitude_rad"), self.amplitude_rad, 0.05, top / params.reference.display_gain)
    }
}

/// The fine-grained record of the last trial (every EMG sample, 4 ms) for plots and reports.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct TrialLog {
    pub t: Vec<f64>,
    pub q: Vec<f64>,
    pub q_ref: Vec<f64>,
    pub pressure: Vec<f64>,
    pub pam_torque: Vec<f64>,
    /// Filtered envelopes (fraction of MVC).
    pub biceps: Vec<f64>,
    pub triceps: Vec<f64>,
}

impl TrialLog {
    /// Largest |q − q_ref| during the trial as a percentage of the shown excursion.
    pub fn max_tracking_error_pct(&self, excursion: f64) -> f64 {
        let e = self.q.iter().zip(&self.q_ref).map(|(q, r)| (q - r).abs()).fold(0.0, f64::max);
        100.0 * e / excursion
    }
}

/// What the user carries from one trial to the next.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct UserMemory {
    /// Expected assistance torque at each integration step of a trial (N·m).
    pub assist: Vec<f64>,
    /// Extra co-contraction from the tracking error of recent trials.
    pub cocontraction: f64,
    /// The assistance torque felt in the last trial, at each integration step (N·m): what the
    /// next trial's assistance is compared with to judge its consistency.
    #[serde(default)]
    pub last_felt: Vec<f64>,
    /// The adaptation rate applied after the last trial.
    #[serde(default)]
    pub last_rate: f64,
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
}

/// Integration steps per EMG sample.
fn emg_stride(params: &ExoParams) -> usize {
    ((1.0 / EMG_RATE_HZ) / params.dt_sim).round().max(1.0) as usize
}

fn delay_steps(seconds: f64, dt: f64) -> usize {
    (seconds / dt).round() as usize
}

impl ExoSim {
    /// A simulator of `task` with validated `params`; the MVC calibration (3 s maximal
    /// isometric contractions of each muscle at 90°) draws its noise from `calibration_seed`.
    pub fn new(params: ExoParams, task: ExoTask, calibration_seed: u64) -> Result<Self> {
        params.validate()?;
        task.validate(&params, "task")?;
        let mvc = calibrate_mvc(&params, calibration_seed)?;
        Ok(Self { params, task, mvc, memory: UserMemory::default(), last_log: None, previous_control_in_state: false })
    }

    fn state(&self, q: f64, qd: f64, emg: &[f64], previous: f64) -> Vec<f64> {
        let mut x = vec![q, qd, emg[0], emg[1]];
        if self.previous_control_in_state {
            x.push(previous);
        }
        x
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

/// The rate at which the user adopts the assistance `felt` in a trial, given the assistance
/// of the trial before (`previous`, empty for a user who has felt none: the user's prior is
/// no assistance). See [`crate::params::UserController::assist_rate`].
pub fn adaptation_rate(c: &crate::params::UserController, felt: &[f64], previous: &[f64]) -> f64 {
    let prev = |i: usize| previous.get(i).copied().unwrap_or(0.0);
    let change: f64 = felt.iter().enumerate().map(|(i, o)| (o - prev(i)).powi(2)).sum();
    let size: f64 = felt.iter().map(|o| o * o).sum::<f64>() + (0..felt.len()).map(|i| prev(i).powi(2)).sum::<f64>();
    // Without assistance in either trial there is nothing to adapt to.
    let rho = if size > 1e-9 { change / size } else { 0.0 };
    c.assist_rate * (-(rho / c.assist_consistency).powi(2)).exp()
}

/// Runs one muscle at maximal excitation for 3 s and processes its EMG: the MVC value.
fn calibrate_mvc(params: &ExoParams, seed: u64) -> Result<[f64; 2]> {
    let mut rng = StdRng::seed_from_u64(seed);
    let window = (CONTROL_PERIOD * EMG_RATE_HZ).round() as usize;
    let mut out = [0.0; 2];
    for value in &mut out {
        let raw = isometric_emg(params, &|_| 1.0, 3.0, 0.0, &mut rng);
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

/// An Ornstein–Uhlenbeck step of unit stationary variance.
fn ou_step(x: f64, tau: f64, dt: f64, rng: &mut StdRng) -> f64 {
    let r = (-dt / tau).exp();
    r * x + (1.0 - r * r).sqrt() * standard_normal(rng)
}

/// One raw surface-EMG sample: an amplitude-modulated Gaussian carrier with drift, plus the
/// amplifier's noise floor.
fn emg_sample(params: &ExoParams, activation: f64, drift: f64, rng: &mut StdRng) -> f64 {
    let sigma = emg_amplitude(&params.muscles, activation) * (1.0 + params.emg.drift * drift).max(0.0);
    sigma * standard_normal(rng) + params.emg.floor * standard_normal(rng)
}

/// Past values at integration-step resolution, for delayed feedback.
struct History {
    buf: VecDeque<[f64; 5]>,
}

impl History {
    fn new(len: usize, rest: [f64; 5]) -> Self {
        Self { buf: VecDeque::from(vec![rest; len + 1]) }
    }
    fn push(&mut self, v: [f64; 5]) {
        self.buf.pop_front();
        self.buf.push_back(v);
    }
    /// The value `steps` integration steps ago.
    fn ago(&self, steps: usize) -> [f64; 5] {
        self.buf[self.buf.len() - 1 - steps.min(self.buf.len() - 1)]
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
        let p = self.params.clone();
        let dt = p.dt_sim;
        let per_period = delay_steps(CONTROL_PERIOD, dt);
        let stride = emg_stride(&p);
        let window = per_period / stride;
        let n_trial = steps * per_period;
        let n_pre = delay_steps(PRE_ROLL, dt);
        if self.memory.assist.len() != n_trial {
            self.memory.assist.resize(n_trial, 0.0);
        }
        let (d_vis, d_ref) = (delay_steps(p.controller.visual_delay, dt), delay_steps(p.controller.reflex_delay, dt));
        let d_em = delay_steps(p.muscles.em_delay, dt);
        let d_lead = delay_steps(p.controller.anticipation, dt);
        let start = p.reference.start_rad;
        let inertia = self.inertia();

        let mut q = start;
        let mut qd = 0.0;
        let c0 = p.controller.cocontraction + self.memory.cocontraction;
        let mut act = [c0, c0];
        let mut act_hist: VecDeque<[f64; 2]> = VecDeque::from(vec![act; d_em + 1]);
        let mut hist = History::new(d_vis.max(d_ref), [start, 0.0, start, 0.0, 0.0]);
        let mut pamst = PamState::vented(delay_steps(p.pam.valve_delay, dt));
        let mut supervisor = Supervisor::new(&p.safety, dt);
        let mut pipe = EmgPipeline::new(EMG_RATE_HZ, window, self.mvc.to_vec())?;
        let rest_level = [emg_amplitude(&p.muscles, c0) * 0.798, emg_amplitude(&p.muscles, c0) * 0.798];
        pipe.settle(&rest_level);
        // The device's velocity estimate: the encoder's velocity through a low-pass filter.
        let mut velocity_filter = Butterworth2::low_pass(p.exo.velocity_cutoff_hz, 1.0 / dt);
        velocity_filter.settle(0.0);
        let mut qd_measured = 0.0;
        let mut drift = [standard_normal(rng), standard_normal(rng)];
        let mut noise = [0.0; 2];

        let mut log = TrialLog::default();
        let mut observed_assist = vec![0.0; n_trial];
        let mut states = Vec::with_capacity(steps + 1);
        let mut controls = Vec::with_capacity(steps);
        let mut emg_state = vec![0.0, 0.0];
        let mut request = 0.0;
        let mut applied = 0.0;
        let mut sq_err = 0.0;

        for i in 0..(n_pre + n_trial) {
            let in_trial = i >= n_pre;
            let k = i.saturating_sub(n_pre);
            if in_trial && k % per_period == 0 {
                if k == 0 {
                    // The pre-roll's last window is the EMG of x_0.
                    states.push(self.state(q, qd_measured, &emg_state, 0.0));
                }
                let x = DVector::from_column_slice(states.last().expect("x_t was recorded"));
                let u = controller.control(k / per_period, &x);
                request = u[0];
                // The trajectory records what the supervisor let through, not the request:
                // a model learns from pressures that happened.
                applied = supervisor.target(request);
                controls.push(vec![applied]);
            }
            let t = if in_trial { k as f64 * dt } else { -1.0 };
            let (qr, qdr, _) = reference(&p.reference, self.task.amplitude_rad, t);
            // The feedforward is planned ahead by the neuromechanical delay.
            let lead = if in_trial { t + p.controller.anticipation } else { t };
            let (qf, qdf, qddf) = reference(&p.reference, self.task.amplitude_rad, lead);
            let lead_k = (k + d_lead).min(n_trial - 1);
            let expected = if in_trial { self.memory.assist[lead_k] } else { 0.0 };

            // The user's command: internal model of arm, load and expected assistance, plus
            // delayed visual and reflex feedback, allocated to the two muscle groups.
            let vis = hist.ago(d_vis);
            let refl = hist.ago(d_ref);
            let tau_ff = inertia * qddf + p.body.damping * qdf + self.gravity(qf) - passive_torque(&p.body, qf)
                + p.exo.coulomb * (qdf / 0.05).tanh()
                - expected;
            let tau_des = tau_ff
                + p.controller.kp * (vis[2] - vis[0])
                + p.controller.kd * (vis[3] - vis[1])
                + p.controller.reflex_kp * (refl[2] - refl[0])
                + p.controller.reflex_kd * (refl[3] - refl[1]);
            let (cap_b, cap_t) = capacities(&p.muscles, qf, qdf);
            let surprise = (refl[4] - expected).abs() / (p.muscles.strength * p.muscles.extensor_max_torque);
            let c = c0 + p.controller.surprise_cocontraction * surprise;
            let net = tau_des - c * (cap_b - cap_t);
            if i % stride == 0 {
                noise = [standard_normal(rng), standard_normal(rng)];
            }
            let cv = p.controller.motor_noise;
            let e_b = ((c + net.max(0.0) / cap_b.max(1e-6)) * (1.0 + cv * noise[0])).clamp(0.0, 1.0);
            let e_t = ((c + (-net).max(0.0) / cap_t.max(1e-6)) * (1.0 + cv * noise[1])).clamp(0.0, 1.0);
            act = [activation_step(&p.muscles, act[0], e_b, dt), activation_step(&p.muscles, act[1], e_t, dt)];
            act_hist.pop_front();
            act_hist.push_back(act);
            let force_act = act_hist[0];

            // The exoskeleton's muscle, behind the supervisor.
            let cmd = if in_trial { supervisor.command(request) } else { supervisor.vent() };
            pamst.step(&p.pam, cmd, dt);
            let tau_pam = pam::torque(&p.pam, &p.body, pamst.pressure, q, qd);

            // Mechanics (semi-implicit Euler).
            let (cap_b_now, cap_t_now) = capacities(&p.muscles, q, qd);
            let (tau_b, tau_t) = (force_act[0] * cap_b_now, force_act[1] * cap_t_now);
            // Every active torque comes from an activation, so it shows in the EMG: the arm's
            // undelayed impedance is the muscles' force–velocity curve, its delayed one the
            // reflexes and the visual loop.
            let tau_h = tau_b - tau_t + passive_torque(&p.body, q);
            let limit = if q < p.body.q_min {
                p.body.limit_stiffness * (p.body.q_min - q) - p.body.limit_damping * qd
            } else if q > p.body.q_max {
                -p.body.limit_stiffness * (q - p.body.q_max) - p.body.limit_damping * qd
            } else {
                0.0
            };
            let qdd = (tau_h + tau_pam - self.gravity(q) - p.body.damping * qd - p.exo.coulomb * (qd / 0.05).tanh()
                + limit)
                / inertia;
            qd += qdd * dt;
            q += qd * dt;
            hist.push([q, qd, qr, qdr, tau_pam]);
            qd_measured = velocity_filter.step(qd);
            if in_trial {
                observed_assist[k] = tau_pam;
                sq_err += (q - qr).powi(2);
            }

            if i % stride == 0 {
                let raw: Vec<f64> = (0..2)
                    .map(|m| {
                        drift[m] = ou_step(drift[m], p.emg.drift_tau, stride as f64 * dt, rng);
                        emg_sample(&p, act[m], drift[m], rng)
                    })
                    .collect();
                if let Some(e) = pipe.push(&raw) {
                    emg_state = e;
                    if in_trial {
                        states.push(self.state(q, qd_measured, &emg_state, applied));
                    }
                }
                if in_trial {
                    let env = pipe.envelope();
                    log.t.push(t);
                    log.q.push(q);
                    log.q_ref.push(qr);
                    log.pressure.push(pamst.pressure);
                    log.pam_torque.push(tau_pam);
                    log.biceps.push(env[0]);
                    log.triceps.push(env[1]);
                }
            }
            if !(q.is_finite() && qd.is_finite()) {
                return Err(mtpilco_core::Error::NotFinite { what: format!("exo simulation at t = {t:.3} s") });
            }
        }

        // Trial-to-trial adaptation: the expected assistance moves toward what was felt, as
        // fast as the felt assistance was consistent with the previous trial's; tracking
        // errors raise co-contraction, which decays when tracking is good.
        let rate = adaptation_rate(&p.controller, &observed_assist, &self.memory.last_felt);
        for (e, o) in self.memory.assist.iter_mut().zip(&observed_assist) {
            *e += rate * (o - *e);
        }
        self.memory.last_felt = observed_assist;
        self.memory.last_rate = rate;
        let rms = (sq_err / n_trial.max(1) as f64).sqrt();
        // 0.3 of the carried co-contraction is kept per trial (0.5 before: a strategy's first
        // meetings then cost for 5–6 trials; see `UserController::error_cocontraction`).
        self.memory.cocontraction = 0.3 * self.memory.cocontraction + p.controller.error_cocontraction * rms;
        self.last_log = Some(log);
        Ok(Trajectory { states, controls, dt: CONTROL_PERIOD })
    }
}
