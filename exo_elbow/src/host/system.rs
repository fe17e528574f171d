//! A task on the device as a [`System`]: the learning session's code runs unchanged on the
//! real exoskeleton (or its emulator). Each trial: self-test if the permit is void, arm, mark
//! the trial, the host loop, disarm; every trial's samples go to disk as they arrive, every
//! trial's record the moment it ends (one a fault interrupts marked incomplete), and what the
//! wearer is asked to do (rest, get ready, go) is published for the subject's monitor.

use crate::host::driver::{Driver, TrialView};
use crate::host::telemetry::{Event, FileEvent, Phase, StateEvent, TrialEnd};
use crate::host::trial_loop::host_trial;
use crate::trial::CONTROL_PERIOD;
use crate::trial::reference::Reference;
use crate::trial::task::ExoTask;
use crate::wire::protocol::mark;
use mtpilco_core::system::{Controller, System, Trajectory};
use mtpilco_core::{Error, Result};
use rand::Rng;
use rand::rngs::StdRng;
use serde::Serialize;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

/// One device shared by the tasks of a session (one wearer, one exoskeleton).
pub type SharedDriver = Arc<Mutex<Driver>>;

/// A trial as the device session keeps it (`device/trial-<task>-NNN.json`, or
/// `incomplete-<task>-NNN.json` when a fault stopped it): what the learning session's trial
/// file holds, and what only the device knows. An incomplete one is learned from only when the
/// session says so ([`Recovery::learn_from_incomplete`]).
#[derive(Clone, Debug, Serialize)]
pub struct DeviceTrial {
    pub task: String,
    pub trial: u32,
    /// What stopped the trial (none: it ran to its end).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fault: Option<String>,
    /// Seconds into the trial when it stopped (the whole trial when it did not).
    pub stopped_at: f64,
    /// The operator marked it disturbed while it ran (kept, and learned from, as any other).
    pub disturbed: bool,
    /// Ticks of the trial that started after their deadline.
    pub late_ticks: u64,
    pub trajectory: Trajectory,
}

pub use crate::host::console::{Decision, Operator};

/// What a session does when a trial meets a fault or a lost link.
#[derive(Clone, Default)]
pub struct Recovery {
    /// Hand an interrupted trial's periods that ended to the session as the trial (it is
    /// also kept as incomplete), instead of stopping the session with the fault. The next
    /// trial still needs the fault cleared, a self-test and an arm.
    pub learn_from_incomplete: bool,
    /// How long a trial that finds the link lost (the device unplugged, reset or answering in
    /// another session) waits for it to come back and reconnects (s); 0: the session stops.
    pub reconnect_within: f64,
    /// Who may clear a latched fault before the next trial (none: the session stops).
    pub operator: Option<Arc<dyn Operator>>,
}

impl std::fmt::Debug for Recovery {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recovery")
            .field("learn_from_incomplete", &self.learn_from_incomplete)
            .field("reconnect_within", &self.reconnect_within)
            .field("operator", &self.operator.is_some())
            .finish()
    }
}

/// A task of the device.
pub struct DeviceSystem {
    pub driver: SharedDriver,
    pub task: ExoTask,
    pub name: String,
    pub mvc: [f64; 2],
    pub previous_control_in_state: bool,
    /// Where every trial's record is written the moment it ends (none: only the error says
    /// what happened to an interrupted one).
    pub trial_dir: Option<PathBuf>,
    pub recovery: Recovery,
    /// When the last trial's first tick came (host clock, s).
    pub last_trial_started_at: Option<f64>,
    /// The start posture (rad) a trial waits for, the arm at rest there (none: no wait).
    pub start_angle: Option<f64>,
    /// The reference the wearer is shown (its start posture is also `start_angle`'s default).
    pub reference: Reference,
    /// Seconds the subject is shown "get ready" before a trial arms (0: none), on top of the
    /// pre-roll's second.
    pub countdown: f64,
    trials: u32,
}

/// Seconds a trial waits for the arm to come to rest at the start posture.
pub const REST_WITHIN: f64 = 10.0;

impl DeviceSystem {
    pub fn new(
        driver: SharedDriver,
        name: &str,
        task: ExoTask,
        mvc: [f64; 2],
        previous_control_in_state: bool,
    ) -> Self {
        let reference = Reference::default();
        Self {
            driver,
            task,
            name: name.into(),
            mvc,
            previous_control_in_state,
            trial_dir: None,
            recovery: Recovery::default(),
            last_trial_started_at: None,
            start_angle: Some(reference.start_rad),
            reference,
            countdown: 0.0,
            trials: 0,
        }
    }
}

/// The error of a session the operator stopped.
fn stopped(what: String) -> Error {
    Error::Invalid { what, reason: "stopped by the operator".into() }
}

/// The error of a session whose latched `fault` nobody cleared.
fn not_cleared(what: String, fault: &str) -> Error {
    Error::Invalid { what, reason: format!("fault latched ({fault}); nothing is armed until an operator clears it") }
}

impl DeviceSystem {
    /// Before a trial: a lost link is reconnected (within [`Recovery::reconnect_within`]), an
    /// operator's pause is waited out, a latched fault is cleared if the operator says so, and
    /// the arm is brought to rest at the start; otherwise the session stops here, with nothing
    /// armed.
    fn recover(&self, driver: &mut Driver, trial: u32) -> Result<()> {
        let what = || format!("device before trial {trial} of task {}", self.name);
        let operator = self.recovery.operator.as_deref();
        let stopping = || operator.is_some_and(|o| o.stopping());
        driver.publish_phase(Phase::Rest, &self.name, trial, None);
        // A host busy between trials learns how the link is from a couple of ticks.
        driver.idle(2.0 * crate::trial::TICK)?;
        if let Some(why) = driver.link_lost() {
            if self.recovery.reconnect_within <= 0.0 {
                return Err(Error::Invalid {
                    what: what(),
                    reason: format!("link lost ({why}); no reconnection time set"),
                });
            }
            let why = why.to_string();
            driver
                .reconnect(self.recovery.reconnect_within)
                .map_err(|e| Error::Invalid { what: what(), reason: format!("link lost ({why}): {e}") })?;
        }
        if operator.is_some_and(|o| o.holding()) {
            driver.publish_phase(Phase::Paused, &self.name, trial, None);
            while operator.is_some_and(|o| o.holding()) && !stopping() {
                driver.idle(0.1)?;
            }
            driver.publish_phase(Phase::Rest, &self.name, trial, None);
        }
        if stopping() {
            return Err(stopped(what()));
        }
        if let Some(fault) = driver.latched_fault() {
            driver.publish_phase(Phase::Fault, &self.name, trial, None);
            let refused = || not_cleared(what(), &fault);
            let Some(op) = operator else { return Err(refused()) };
            op.awaiting_clear(Some(&fault));
            let outcome = loop {
                match op.decide(&fault) {
                    Decision::Stop if op.stopping() => break Err(stopped(what())),
                    Decision::Stop => break Err(refused()),
                    Decision::Wait => driver.idle(0.1)?,
                    // The device refuses while the cause is there: the operator is told, and
                    // the session waits on.
                    Decision::Clear => match driver.clear() {
                        Ok(()) => break Ok(()),
                        Err(e) => {
                            eprintln!("clear refused: {e}");
                            driver.publish(Event::Action(crate::host::telemetry::ActionEvent {
                                action: "clear".into(),
                                accepted: false,
                                detail: e.to_string(),
                                wall_ms: crate::host::telemetry::wall_ms(),
                            }));
                        }
                    },
                }
            };
            op.awaiting_clear(None);
            outcome?;
            driver.publish_phase(Phase::Rest, &self.name, trial, None);
        }
        // A trial starts from the start posture at rest, as the simulator's do (and as the
        // model's initial state distribution says): the wearer brings the arm back first.
        if let Some(start) = self.start_angle
            && let Err((angle, velocity)) = driver.await_rest_at(start, REST_WITHIN)?
        {
            return Err(Error::Invalid {
                what: what(),
                reason: format!(
                    "the arm is not at rest at the start posture after {REST_WITHIN} s: at {:.1}°, {:.1}°/s \
                     (start {:.1}°, within {:.0}°)",
                    angle.to_degrees(),
                    velocity.to_degrees(),
                    start.to_degrees(),
                    crate::host::driver::POSTURE_TOLERANCE.to_degrees()
                ),
            });
        }
        Ok(())
    }

    /// Runs one trial and keeps its record (on disk, with `trial_dir`, the moment it ends):
    /// complete, or stopped by a fault (then `fault` says which). An error when the trial could
    /// not start (a fault nobody cleared, a lost link, a failed self-test, the operator's stop
    /// before it) or the link failed under it.
    pub fn run_device_trial(
        &mut self,
        controller: &mut dyn Controller,
        steps: usize,
        rng: &mut StdRng,
    ) -> Result<DeviceTrial> {
        let noise_seed = rng.random::<u64>();
        self.trials += 1;
        let trial = self.trials;
        let driver = self.driver.clone();
        let mut driver = driver.lock().map_err(|_| Error::Invalid {
            what: "device driver".into(),
            reason: "a thread panicked while driving the device".into(),
        })?;
        let operator = self.recovery.operator.clone();
        // Until armed: a fault that latches during the self-test or the countdown (or refuses
        // the arm) sends the trial back to the operator, and from the start again.
        loop {
            self.recover(&mut driver, trial)?;
            if !driver.permit_valid() {
                let report = driver.self_test()?;
                if !report.passed {
                    let failed: Vec<String> = report
                        .checks
                        .iter()
                        .filter(|c| !c.passed)
                        .map(|c| format!("{}: {}", c.name, c.detail))
                        .collect();
                    return Err(Error::Invalid { what: "device self-test".into(), reason: failed.join("; ") });
                }
            }
            if let Some(op) = &operator {
                op.trial_running(true);
            }
            if self.countdown > 0.0 {
                let go_in = self.countdown + crate::trial::PRE_ROLL;
                driver.publish_phase(Phase::GetReady, &self.name, trial, Some(go_in));
                driver.idle(self.countdown)?;
                if operator.as_ref().is_some_and(|o| o.stopping()) {
                    return Err(stopped(format!("device before trial {trial} of task {}", self.name)));
                }
            }
            let armed = match driver.latched_fault() {
                Some(_) => Ok(false),
                None => driver.arm().map(|_| true),
            };
            match armed {
                Ok(true) => break,
                Err(e) if driver.latched_fault().is_none() => return Err(e),
                _ if operator.is_none() => {
                    let fault = driver.latched_fault().unwrap_or_default();
                    return Err(not_cleared(format!("device before trial {trial} of task {}", self.name), &fault));
                }
                _ => {}
            }
        }
        let steps_u16 = u16::try_from(steps)
            .map_err(|_| Error::Invalid { what: "trial steps".into(), reason: format!("{steps} is too many") })?;
        driver.mark(mark::TRIAL_START, trial, steps_u16, self.task.load_kg, self.task.amplitude_rad, noise_seed)?;
        // The trial's samples start with the trial's first tick.
        driver.align();
        driver.publish_phase(Phase::GetReady, &self.name, trial, Some(crate::trial::PRE_ROLL));
        driver.show_trial(Some(TrialView {
            task: self.name.clone(),
            trial,
            amplitude: self.task.amplitude_rad,
            reference: self.reference.clone(),
        }));
        self.last_trial_started_at = Some(driver.now());
        let late_before = driver.timing.overruns;
        let result = host_trial(&mut *driver, controller, steps, self.mvc, self.previous_control_in_state);
        driver.show_trial(None);
        let end =
            driver.mark(mark::TRIAL_END, trial, steps_u16, self.task.load_kg, self.task.amplitude_rad, noise_seed);
        let disarmed = driver.disarm();
        let disturbed = operator.as_ref().is_some_and(|o| o.take_disturbed());
        if let Some(op) = &operator {
            op.trial_running(false);
        }
        driver.publish_phase(Phase::Rest, &self.name, trial, None);
        let out = result?;
        end?;
        disarmed?;
        let record = DeviceTrial {
            task: self.name.clone(),
            trial,
            fault: out.interrupted.as_ref().map(|f| f.to_string()),
            stopped_at: out.stopped_at,
            disturbed,
            late_ticks: driver.timing.overruns - late_before,
            trajectory: out.trajectory,
        };
        self.keep(&driver, &record)?;
        if out.late_windows > 0 {
            // Not a fault (the supervisor saw fresh sensors throughout), and the periods kept
            // are whole: the operator hears of it, the session goes on.
            eprintln!(
                "device trial {trial} of task {}: the EMG of the last {} period(s) came too late; \
                 the trial keeps its first {} periods",
                self.name,
                out.late_windows,
                record.trajectory.controls.len()
            );
        }
        Ok(record)
    }

    /// Publishes the trial's states and end, and writes its record.
    fn keep(&self, driver: &Driver, record: &DeviceTrial) -> Result<()> {
        let now = driver.now();
        let t = &record.trajectory;
        for (period, x) in t.states.iter().enumerate() {
            driver.publish(Event::State(StateEvent {
                task: record.task.clone(),
                trial: record.trial,
                period,
                state: x.clone(),
                control: t.controls.get(period).and_then(|u| u.first().copied()),
                host_time: now,
            }));
        }
        driver.publish(Event::TrialEnd(TrialEnd {
            task: record.task.clone(),
            trial: record.trial,
            periods: t.controls.len(),
            fault: record.fault.clone(),
            late_ticks: record.late_ticks,
            disturbed: record.disturbed,
            host_time: now,
        }));
        let Some(path) = self.record_path(record) else { return Ok(()) };
        let kind = if record.fault.is_some() { "incomplete" } else { "complete" };
        let json = serde_json::to_vec_pretty(record)
            .map_err(|e| Error::Invalid { what: format!("{kind} trial"), reason: e.to_string() })?;
        mtpilco_core::output::persist::write_durably(&path, &json)?;
        driver.publish(Event::File(FileEvent {
            path: path.display().to_string(),
            what: format!("{kind} trial"),
            wall_ms: crate::host::telemetry::wall_ms(),
        }));
        Ok(())
    }

    /// Where `record` is kept, if trials are kept.
    pub fn record_path(&self, record: &DeviceTrial) -> Option<PathBuf> {
        let kind = if record.fault.is_some() { "incomplete" } else { "trial" };
        self.trial_dir.as_ref().map(|d| {
            d.join(format!("{kind}-{}-{:03}.json", mtpilco_core::learn::task::file_safe(&record.task), record.trial))
        })
    }
}

impl System for DeviceSystem {
    fn state_dim(&self) -> usize {
        if self.previous_control_in_state { 5 } else { 4 }
    }
    fn control_dim(&self) -> usize {
        1
    }
    fn dt(&self) -> f64 {
        CONTROL_PERIOD
    }

    fn run_trial(&mut self, controller: &mut dyn Controller, steps: usize, rng: &mut StdRng) -> Result<Trajectory> {
        let record = self.run_device_trial(controller, steps, rng)?;
        let Some(fault) = &record.fault else { return Ok(record.trajectory) };
        if self.recovery.learn_from_incomplete && !record.trajectory.controls.is_empty() {
            return Ok(record.trajectory);
        }
        let saved = self.record_path(&record).map(|p| format!(" (kept in {})", p.display())).unwrap_or_default();
        Err(Error::Invalid {
            what: format!("device trial {} of task {}", record.trial, self.name),
            reason: format!("stopped by the supervisor at {:.2} s: {fault}{saved}", record.stopped_at),
        })
    }
}
