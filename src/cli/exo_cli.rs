//! `mtpilco exo …`: the elbow-exoskeleton experiments on the simulated user.

use super::exo_display_cli::{DisplayArgs, ProgressObserver, Watching};
use anyhow::{Context, Result, bail};
use clap::Subcommand;
use mtpilco_core::error::Checked;
use mtpilco_core::learn::task::file_safe;
use mtpilco_exo_elbow::reports::report::{self, write_outputs};
use mtpilco_exo_elbow::scenarios::experiment::Strategy;
use mtpilco_exo_elbow::scenarios::frontier;
use mtpilco_exo_elbow::scenarios::reproduce;
use mtpilco_exo_elbow::scenarios::scenario::TaskSpec;
use mtpilco_exo_elbow::{ExoParams, ScenarioConfig};
use std::path::{Path, PathBuf};

/// The task a learned strategy runs on: its η and what the display shows.
#[derive(clap::Args, Debug)]
pub struct StrategyTask {
    /// Task parameter η given to the strategy.
    #[arg(long)]
    eta: f64,
    /// Load in the hand (kg).
    #[arg(long, default_value_t = 2.5)]
    load: f64,
    /// Amplitude of the reference (rad).
    #[arg(long, default_value_t = 2.0943951023931953)]
    amplitude: f64,
}

#[derive(Subcommand)]
pub enum Exo {
    /// Reproduces one of the paper's scenarios on the simulated user: learns the multi-task,
    /// single-task and no-assistance strategies, tests them on every task, and writes the
    /// %MVC table (results.json, results.csv, table.txt), the bar chart (mvc_bars.svg) and
    /// every trial to the output folder.
    Reproduce {
        /// A bundled scenario: weights or trajectories.
        #[arg(long, default_value = "weights")]
        scenario: String,
        /// A scenario TOML file instead of a bundled one.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Output folder.
        #[arg(long, default_value = "results")]
        out: PathBuf,
        /// No progress lines.
        #[arg(long)]
        quiet: bool,
        /// Print results.json to standard output instead of the table.
        #[arg(long)]
        json: bool,
        /// Independent seeds of the whole scenario (two at a time, one per core), each in
        /// `<out>/seed-<S>/`, summarized in `<out>/summary.{json,txt}` and
        /// `summary_bars.svg`; 1 keeps the single run in `<out>`.
        #[arg(long, default_value_t = 1)]
        seeds: usize,
        /// The first seed (default: the scenario's).
        #[arg(long)]
        first_seed: Option<u64>,
        /// Also every method beyond the paper, as extra rows after the paper's (η-informed,
        /// shared η-model, phase input), besides any the scenario names.
        #[arg(long)]
        extra_rows: bool,
    },
    /// Prints the simulated user's validation figures on a scenario's training tasks
    /// (exploration regression, familiarization, tracking, EMG noise and lag, an unexpected
    /// push, over-assistance) and the calibration table (torque demand against the muscle's
    /// torque at η·u_max, per control period).
    Validate {
        /// A bundled scenario: weights or trajectories.
        #[arg(long, default_value = "weights")]
        scenario: String,
        /// A scenario TOML file instead of a bundled one.
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// One durable learning session of one method: every trial and a checkpoint after each
    /// iteration go to the output folder; run it again on the same folder (or `exo resume`)
    /// after a crash and it continues exactly where the checkpoint left it.
    Learn {
        /// A bundled scenario: weights or trajectories.
        #[arg(long, default_value = "weights")]
        scenario: String,
        /// A scenario TOML file instead of a bundled one.
        #[arg(long)]
        config: Option<PathBuf>,
        /// multi-task or "single-task <task>".
        #[arg(long, default_value = "multi-task")]
        method: String,
        /// Session index (seeds differ per session).
        #[arg(long, default_value_t = 0)]
        session: usize,
        /// The session folder.
        #[arg(long)]
        out: PathBuf,
        /// Learn on a device instead of the simulator: a serial path (the exoskeleton, or the
        /// emulator's pseudo-terminal) or udp:HOST:PORT. Self-test before every arm; sensor
        /// batches, self-test reports, incomplete trials and timing under `<out>/device/`.
        #[arg(long)]
        device: Option<String>,
        /// The driver's settings (TOML: muscle_rating, limits, firmware_hashes, watchdog_ms,
        /// ttl_ms, ...); checked, and written into the session folder as device/driver.toml.
        #[arg(long)]
        device_config: Option<PathBuf>,
        /// Learn from the periods of a trial the supervisor interrupted (it is kept under
        /// `<out>/device/` as incomplete either way); without it the session stops at the
        /// fault. The next trial still needs the fault cleared, a self-test and an arm.
        #[arg(long)]
        learn_from_incomplete: bool,
        /// A trial that finds the link lost (device unplugged or reset) waits this long for it
        /// and reconnects (s; 0: the session stops). A fault latched meanwhile is cleared only
        /// by the operator at the terminal; then the self-test runs before the next arm.
        #[arg(long, default_value_t = DEFAULT_RECONNECT_S)]
        reconnect_within: f64,
        #[command(flatten)]
        display: DisplayArgs,
    },
    /// Continues a session of `exo learn` from its folder.
    Resume {
        /// The session folder of `exo learn`.
        dir: PathBuf,
        /// The device the session was learning on, if it was.
        #[arg(long)]
        device: Option<String>,
        /// The driver's settings (default: the session's own device/driver.toml).
        #[arg(long)]
        device_config: Option<PathBuf>,
        #[command(flatten)]
        display: DisplayArgs,
    },
    /// Plays a device session folder back on the operator's console (and the subject's
    /// monitor) from its journals, at its recorded pace or faster, from when the first page
    /// opens; actions are refused.
    Replay {
        /// A session folder of `exo learn --device`, `exo run` or `exo timing`.
        dir: PathBuf,
        /// Serve the pages on ADDR (default 127.0.0.1 and a free port; printed on standard error).
        #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:0", default_value = "127.0.0.1:0")]
        display: String,
        /// Playback speed (1: as recorded).
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// Serve the pages this long after the end (s; default: until interrupted).
        #[arg(long)]
        hold: Option<f64>,
    },
    /// Serves an emulated exoskeleton: the firmware's rules (boots vented, 100 ms watchdog,
    /// command time-to-live, its own clamp, latched faults) around the simulated user and
    /// muscle. Prints the device to connect to (a pseudo-terminal path or udp:…), then serves
    /// until killed; its events go to standard error with their times.
    Emulate {
        /// pty, or udp:127.0.0.1:PORT.
        #[arg(long, default_value = "pty")]
        link: String,
        /// A user preset or a user TOML file.
        #[arg(long, default_value = "default")]
        user: String,
        /// A fault plan (TOML) to inject.
        #[arg(long)]
        faults: Option<PathBuf>,
        /// Seed of the emulator's noise and faults.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Stop after this many seconds.
        #[arg(long)]
        seconds: Option<f64>,
        /// Break one rule of the protocol on purpose (a conformance suite's check must then
        /// fail), e.g. peer-binding, ttl-one-tick, hello-while-live.
        #[arg(long, value_parser = super::exo_device_cli::parse_broken)]
        broken: Option<mtpilco_exo_elbow::device::firmware::Broken>,
    },
    /// Checks every rule of the hardware chapter on a device (sessions, replay, sequence,
    /// TTL, host time, cap, slew, range of motion, watchdog, CONFIG validity, ARM checks,
    /// each fault bit, each malformed-frame kind, UDP peer binding) and prints a table, pass
    /// or fail per rule with the figure measured. Nobody may wear the device: it is armed and
    /// pressurised. Fails when a rule fails.
    Conformance {
        /// A serial path, udp:HOST:PORT, or in-process (the emulator in this process, every
        /// fault's cause injected).
        #[arg(long)]
        device: String,
        /// Ask the operator at the terminal to bring about the physical causes (E-stop,
        /// encoder, supply, over-pressure, reset); without it those rules are not run.
        #[arg(long)]
        operator: bool,
        /// With --device in-process: the emulator breaks this rule.
        #[arg(long, value_parser = super::exo_device_cli::parse_broken)]
        broken: Option<mtpilco_exo_elbow::device::firmware::Broken>,
        /// Also write the report as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Runs the self-test on a device and prints its report (handshake, configuration read
    /// back, sensors at rest, watchdog proof, clamp, link round trip).
    Selftest {
        /// A serial path or udp:HOST:PORT.
        #[arg(long)]
        device: String,
        /// Also write selftest.json here.
        #[arg(long)]
        out: Option<PathBuf>,
        /// The driver's settings (TOML: muscle_rating, limits, firmware_hashes, watchdog_ms,
        /// ttl_ms, ...); checked.
        #[arg(long)]
        device_config: Option<PathBuf>,
        #[command(flatten)]
        display: DisplayArgs,
    },
    /// Runs a learned strategy (a strategy.json of `exo learn`, or `<method>.strategy.json`
    /// of `exo reproduce`) on a device, without learning.
    Run {
        /// A serial path or udp:HOST:PORT.
        #[arg(long)]
        device: String,
        /// The strategy file.
        strategy: PathBuf,
        #[command(flatten)]
        task: StrategyTask,
        /// Recorded trials.
        #[arg(long, default_value_t = 5)]
        trials: usize,
        /// Output folder: every trial, the device's sensor batches, self-tests and timing.
        #[arg(long)]
        out: PathBuf,
        /// As for `exo learn`: how long a trial waits for a lost link to come back (s).
        #[arg(long, default_value_t = DEFAULT_RECONNECT_S)]
        reconnect_within: f64,
        /// The wearer (a user preset or a user TOML file): its reference's start posture is
        /// where every trial waits for the arm, and its range bounds the task.
        #[arg(long, default_value = "default")]
        user: String,
        /// The driver's settings (TOML: muscle_rating, limits, firmware_hashes, watchdog_ms,
        /// ttl_ms, ...); checked, and written into the session folder as device/driver.toml.
        #[arg(long)]
        device_config: Option<PathBuf>,
        #[command(flatten)]
        display: DisplayArgs,
    },
    /// Measures the host–device loop at 50 Hz for a while (armed, a constant low pressure):
    /// round trip, tick period, sensor age, command to apply, with p50 / p99 / max.
    Timing {
        /// A serial path or udp:HOST:PORT.
        #[arg(long)]
        device: String,
        /// How long to measure.
        #[arg(long, default_value_t = 600.0)]
        seconds: f64,
        /// The pressure held (MPa).
        #[arg(long, default_value_t = 0.05)]
        pressure: f64,
        /// Output folder (timing.json and the sensor batches).
        #[arg(long)]
        out: PathBuf,
        /// The driver's settings (TOML: muscle_rating, limits, firmware_hashes, watchdog_ms,
        /// ttl_ms, ...); checked, and written into the session folder as device/driver.toml.
        #[arg(long)]
        device_config: Option<PathBuf>,
    },
    /// Runs a learned strategy (from a `reproduce` output folder) on any task and any
    /// simulated user, without learning.
    Evaluate {
        /// The output folder of `mtpilco exo reproduce`.
        session: PathBuf,
        /// The strategy: multi-task, "single-task <task>" or no-assistance.
        #[arg(long, default_value = "multi-task")]
        method: String,
        #[command(flatten)]
        task: StrategyTask,
        /// A user preset (default, weak, strong, slow-feedback) or a user TOML file.
        #[arg(long, default_value = "default")]
        user: String,
        /// Output folder (results.json, table.txt, mvc_bars.svg).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print results.json to standard output instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// The yardstick of a finished `reproduce` folder: for every task, the best open-loop
    /// pressure schedules under the multi-task strategy's cap η·u_max (lowest biceps, lowest
    /// triceps, lowest biceps with the triceps below every other learned strategy's, lowest
    /// EMG cost), searched on the simulated user and measured as the table is; how many of
    /// the task's two cells any such assistance could win. Writes frontier.json and
    /// frontier.txt to the folder; on a folder of `reproduce --seeds N`, to every seed's
    /// folder and, with the counts over seeds, to the folder itself.
    Frontier {
        /// The output folder of `mtpilco exo reproduce`.
        session: PathBuf,
        /// Pressure levels from 0 to the cap.
        #[arg(long, default_value_t = 17)]
        levels: usize,
        /// Passes of coordinate descent per start.
        #[arg(long, default_value_t = 6)]
        sweeps: usize,
        /// Print frontier.json to standard output instead of the table.
        #[arg(long)]
        json: bool,
    },
}

/// The frontier of one `reproduce` folder, written to its frontier.json and frontier.txt.
fn frontier_of(folder: &Path, budget: frontier::SearchBudget) -> Result<Vec<frontier::TaskFrontier>> {
    let config = folder_config(folder)?;
    let path = folder.join("results.json");
    let results: mtpilco_exo_elbow::Results =
        serde_json::from_str(&std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?)
            .with_context(|| format!("{}", path.display()))?;
    let rows = frontier::frontier(&config, &results, budget)?;
    report::write_json(&folder.join("frontier.json"), &rows)?;
    report::write_text(&folder.join("frontier.txt"), &frontier::table(&rows))?;
    Ok(rows)
}

/// The config of a `reproduce` output folder.
fn folder_config(folder: &Path) -> Result<Checked<ScenarioConfig>> {
    let path = folder.join("config.toml");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("{}: not the output folder of `mtpilco exo reproduce`", folder.display()))?;
    Ok(ScenarioConfig::from_toml(&text, &path.display().to_string())?)
}

fn load_user(user: &str) -> Result<Checked<ExoParams>> {
    if mtpilco_exo_elbow::user::params::PRESETS.contains(&user) || user.starts_with("subject-") {
        return Ok(ExoParams::preset(user)?);
    }
    let path = Path::new(user);
    if !path.exists() {
        bail!("--user {user}: neither a preset ({}) nor a file", mtpilco_exo_elbow::user::params::PRESETS.join(", "));
    }
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(ExoParams::from_toml(&text, &path.display().to_string())?)
}

fn read_config(config: Option<PathBuf>, scenario: &str) -> Result<Checked<ScenarioConfig>> {
    Ok(match config {
        Some(path) => {
            let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
            ScenarioConfig::from_toml(&text, &path.display().to_string())?
        }
        None => ScenarioConfig::bundled(scenario)?,
    })
}

/// The session description kept beside its checkpoint.
#[derive(serde::Serialize, serde::Deserialize)]
struct SessionFile {
    method: String,
    session: usize,
    /// `--learn-from-incomplete`, kept for `exo resume`.
    #[serde(default)]
    learn_from_incomplete: bool,
    /// `--reconnect-within`, kept for `exo resume`.
    #[serde(default = "default_reconnect")]
    reconnect_within: f64,
}

/// How long a device session waits for a lost link by default (s): an unplugged cable put back.
const DEFAULT_RECONNECT_S: f64 = 30.0;

fn default_reconnect() -> f64 {
    DEFAULT_RECONNECT_S
}

fn learn(
    config: &Checked<ScenarioConfig>,
    desc: SessionFile,
    out: &Path,
    device: Option<&super::exo_device_cli::DeviceSpec>,
    display: &DisplayArgs,
) -> Result<()> {
    let (method_name, session) = (desc.method.as_str(), desc.session);
    let method = config
        .methods()
        .into_iter()
        .find(|m| m.name(config) == method_name && *m != mtpilco_exo_elbow::Method::NoAssistance)
        .with_context(|| {
            let names: Vec<String> = config.methods().iter().map(|m| m.name(config)).collect();
            format!("--method {method_name}: not a learned method of this scenario ({})", names.join(", "))
        })?;
    mtpilco_exo_elbow::scenarios::reproduce::claim_folder(config, out)?;
    let file = out.join("session.json");
    if let Ok(text) = std::fs::read_to_string(&file) {
        let old: SessionFile = serde_json::from_str(&text).with_context(|| format!("{}", file.display()))?;
        if old.method != desc.method || old.session != desc.session {
            bail!("{} holds session {} of {}; choose another --out", out.display(), old.session, old.method);
        }
    }
    mtpilco_core::output::persist::write_durably(&file, serde_json::to_string(&desc)?.as_bytes())?;
    if device.is_none() && display.display.is_some() {
        bail!("--display: only with --device (the pages show a session on a device)");
    }
    let watching = Watching::new(display)?;
    let recovery = super::exo_device_cli::recovery(desc.learn_from_incomplete, desc.reconnect_within, &watching)?;
    let reference = config.user_params()?.reference.clone();
    let learned = (|| {
        let binding = device
            .map(|d| super::exo_device_cli::binding(d, out, config.seed, (recovery, &watching), &reference))
            .transpose()?;
        let mut progress = ProgressObserver::new(&watching, config, session, out)?;
        let outcome = mtpilco_exo_elbow::scenarios::experiment::learn_session_on(
            config,
            &method,
            session,
            Some(out),
            &mut progress,
            binding.clone(),
        )?;
        if let Some(b) = &binding {
            super::exo_device_cli::finish(b, out, &watching)?;
        }
        anyhow::Ok(outcome)
    })();
    if device.is_some() {
        watching.end(&learned);
    }
    let outcome = learned?;
    let (cost, seconds) = (outcome.accumulated_cost, outcome.interaction_s);
    let strategy = Strategy {
        method: method_name.to_string(),
        policy: Some(outcome.policy),
        accumulated_cost: cost,
        interaction_s: seconds,
        session_costs: vec![cost],
        chosen_session: session,
        eta_input: method.eta_input(),
        sensitivity: vec![outcome.sensitivity],
    };
    report::write_json(&out.join("strategy.json"), &strategy)?;
    println!("{method_name}, session {session}: accumulated cost {cost:.4} over {seconds:.0} s of interaction");
    Ok(())
}

pub fn run(cmd: Exo) -> Result<()> {
    match cmd {
        Exo::Learn {
            scenario,
            config,
            method,
            session,
            out,
            device,
            device_config,
            learn_from_incomplete,
            reconnect_within,
            display,
        } => {
            let desc = SessionFile { method, session, learn_from_incomplete, reconnect_within };
            let device = device
                .map(|d| super::exo_device_cli::DeviceSpec::new(d, device_config.as_deref(), None))
                .transpose()?;
            learn(&read_config(config, &scenario)?, desc, &out, device.as_ref(), &display)
        }
        Exo::Replay { dir, display, speed, hold } => super::exo_display_cli::replay(&dir, &display, speed, hold),
        Exo::Resume { dir, device, device_config, display } => {
            let text = std::fs::read_to_string(dir.join("session.json"))
                .with_context(|| format!("{}: not a folder of `mtpilco exo learn`", dir.display()))?;
            let desc: SessionFile = serde_json::from_str(&text)?;
            let config = read_config(Some(dir.join("config.toml")), "")?;
            let stored = super::exo_device_cli::driver_file(&dir);
            let device = device
                .map(|d| super::exo_device_cli::DeviceSpec::new(d, device_config.as_deref(), Some(&stored)))
                .transpose()?;
            learn(&config, desc, &dir, device.as_ref(), &display)
        }
        Exo::Conformance { device, operator, broken, json } => {
            super::exo_device_cli::conformance(&device, operator, broken, json.as_deref())
        }
        Exo::Emulate { link, user, faults, seed, seconds, broken } => {
            if let Some(s) = seconds.filter(|s| !(s.is_finite() && *s > 0.0)) {
                bail!("--seconds {s}: must be a positive number");
            }
            super::exo_device_cli::emulate(&link, load_user(&user)?, faults.as_deref(), seed, seconds, broken)
        }
        Exo::Selftest { device, out, device_config, display } => {
            let device = super::exo_device_cli::DeviceSpec::new(device, device_config.as_deref(), None)?;
            super::exo_device_cli::selftest(&device, out.as_deref(), &Watching::new(&display)?)
        }
        Exo::Run {
            device,
            strategy,
            task: StrategyTask { eta, load, amplitude },
            trials,
            out,
            reconnect_within,
            user,
            device_config,
            display,
        } => {
            let device = super::exo_device_cli::DeviceSpec::new(device, device_config.as_deref(), None)?;
            let user = load_user(&user)?;
            let task = mtpilco_exo_elbow::ExoTask { load_kg: load, amplitude_rad: amplitude };
            task.validate(&user, "--load/--amplitude")?;
            let watching = Watching::new(&display)?;
            let recovery = super::exo_device_cli::recovery(false, reconnect_within, &watching)?;
            let on = super::exo_device_cli::RunOn { eta, task, reference: user.reference.clone() };
            super::exo_device_cli::run(&device, &strategy, on, trials, &out, (recovery, &watching))
        }
        Exo::Timing { device, seconds, pressure, out, device_config } => {
            let device = super::exo_device_cli::DeviceSpec::new(device, device_config.as_deref(), None)?;
            if !(seconds.is_finite() && seconds > 0.0) {
                bail!("--seconds {seconds}: must be a positive number");
            }
            if !(0.0..=0.8).contains(&pressure) {
                bail!("--pressure {pressure}: must be within [0, 0.8] MPa");
            }
            super::exo_device_cli::timing(&device, seconds, pressure, &out, &Watching::new(&DisplayArgs::default())?)
        }
        Exo::Validate { scenario, config } => {
            print!("{}", mtpilco_exo_elbow::validation::report(&read_config(config, &scenario)?)?);
            Ok(())
        }
        Exo::Reproduce { scenario, config, out, quiet, json, seeds, first_seed, extra_rows } => {
            let mut config = read_config(config, &scenario)?;
            if seeds == 0 {
                bail!("--seeds: must be at least 1");
            }
            if extra_rows {
                config = config.change(|c| {
                    for e in mtpilco_exo_elbow::scenarios::scenario::ExtraMethod::ALL {
                        if !c.extra_methods.contains(&e) {
                            c.extra_methods.push(e);
                        }
                    }
                })?;
            }
            if let Some(s) = first_seed {
                config = config.change(|c| c.seed = s)?;
            }
            if seeds > 1 {
                let quiet = quiet || json;
                let summary =
                    mtpilco_exo_elbow::scenarios::seeds::reproduce_seeds(&config, config.seed, seeds, &out, &|line| {
                        if !quiet {
                            eprintln!("{line}");
                        }
                    })?;
                if json {
                    println!("{}", serde_json::to_string(&summary)?);
                } else {
                    print!("{}", mtpilco_exo_elbow::scenarios::seeds::table(&summary));
                    println!("written to {}", out.display());
                }
                return Ok(());
            }
            let bar = super::session_cli::progress_bar(config.methods().len() as u64, "methods", quiet || json);
            bar.set_message(format!("learning {} sessions per method", config.sessions));
            let results = reproduce::reproduce(&config, &out, &mut |line| {
                bar.inc(1);
                bar.println(line);
            })?;
            bar.finish_and_clear();
            if json {
                println!("{}", serde_json::to_string(&results)?);
            } else {
                print!("{}", report::table(&results));
                println!("written to {}", out.display());
            }
            Ok(())
        }
        Exo::Evaluate { session, method, task: StrategyTask { eta, load, amplitude }, user, out, json } => {
            let config = folder_config(&session)?;
            let file = session.join(format!("{}.strategy.json", file_safe(&method)));
            let strategy: Strategy = serde_json::from_str(
                &std::fs::read_to_string(&file)
                    .with_context(|| format!("strategy {method}: reading {}", file.display()))?,
            )
            .with_context(|| format!("strategy {method}: {}", file.display()))?;
            let params = load_user(&user)?;
            let task = TaskSpec {
                name: format!("{load} kg, {amplitude:.3} rad"),
                load_kg: load,
                amplitude_rad: amplitude,
                eta,
            };
            let results = reproduce::evaluate(&config, &strategy, &task, params, &user)?;
            if let Some(out) = &out {
                std::fs::create_dir_all(out)?;
                write_outputs(&results, out)?;
            }
            if json {
                println!("{}", serde_json::to_string(&results)?);
            } else {
                print!("{}", report::table(&results));
            }
            Ok(())
        }
        Exo::Frontier { session, levels, sweeps, json } => {
            let budget = frontier::SearchBudget { levels, sweeps };
            // A folder of `reproduce --seeds N`: every seed's folder, then the counts over seeds.
            let seeds: Vec<PathBuf> = match std::fs::read_dir(&session) {
                Ok(entries) => {
                    let mut v: Vec<PathBuf> = entries
                        .filter_map(|e| e.ok().map(|e| e.path()))
                        .filter(|p| {
                            p.is_dir() && p.file_name().is_some_and(|n| n.to_string_lossy().starts_with("seed-"))
                        })
                        .collect();
                    // In seed order (seed-2 before seed-10).
                    v.sort_by_key(|p| {
                        let name = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                        (name.trim_start_matches("seed-").parse::<u64>().unwrap_or(u64::MAX), name)
                    });
                    v
                }
                Err(e) => bail!("{}: {e}", session.display()),
            };
            let folders = if seeds.is_empty() { vec![session.clone()] } else { seeds };
            let mut all = vec![];
            let mut text = String::new();
            for folder in &folders {
                let rows = frontier_of(folder, budget)?;
                text.push_str(&format!("{}\n{}\n", folder.display(), frontier::table(&rows)));
                all.push((folder.display().to_string(), rows));
            }
            if folders.len() > 1 {
                text.push_str(&frontier::over_seeds(&all.iter().map(|(_, r)| r.clone()).collect::<Vec<_>>()));
                report::write_json(&session.join("frontier.json"), &all)?;
                report::write_text(&session.join("frontier.txt"), &text)?;
            }
            if json && all.len() == 1 {
                println!("{}", serde_json::to_string(&all[0].1)?);
            } else if json {
                println!("{}", serde_json::to_string(&all)?);
            } else {
                print!("{text}");
            }
            Ok(())
        }
    }
}
