//! The safety limits' types: the ceilings a configuration may lower and never raise, shared
//! by the simulated user's parameters, the host's supervisor and the device's configuration.

use serde::{Deserialize, Serialize};

/// The paper's absolute pressure limit (MPa); no configuration can raise it.
pub const ABSOLUTE_PRESSURE_CAP: f64 = 0.8;

/// The supervisor's limits. Each default is a ceiling: a configuration may lower it, never
/// raise it ([`SafetyLimits::lowered`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyLimits {
    /// Pressure cap (MPa): min(0.8, the muscle's rating, this).
    pub pressure_cap: f64,
    /// Largest rise and fall of the commanded pressure in normal operation (MPa/s). 8 MPa/s is
    /// the simulator's slew since the start; the valve's own lag (τ 0.10–0.13 s) is slower.
    pub slew: f64,
    /// Rate of a soft stop and of a policy stall's ramp to 0 (MPa/s): from the cap to 0 in
    /// 0.4 s, so that a flexion-assisting muscle does not drop the forearm at once, and a stall
    /// detected after `policy_timeout` is vented within 1 s of the last action.
    pub stop_rate: f64,
    /// No new policy action for this long is a stall (s).
    pub policy_timeout: f64,
    /// A sensor batch older than this at a decision is stale (s).
    pub sensor_max_age: f64,
    /// More sensor batches lost than this over the last second is a lossy link.
    pub max_lost_per_second: u32,
    /// Range of motion (rad): pressure tapers to 0 over the last `rom_taper` before the upper
    /// limit (the muscle only flexes), and beyond either limit the muscle is vented. The
    /// defaults, −15° and 150°, sit outside the bundled tasks' references (0.1–2.40 rad) so that
    /// the taper never shapes a trial that goes as asked, and outside the simulated elbow's
    /// soft stop at 0 rad (a fast return presses the arm up to 5.3° past it, measured on
    /// `exo validate --scenario weights`). A lab sets its own, inside its mechanical stops.
    pub rom_min: f64,
    pub rom_max: f64,
    pub rom_taper: f64,
    /// Filtered speed above this while pressurised is a soft stop (rad/s): 15 rad/s ≈ 860°/s,
    /// about a person's fastest voluntary elbow flexion. The bundled references peak at
    /// 4.3 rad/s, but pressure the user does not expect throws the simulated arm faster: while
    /// pressurised, at most 9.4 / 11.4 rad/s over the 976 trials of `exo validate` (weights /
    /// trajectories; 99th percentile 7.6 / 8.3) and 9.8 rad/s over the 460 trials of one
    /// trajectories `exo reproduce`. A lab lowers it to what its users and device allow.
    pub max_velocity: f64,
    /// Measured pressure away from the expected one by more than this (MPa) for longer than
    /// `leak_time` (s) is a valve, leak or supply fault.
    pub leak_tolerance: f64,
    pub leak_time: f64,
    /// Time constant of the expected pressure's response to the target (s): the slower of the
    /// valve's fill and exhaust.
    pub valve_tau: f64,
    /// Measured pressure above the cap by this much (MPa) is a regulator failure.
    pub regulator_margin: f64,
    /// This many late control ticks in a row is a soft stop.
    pub late_ticks: u32,
    /// A joint angle change per tick above this (rad) is an encoder jump (0.5 rad in 20 ms is
    /// 25 rad/s, beyond any elbow: a glitch, not a movement); an angle that does
    /// not move for `encoder_stuck_time` (s) while the measured pressure changes by more than
    /// `encoder_stuck_pressure` (MPa) is a stuck encoder.
    pub encoder_jump: f64,
    pub encoder_stuck_time: f64,
    pub encoder_stuck_pressure: f64,
}

impl Default for SafetyLimits {
    fn default() -> Self {
        Self {
            pressure_cap: ABSOLUTE_PRESSURE_CAP,
            slew: 8.0,
            stop_rate: 2.0,
            policy_timeout: 0.5,
            sensor_max_age: 0.06,
            max_lost_per_second: 5,
            rom_min: (-15.0f64).to_radians(),
            rom_max: 150.0f64.to_radians(),
            rom_taper: 10.0f64.to_radians(),
            max_velocity: 15.0,
            leak_tolerance: 0.1,
            leak_time: 0.3,
            valve_tau: 0.13,
            regulator_margin: 0.05,
            late_ticks: 3,
            encoder_jump: 0.5,
            encoder_stuck_time: 0.5,
            encoder_stuck_pressure: 0.1,
        }
    }
}

/// A limit that a configuration asked to raise, or that makes no sense.
#[derive(Clone, Debug, PartialEq)]
pub struct LimitError {
    pub field: &'static str,
    pub value: f64,
    pub reason: String,
}

impl std::fmt::Display for LimitError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "safety.{} = {}: {}", self.field, self.value, self.reason)
    }
}

impl std::error::Error for LimitError {}

impl SafetyLimits {
    /// These limits checked against the defaults: every limit may only be tightened (a lower
    /// cap, slew, range, timeout…), never loosened; `muscle_rating` (MPa) caps the pressure too.
    pub fn lowered(&self, muscle_rating: f64) -> Result<SafetyLimits, LimitError> {
        let d = SafetyLimits::default();
        let mut out = *self;
        let not_above = |field: &'static str, value: f64, ceiling: f64| {
            if !value.is_finite() || value <= 0.0 {
                Err(LimitError { field, value, reason: "must be a positive number".into() })
            } else if value > ceiling {
                Err(LimitError { field, value, reason: format!("may be lowered, never raised above {ceiling}") })
            } else {
                Ok(())
            }
        };
        not_above("pressure_cap", self.pressure_cap, d.pressure_cap)?;
        not_above("slew", self.slew, d.slew)?;
        not_above("policy_timeout", self.policy_timeout, d.policy_timeout)?;
        not_above("sensor_max_age", self.sensor_max_age, d.sensor_max_age)?;
        not_above("rom_max", self.rom_max, d.rom_max)?;
        not_above("max_velocity", self.max_velocity, d.max_velocity)?;
        not_above("leak_tolerance", self.leak_tolerance, d.leak_tolerance)?;
        not_above("leak_time", self.leak_time, d.leak_time)?;
        not_above("regulator_margin", self.regulator_margin, d.regulator_margin)?;
        not_above("encoder_jump", self.encoder_jump, d.encoder_jump)?;
        not_above("encoder_stuck_time", self.encoder_stuck_time, d.encoder_stuck_time)?;
        not_above("encoder_stuck_pressure", self.encoder_stuck_pressure, d.encoder_stuck_pressure)?;
        // A faster stop is tighter; a slower one leaves pressure up for longer.
        if !(self.stop_rate.is_finite() && self.stop_rate >= d.stop_rate) {
            return Err(LimitError {
                field: "stop_rate",
                value: self.stop_rate,
                reason: format!("may be raised (a faster stop), never lowered below {}", d.stop_rate),
            });
        }
        if !(self.rom_min.is_finite() && self.rom_min >= d.rom_min && self.rom_min < self.rom_max) {
            return Err(LimitError {
                field: "rom_min",
                value: self.rom_min,
                reason: format!("must lie in [{}, rom_max)", d.rom_min),
            });
        }
        if !(self.rom_taper.is_finite()
            && self.rom_taper >= d.rom_taper
            && self.rom_taper < self.rom_max - self.rom_min)
        {
            return Err(LimitError {
                field: "rom_taper",
                value: self.rom_taper,
                reason: format!("must be at least {} and less than the range of motion", d.rom_taper),
            });
        }
        if self.max_lost_per_second > d.max_lost_per_second {
            return Err(LimitError {
                field: "max_lost_per_second",
                value: self.max_lost_per_second as f64,
                reason: format!("may be lowered, never raised above {}", d.max_lost_per_second),
            });
        }
        if self.late_ticks == 0 || self.late_ticks > d.late_ticks {
            return Err(LimitError {
                field: "late_ticks",
                value: self.late_ticks as f64,
                reason: format!("must be in 1..={}", d.late_ticks),
            });
        }
        if !(self.valve_tau.is_finite() && self.valve_tau > 0.0 && self.valve_tau < 1.0) {
            return Err(LimitError { field: "valve_tau", value: self.valve_tau, reason: "must be in (0, 1) s".into() });
        }
        if !(muscle_rating.is_finite() && muscle_rating > 0.0) {
            return Err(LimitError {
                field: "muscle_rating",
                value: muscle_rating,
                reason: "must be a positive pressure".into(),
            });
        }
        out.pressure_cap = self.pressure_cap.min(muscle_rating).min(ABSOLUTE_PRESSURE_CAP);
        Ok(out)
    }
}
