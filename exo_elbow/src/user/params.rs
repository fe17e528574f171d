//! Parameters of the simulated user and exoskeleton (values and sources:
//! `exo-sim-model.md` §9 of the design notes), user presets, and their validation.
//!
//! Angle convention: q is the elbow flexion angle of the exoskeleton joint in rad, 0 = forearm
//! hanging (full extension), gravity acting with the upper arm vertical. The reference on the
//! monitor rises from `reference.start_rad` by `display_gain · A` and returns (A = the
//! paper's amplitude). The paper's largest amplitude, 11π/12 rad, exceeds the anatomical range
//! (≈ 2.5 rad), so the display maps the task's amplitude to the joint with gain 0.8 by default:
//! every paper amplitude (7π/12 … 11π/12) then stays within [q_min, q_max] = [0, 2.5] rad.
//! Tracking errors are reported relative to the excursion actually shown, so they are the same
//! percentages whatever the gain.

use mtpilco_core::error::{Checked, Validate};
use mtpilco_core::{Error, Result};
use serde::{Deserialize, Serialize};

/// Everything the simulator needs, grouped as in the model notes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExoParams {
    /// Integration step (s); at most 1 ms.
    pub dt_sim: f64,
    pub body: Body,
    pub exo: Exo,
    pub muscles: Muscles,
    pub controller: UserController,
    pub emg: EmgNoise,
    pub pam: Pam,
    pub safety: Safety,
    pub reference: Reference,
}

/// The user's forearm and elbow joint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Body {
    pub forearm_mass_kg: f64,
    pub forearm_com_m: f64,
    /// Forearm + hand inertia about the elbow (kg·m²).
    pub forearm_inertia: f64,
    /// Viscous joint damping (N·m·s/rad).
    pub damping: f64,
    /// Range of motion (rad); outside it a stiff spring-damper pushes back.
    pub q_min: f64,
    pub q_max: f64,
    pub limit_stiffness: f64,
    pub limit_damping: f64,
    /// Distance of the hand-held load from the elbow (m).
    pub load_radius_m: f64,
}

/// The exoskeleton link (the paper: 0.4 m, 1.7 kg).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Exo {
    pub mass_kg: f64,
    pub com_m: f64,
    pub inertia: f64,
    /// Bearing Coulomb friction (N·m).
    pub coulomb: f64,
    /// Cut-off of the low-pass filter on the encoder velocity that the state reports (Hz).
    pub velocity_cutoff_hz: f64,
}

/// The two lumped muscle groups (flexors, extensors).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Muscles {
    /// Peak isometric torques (N·m).
    pub flexor_max_torque: f64,
    pub extensor_max_torque: f64,
    /// Per-subject strength factor (1 = average adult male).
    pub strength: f64,
    /// Maximum shortening velocity of the joint (rad/s) in the force–velocity curve.
    pub omega_max: f64,
    /// Activation and deactivation time constants (s).
    pub tau_act: f64,
    pub tau_deact: f64,
    /// Electromechanical delay between EMG and force (s).
    pub em_delay: f64,
    /// Shape factor A of the EMG–activation curve (−3 < A < 0; Lloyd & Besier).
    pub emg_shape: f64,
}

/// The user's tracking controller and its trial-to-trial adaptation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UserController {
    /// Visual feedback gains (N·m/rad, N·m·s/rad) and delay (s).
    pub kp: f64,
    pub kd: f64,
    pub visual_delay: f64,
    /// How far ahead the feedforward command is planned (s): the neuromechanical delay the
    /// internal model compensates (a departure from §9, see the default).
    pub anticipation: f64,
    /// Reflex feedback gains and delay (s).
    pub reflex_kp: f64,
    pub reflex_kd: f64,
    pub reflex_delay: f64,
    /// Baseline co-contraction (fraction of maximal excitation).
    pub cocontraction: f64,
    /// Extra co-contraction per N·m of assistance the user did not expect (per extensor
    /// peak torque): unpredictable assistance costs effort.
    pub surprise_cocontraction: f64,
    /// Extra co-contraction per rad of RMS tracking error in the previous trial.
    pub error_cocontraction: f64,
    /// How much of the difference between the felt and the expected assistance the user
    /// adopts after trials whose assistance was consistent: τ̂ ← τ̂ + r·(τ_felt − τ̂) with
    /// r = `assist_rate` · m, m the consistency memory (below), fed by each trial's
    /// consistency c = exp(−(ρ/`assist_consistency`)²), ρ = Σ(τ_i − τ_{i−1})² / (Σ τ_i² +
    /// Σ τ_{i−1}²) the relative trial-to-trial change of the felt assistance (0 = the same,
    /// 1 = unrelated or newly switched on). People adapt fast to a consistent perturbation and
    /// little to a variable one (Burge, Ernst & Banks 2008), and their sensitivity to errors
    /// grows with a history of consistent errors and falls with a switching one (Herzfeld et
    /// al. 2014), so the exploration's random pressures barely enter the expectation while a
    /// strategy met trial after trial is adopted within a few trials.
    pub assist_rate: f64,
    /// ρ at which a trial's consistency falls to 1/e.
    pub assist_consistency: f64,
    /// How fast the consistency memory follows each trial's consistency: m ← m + k·(c − m),
    /// from m = 0 for a user who has felt no assistance (Herzfeld et al.'s memory of errors).
    pub assist_memory: f64,
    /// Coefficient of variation of the motor noise on the excitations.
    pub motor_noise: f64,
}

/// Surface-EMG generation noise.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EmgNoise {
    /// Amplifier noise floor (fraction of the MVC amplitude).
    pub floor: f64,
    /// Relative amplitude drift (electrodes, fatigue) and its time constant (s).
    pub drift: f64,
    pub drift_tau: f64,
}

/// The pneumatic artificial muscle (Tondu–Lopez static model, DMSP-20-like).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Pam {
    pub radius_m: f64,
    pub braid_angle_deg: f64,
    pub k: f64,
    /// Pressure below which the bladder does not pull (MPa).
    pub dead_pressure: f64,
    pub rest_length_m: f64,
    /// How the muscle acts on the joint: a cable on a pulley, or a lever (cable from the upper-arm
    /// frame to the forearm link) whose moment arm grows with flexion.
    pub mount: Mount,
    pub pulley_radius_m: f64,
    /// Lever mount: attachment distances from the elbow on the upper arm and on the forearm (m).
    pub lever_upper_m: f64,
    pub lever_forearm_m: f64,
    /// Contraction at full extension.
    pub pre_contraction: f64,
    /// Pressure time constants when filling and exhausting (s) and the valve delay (s).
    pub tau_fill: f64,
    pub tau_exhaust: f64,
    pub valve_delay: f64,
    /// Braid friction as a fraction of the static force.
    pub friction: f64,
}

/// How the PAM acts on the elbow.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mount {
    Pulley,
    Lever,
}

/// Limits that no command can exceed (the supervisor applies them).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Safety {
    /// Pressure limit (MPa); the paper's 0.8.
    pub pressure_limit: f64,
    /// Largest change of the commanded pressure per second (MPa/s).
    pub slew_limit: f64,
}

/// The reference shown on the monitor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Reference {
    /// Joint angle at the start and end of a trial (rad).
    pub start_rad: f64,
    /// Joint excursion per rad of task amplitude.
    pub display_gain: f64,
    /// Rise time of the min-jerk excursion (s); the return takes as long.
    pub rise_s: f64,
}

impl Default for ExoParams {
    fn default() -> Self {
        Self {
            dt_sim: 0.001,
            body: Body::default(),
            exo: Exo::default(),
            muscles: Muscles::default(),
            controller: UserController::default(),
            emg: EmgNoise::default(),
            pam: Pam::default(),
            safety: Safety::default(),
            reference: Reference::default(),
        }
    }
}

impl Default for Body {
    fn default() -> Self {
        Self {
            forearm_mass_kg: 1.55,
            forearm_com_m: 0.18,
            forearm_inertia: 0.070,
            damping: 0.2,
            q_min: 0.0,
            q_max: 2.5,
            // A bony end stop, not a soft spring: 50 N·m/rad and 1 N·m·s/rad (the values
            // before the supervisor wrapped the simulator) let a forearm dropped at the end of
            // a trial reach −16° of hyperextension (a frontier schedule, tests/exo_cli.rs),
            // which no elbow does; 500 / 5 stop it within a few degrees (ζ ≈ 0.3).
            limit_stiffness: 500.0,
            limit_damping: 5.0,
            load_radius_m: 0.32,
        }
    }
}

impl Default for Exo {
    fn default() -> Self {
        Self { mass_kg: 1.7, com_m: 0.2, inertia: 0.091, coulomb: 0.1, velocity_cutoff_hz: 5.0 }
    }
}

impl Default for Muscles {
    fn default() -> Self {
        Self {
            flexor_max_torque: 60.0,
            extensor_max_torque: 40.0,
            strength: 1.0,
            omega_max: 12.0,
            tau_act: 0.015,
            tau_deact: 0.050,
            em_delay: 0.04,
            emg_shape: -1.5,
        }
    }
}

impl Default for UserController {
    /// Model notes §9 where no validation target argued otherwise; each departure says
    /// which target did and what was measured (`mtpilco exo validate` prints the figures).
    fn default() -> Self {
        Self {
            // Visual PD 10 / 0.5 instead of §9's 40 / 3: with the 0.13 s visual delay the
            // spec's gains oscillate (unassisted max tracking error 16–18 % at 2.5 kg and
            // 31–32 % at 3.75 kg over 10 users, target 4–10 %); K_d 1 and 2 let the unloaded
            // arm ring at the end of the return (errors 10–17 %).
            kp: 10.0,
            kd: 0.5,
            visual_delay: 0.13,
            // §9 has no lead; without one the feedforward lags by the electromechanical
            // delay and activation (unassisted errors 12–20 %); 0.05 s ≈ the 0.04 s EMD
            // plus activation gives 4.0–4.8 % on the training tasks.
            anticipation: 0.05,
            // §9 gives no reflex gains ([D]); K_d 4 damps the unloaded landing best of 2–4.
            reflex_kp: 20.0,
            reflex_kd: 4.0,
            reflex_delay: 0.04,
            cocontraction: 0.04,
            // §3.3's extra co-contraction for unexpected assistance; 0.2 and more made an
            // unexpected +0.1 MPa push raise the biceps (target: lower by ≥ 2 %MVC).
            surprise_cocontraction: 0.1,
            // A simpler form of §3.1's V-shaped rule (error raises co-contraction, which
            // decays): 0.1 per rad of RMS error, 0.3 of it kept per trial (0.2 / 0.5 before:
            // a strategy's first meetings then cost for 5–6 trials, against Lenzi et al.'s
            // near-instant adaptation).
            error_cocontraction: 0.1,
            // §3.2's correction: the rate depends on consistency. 0.7 is the fast end of the
            // notes' forgetting range (f = 0.3). ρ between consecutive trials, measured on the
            // default user over 100 sessions of the bundled exploration: 2.5 kg p5 0.074 /
            // median 0.22, 3.75 kg p5 0.038 / median 0.14 (its pressures often at the
            // η·u_max clamp), trajectories p5 0.10–0.14; a learned strategy met again: median
            // 0.002, 90 % below 0.03. With ρ0 = 0.05 and no memory the odd consistent pair of
            // exploratory trials at 3.75 kg was adopted at up to 0.4, and the carried
            // expectation weighed 0.75 of the applied pressures (target ≤ 0.5); ρ0 = 0.025
            // with memory 0.3 gives 0.22–0.34 (100 sessions, seeds 1–4) while a repeated
            // strategy is still adopted within the familiarization trials (≥ 99 %).
            assist_rate: 0.7,
            assist_consistency: 0.025,
            assist_memory: 0.3,
            motor_noise: 0.05,
        }
    }
}

impl Default for EmgNoise {
    fn default() -> Self {
        Self { floor: 0.015, drift: 0.1, drift_tau: 1.0 }
    }
}

impl Default for Pam {
    fn default() -> Self {
        Self {
            radius_m: 0.010,
            braid_angle_deg: 25.3,
            k: 1.45,
            dead_pressure: 0.03,
            // Calibrated to the paper's settings (book: "Calibration"), not to any learning
            // result: model notes §9 put the muscle on a 3 cm pulley with L0 = 0.35 m, which
            // gives ≈ 18 N·m near extension at 0.3 MPa but ≈ 6 N·m at the top of the 2π/3
            // motion, where 2.5 kg needs 12–14 N·m, so u_max bound mid-motion on every task
            // and random exploratory pressures near extension threw the arm (tracking errors
            // of 20–40 %). A lever mount (cable from 0.28 m up the upper-arm frame to 0.065 m
            // along the forearm link) with a 0.5 m muscle (routed off the arm, as the group's
            // Bowden-cable exoskeletons do) delivers at 0.3 MPa at least the torque the η = 1
            // task (2.5 kg) needs in every control period (3.9 vs 3.7 N·m in the first,
            // 15.2 vs 12.1 at the top, 22.8 vs 12.2 mid-motion) and at most 3.9 N·m near
            // extension; the contraction stays below 0.24 over the range of motion.
            rest_length_m: 0.5,
            mount: Mount::Lever,
            pulley_radius_m: 0.03,
            lever_upper_m: 0.28,
            lever_forearm_m: 0.065,
            pre_contraction: 0.01,
            // §9's valve (τ_p 0.10 s, exhaust 1.3× slower, 0.02 s delay); an earlier version
            // ran it twice as fast.
            tau_fill: 0.10,
            tau_exhaust: 0.13,
            valve_delay: 0.02,
            friction: 0.04,
        }
    }
}

impl Default for Safety {
    fn default() -> Self {
        Self { pressure_limit: 0.8, slew_limit: 8.0 }
    }
}

impl Default for Reference {
    fn default() -> Self {
        Self { start_rad: 0.1, display_gain: 0.8, rise_s: 1.0 }
    }
}

/// The bundled simulated users.
pub const PRESETS: [&str; 4] = ["default", "weak", "strong", "slow-feedback"];

impl ExoParams {
    /// The host supervisor's limits for this exoskeleton: the pressure limit and slew set
    /// here, everything else at the supervisor's defaults (which no setting can loosen).
    pub fn supervisor_limits(&self) -> Result<crate::device::supervisor::SafetyLimits> {
        let limits = crate::device::supervisor::SafetyLimits {
            pressure_cap: self.safety.pressure_limit,
            slew: self.safety.slew_limit,
            ..Default::default()
        };
        limits.lowered(crate::device::supervisor::ABSOLUTE_PRESSURE_CAP).map_err(|e| Error::Invalid {
            what: format!("user_params.safety.{}", e.field),
            reason: format!("{}: {}", e.value, e.reason),
        })
    }

    /// A bundled user: `default` (average adult male), `weak` (0.6× strength), `strong`
    /// (1.3×), `slow-feedback` (visual delay 0.2 s, lower gains).
    pub fn preset(name: &str) -> Result<Checked<Self>> {
        let mut p = Self::default();
        match name {
            "default" => {}
            "weak" => p.muscles.strength = 0.6,
            "strong" => p.muscles.strength = 1.3,
            "slow-feedback" => {
                p.controller.visual_delay = 0.2;
                p.controller.kp = 14.0;
                p.controller.kd = 1.0;
            }
            other => {
                return Err(Error::Invalid {
                    what: "user preset".into(),
                    reason: format!("unknown preset `{other}`; known: {}", PRESETS.join(", ")),
                });
            }
        }
        p.checked()
    }

    /// A user from a TOML file's text (fields absent from it keep their defaults), validated.
    pub fn from_toml(text: &str, origin: &str) -> Result<Checked<Self>> {
        let p: Self = toml::from_str(text)
            .map_err(|e| Error::Invalid { what: format!("user file {origin}"), reason: e.to_string() })?;
        p.checked()
    }

    /// Every bounded field as (name, value, lowest, highest): what [`ExoParams::validate`]
    /// checks and the book's configuration reference lists.
    pub fn ranges(&self) -> Vec<(&'static str, f64, f64, f64)> {
        let b = &self.body;
        let m = &self.muscles;
        let c = &self.controller;
        let p = &self.pam;
        vec![
            ("dt_sim", self.dt_sim, 1e-5, 1e-3),
            ("body.forearm_mass_kg", b.forearm_mass_kg, 0.1, 10.0),
            ("body.forearm_com_m", b.forearm_com_m, 0.01, 0.5),
            ("body.forearm_inertia", b.forearm_inertia, 1e-3, 1.0),
            ("body.damping", b.damping, 0.0, 10.0),
            ("body.q_min", b.q_min, -0.5, 1.0),
            ("body.q_max", b.q_max, 1.0, 3.2),
            ("body.limit_stiffness", b.limit_stiffness, 0.0, 1e4),
            ("body.limit_damping", b.limit_damping, 0.0, 100.0),
            ("body.load_radius_m", b.load_radius_m, 0.0, 0.6),
            ("exo.mass_kg", self.exo.mass_kg, 0.0, 20.0),
            ("exo.com_m", self.exo.com_m, 0.0, 1.0),
            ("exo.inertia", self.exo.inertia, 0.0, 5.0),
            ("exo.coulomb", self.exo.coulomb, 0.0, 5.0),
            ("exo.velocity_cutoff_hz", self.exo.velocity_cutoff_hz, 0.5, 200.0),
            ("muscles.flexor_max_torque", m.flexor_max_torque, 1.0, 300.0),
            ("muscles.extensor_max_torque", m.extensor_max_torque, 1.0, 300.0),
            ("muscles.strength", m.strength, 0.1, 3.0),
            ("muscles.omega_max", m.omega_max, 1.0, 50.0),
            ("muscles.tau_act", m.tau_act, 1e-3, 0.2),
            ("muscles.tau_deact", m.tau_deact, 1e-3, 0.5),
            ("muscles.em_delay", m.em_delay, 0.0, 0.2),
            ("muscles.emg_shape", m.emg_shape, -3.0, -1e-3),
            ("controller.kp", c.kp, 0.0, 500.0),
            ("controller.kd", c.kd, 0.0, 50.0),
            ("controller.visual_delay", c.visual_delay, 0.0, 0.5),
            ("controller.reflex_kp", c.reflex_kp, 0.0, 500.0),
            ("controller.reflex_kd", c.reflex_kd, 0.0, 50.0),
            ("controller.reflex_delay", c.reflex_delay, 0.0, 0.2),
            ("controller.cocontraction", c.cocontraction, 0.0, 0.5),
            ("controller.assist_rate", c.assist_rate, 0.0, 1.0),
            ("controller.assist_consistency", c.assist_consistency, 1e-3, 10.0),
            ("controller.assist_memory", c.assist_memory, 0.0, 1.0),
            ("controller.motor_noise", c.motor_noise, 0.0, 0.5),
            ("emg.floor", self.emg.floor, 0.0, 0.5),
            ("emg.drift", self.emg.drift, 0.0, 0.5),
            ("emg.drift_tau", self.emg.drift_tau, 0.01, 100.0),
            ("pam.radius_m", p.radius_m, 1e-3, 0.05),
            ("pam.braid_angle_deg", p.braid_angle_deg, 5.0, 54.0),
            ("pam.rest_length_m", p.rest_length_m, 0.05, 2.0),
            ("pam.pulley_radius_m", p.pulley_radius_m, 1e-3, 0.2),
            ("pam.lever_upper_m", p.lever_upper_m, 0.02, 0.5),
            ("pam.lever_forearm_m", p.lever_forearm_m, 0.01, 0.3),
            ("pam.tau_fill", p.tau_fill, 1e-3, 1.0),
            ("safety.pressure_limit", self.safety.pressure_limit, 0.0, 0.8),
            ("reference.display_gain", self.reference.display_gain, 0.1, 1.0),
            ("controller.anticipation", c.anticipation, 0.0, 0.3),
            ("pam.tau_exhaust", p.tau_exhaust, 1e-3, 1.0),
            ("pam.valve_delay", p.valve_delay, 0.0, 0.2),
            ("pam.k", p.k, 0.5, 3.0),
            ("pam.dead_pressure", p.dead_pressure, 0.0, 0.2),
            ("pam.pre_contraction", p.pre_contraction, 0.0, 0.2),
            ("pam.friction", p.friction, 0.0, 0.5),
            ("safety.slew_limit", self.safety.slew_limit, 0.01, 1e3),
            ("reference.rise_s", self.reference.rise_s, 0.2, 5.0),
            ("reference.start_rad", self.reference.start_rad, b.q_min, b.q_max),
            ("controller.surprise_cocontraction", c.surprise_cocontraction, 0.0, 5.0),
            ("controller.error_cocontraction", c.error_cocontraction, 0.0, 5.0),
        ]
    }
}

impl Validate for ExoParams {
    /// Refuses out-of-range values, naming the field.
    fn validate(&self) -> Result<()> {
        let b = &self.body;
        for (field, value, lo, hi) in self.ranges() {
            in_range(field, value, lo, hi)?;
        }
        if b.q_max <= b.q_min {
            return Err(invalid("body.q_max", format!("must exceed body.q_min ({})", b.q_min)));
        }
        // The EMG chain (2 Hz Butterworth at 250 Hz, 5 samples per 20 ms device tick) is
        // designed for one rate: the integration step must divide its 4 ms sample evenly.
        let sample = 1.0 / crate::emg::EMG_RATE_HZ;
        let per_sample = (sample / self.dt_sim).round();
        if (per_sample * self.dt_sim - sample).abs() > 1e-9 * sample {
            return Err(invalid(
                "dt_sim",
                format!(
                    "{} s does not divide the EMG's 4 ms sample (250 Hz) evenly; e.g. 0.001 or 0.0005",
                    self.dt_sim
                ),
            ));
        }
        Ok(())
    }
}

/// The error for a field that is out of range.
pub fn invalid(field: &str, reason: String) -> Error {
    Error::Invalid { what: field.to_string(), reason }
}

pub use mtpilco_core::error::in_range;
