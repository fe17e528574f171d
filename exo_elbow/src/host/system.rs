//! A task on the device as a [`System`]: the learning session's code runs unchanged on the
//! real exoskeleton (or its emulator). Each trial: self-test if the permit is void, arm, mark
//! the trial, the host loop, disarm; every trial's samples go to disk as they arrive, and a
//! trial a fault interrupts is kept, marked incomplete.

use crate::host::driver::Driver;
use crate::host::trial_loop::host_trial;
use crate::trial::CONTROL_PERIOD;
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

/// A trial the supervisor stopped: kept on disk, learned from only when the session says so
/// ([`Recovery::learn_from_incomplete`]).
#[derive(Clone, Debug, Serialize)]
pub struct IncompleteTrial {
    pub task: String,
    pub trial: u32,
    pub fault: String,
    pub stopped_at: f64,
    pub trajectory: Trajectory,
}

/// Who clears a latched fault: a person who has checked the wearer and the device. A trial
/// that finds a fault latched asks before anything is armed; no operator, or no answer, is no.
pub trait Operator: Send + Sync {
    /// Whether to clear `fault` (what the supervisor latched) now.
    fn clear(&self, fault: &str) -> bool;
}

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
    /// Where incomplete trials are written (none: only the error says what happened).
    pub incomplete_dir: Option<PathBuf>,
    pub recovery: Recovery,
    /// When the last trial's first tick came (host clock, s).
    pub last_trial_started_at: Option<f64>,
    /// The start posture (rad) a trial waits for, the arm at rest there (none: no wait).
    pub start_angle: Option<f64>,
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
        Self {
            driver,
            task,
            name: name.into(),
            mvc,
            previous_control_in_state,
            incomplete_dir: None,
            recovery: Recovery::default(),
            last_trial_started_at: None,
            start_angle: Some(crate::trial::reference::Reference::default().start_rad),
            trials: 0,
        }
    }
}

impl DeviceSystem {
    /// Before a trial: a lost link is reconnected (within [`Recovery::reconnect_within`]) and a
    /// latched fault is cleared if the operator says so; otherwise the session stops here,
    /// with nothing armed.
    fn recover(&self, driver: &mut Driver, trial: u32) -> Result<()> {
        let what = || format!("device before trial {trial} of task {}", self.name);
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
        if let Some(fault) = driver.latched_fault() {
            let cleared = self.recovery.operator.as_ref().is_some_and(|op| op.clear(&fault));
            if !cleared {
                return Err(Error::Invalid {
                    what: what(),
                    reason: format!("fault latched ({fault}); nothing is armed until an operator clears it"),
                });
            }
            driver.clear()?;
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
        let noise_seed = rng.random::<u64>();
        self.trials += 1;
        let trial = self.trials;
        let mut driver = self.driver.lock().map_err(|_| Error::Invalid {
            what: "device driver".into(),
            reason: "a thread panicked while driving the device".into(),
        })?;
        self.recover(&mut driver, trial)?;
        if !driver.permit_valid() {
            let report = driver.self_test()?;
            if !report.passed {
                let failed: Vec<String> =
                    report.checks.iter().filter(|c| !c.passed).map(|c| format!("{}: {}", c.name, c.detail)).collect();
                return Err(Error::Invalid { what: "device self-test".into(), reason: failed.join("; ") });
            }
        }
        driver.arm()?;
        let steps_u16 = u16::try_from(steps)
            .map_err(|_| Error::Invalid { what: "trial steps".into(), reason: format!("{steps} is too many") })?;
        driver.mark(mark::TRIAL_START, trial, steps_u16, self.task.load_kg, self.task.amplitude_rad, noise_seed)?;
        // The trial's samples start with the trial's first tick.
        driver.align();
        self.last_trial_started_at = Some(driver.now());
        let result = host_trial(&mut *driver, controller, steps, self.mvc, self.previous_control_in_state);
        let end =
            driver.mark(mark::TRIAL_END, trial, steps_u16, self.task.load_kg, self.task.amplitude_rad, noise_seed);
        let disarmed = driver.disarm();
        let out = result?;
        end?;
        disarmed?;
        if let Some(f) = out.interrupted {
            let record = IncompleteTrial {
                task: self.name.clone(),
                trial,
                fault: f.to_string(),
                stopped_at: out.stopped_at,
                trajectory: out.trajectory,
            };
            let mut saved = String::new();
            if let Some(dir) = &self.incomplete_dir {
                let path = dir
                    .join(format!("incomplete-{}-{trial:03}.json", mtpilco_core::learn::task::file_safe(&self.name)));
                let json = serde_json::to_vec_pretty(&record)
                    .map_err(|e| Error::Invalid { what: "incomplete trial".into(), reason: e.to_string() })?;
                mtpilco_core::output::persist::write_durably(&path, &json)?;
                saved = format!(" (kept in {})", path.display());
            }
            if self.recovery.learn_from_incomplete && !record.trajectory.controls.is_empty() {
                return Ok(record.trajectory);
            }
            return Err(Error::Invalid {
                what: format!("device trial {trial} of task {}", self.name),
                reason: format!("stopped by the supervisor at {:.2} s: {}{saved}", out.stopped_at, record.fault),
            });
        }
        if out.late_windows > 0 {
            // Not a fault (the supervisor saw fresh sensors throughout), and the periods kept
            // are whole: the operator hears of it, the session goes on.
            eprintln!(
                "device trial {trial} of task {}: the EMG of the last {} period(s) came too late; \
                 the trial keeps its first {} periods",
                self.name,
                out.late_windows,
                out.trajectory.controls.len()
            );
        }
        Ok(out.trajectory)
    }
}
