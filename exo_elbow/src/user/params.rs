//! Parameters of the simulated user and exoskeleton (values and sources:
//! `exo_elbow/exo-sim-model.md` §9, the simulator's design notes), user presets, and their validation.
//!
//! Angle convention: q is the elbow flexion angle of the exoskeleton joint in rad, 0 = forearm
//! hanging (full extension), gravity acting with the upper arm vertical. The reference on the
//! monitor rises from `reference.start_rad` by `display_gain · A` and returns (A = the
//! paper's amplitude). The paper's largest amplitude, 11π/12 rad, exceeds the anatomical range
//! (≈ 2.5 rad), so the display maps the task's amplitude to the joint with gain 0.8 by default:
//! every paper amplitude (7π/12 … 11π/12) then stays within [q_min, q_max] = [0, 2.5] rad.
//! Tracking errors are reported relative to the excursion actually shown, so they are the same
//! percentages whatever the gain.
//!
//! Over 600 lines: every parameter of the simulated user with its default, its range and the
//! reason for each departure from the model notes, where the value is set.

use crate::trial::reference::Reference;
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
    /// Short-range stiffness κ (per rad): each muscle's force is scaled by
    /// clip(1 ∓ κ(e + ζ ė), 0, y), e = q − q_plan, the sign making it resist a stretch, so
    /// the arm's undelayed stiffness is κ(τ_b + τ_t) and grows with co-activation (Hogan
    /// 1984; Burdet et al. 2001). Model notes §3.1: κ ≈ 3–5.
    pub short_range_stiffness: f64,
    /// ζ (s): the matching damping, as a time constant of the stiffness.
    pub short_range_damping: f64,
    /// y: the largest factor a stretch can raise a muscle's force by (short-range yield,
    /// Rack & Westbury 1974); the factor falls to 0 when the muscle is shortened by 1/κ.
    pub short_range_yield: f64,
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
    /// The share of an unexpected assistance torque (felt less expected, at the reflex delay)
    /// the reflexes take off the muscles' command: the unloading reflex, by which the agonist
    /// falls silent when a load is taken from it, and the load-compensating long-latency
    /// response (Lee & Tatton 1975; Pruszynski & Scott 2012) — felt through the cuff and the
    /// muscles' own force, not through the visual error.
    pub reflex_load_gain: f64,
    /// Baseline co-contraction (fraction of maximal excitation).
    pub cocontraction: f64,
    /// Extra co-contraction per unit of the assistance's unpredictability: unpredictable
    /// assistance costs effort (model notes §3.3). The unpredictability sums every change of
    /// the unexpected torque (felt less expected, per extensor peak torque) and fades with
    /// `surprise_time_constant`, so a held push surprises once, at its onset, and white-noise
    /// pressures all along: people co-contract against unpredictable perturbations and not
    /// against steady ones (Takahashi, Scheidt & Reinkensmeyer 2001; Franklin et al. 2003).
    pub surprise_cocontraction: f64,
    /// How long a change of the assistance keeps the user co-contracted (s).
    pub surprise_time_constant: f64,
    /// How late the user's own plan of the motion runs behind the reference shown (s): the
    /// intended trajectory the muscles' short-range impedance holds is the reference this
    /// much earlier.
    pub plan_lag: f64,
    /// The V-shaped rule of model notes §3.1 (Franklin et al. 2008), per muscle k and phase t
    /// of the trial, after each trial: Δe_k(t) ← [Δe_k(t) + α[ε_k(t)]⁺ − β[ε_k(t)]⁻ − γ]⁺,
    /// ε_k the stretch of muscle k against the plan (rad), Δe_k the excitation the user adds
    /// to that phase's command. An error either way raises co-contraction (α > β), its sign
    /// shifts the reciprocal activation, γ sheds what is not needed.
    pub v_rule_stretch: f64,
    /// β of the V-rule (per rad of shortening).
    pub v_rule_shortening: f64,
    /// γ of the V-rule (excitation per trial).
    pub v_rule_decay: f64,
    /// The share of the V-rule's added excitation kept from one trial to the next (before the
    /// trial's own update): the retention factor of error-based adaptation (Emken et al.
    /// 2007's x ← f·x + g·e), so that co-contraction bought on first meeting is shed as the
    /// internal model of the assistance forms.
    pub v_rule_retention: f64,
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
            // Model notes §3.1's correction: κ = 4 /rad and yield 1.3. The notes' "matching
            // damping" as 0.03 s of the stiffness (the force–velocity curve adds 0.05 s): with
            // 0.1 s the damping alone drove a stretched muscle to its yield within a 5 N·m
            // step, and the stiffness the step implied fell to 0.55 of κ(τ_b + τ_t) (the
            // default user, unloaded arm); with 0.03 s it is 0.92 and 1.10 (co-contraction
            // 0.04 and 0.2).
            short_range_stiffness: 4.0,
            short_range_damping: 0.03,
            short_range_yield: 1.3,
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
            // Not in the notes: with the muscles' stiffness the arm barely moves under an
            // unexpected +0.1 MPa, so the position reflexes barely lower the biceps (0.3–0.6
            // %MVC in x_3, x_4 with the unpredictability's co-contraction at 0.3; target ≥ 2);
            // a load reflex taking 0.4 of the unexpected torque off the command lowers it by
            // 2.7–5.1 %MVC and cuts the exploration's median tracking error from 21–25 % to
            // 12–14 % (0.3 and 0.6 measured too: 2.9–5.5 and 4.6–8.0 %MVC).
            reflex_load_gain: 0.4,
            cocontraction: 0.04,
            // §3.3 makes the extra co-contraction ∝ |τ_pam − τ̂_assist|; that raised the
            // biceps under a steady unexpected push (against the target: lower by ≥ 2 %MVC)
            // whatever the gain that held the exploration's errors (0.5: 14–15 % median, the
            // push's biceps 1.8–3.6 %MVC higher). Driven by the changes of the unexpected
            // torque instead, 0.2 with a 1 s memory: exploration within 12–14 % median (20
            // subjects, weights), the push's biceps lower by 2.7–5.1.
            surprise_cocontraction: 0.2,
            surprise_time_constant: 1.0,
            // Not in the notes. With the short-range stiffness the default user tracked within
            // 1.1 % unassisted (target 4–10 %, the paper's errors 7.5–7.8 %): the stiffness
            // holds the arm on its plan. A person tracking a target on a monitor runs a little
            // behind it; 25 ms gives 4.4–4.9 % (default user) and 5.1–7.0 % median over 20
            // subjects, 30 ms put the whole-demand assistance above the 10 % bound (10.2 %).
            plan_lag: 0.025,
            // §3.1's V-rule constants.
            v_rule_stretch: 0.5,
            v_rule_shortening: 0.25,
            v_rule_decay: 0.005,
            // Not in the notes: with the notes' γ alone (0.005 a trial) the triceps excitation
            // bought in a strategy's first meetings (0.17–0.26) stayed while the internal model
            // formed, the arm then lagged and the V-rule raised the biceps too: 1.5× the
            // demand ended at triceps activation 0.88 and errors of 9 % after ten trials. Half
            // kept per trial (Emken et al.'s forgetting): 3.9 %, activation 0.63.
            v_rule_retention: 0.5,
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
            // result. Model notes §9: a 3 cm pulley, L0 = 0.35 m, gives ≈ 6 N·m at the top of
            // the 2π/3 motion at 0.3 MPa, where 2.5 kg needs 12–14 N·m. The same pulley with a
            // 0.7 m muscle (routed off the arm through a Bowden cable, as the group's
            // exoskeletons do; contraction ≤ 0.12 over the range of motion) delivers at 0.3 MPa
            // the torque the η = 1 task needs in every control period (12.3 against 12.1 N·m
            // at the top, 18.8 against 3.7 near extension). A lever mount (cable from 0.28 m up
            // the upper-arm frame to 0.065 m along the forearm link, L0 = 0.5 m) delivered it
            // too with little torque near extension, but its torque rises with flexion there
            // (dτ/dq = +33 to +89 N·m/rad at 0.3–0.75 MPa), more than the arm's stiffness: a
            // leading arm was pushed further, and 1.5× the demand needed triceps excitation
            // 0.75–0.9 in the descent (no person could follow it). The pulley's torque falls
            // with flexion (−4 N·m/rad at 0.3 MPa near extension).
            rest_length_m: 0.7,
            mount: Mount::Pulley,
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
        // The DMSP-20's rated 0.6 MPa (model notes §4.1), below the paper's 0.8 MPa software
        // limit: η·u_max of the paper's heaviest task (5 kg, η = 2) is 0.6.
        Self { pressure_limit: 0.6, slew_limit: 8.0 }
    }
}

/// The bundled simulated users; `subject-K` (K = 1, 2, …) names the K-th subject drawn from
/// the population ([`ExoParams::subject`]).
pub const PRESETS: [&str; 5] = ["default", "weak", "strong", "slow-feedback", "subject-K"];

/// Fields of the user file that were renamed or replaced: (old, what to write instead).
pub const RENAMED_FIELDS: [(&str, &str); 1] = [(
    "controller.error_cocontraction",
    "controller.v_rule_stretch, controller.v_rule_shortening and controller.v_rule_decay (the V-shaped rule)",
)];

/// Refuses a user table (`[user_params]` of a scenario, or a user file) that sets a field under
/// its old name, naming the field to use instead.
pub fn refuse_renamed_fields(table: &toml::Table, origin: &str) -> Result<()> {
    for (old, new) in RENAMED_FIELDS {
        let (section, field) = old.split_once('.').expect("renamed fields are section.field");
        if table.get(section).and_then(|t| t.get(field)).is_some() {
            return Err(Error::Invalid {
                what: format!("{origin}: {old}"),
                reason: format!("this field was replaced; use {new}"),
            });
        }
    }
    Ok(())
}

impl ExoParams {
    /// The host supervisor's limits for this exoskeleton: the pressure limit and slew set
    /// here, everything else at the supervisor's defaults (which no setting can loosen).
    pub fn supervisor_limits(&self) -> Result<crate::trial::limits::SafetyLimits> {
        let limits = crate::trial::limits::SafetyLimits {
            pressure_cap: self.safety.pressure_limit,
            slew: self.safety.slew_limit,
            ..Default::default()
        };
        limits.lowered(crate::trial::limits::ABSOLUTE_PRESSURE_CAP).map_err(|e| Error::Invalid {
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
            other if other.starts_with("subject-") => {
                let k = other["subject-".len()..].parse::<u64>().ok().filter(|k| *k >= 1).ok_or_else(|| {
                    Error::Invalid {
                        what: "user preset".into(),
                        reason: format!("`{other}`: a drawn subject is subject-K with K a whole number ≥ 1"),
                    }
                })?;
                return Self::subject(k);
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
        let table: toml::Table = toml::from_str(text)
            .map_err(|e| Error::Invalid { what: format!("user file {origin}"), reason: e.to_string() })?;
        refuse_renamed_fields(&table, &format!("user file {origin}"))?;
        // Parsed again as the user, so that an error keeps its line and column.
        let p: Self = toml::from_str(text)
            .map_err(|e| Error::Invalid { what: format!("user file {origin}"), reason: e.to_string() })?;
        p.checked()
    }

    /// The K-th subject drawn from the population about the default user ([`ExoParams::drawn`]).
    pub fn subject(k: u64) -> Result<Checked<Self>> {
        Self::default().drawn(k)
    }

    /// The K-th subject drawn from the population about this user (K ≥ 1; the same K, the same
    /// draw): its values varied within the model notes' ranges, one draw per subject from its
    /// own seed. Strength N(1, 0.2) (§2.2); body mass N(75, 10) kg and forearm length ±5 %
    /// scale the forearm's mass, centre of mass, inertia and the load's radius (§1.1);
    /// visual delay 0.11–0.15 s, reflex delay 0.03–0.05 s (§3.1); activation 10–15 ms,
    /// deactivation 40–60 ms, electromechanical delay 30–60 ms, EMG shape −2.5…−0.5 (§2.4–2.5);
    /// motor noise CV 3–7 %, EMG floor 1–2 %, drift 5–15 % (§2.6); short-range stiffness 3–5
    /// (§3.1); baseline co-contraction 0.03–0.05 (§2.5); the plan's lag and the adaptation
    /// rates ±30 % about the default's.
    pub fn drawn(&self, k: u64) -> Result<Checked<Self>> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(0x5ab_1ec7 ^ k.wrapping_mul(0x9e37_79b9_7f4a_7c15));
        let normal = |mean: f64, sd: f64, lo: f64, hi: f64, rng: &mut rand::rngs::StdRng| {
            (mean + sd * mtpilco_core::system::standard_normal(rng)).clamp(lo, hi)
        };
        let mut p = self.clone();
        let d = self;
        p.muscles.strength = d.muscles.strength * normal(1.0, 0.2, 0.5, 1.6, &mut rng);
        let mass = normal(75.0, 10.0, 50.0, 105.0, &mut rng) / 75.0;
        let length = normal(1.0, 0.05, 0.85, 1.15, &mut rng);
        p.body.forearm_mass_kg = d.body.forearm_mass_kg * mass;
        p.body.forearm_com_m = d.body.forearm_com_m * length;
        p.body.forearm_inertia = d.body.forearm_inertia * mass * length * length;
        p.body.load_radius_m = d.body.load_radius_m * length;
        // Each value about this user's by a factor whose range, on the default user, spans the
        // model notes' range (written after each).
        let mut about = |base: f64, lo: f64, hi: f64| base * rng.random_range(lo..=hi);
        let (c, dc) = (&mut p.controller, &d.controller);
        c.visual_delay = about(dc.visual_delay, 0.85, 1.15); // 0.11–0.15 s
        c.reflex_delay = about(dc.reflex_delay, 0.75, 1.25); // 0.03–0.05 s
        c.cocontraction = about(dc.cocontraction, 0.75, 1.25); // 0.03–0.05
        c.motor_noise = about(dc.motor_noise, 0.6, 1.4); // CV 3–7 %
        c.plan_lag = about(dc.plan_lag, 0.7, 1.3);
        c.assist_rate = about(dc.assist_rate, 0.7, 1.3).min(1.0);
        let v_rule = about(1.0, 0.7, 1.3);
        c.v_rule_stretch = dc.v_rule_stretch * v_rule;
        c.v_rule_shortening = dc.v_rule_shortening * v_rule;
        let (m, dm) = (&mut p.muscles, &d.muscles);
        m.tau_act = about(dm.tau_act, 2.0 / 3.0, 1.0); // 10–15 ms
        m.tau_deact = about(dm.tau_deact, 0.8, 1.2); // 40–60 ms
        m.em_delay = about(dm.em_delay, 0.75, 1.5); // 30–60 ms
        m.emg_shape = about(dm.emg_shape, 1.0 / 3.0, 5.0 / 3.0).clamp(-3.0, -1e-3); // −2.5…−0.5
        m.short_range_stiffness = about(dm.short_range_stiffness, 0.75, 1.25); // 3–5 /rad
        p.emg.floor = about(d.emg.floor, 2.0 / 3.0, 4.0 / 3.0); // 1–2 % of MVC
        p.emg.drift = about(d.emg.drift, 0.5, 1.5); // 5–15 %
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
            ("controller.reflex_load_gain", c.reflex_load_gain, 0.0, 1.0),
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
            ("controller.surprise_time_constant", c.surprise_time_constant, 0.01, 10.0),
            ("controller.plan_lag", c.plan_lag, 0.0, 0.2),
            ("controller.v_rule_stretch", c.v_rule_stretch, 0.0, 5.0),
            ("controller.v_rule_shortening", c.v_rule_shortening, 0.0, 5.0),
            ("controller.v_rule_decay", c.v_rule_decay, 0.0, 0.5),
            ("controller.v_rule_retention", c.v_rule_retention, 0.0, 1.0),
            ("muscles.short_range_stiffness", m.short_range_stiffness, 0.0, 20.0),
            ("muscles.short_range_damping", m.short_range_damping, 0.0, 1.0),
            ("muscles.short_range_yield", m.short_range_yield, 1.0, 3.0),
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
