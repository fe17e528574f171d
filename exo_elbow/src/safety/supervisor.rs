//! The host's safety supervisor (layer L2 of the book's hardware chapter): the only path from
//! any policy to the valve. It is a deterministic function of what it is given and the time
//! (no I/O, no clock of its own): the same inputs give the same verdicts, so it is tested
//! exhaustively and the simulator goes through the very same clamp as the hardware.
//!
//! A [`ValveCommand`] can only be made here: a driver or a simulator that wants pressure must
//! ask the supervisor for it.

use crate::emg::monitor::{EmgMonitor, EmgProblem};
use crate::trial::limits::SafetyLimits;
use crate::trial::{TICK_EMG_CAPACITY, emg_prefix};
use serde::{Deserialize, Serialize};

/// The pressure the valve may be driven to. Only the supervisor makes one.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ValveCommand {
    mpa: f64,
    vent: bool,
}

impl ValveCommand {
    /// The target pressure (MPa), within [0, cap].
    pub fn mpa(&self) -> f64 {
        self.mpa
    }
    /// Whether the muscle must be vented now (dump valve open, target 0).
    pub fn vent(&self) -> bool {
        self.vent
    }
    fn vented() -> Self {
        Self { mpa: 0.0, vent: true }
    }
}

/// The lifecycle the supervisor enforces.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SupervisorState {
    /// No device configuration accepted yet: vented.
    Unconfigured,
    /// Configured and streaming, no pressure.
    Inactive,
    /// Pressure follows the policy within the limits.
    Active,
    /// Ramping down after a soft fault, then latched.
    Stopping,
    /// Vented until an operator clears the fault; then inactive, never straight back to active.
    FaultLatched,
}

/// What went wrong. Each fault names its cause; soft faults ramp down, hard faults vent at once.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "fault")]
pub enum Fault {
    PolicyOutput {
        value: f64,
    },
    PolicyStall {
        seconds: f64,
    },
    StaleSensors {
        age: f64,
    },
    LossySensors {
        lost: u32,
    },
    LinkLost {
        why: String,
    },
    RangeOfMotion {
        angle: f64,
    },
    Velocity {
        velocity: f64,
    },
    PressureMismatch {
        measured: f64,
        expected: f64,
    },
    PressureSensor {
        measured: f64,
        expected_change: f64,
    },
    RegulatorFailure {
        measured: f64,
    },
    Encoder {
        why: String,
    },
    Emg {
        channel: usize,
        why: String,
    },
    LateTicks {
        count: u32,
    },
    Device {
        bits: u32,
    },
    /// The operator stopped the session (the console's stop): vented at once, as a hard fault.
    OperatorStop,
}

impl Fault {
    /// Hard faults vent at once; soft faults ramp down at the stop rate first.
    pub fn is_hard(&self) -> bool {
        matches!(
            self,
            Fault::LinkLost { .. }
                | Fault::RangeOfMotion { .. }
                | Fault::RegulatorFailure { .. }
                | Fault::Device { .. }
                | Fault::OperatorStop
        )
    }
}

impl std::fmt::Display for Fault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Fault::PolicyOutput { value } => write!(f, "policy output {value} is not a pressure"),
            Fault::PolicyStall { seconds } => write!(f, "no policy action for {seconds:.3} s"),
            Fault::StaleSensors { age } => write!(f, "sensor batch {:.1} ms old at a decision", age * 1e3),
            Fault::LossySensors { lost } => write!(f, "{lost} sensor batches lost in the last second"),
            Fault::LinkLost { why } => write!(f, "link lost: {why}"),
            Fault::RangeOfMotion { angle } => {
                write!(f, "joint angle {:.1}° beyond the range of motion", angle.to_degrees())
            }
            Fault::Velocity { velocity } => write!(f, "joint speed {velocity:.2} rad/s while pressurised"),
            Fault::PressureMismatch { measured, expected } => {
                write!(f, "measured pressure {measured:.3} MPa against {expected:.3} expected (valve, leak or supply)")
            }
            Fault::PressureSensor { measured, expected_change } => write!(
                f,
                "measured pressure stuck at {measured:.3} MPa while the expected pressure moved {expected_change:.3} MPa"
            ),
            Fault::RegulatorFailure { measured } => write!(f, "measured pressure {measured:.3} MPa above the cap"),
            Fault::Encoder { why } => write!(f, "encoder: {why}"),
            Fault::Emg { channel, why } => write!(f, "EMG channel {channel}: {why}"),
            Fault::LateTicks { count } => write!(f, "{count} late control ticks in a row"),
            Fault::Device { bits } => {
                write!(f, "device reports fault bits 0x{bits:08x} ({})", crate::wire::protocol::fault::names(*bits))
            }
            Fault::OperatorStop => write!(f, "stopped by the operator"),
        }
    }
}

/// The policy's latest wish and when it was computed (s, the supervisor's time base).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PolicyTarget {
    pub mpa: f64,
    pub at: f64,
}

/// The latest sensor reading as the driver (or the simulator) sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorReading {
    /// When the batch was received (s).
    pub received_at: f64,
    pub angle: f64,
    pub velocity: f64,
    pub p_measured: f64,
    /// Latched fault bits the device reports (0 when none).
    pub device_faults: u32,
    /// The batch's new EMG samples (biceps, triceps), `emg_count` of them.
    pub emg: [[f64; 2]; TICK_EMG_CAPACITY],
    pub emg_count: usize,
}

/// The health of the link.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct LinkHealth {
    /// Why the link is down (EOF, I/O error, session mismatch, a BOOT seen), if it is.
    pub lost: Option<String>,
    /// Sensor batches lost over the last second.
    pub lost_last_second: u32,
}

/// Everything one tick of the supervisor looks at.
#[derive(Clone, Debug, PartialEq)]
pub struct TickInput {
    /// Now (s).
    pub now: f64,
    pub policy: Option<PolicyTarget>,
    pub sensors: Option<SensorReading>,
    pub link: LinkHealth,
    /// This tick started after its deadline.
    pub late: bool,
}

/// One tick's decision.
#[derive(Clone, Debug, PartialEq)]
pub struct Verdict {
    pub command: ValveCommand,
    /// The pressure the supervisor is heading for (MPa): the policy's wish within [0, cap] and
    /// the range-of-motion taper while active, 0 otherwise. A trial records it as applied.
    pub target: f64,
    pub state: SupervisorState,
    /// The fault raised at this tick, if any.
    pub fault: Option<Fault>,
    /// The policy's target was above the cap (or below 0) and was clamped.
    pub clamped: bool,
}

/// A self-test's outcome as the supervisor needs it to allow arming.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ArmPermit {
    /// The self-test passed every check.
    pub passed: bool,
    /// The hash of the device configuration it was run with.
    pub config_crc: u32,
    /// The fault epoch it was run in (a fault or clear after it voids it).
    pub epoch: u64,
}

/// Why activation was refused.
#[derive(Clone, Debug, PartialEq)]
pub enum Refusal {
    NotConfigured,
    FaultLatched,
    SelfTestFailed,
    SelfTestStale,
    ConfigChanged,
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Refusal::NotConfigured => "the device configuration was not read back and accepted",
            Refusal::FaultLatched => "a fault is latched: clear it and run the self-test first",
            Refusal::SelfTestFailed => "the self-test failed",
            Refusal::SelfTestStale => "the self-test predates the last fault or clear: run it again",
            Refusal::ConfigChanged => "the self-test ran with another device configuration",
        })
    }
}

impl std::error::Error for Refusal {}

/// The supervisor.
#[derive(Clone, Debug)]
pub struct SafetySupervisor {
    limits: SafetyLimits,
    state: SupervisorState,
    config_crc: Option<u32>,
    epoch: u64,
    last_now: Option<f64>,
    /// The last commanded pressure (MPa).
    last: f64,
    expected_pressure: f64,
    mismatch_since: Option<f64>,
    /// Since when the measured pressure has read exactly the same, that reading, and the
    /// expected pressure then.
    pressure_frozen: Option<(f64, f64, f64)>,
    late_in_row: u32,
    last_angle: Option<(f64, f64)>,
    stuck: Option<(f64, f64, f64)>,
    emg: [EmgMonitor; 2],
    latched: Option<Fault>,
}

impl SafetySupervisor {
    /// A supervisor with checked limits ([`SafetyLimits::lowered`]); `emg_rate` is the EMG
    /// sample rate (Hz) its EMG monitor runs at.
    pub fn new(limits: SafetyLimits, emg_rate: f64) -> Self {
        Self {
            limits,
            state: SupervisorState::Unconfigured,
            config_crc: None,
            epoch: 0,
            last_now: None,
            last: 0.0,
            expected_pressure: 0.0,
            mismatch_since: None,
            pressure_frozen: None,
            late_in_row: 0,
            last_angle: None,
            stuck: None,
            emg: [EmgMonitor::new(emg_rate), EmgMonitor::new(emg_rate)],
            latched: None,
        }
    }

    pub fn limits(&self) -> &SafetyLimits {
        &self.limits
    }

    /// Lowers the pressure cap to `cap` MPa, never raises it: the cap a device reports for its
    /// own muscle and regulator, so that the host never commands what the device would clamp.
    pub fn lower_pressure_cap(&mut self, cap: f64) {
        if cap.is_finite() && cap >= 0.0 && cap < self.limits.pressure_cap {
            self.limits.pressure_cap = cap;
        }
    }
    pub fn state(&self) -> SupervisorState {
        self.state
    }
    /// The fault that is latched, if any.
    pub fn latched(&self) -> Option<&Fault> {
        self.latched.as_ref()
    }
    /// What each EMG channel's monitor judged of its last complete 0.5 s block (None: fine,
    /// or no block yet), watched or not: the operator sees a bad electrode before arming.
    pub fn emg_quality(&self) -> [Option<EmgProblem>; 2] {
        [self.emg[0].last_problem(), self.emg[1].last_problem()]
    }

    /// The operator's stop: latched at once, vented (the same path as the supervisor's own
    /// hard faults), cleared only as they are.
    pub fn operator_stop(&mut self) {
        self.raise(Fault::OperatorStop);
    }
    /// The fault epoch: it changes at every fault and clear, voiding earlier self-tests.
    pub fn epoch(&self) -> u64 {
        self.epoch
    }

    /// The device's configuration was read back equal to what was sent (its CRC).
    pub fn configured(&mut self, config_crc: u32) {
        self.config_crc = Some(config_crc);
        if self.state == SupervisorState::Unconfigured {
            self.state = SupervisorState::Inactive;
        }
    }

    /// Arms, if the self-test `permit` passed in this epoch with this configuration: the
    /// pressure then ramps in from 0.
    pub fn activate(&mut self, permit: &ArmPermit) -> Result<(), Refusal> {
        match self.state {
            SupervisorState::Unconfigured => return Err(Refusal::NotConfigured),
            SupervisorState::FaultLatched | SupervisorState::Stopping => return Err(Refusal::FaultLatched),
            SupervisorState::Inactive | SupervisorState::Active => {}
        }
        if !permit.passed {
            return Err(Refusal::SelfTestFailed);
        }
        if permit.epoch != self.epoch {
            return Err(Refusal::SelfTestStale);
        }
        if Some(permit.config_crc) != self.config_crc {
            return Err(Refusal::ConfigChanged);
        }
        if self.state == SupervisorState::Inactive {
            self.state = SupervisorState::Active;
            self.last = 0.0;
            self.late_in_row = 0;
            self.mismatch_since = None;
            self.pressure_frozen = None;
        }
        Ok(())
    }

    /// Back to inactive: the pressure is vented at the stop rate by the following ticks.
    pub fn deactivate(&mut self) {
        if self.state == SupervisorState::Active {
            self.state = SupervisorState::Inactive;
        }
    }

    /// An operator's clear: from a latched fault to inactive (a new self-test is needed to
    /// arm). Refused while the supervisor is still ramping down.
    pub fn clear(&mut self) -> bool {
        if self.state != SupervisorState::FaultLatched {
            return false;
        }
        self.state = if self.config_crc.is_some() { SupervisorState::Inactive } else { SupervisorState::Unconfigured };
        self.latched = None;
        self.epoch += 1;
        self.emg = [self.emg[0].reset(), self.emg[1].reset()];
        self.stuck = None;
        true
    }

    /// One control tick.
    pub fn tick(&mut self, input: &TickInput) -> Verdict {
        let dt = match self.last_now {
            Some(t) if input.now > t => input.now - t,
            _ => 0.0,
        };
        self.last_now = Some(input.now.max(self.last_now.unwrap_or(f64::NEG_INFINITY)));
        let mut clamped = false;
        let mut target = 0.0;
        let fault = self.check(input, dt);
        if let Some(f) = &fault {
            self.raise(f.clone());
        }
        let command = match self.state {
            SupervisorState::Unconfigured | SupervisorState::FaultLatched => {
                self.last = 0.0;
                ValveCommand::vented()
            }
            SupervisorState::Inactive | SupervisorState::Stopping => {
                let next = (self.last - self.limits.stop_rate * dt).max(0.0);
                self.last = next;
                if next == 0.0 && self.state == SupervisorState::Stopping {
                    self.state = SupervisorState::FaultLatched;
                }
                ValveCommand { mpa: next, vent: next == 0.0 }
            }
            SupervisorState::Active => {
                let wish = input.policy.map(|p| p.mpa).unwrap_or(0.0);
                let cap = self.rom_cap(input.sensors.as_ref().map(|s| s.angle));
                target = wish.clamp(0.0, cap);
                clamped = target != wish;
                let step = self.limits.slew * dt;
                let next = target.clamp(self.last - step, self.last + step).clamp(0.0, self.limits.pressure_cap);
                self.last = next;
                ValveCommand { mpa: next, vent: false }
            }
        };
        let tau = self.limits.valve_tau;
        self.expected_pressure = command.mpa + (self.expected_pressure - command.mpa) * (-dt / tau).exp();
        Verdict { command, target, state: self.state, fault, clamped }
    }

    /// The cap at this angle: the full cap below the taper zone, falling linearly to 0 at the
    /// upper limit of the range of motion.
    fn rom_cap(&self, angle: Option<f64>) -> f64 {
        let l = &self.limits;
        match angle {
            Some(q) if q > l.rom_max - l.rom_taper => l.pressure_cap * ((l.rom_max - q) / l.rom_taper).clamp(0.0, 1.0),
            _ => l.pressure_cap,
        }
    }

    fn raise(&mut self, fault: Fault) {
        self.epoch += 1;
        if self.latched.is_none() {
            self.latched = Some(fault.clone());
        }
        let ramping =
            matches!(self.state, SupervisorState::Active | SupervisorState::Stopping | SupervisorState::Inactive);
        self.state = if fault.is_hard() || !ramping || self.last == 0.0 {
            self.last = 0.0;
            SupervisorState::FaultLatched
        } else {
            SupervisorState::Stopping
        };
    }

    /// The first fault this tick's input shows, if any.
    fn check(&mut self, input: &TickInput, dt: f64) -> Option<Fault> {
        let l = self.limits;
        if let Some(why) = &input.link.lost {
            return Some(Fault::LinkLost { why: why.clone() });
        }
        let watching = matches!(self.state, SupervisorState::Active | SupervisorState::Stopping);
        self.late_in_row = if input.late { self.late_in_row + 1 } else { 0 };
        if let Some(s) = &input.sensors {
            // Pressure above the cap is a hazard whatever the state.
            if s.p_measured > l.pressure_cap + l.regulator_margin {
                return Some(Fault::RegulatorFailure { measured: s.p_measured });
            }
            // While inactive the device is vented and refuses to arm with a fault latched on
            // it; the self-test provokes and clears one (the watchdog proof).
            if watching && s.device_faults != 0 {
                return Some(Fault::Device { bits: s.device_faults });
            }
            if watching && (s.angle < l.rom_min || s.angle > l.rom_max) {
                return Some(Fault::RangeOfMotion { angle: s.angle });
            }
            for (channel, monitor) in self.emg.iter_mut().enumerate() {
                for sample in emg_prefix(&s.emg, s.emg_count) {
                    if let Some(problem) = monitor.push(sample[channel])
                        && watching
                    {
                        let why = match problem {
                            EmgProblem::FlatLine => "flat line for 0.5 s",
                            EmgProblem::Clipping => "clipping for 0.5 s",
                            EmgProblem::Mains => "dominated by mains interference for 0.5 s",
                            EmgProblem::NotFinite => "a sample that is not a number",
                        };
                        return Some(Fault::Emg { channel, why: why.into() });
                    }
                }
            }
            if let Some(f) = self.encoder_check(s, input.now) {
                return Some(f);
            }
        }
        if !watching {
            return None;
        }
        if self.state == SupervisorState::Active {
            match input.policy {
                Some(p) if !p.mpa.is_finite() || p.mpa.abs() > 10.0 * l.pressure_cap => {
                    return Some(Fault::PolicyOutput { value: p.mpa });
                }
                Some(p) if input.now - p.at > l.policy_timeout => {
                    return Some(Fault::PolicyStall { seconds: input.now - p.at });
                }
                None => {}
                _ => {}
            }
        }
        if self.late_in_row >= l.late_ticks {
            return Some(Fault::LateTicks { count: self.late_in_row });
        }
        if input.link.lost_last_second > l.max_lost_per_second {
            return Some(Fault::LossySensors { lost: input.link.lost_last_second });
        }
        let Some(s) = &input.sensors else {
            return Some(Fault::StaleSensors { age: f64::INFINITY });
        };
        let age = input.now - s.received_at;
        if age > l.sensor_max_age {
            return Some(Fault::StaleSensors { age });
        }
        if self.last > 0.0 && s.velocity.abs() > l.max_velocity {
            return Some(Fault::Velocity { velocity: s.velocity });
        }
        // The expected pressure is updated after the command; compare with the previous one.
        if (s.p_measured - self.expected_pressure).abs() > l.leak_tolerance {
            let since = *self.mismatch_since.get_or_insert(input.now - dt);
            if input.now - since > l.leak_time {
                return Some(Fault::PressureMismatch { measured: s.p_measured, expected: self.expected_pressure });
            }
        } else {
            self.mismatch_since = None;
        }
        // A live sensor's reading changes while the pressure moves: one that reads exactly the
        // same for the leak time while the expected pressure moves by more than the leak
        // tolerance is stuck (a stuck reading near the middle of an alternating command never
        // differs from the expected one by the tolerance for that long).
        match self.pressure_frozen {
            Some((since, p, e0)) if p == s.p_measured => {
                let moved = (self.expected_pressure - e0).abs();
                if input.now - since > l.leak_time && moved > l.leak_tolerance {
                    return Some(Fault::PressureSensor { measured: p, expected_change: moved });
                }
            }
            _ => self.pressure_frozen = Some((input.now, s.p_measured, self.expected_pressure)),
        }
        None
    }

    fn encoder_check(&mut self, s: &SensorReading, now: f64) -> Option<Fault> {
        let l = &self.limits;
        if !(s.angle.is_finite() && s.velocity.is_finite()) {
            return Some(Fault::Encoder { why: "reading is not a number".into() });
        }
        if let Some((_, q)) = self.last_angle
            && (s.angle - q).abs() > l.encoder_jump
        {
            let jump = (s.angle - q).abs();
            self.last_angle = Some((now, s.angle));
            return Some(Fault::Encoder { why: format!("jumped {:.1}° in one tick", jump.to_degrees()) });
        }
        self.last_angle = Some((now, s.angle));
        // Stuck: the angle exactly unchanged while the pressure moves.
        match self.stuck {
            Some((since, q, p)) if q == s.angle => {
                if now - since > l.encoder_stuck_time && (s.p_measured - p).abs() > l.encoder_stuck_pressure {
                    return Some(Fault::Encoder {
                        why: format!(
                            "stuck at {:.2}° for {:.2} s while the pressure changed by {:.3} MPa",
                            q.to_degrees(),
                            now - since,
                            (s.p_measured - p).abs()
                        ),
                    });
                }
            }
            _ => self.stuck = Some((now, s.angle, s.p_measured)),
        }
        None
    }
}
