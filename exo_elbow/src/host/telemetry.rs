//! What a device session shows as it runs: every tick (angle, reference, the four pressures,
//! EMG, supervisor, link), the trial's phases, faults, progress and the files written, as JSON
//! events. Publishing never waits: the events go to a journal written by a thread of its own
//! (what `exo replay` plays back) and to whoever watches (the console's pages), which may miss
//! some; the trial files never depend on either.

use crate::emg::monitor::EmgProblem;
use crate::safety::supervisor::SupervisorState;
use crate::trial::reference::Reference;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};

/// Milliseconds since the Unix epoch on this machine's clock: what a page on the same machine
/// compares its own clock with, to know how late it shows a tick.
pub fn wall_ms() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64() * 1e3)
}

/// One event of a session.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "kebab-case")]
pub enum Event {
    /// What the session is: first in every journal.
    Session(SessionInfo),
    Tick(TickEvent),
    /// The wearer's side of a trial: rest, get ready, go, paused.
    Phase(PhaseEvent),
    /// A period's state as the trial records it (what its trial file holds).
    State(StateEvent),
    /// The supervisor latched a fault.
    Fault(FaultEvent),
    /// The operator cleared the latched fault (a self-test comes next).
    Cleared {
        host_time: f64,
        wall_ms: f64,
    },
    Progress(Progress),
    /// A file the session wrote (a trial, a self-test report, ...), the moment it landed.
    File(FileEvent),
    /// A trial ended: complete, or stopped by a fault.
    TrialEnd(TrialEnd),
    /// An operator action and what became of it.
    Action(ActionEvent),
    /// The session ended, and why.
    Ended {
        why: String,
        wall_ms: f64,
    },
}

impl Event {
    /// The host time (s) the event happened at, where it has one.
    pub fn host_time(&self) -> Option<f64> {
        match self {
            Event::Tick(t) => Some(t.host_time),
            Event::Phase(p) => Some(p.host_time),
            Event::State(s) => Some(s.host_time),
            Event::Fault(f) => Some(f.host_time),
            Event::Cleared { host_time, .. } => Some(*host_time),
            Event::TrialEnd(t) => Some(t.host_time),
            _ => None,
        }
    }
}

/// The session's setting: what the pages draw with.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SessionInfo {
    /// `learn`, `run`, `selftest`, ...
    pub command: String,
    /// The session folder.
    pub folder: String,
    /// The device link.
    pub device: String,
    /// The reference's geometry (start posture, display gain, rise time).
    pub reference: Reference,
    /// The supervisor's range of motion (deg) and pressure cap (MPa).
    pub rom_deg: [f64; 2],
    pub pressure_cap: f64,
    pub watchdog_ms: u16,
    /// The wall clock at the start (ms since the epoch).
    pub wall_ms: f64,
    /// Played back by `exo replay` (actions refused), not live.
    #[serde(default)]
    pub replay: bool,
}

/// One 20 ms tick as the host saw it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TickEvent {
    /// Host time (s) at the tick's end, and the wall clock then (ms since the epoch).
    pub host_time: f64,
    pub wall_ms: f64,
    /// The device's clock at the newest batch's sample (µs).
    pub device_time_us: u64,
    pub angle_deg: f64,
    pub velocity_deg_s: f64,
    /// The trial's time (s from the reference's start; negative in the pre-roll) and the
    /// reference shown then (deg): only while a trial runs.
    pub trial_time: Option<f64>,
    pub reference_deg: Option<f64>,
    /// The policy's wish (MPa; only while a trial runs), what the supervisor let through, what
    /// the device applied and what it measured.
    pub p_commanded: Option<f64>,
    pub p_clamped: f64,
    pub p_applied: f64,
    pub p_measured: f64,
    /// Filtered EMG envelopes, biceps and triceps (% MVC; only while a trial runs).
    pub emg_pct: Option<[f64; 2]>,
    /// The EMG monitor's verdict on each channel's last 0.5 s (none: fine).
    pub emg_quality: [Option<EmgProblem>; 2],
    pub supervisor: SupervisorState,
    /// The device's status and fault bits (names).
    pub device_status: u16,
    pub device_faults: String,
    /// This tick started after its deadline; late ticks since the session began.
    pub late: bool,
    pub late_ticks: u64,
    /// The latest command-to-apply time (ms), sensor batches lost in the last second.
    pub round_trip_ms: Option<f64>,
    pub lost_last_second: u32,
}

/// What the wearer is asked to do.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Phase {
    /// Between trials, or bringing the arm back to the start posture.
    Rest,
    /// The countdown: hold still at the start, the trial begins in `go_in` s.
    GetReady,
    /// The reference moves: track it.
    Go,
    /// The operator paused the session before the next trial.
    Paused,
    /// A fault is latched: waiting for the operator.
    Fault,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PhaseEvent {
    pub phase: Phase,
    pub task: String,
    /// The trial (1-based, per task) it is about.
    pub trial: u32,
    /// Seconds until the reference starts (with `get-ready`).
    pub go_in: Option<f64>,
    pub host_time: f64,
    pub wall_ms: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StateEvent {
    pub task: String,
    pub trial: u32,
    /// The period (0 = x_0).
    pub period: usize,
    pub state: Vec<f64>,
    /// The control applied from this state (none for the last).
    pub control: Option<f64>,
    pub host_time: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FaultEvent {
    /// What the supervisor latched, in words (its cause).
    pub cause: String,
    /// Vented at once (hard) or ramped down first (soft).
    pub hard: bool,
    pub host_time: f64,
    pub wall_ms: f64,
}

/// Where the session is.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    pub task: String,
    /// Trial k of n of this task (1-based).
    pub trial: usize,
    pub trials: usize,
    /// Session s of n (1-based; learning only).
    pub session: Option<usize>,
    pub sessions: Option<usize>,
    /// The learning iteration (1-based), the policy's predicted cost of it and the real cost of
    /// the trials run with it so far (learning only).
    pub iteration: Option<usize>,
    pub predicted_cost: Option<f64>,
    pub real_cost: Option<f64>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FileEvent {
    pub path: String,
    /// What it holds: trial, incomplete-trial, selftest, mvc, timing, strategy, checkpoint.
    pub what: String,
    pub wall_ms: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialEnd {
    pub task: String,
    pub trial: u32,
    /// Periods recorded, and the fault that stopped the trial (none: complete).
    pub periods: usize,
    pub fault: Option<String>,
    /// Ticks of this trial that started after their deadline.
    pub late_ticks: u64,
    pub disturbed: bool,
    pub host_time: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActionEvent {
    pub action: String,
    pub accepted: bool,
    pub detail: String,
    pub wall_ms: f64,
}

/// A watcher of the events: given each one and its JSON; must return at once.
pub type Watcher = Box<dyn Fn(&Event, &Arc<str>) + Send + Sync>;

/// Where a session's events go: a journal on disk and any watchers.
#[derive(Default)]
pub struct Telemetry {
    journal: Mutex<Option<Journal>>,
    watchers: Mutex<Vec<Watcher>>,
}

impl Telemetry {
    pub fn new() -> Arc<Self> {
        Arc::new(Self::default())
    }

    /// Journals every event from now on to `path` (JSON lines), written by a thread of its own.
    pub fn journal_to(&self, path: &Path) -> std::io::Result<()> {
        let journal = Journal::create(path)?;
        *self.journal.lock().unwrap_or_else(|e| e.into_inner()) = Some(journal);
        Ok(())
    }

    /// Adds a watcher.
    pub fn watch(&self, watcher: Watcher) {
        self.watchers.lock().unwrap_or_else(|e| e.into_inner()).push(watcher);
    }

    /// Publishes `event`: serialized once, handed to the journal's thread and to the watchers.
    pub fn publish(&self, event: Event) {
        let Ok(json) = serde_json::to_string(&event) else { return };
        self.publish_json(&event, json.into());
    }

    /// Publishes an event already serialized (a replay passes the journal's lines on).
    pub fn publish_json(&self, event: &Event, json: Arc<str>) {
        if let Some(j) = self.journal.lock().unwrap_or_else(|e| e.into_inner()).as_ref() {
            j.send(json.clone());
        }
        for w in self.watchers.lock().unwrap_or_else(|e| e.into_inner()).iter() {
            w(event, &json);
        }
    }

    /// Waits until the journal holds every event published so far, and closes it.
    pub fn finish(&self) {
        if let Some(j) = self.journal.lock().unwrap_or_else(|e| e.into_inner()).take() {
            j.close();
        }
    }
}

/// The journal's writer thread and the channel to it (unbounded: the control loop never waits
/// on the disk; the thread writes and flushes each line).
struct Journal {
    tx: mpsc::Sender<Arc<str>>,
    thread: std::thread::JoinHandle<()>,
}

impl Journal {
    fn create(path: &Path) -> std::io::Result<Self> {
        let file = std::fs::File::create(path)?;
        let (tx, rx) = mpsc::channel::<Arc<str>>();
        let path: PathBuf = path.into();
        let thread = std::thread::Builder::new().name("journal".into()).spawn(move || {
            let mut w = std::io::BufWriter::new(file);
            while let Ok(line) = rx.recv() {
                let written = writeln!(w, "{line}").and_then(|_| {
                    // What is queued is written before the flush: one flush a burst.
                    while let Ok(more) = rx.try_recv() {
                        writeln!(w, "{more}")?;
                    }
                    w.flush()
                });
                if let Err(e) = written {
                    eprintln!("journal {}: {e}; no more events are journaled", path.display());
                    return;
                }
            }
            let _ = w.get_ref().sync_all();
        })?;
        Ok(Self { tx, thread })
    }

    fn send(&self, line: Arc<str>) {
        let _ = self.tx.send(line);
    }

    fn close(self) {
        drop(self.tx);
        let _ = self.thread.join();
    }
}

/// Reads a journal: its events with their JSON lines, in order. A line that does not parse
/// names its place (a journal cut short by a crash ends at its last whole line).
pub fn read_journal(path: &Path) -> mtpilco_core::Result<Vec<(Event, Arc<str>)>> {
    let text = std::fs::read_to_string(path).map_err(|e| mtpilco_core::Error::Invalid {
        what: format!("journal {}", path.display()),
        reason: e.to_string(),
    })?;
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    let mut events = Vec::with_capacity(lines.len());
    for (i, line) in lines.iter().enumerate() {
        match serde_json::from_str::<Event>(line) {
            Ok(e) => events.push((e, Arc::from(*line))),
            // Only the last line may be cut short.
            Err(_) if i + 1 == lines.len() && !text.ends_with('\n') => break,
            Err(e) => {
                return Err(mtpilco_core::Error::Invalid {
                    what: format!("journal {} line {}", path.display(), i + 1),
                    reason: e.to_string(),
                });
            }
        }
    }
    Ok(events)
}
