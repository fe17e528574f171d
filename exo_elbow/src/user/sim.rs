//! The simulated user + exoskeleton as a [`System`]: rigid elbow and exo link with the
//! hand-held load, the user's two muscle groups driven by a tracking controller (internal
//! model with the expected assistance, delayed visual and reflex feedback, co-contraction)
//! that adapts from trial to trial, one PAM behind the safety supervisor, and surface EMG
//! through the paper's processing chain. State every control period: x = [q, q̇, E_b, E_t].

use crate::device::host::{SimulatedDevice, host_trial};
use crate::device::pam::{self, PamState};
use crate::device::supervisor::{ArmPermit, SafetySupervisor};
use crate::emg::{Butterworth2, EMG_RATE_HZ, mvc_from_recording};
use crate::user::params::{ExoParams, in_range};
use crate::user::physiology::{activation_step, capacities, emg_amplitude, impedance_factors, passive_torque};
use crate::user::reference::{reference, shown_excursion};
use mtpilco_core::Result;
use mtpilco_core::error::Checked;
use mtpilco_core::system::{Controller, System, Trajectory, standard_normal};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Gravitational acceleration (m/s²).
const G: f64 = 9.81;
/// Control period of the assistive strategy (s).
pub const CONTROL_PERIOD: f64 = 0.2;
/// Rest before each trial, so that the EMG filters start settled (s).
const PRE_ROLL: f64 = 1.0;
/// The device's tick: one sensor batch and one valve command (s).
pub const TICK: f64 = 0.02;

/// Ticks of rest before every trial.
pub fn pre_roll_ticks() -> usize {
    (PRE_ROLL / TICK).round() as usize
}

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

    /// The task as a trial's mark carries it to a device (1 g, 1 µrad): what the simulated
    /// user does, on the simulator as on the emulated device.
    pub fn as_marked(&self) -> Self {
        use crate::device::protocol::{amplitude_from_wire, amplitude_to_wire, load_from_wire, load_to_wire};
        Self {
            load_kg: load_from_wire(load_to_wire(self.load_kg)),
            amplitude_rad: amplitude_from_wire(amplitude_to_wire(self.amplitude_rad)),
        }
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
    /// Muscle activations [biceps, triceps] (0–1).
    #[serde(default)]
    pub activation: Vec<[f64; 2]>,
    /// The muscles' active torques [flexors, extensors] (N·m, both ≥ 0).
    #[serde(default)]
    pub muscle_torque: Vec<[f64; 2]>,
    /// The torque the experimenter's probe applied (N·m, flexing positive).
    #[serde(default)]
    pub probe_torque: Vec<f64>,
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
            .map(|x| crate::device::protocol::emg_from_wire(crate::device::protocol::emg_to_wire(x)))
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

/// Integration steps per 20 ms device tick.
fn tick_steps(params: &ExoParams) -> usize {
    delay_steps(TICK, params.dt_sim)
}

/// One trial of the simulated user, arm and muscle, stepped one 20 ms device tick at a time:
/// what a device would measure, given the valve target it is sent. The simulator's host loop
/// and the device emulator both drive it, so a trial on either is the same physics.
pub struct TrialPlant {
    p: ExoParams,
    task: ExoTask,
    /// The user's expected assistance at each integration step (N·m), as carried in.
    expected: Vec<f64>,
    /// The V-rule's added excitations at each integration step, as carried in.
    added: Vec<[f64; 2]>,
    /// The biceps' stretch against the plan, q_plan − q, at each integration step (rad).
    stretch: Vec<f64>,
    rng: StdRng,
    /// Integration step since the start of the pre-roll.
    i: usize,
    n_pre: usize,
    n_trial: usize,
    stride: usize,
    d_vis: usize,
    d_ref: usize,
    d_lead: usize,
    inertia: f64,
    q: f64,
    qd: f64,
    c0: f64,
    act: [f64; 2],
    act_hist: VecDeque<[f64; 2]>,
    hist: History,
    pam: PamState,
    valve: ValveStage,
    velocity_filter: Butterworth2,
    qd_measured: f64,
    /// A torque pulse an experimenter applies to the arm (validation only; none in trials).
    probe: Option<TorquePulse>,
    /// The unexpected assistance torque felt at the last step (N·m) and how much it has
    /// changed lately (see [`crate::user::params::UserController::surprise_time_constant`]).
    last_unexpected: f64,
    unpredictability: f64,
    drift: [f64; 2],
    noise: [f64; 2],
    observed_assist: Vec<f64>,
    log: TrialLog,
}

/// A torque pulse on the forearm: `torque` N·m (flexing positive) from `start` s into the
/// trial for `duration` s, the perturbation by which stiffness is measured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TorquePulse {
    pub start: f64,
    pub duration: f64,
    pub torque: f64,
}

impl TorquePulse {
    fn torque_at(&self, t: f64) -> f64 {
        if t >= self.start && t < self.start + self.duration { self.torque } else { 0.0 }
    }
}

/// EMG samples one tick can carry: its own five, and as many again that came late with it (a
/// backlog from a late batch is then taken up at the next tick, not carried to the trial's end).
pub const TICK_EMG_CAPACITY: usize = 10;

/// What the device measures over one tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TickSample {
    /// Raw EMG (mV), biceps and triceps, at 250 Hz: the first `emg_count` (at most
    /// [`TICK_EMG_CAPACITY`]).
    pub emg: [[f64; 2]; TICK_EMG_CAPACITY],
    /// Joint angle (rad) and filtered velocity (rad/s) measured with each EMG sample: a state
    /// recorded at a sample takes these, in whichever tick its batch came.
    pub emg_motion: [[f64; 2]; TICK_EMG_CAPACITY],
    pub emg_count: usize,
    /// Joint angle (rad) and the device's filtered velocity (rad/s): the newest measured.
    pub angle: f64,
    pub velocity: f64,
    /// Pressure in the muscle at the end of the tick (MPa).
    pub pressure: f64,
}

impl TickSample {
    /// No EMG yet; the arm at `angle` (rad) moving at `velocity` (rad/s), the muscle at
    /// `pressure` (MPa).
    pub fn at(angle: f64, velocity: f64, pressure: f64) -> Self {
        let none = [[0.0; 2]; TICK_EMG_CAPACITY];
        Self { emg: none, emg_motion: none, emg_count: 0, angle, velocity, pressure }
    }

    /// Appends an EMG sample and the angle and velocity measured with it (beyond the capacity
    /// it is counted, not kept).
    pub fn push_emg(&mut self, raw: [f64; 2], motion: [f64; 2]) {
        if self.emg_count < TICK_EMG_CAPACITY {
            self.emg[self.emg_count] = raw;
            self.emg_motion[self.emg_count] = motion;
        }
        self.emg_count += 1;
    }

    /// The EMG samples the tick carried, in order.
    pub fn emg_samples(&self) -> &[[f64; 2]] {
        emg_prefix(&self.emg, self.emg_count)
    }
}

/// The first `count` of a tick's EMG slots (all of them beyond the capacity).
pub fn emg_prefix(emg: &[[f64; 2]; TICK_EMG_CAPACITY], count: usize) -> &[[f64; 2]] {
    &emg[..count.min(TICK_EMG_CAPACITY)]
}

/// The firmware's last stage before the valve: its own clamp and a fine slew at the
/// integration rate, so a coarse 50 Hz target reaches the valve as a ramp.
#[derive(Clone, Debug)]
pub struct ValveStage {
    cap: f64,
    max_step: f64,
    last: f64,
}

impl ValveStage {
    /// Clamp at `cap` (MPa), slew `slew` (MPa/s), for steps of `dt` (s).
    pub fn new(cap: f64, slew: f64, dt: f64) -> Self {
        Self { cap, max_step: slew * dt, last: 0.0 }
    }
    /// The valve set point this step for the target `target` (0 for anything not a number).
    pub fn step(&mut self, target: f64) -> f64 {
        let t = if target.is_finite() { target.clamp(0.0, self.cap) } else { 0.0 };
        self.last = t.clamp(self.last - self.max_step, self.last + self.max_step);
        self.last
    }
    /// Vents at once (the dump valve).
    pub fn vent(&mut self) {
        self.last = 0.0;
    }
}

impl ExoSim {
    /// Starts a trial of `steps` control periods whose noise comes from `noise_seed`: the plant
    /// first runs `PRE_ROLL` seconds at rest ([`TrialPlant::pre_roll_ticks`]), then the trial.
    pub fn begin_trial(&mut self, steps: usize, noise_seed: u64) -> Result<TrialPlant> {
        let p = self.params.clone();
        let dt = p.dt_sim;
        let stride = emg_stride(&p);
        if !tick_steps(&p).is_multiple_of(stride) || tick_steps(&p) / stride != crate::device::protocol::BATCH_SAMPLES {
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

impl TrialPlant {
    /// Ticks of rest before the trial proper.
    pub fn pre_roll_ticks(&self) -> usize {
        self.n_pre / tick_steps(&self.p)
    }
    /// Ticks of the trial proper.
    pub fn trial_ticks(&self) -> usize {
        self.n_trial / tick_steps(&self.p)
    }

    /// What the device reads before the first tick: the arm at rest, no EMG yet.
    pub fn at_rest(&self) -> TickSample {
        TickSample::at(self.q, self.qd_measured, self.pam.pressure)
    }

    /// Advances one 20 ms tick with the valve driven toward `valve` (MPa; `vent` opens the
    /// dump valve): the samples the device measures meanwhile.
    pub fn tick(&mut self, valve: f64, vent: bool) -> Result<TickSample> {
        let mut out = TickSample::at(self.q, 0.0, 0.0);
        for _ in 0..tick_steps(&self.p) {
            if vent {
                self.valve.vent();
            }
            let cmd = if vent { 0.0 } else { self.valve.step(valve) };
            if let Some(raw) = self.step(cmd)? {
                out.push_emg(raw, [self.q, self.qd_measured]);
                out.angle = self.q;
                out.velocity = self.qd_measured;
            }
        }
        out.pressure = self.pam.pressure;
        Ok(out)
    }

    /// One integration step with valve set point `cmd`; the raw EMG when a sample is taken.
    fn step(&mut self, cmd: f64) -> Result<Option<[f64; 2]>> {
        let p = &self.p;
        let dt = p.dt_sim;
        let i = self.i;
        self.i += 1;
        let in_trial = i >= self.n_pre;
        let k = i.saturating_sub(self.n_pre);
        if in_trial && k >= self.n_trial {
            return Err(mtpilco_core::Error::Invalid {
                what: "exo simulation".into(),
                reason: "ticked past the end of the trial".into(),
            });
        }
        let t = if in_trial { k as f64 * dt } else { -1.0 };
        let (qr, qdr, _) = reference(&p.reference, self.task.amplitude_rad, t);
        // The user's plan runs `plan_lag` behind the reference; the feedforward is planned
        // ahead of it by the neuromechanical delay.
        let plan = if in_trial { t - p.controller.plan_lag } else { t };
        let (qp, qdp, _) = reference(&p.reference, self.task.amplitude_rad, plan);
        let lead = if in_trial { plan + p.controller.anticipation } else { t };
        let (qf, qdf, qddf) = reference(&p.reference, self.task.amplitude_rad, lead);
        let lead_k = (k + self.d_lead).min(self.n_trial - 1);
        let (expected, added) = if in_trial { (self.expected[lead_k], self.added[lead_k]) } else { (0.0, [0.0; 2]) };

        // The user's command: internal model of arm, load and expected assistance, plus
        // delayed visual and reflex feedback, allocated to the two muscle groups.
        let vis = self.hist.ago(self.d_vis);
        let refl = self.hist.ago(self.d_ref);
        // The assistance the user expected when the torque the reflexes now feel was applied.
        let expected_felt = if in_trial && k >= self.d_ref { self.expected[k - self.d_ref] } else { 0.0 };
        let tau_ff = self.inertia * qddf + p.body.damping * qdf + self.task.gravity(p, qf)
            - passive_torque(&p.body, qf)
            + p.exo.coulomb * (qdf / 0.05).tanh()
            - expected;
        let tau_des = tau_ff
            + p.controller.kp * (vis[2] - vis[0])
            + p.controller.kd * (vis[3] - vis[1])
            + p.controller.reflex_kp * (refl[2] - refl[0])
            + p.controller.reflex_kd * (refl[3] - refl[1])
            - p.controller.reflex_load_gain * (refl[4] - expected_felt);
        let (cap_b, cap_t) = capacities(&p.muscles, qf, qdf);
        // How unpredictable the assistance has been lately: every change of the unexpected
        // torque adds to it (per extensor peak torque), and it fades.
        let unexpected = refl[4] - expected_felt;
        let change = (unexpected - self.last_unexpected).abs() / (p.muscles.strength * p.muscles.extensor_max_torque);
        self.last_unexpected = unexpected;
        self.unpredictability = self.unpredictability * (-dt / p.controller.surprise_time_constant).exp() + change;
        let surprise = self.unpredictability;
        let c = self.c0 + p.controller.surprise_cocontraction * surprise;
        let net = tau_des - c * (cap_b - cap_t);
        if i.is_multiple_of(self.stride) {
            self.noise = [standard_normal(&mut self.rng), standard_normal(&mut self.rng)];
        }
        let cv = p.controller.motor_noise;
        let e_b = ((c + added[0] + net.max(0.0) / cap_b.max(1e-6)) * (1.0 + cv * self.noise[0])).clamp(0.0, 1.0);
        let e_t = ((c + added[1] + (-net).max(0.0) / cap_t.max(1e-6)) * (1.0 + cv * self.noise[1])).clamp(0.0, 1.0);
        self.act =
            [activation_step(&p.muscles, self.act[0], e_b, dt), activation_step(&p.muscles, self.act[1], e_t, dt)];
        self.act_hist.pop_front();
        self.act_hist.push_back(self.act);
        let force_act = self.act_hist[0];

        // The exoskeleton's muscle.
        self.pam.step(&p.pam, cmd, dt);
        let (q, qd) = (self.q, self.qd);
        let tau_pam = pam::torque(&p.pam, &p.body, self.pam.pressure, q, qd);

        // Mechanics (semi-implicit Euler).
        let (cap_b_now, cap_t_now) = capacities(&p.muscles, q, qd);
        let (imp_b, imp_t) = impedance_factors(&p.muscles, q - qp, qd - qdp);
        let (tau_b, tau_t) = (force_act[0] * cap_b_now * imp_b, force_act[1] * cap_t_now * imp_t);
        // Every active torque comes from an activation, so it shows in the EMG: the arm's
        // undelayed impedance is each muscle's short-range stiffness and its force–velocity
        // curve, its delayed one the reflexes and the visual loop.
        let tau_h = tau_b - tau_t + passive_torque(&p.body, q);
        let limit = if q < p.body.q_min {
            p.body.limit_stiffness * (p.body.q_min - q) - p.body.limit_damping * qd
        } else if q > p.body.q_max {
            -p.body.limit_stiffness * (q - p.body.q_max) - p.body.limit_damping * qd
        } else {
            0.0
        };
        let probe = self.probe.map_or(0.0, |pr| pr.torque_at(t));
        let qdd = (tau_h + tau_pam + probe
            - self.task.gravity(p, q)
            - p.body.damping * qd
            - p.exo.coulomb * (qd / 0.05).tanh()
            + limit)
            / self.inertia;
        self.qd += qdd * dt;
        self.q += self.qd * dt;
        self.hist.push([self.q, self.qd, qr, qdr, tau_pam]);
        self.qd_measured = self.velocity_filter.step(self.qd);
        if in_trial {
            self.observed_assist[k] = tau_pam;
            self.stretch[k] = qp - self.q;
        }
        if !(self.q.is_finite() && self.qd.is_finite()) {
            return Err(mtpilco_core::Error::NotFinite { what: format!("exo simulation at t = {t:.3} s") });
        }
        if !i.is_multiple_of(self.stride) {
            return Ok(None);
        }
        let mut raw = [0.0; 2];
        for (m, r) in raw.iter_mut().enumerate() {
            self.drift[m] = ou_step(self.drift[m], p.emg.drift_tau, self.stride as f64 * dt, &mut self.rng);
            *r = emg_sample(p, self.act[m], self.drift[m], &mut self.rng);
        }
        if in_trial {
            self.log.t.push(t);
            self.log.q.push(self.q);
            self.log.q_ref.push(qr);
            self.log.pressure.push(self.pam.pressure);
            self.log.pam_torque.push(tau_pam);
            self.log.activation.push(self.act);
            self.log.muscle_torque.push([tau_b, tau_t]);
            self.log.probe_torque.push(probe);
        }
        Ok(Some(raw))
    }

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
