//! `--display` on the device commands (the subject's monitor and the operator's console served
//! by the session), the journal every device session keeps, and `exo replay`.

use anyhow::{Context, Result, bail};
use mtpilco_core::learn::observer::Observer;
use mtpilco_exo_elbow::display::Display;
use mtpilco_exo_elbow::host::console::{Console, Operator};
use mtpilco_exo_elbow::host::driver::Driver;
use mtpilco_exo_elbow::host::telemetry::{Event, FileEvent, Progress, SessionInfo, Telemetry, read_journal, wall_ms};
use mtpilco_exo_elbow::trial::reference::Reference;
use std::path::Path;
use std::sync::Arc;

/// `--display [ADDR]` and `--countdown`.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct DisplayArgs {
    /// Serve the subject's monitor and the operator's console from this command, on ADDR
    /// (default 127.0.0.1 and a free port; both addresses are printed on standard error). The
    /// console's clear replaces the terminal's; the page is never needed for safety.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:0")]
    pub display: Option<String>,
    /// Seconds of "get ready" the subject is shown before each trial arms, on top of the
    /// second of rest the trial begins with (with --display).
    #[arg(long, default_value_t = 3.0)]
    pub countdown: f64,
}

/// Who watches a device session: its telemetry (journaled beside the sensor batches), and the
/// pages with their console when `--display` asks for them.
pub struct Watching {
    pub telemetry: Arc<Telemetry>,
    console: Option<Arc<Console>>,
    display: Option<Display>,
    countdown: f64,
}

impl Watching {
    /// Starts the pages if `args` asks for them.
    pub fn new(args: &DisplayArgs) -> Result<Self> {
        if !(args.countdown.is_finite() && (0.0..=60.0).contains(&args.countdown)) {
            bail!("--countdown {}: must be within [0, 60] s", args.countdown);
        }
        let telemetry = Telemetry::new();
        let (console, display) = match &args.display {
            Some(addr) => {
                let console = Console::new(telemetry.clone());
                let display = Display::serve(addr, &telemetry, console.clone())
                    .with_context(|| format!("--display {addr}: cannot serve the pages there"))?;
                eprintln!("subject's monitor: {}", display.subject_url());
                eprintln!("operator's console: {}", display.operator_url());
                (Some(console), Some(display))
            }
            None => (None, None),
        };
        Ok(Self { telemetry, console, display, countdown: args.countdown })
    }

    /// Who clears a latched fault: the console's operator with `--display`, else the terminal's.
    pub fn operator(&self) -> Arc<dyn Operator> {
        match &self.console {
            Some(c) => c.clone(),
            None => Arc::new(super::exo_device_cli::TerminalOperator),
        }
    }

    /// The countdown before each trial: the subject only sees one with the pages.
    pub fn countdown(&self) -> f64 {
        if self.display.is_some() { self.countdown } else { 0.0 }
    }

    /// Watches `driver`, journals to `journal` (if given) and announces the session.
    pub fn attach(&self, driver: &mut Driver, journal: Option<&Path>, info: (&str, &Path, &Reference)) -> Result<()> {
        if let Some(j) = journal {
            self.telemetry.journal_to(j).with_context(|| format!("creating the journal {}", j.display()))?;
        }
        driver.attach(self.telemetry.clone(), Some(self.operator()));
        let (command, folder, reference) = info;
        let limits = driver.supervisor_limits();
        self.telemetry.publish(Event::Session(SessionInfo {
            command: command.into(),
            folder: folder.display().to_string(),
            device: driver.describe(),
            reference: reference.clone(),
            rom_deg: [limits.rom_min.to_degrees(), limits.rom_max.to_degrees()],
            pressure_cap: limits.pressure_cap,
            watchdog_ms: driver.watchdog_ms(),
            wall_ms: wall_ms(),
            replay: false,
        }));
        Ok(())
    }

    /// A file the session wrote.
    pub fn file(&self, path: &Path, what: &str) {
        self.telemetry.publish(Event::File(FileEvent {
            path: path.display().to_string(),
            what: what.into(),
            wall_ms: wall_ms(),
        }));
    }

    pub fn progress(&self, progress: Progress) {
        self.telemetry.publish(Event::Progress(progress));
    }

    /// The session ended (`outcome`): the pages are told, the journal is closed, and the pages
    /// get a moment to show it before the process goes.
    pub fn end<T>(&self, outcome: &Result<T>) {
        let why = match outcome {
            Ok(_) => "done".to_string(),
            Err(e) => format!("{e:#}"),
        };
        self.telemetry.publish(Event::Ended { why, wall_ms: wall_ms() });
        self.telemetry.finish();
        if self.display.as_ref().is_some_and(|d| d.watchers() > 0) {
            std::thread::sleep(std::time::Duration::from_millis(500));
        }
    }
}

/// The learning session's progress on the console: trial k of n of each task, the iteration,
/// the optimizer's predicted cost and the real cost of the trials run with that policy.
pub struct ProgressObserver<'a> {
    pub watching: &'a Watching,
    pub trials_per_task: usize,
    pub initial_trials: usize,
    pub session: usize,
    pub sessions: usize,
    /// The real cost of a trial (the session's cost, summed over its states after x_0).
    pub cost: Box<dyn mtpilco_core::cost::Cost>,
    pub folder: std::path::PathBuf,
    iteration: Option<usize>,
    predicted: Option<f64>,
    real: f64,
}

impl<'a> ProgressObserver<'a> {
    pub fn new(
        watching: &'a Watching,
        config: &mtpilco_exo_elbow::ScenarioConfig,
        session: usize,
        folder: &Path,
    ) -> Result<Self> {
        let dim = if config.model_previous_pressure { 5 } else { 4 };
        Ok(Self {
            watching,
            trials_per_task: config.initial_trials + config.learning_trials,
            initial_trials: config.initial_trials,
            session: session + 1,
            sessions: config.sessions,
            cost: Box::new(mtpilco_exo_elbow::scenarios::experiment::emg_cost_on(dim)),
            folder: folder.into(),
            iteration: None,
            predicted: None,
            real: 0.0,
        })
    }
}

impl Observer for ProgressObserver<'_> {
    fn trial_done(
        &mut self,
        task: &str,
        index: usize,
        trial: &mtpilco_core::system::Trajectory,
    ) -> mtpilco_core::Result<()> {
        if index >= self.initial_trials {
            self.real += trial
                .states
                .get(1..)
                .unwrap_or_default()
                .iter()
                .map(|x| self.cost.instant(&nalgebra::DVector::from_column_slice(x)))
                .sum::<f64>();
        }
        let stem = format!("{}-{index:04}", mtpilco_core::learn::task::file_safe(task));
        self.watching.file(&self.folder.join("trials").join(format!("{stem}.json")), "trial");
        self.watching.progress(Progress {
            task: task.into(),
            trial: index + 1,
            trials: self.trials_per_task,
            session: Some(self.session),
            sessions: Some(self.sessions),
            iteration: self.iteration.map(|i| i + 1),
            predicted_cost: self.predicted,
            real_cost: self.iteration.map(|_| self.real),
        });
        Ok(())
    }
    fn optimized(&mut self, iteration: usize, _restart: usize, minimum: &mtpilco_core::optim::Minimum) {
        if self.iteration != Some(iteration) {
            self.iteration = Some(iteration);
            self.predicted = None;
            self.real = 0.0;
        }
        if self.predicted.is_none_or(|p| minimum.value < p) {
            self.predicted = Some(minimum.value);
        }
    }
}

/// `exo replay DIR`: plays a device session's journals back to the pages at `speed`× (every
/// event at its recorded time; actions refused) once the first page is open, then serves them
/// for `hold` s more (none: until interrupted).
pub fn replay(dir: &Path, display: &str, speed: f64, hold: Option<f64>) -> Result<()> {
    if !(speed.is_finite() && speed > 0.0) {
        bail!("--speed {speed}: must be a positive number");
    }
    let mut journals: Vec<_> = std::fs::read_dir(dir.join("device"))
        .with_context(|| format!("{}: not a device session folder (no device/)", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.file_name().is_some_and(|n| n.to_string_lossy().starts_with("journal-")))
        .collect();
    journals.sort();
    if journals.is_empty() {
        bail!("{}: no device/journal-*.jsonl to replay", dir.display());
    }
    let telemetry = Telemetry::new();
    let console = Console::replay(telemetry.clone());
    let pages = Display::serve(display, &telemetry, console)
        .with_context(|| format!("--display {display}: cannot serve the pages there"))?;
    eprintln!("subject's monitor: {}", pages.subject_url());
    eprintln!("operator's console: {}", pages.operator_url());
    // A replay is watched from its start: it waits for the first page.
    eprintln!("waiting for a page to open");
    while pages.watchers() == 0 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    for journal in &journals {
        let events = read_journal(journal)?;
        eprintln!("replaying {} ({} events) at {speed}×", journal.display(), events.len());
        let started = std::time::Instant::now();
        let first = events.iter().find_map(|(e, _)| e.host_time());
        for (event, json) in events {
            if let (Some(t0), Some(t)) = (first, event.host_time()) {
                let due = std::time::Duration::from_secs_f64(((t - t0) / speed).max(0.0));
                if let Some(wait) = due.checked_sub(started.elapsed()) {
                    std::thread::sleep(wait);
                }
            }
            match event {
                Event::Session(mut info) => {
                    info.replay = true;
                    telemetry.publish(Event::Session(info));
                }
                other => telemetry.publish_json(&other, json),
            }
        }
    }
    eprintln!("replay ended");
    telemetry.publish(Event::Ended { why: "replay ended".into(), wall_ms: wall_ms() });
    match hold {
        Some(s) => std::thread::sleep(std::time::Duration::from_secs_f64(s.max(0.0))),
        None => loop {
            std::thread::park();
        },
    }
    Ok(())
}
