//! One trial of the simulated user, arm and muscle, stepped one 20 ms device tick at a time
//! (`TrialPlant`): the body's and the muscles' physics, the user's tracking controller within
//! the trial, the sensors, and the fine log of the trial.

use crate::emg::{Butterworth2, EMG_RATE_HZ};
use crate::trial::reference::reference;
use crate::trial::task::ExoTask;
use crate::trial::{TICK, TickSample};
use crate::user::pam::{self, PamState};
use crate::user::params::{ExoParams, in_range};
use crate::user::physiology::{activation_step, capacities, emg_amplitude, impedance_factors, passive_torque};
use mtpilco_core::Result;
use mtpilco_core::system::standard_normal;
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Gravitational acceleration (m/s²).
pub(super) const G: f64 = 9.81;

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

/// Integration steps per EMG sample.
pub(super) fn emg_stride(params: &ExoParams) -> usize {
    ((1.0 / EMG_RATE_HZ) / params.dt_sim).round().max(1.0) as usize
}

pub(super) fn delay_steps(seconds: f64, dt: f64) -> usize {
    (seconds / dt).round() as usize
}

/// An Ornstein–Uhlenbeck step of unit stationary variance.
pub(super) fn ou_step(x: f64, tau: f64, dt: f64, rng: &mut StdRng) -> f64 {
    let r = (-dt / tau).exp();
    r * x + (1.0 - r * r).sqrt() * standard_normal(rng)
}

/// One raw surface-EMG sample: an amplitude-modulated Gaussian carrier with drift, plus the
/// amplifier's noise floor.
pub(super) fn emg_sample(params: &ExoParams, activation: f64, drift: f64, rng: &mut StdRng) -> f64 {
    let sigma = emg_amplitude(&params.muscles, activation) * (1.0 + params.emg.drift * drift).max(0.0);
    sigma * standard_normal(rng) + params.emg.floor * standard_normal(rng)
}

/// Past values at integration-step resolution, for delayed feedback.
pub(super) struct History {
    buf: VecDeque<[f64; 5]>,
}

impl History {
    pub(super) fn new(len: usize, rest: [f64; 5]) -> Self {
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
pub(super) fn tick_steps(params: &ExoParams) -> usize {
    delay_steps(TICK, params.dt_sim)
}

/// One trial of the simulated user, arm and muscle, stepped one 20 ms device tick at a time:
/// what a device would measure, given the valve target it is sent. The simulator's host loop
/// and the device emulator both drive it, so a trial on either is the same physics.
pub struct TrialPlant {
    pub(super) p: ExoParams,
    pub(super) task: ExoTask,
    /// The user's expected assistance at each integration step (N·m), as carried in.
    pub(super) expected: Vec<f64>,
    /// The V-rule's added excitations at each integration step, as carried in.
    pub(super) added: Vec<[f64; 2]>,
    /// The biceps' stretch against the plan, q_plan − q, at each integration step (rad).
    pub(super) stretch: Vec<f64>,
    pub(super) rng: StdRng,
    /// Integration step since the start of the pre-roll.
    pub(super) i: usize,
    pub(super) n_pre: usize,
    pub(super) n_trial: usize,
    pub(super) stride: usize,
    pub(super) d_vis: usize,
    pub(super) d_ref: usize,
    pub(super) d_lead: usize,
    pub(super) inertia: f64,
    pub(super) q: f64,
    pub(super) qd: f64,
    pub(super) c0: f64,
    pub(super) act: [f64; 2],
    pub(super) act_hist: VecDeque<[f64; 2]>,
    pub(super) hist: History,
    pub(super) pam: PamState,
    pub(super) valve: ValveStage,
    pub(super) velocity_filter: Butterworth2,
    pub(super) qd_measured: f64,
    /// A torque pulse an experimenter applies to the arm (validation only; none in trials).
    pub(super) probe: Option<TorquePulse>,
    /// The unexpected assistance torque felt at the last step (N·m) and how much it has
    /// changed lately (see [`crate::user::params::UserController::surprise_time_constant`]).
    pub(super) last_unexpected: f64,
    pub(super) unpredictability: f64,
    pub(super) drift: [f64; 2],
    pub(super) noise: [f64; 2],
    pub(super) observed_assist: Vec<f64>,
    pub(super) log: TrialLog,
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
}
