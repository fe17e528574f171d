//! `mtpilco exo emulate | selftest | run | timing`, and `exo learn --device`: the exoskeleton
//! on a device (the real one, or its emulator on a pseudo-terminal or UDP).

use anyhow::{Context, Result, bail};
use mtpilco_core::error::Checked;
use mtpilco_core::output::persist::write_durably;
use mtpilco_core::system::System;
use mtpilco_exo_elbow::device::emulator::Emulator;
use mtpilco_exo_elbow::device::faults::FaultPlan;
use mtpilco_exo_elbow::device::firmware::Broken;
use mtpilco_exo_elbow::device::serve::{ServeLink, serve};
use mtpilco_exo_elbow::host::conformance;
use mtpilco_exo_elbow::host::driver::{Driver, DriverConfig, SelfTestReport};
use mtpilco_exo_elbow::host::system::{Decision, DeviceSystem, Operator, Recovery, SharedDriver};
use mtpilco_exo_elbow::host::telemetry::Progress;
use mtpilco_exo_elbow::host::transport;
use mtpilco_exo_elbow::scenarios::experiment::{DeviceBinding, Strategy};
use mtpilco_exo_elbow::trial::reference::Reference;
use mtpilco_exo_elbow::{ExoParams, ExoTask};
use rand::SeedableRng;
use std::path::Path;
use std::sync::{Arc, Mutex};

pub use super::exo_display_cli::Watching;

/// Serves an emulated device until killed (or `seconds`).
pub fn emulate(
    link: &str,
    params: Checked<ExoParams>,
    faults: Option<&Path>,
    seed: u64,
    seconds: Option<f64>,
    broken: Option<Broken>,
) -> Result<()> {
    let plan = match faults {
        Some(p) => {
            FaultPlan::from_toml(&std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?)?
        }
        None => FaultPlan::default(),
    };
    let mut emulator = Emulator::new(params, plan, seed)?;
    // A fresh boot id at every start, as a device's must be: the sessions it chooses then
    // differ from those of any earlier run (the noise and faults stay the seed's).
    emulator.firmware.power_on(rand::random::<u32>() | 1);
    if let Some(b) = broken {
        emulator = emulator.with_broken(b);
    }
    let link = if link == "pty" {
        ServeLink::pty().context("creating a pseudo-terminal")?
    } else if let Some(addr) = link.strip_prefix("udp:") {
        ServeLink::udp(addr).with_context(|| format!("binding {addr}"))?
    } else {
        bail!("--link {link}: pty or udp:127.0.0.1:PORT");
    };
    // The one line on standard output: where to connect.
    println!("{}", link.device());
    use std::io::Write;
    std::io::stdout().flush()?;
    serve(emulator, link, seconds).context("serving the emulated device")?;
    Ok(())
}

/// A device and how the host drives it.
pub struct DeviceSpec {
    /// A serial path or udp:HOST:PORT.
    pub link: String,
    /// The driver's settings (`--device-config`, or the defaults).
    pub driver: DriverConfig,
}

impl DeviceSpec {
    /// `link` driven with the settings of `config` (a `--device-config` TOML file), else
    /// `fallback`'s if that file exists (a session folder's own), else the defaults.
    pub fn new(link: String, config: Option<&Path>, fallback: Option<&Path>) -> Result<Self> {
        let file = config.or(fallback.filter(|f| f.exists()));
        let driver = match file {
            Some(f) => {
                let text = std::fs::read_to_string(f).with_context(|| format!("reading {}", f.display()))?;
                DriverConfig::from_toml(&text).with_context(|| format!("{}", f.display()))?
            }
            None => DriverConfig::default(),
        };
        Ok(Self { link, driver })
    }
}

/// Where a session folder keeps the driver settings it ran with.
pub fn driver_file(out: &Path) -> std::path::PathBuf {
    out.join("device").join("driver.toml")
}

/// Connects to the device with its driver settings.
pub fn connect(device: &DeviceSpec) -> Result<Driver> {
    let link = transport::open(&device.link).with_context(|| format!("opening {}", device.link))?;
    let nonce_seed = rand::random::<u32>() | 1;
    Ok(Driver::connect(link, device.driver.clone(), nonce_seed)?)
}

fn print_report(r: &SelfTestReport) {
    for c in &r.checks {
        println!("{:<26} {}  {}", c.name, if c.passed { "pass" } else { "FAIL" }, c.detail);
    }
    println!("self-test {}", if r.passed { "passed" } else { "FAILED" });
}

/// Runs the self-test and prints its report; an error when it fails. Watched, the pages show
/// it as it runs (journaled to `out/device/` with an `out`).
pub fn selftest(device: &DeviceSpec, out: Option<&Path>, watching: &Watching) -> Result<()> {
    let outcome = (|| {
        let mut d = connect(device)?;
        let journal = out.map(|o| o.join("device").join("journal-selftest.jsonl"));
        if let Some(j) = &journal {
            std::fs::create_dir_all(j.parent().expect("a folder"))?;
        }
        let folder = out.unwrap_or(Path::new("."));
        watching.attach(&mut d, journal.as_deref(), ("selftest", folder, &Reference::default()))?;
        let r = d.self_test()?;
        print_report(&r);
        if let Some(out) = out {
            let path = out.join("selftest.json");
            write_durably(&path, serde_json::to_string_pretty(&r)?.as_bytes())?;
            watching.file(&path, "self-test report");
        }
        if !r.passed {
            bail!("self-test failed on {}", device.link);
        }
        Ok(())
    })();
    watching.end(&outcome);
    outcome
}

fn mvc_of(driver: &mut Driver, out: &Path, seed: u64, watching: &Watching) -> Result<[f64; 2]> {
    let file = out.join("device").join("mvc.json");
    if let Ok(text) = std::fs::read_to_string(&file) {
        return serde_json::from_str(&text).with_context(|| format!("{}", file.display()));
    }
    eprintln!("MVC calibration: 3 s of maximal biceps, then 3 s of maximal triceps contraction");
    let mvc = driver.calibrate_mvc(seed)?;
    write_durably(&file, serde_json::to_string(&mvc)?.as_bytes())?;
    watching.file(&file, "MVC calibration");
    Ok(mvc)
}

/// Connects, watched from now on (the journal beside the sensor batches), with the session's
/// settings written and a passed self-test.
fn prepare(
    device: &DeviceSpec,
    out: &Path,
    watching: &Watching,
    command: &str,
    reference: &Reference,
) -> Result<Driver> {
    let mut d = connect(device)?;
    let dir = out.join("device");
    std::fs::create_dir_all(&dir)?;
    // The settings this folder ran with, beside its MVC (a resumed session reads them back).
    write_durably(&driver_file(out), toml::to_string(&device.driver)?.as_bytes())?;
    let n = std::fs::read_dir(&dir)?
        .filter(|e| e.as_ref().is_ok_and(|e| e.file_name().to_string_lossy().starts_with("sensors-")))
        .count();
    d.log_batches_to(&dir.join(format!("sensors-{n:03}.csv")))?;
    watching.attach(&mut d, Some(&dir.join(format!("journal-{n:03}.jsonl"))), (command, out, reference))?;
    let r = d.self_test()?;
    print_report(&r);
    let report = dir.join(format!("selftest-{n:03}.json"));
    write_durably(&report, serde_json::to_string_pretty(&r)?.as_bytes())?;
    watching.file(&report, "self-test report");
    if !r.passed {
        bail!("self-test failed on {}: not arming", device.link);
    }
    Ok(d)
}

fn write_timing(driver: &SharedDriver, out: &Path, watching: &Watching) -> Result<String> {
    let d = driver.lock().map_err(|_| anyhow::anyhow!("the driver's thread panicked"))?;
    let t = d.timing.summary(d.counters());
    let path = out.join("device").join("timing.json");
    write_durably(&path, serde_json::to_string_pretty(&t)?.as_bytes())?;
    watching.file(&path, "timing");
    Ok(t.to_string())
}

/// The operator at the terminal: told the fault on standard error, answers on standard input.
/// Without a terminal there is nobody to check the wearer, so nothing is cleared.
pub struct TerminalOperator;

impl Operator for TerminalOperator {
    fn decide(&self, fault: &str) -> Decision {
        use std::io::IsTerminal;
        eprintln!("fault latched: {fault}");
        if !std::io::stdin().is_terminal() {
            eprintln!("no operator at a terminal to clear it");
            return Decision::Stop;
        }
        eprint!("check the wearer and the device, then type `clear` (anything else stops the session): ");
        let mut line = String::new();
        if std::io::stdin().read_line(&mut line).is_ok() && line.trim() == "clear" {
            Decision::Clear
        } else {
            Decision::Stop
        }
    }
}

/// What a device session does with faults and lost links (`--learn-from-incomplete`,
/// `--reconnect-within`), the operator being `watching`'s (the console's, or the terminal's).
pub fn recovery(learn_from_incomplete: bool, reconnect_within: f64, watching: &Watching) -> Result<Recovery> {
    if !(reconnect_within.is_finite() && (0.0..=3600.0).contains(&reconnect_within)) {
        bail!("--reconnect-within {reconnect_within}: must be within [0, 3600] s");
    }
    Ok(Recovery { learn_from_incomplete, reconnect_within, operator: Some(watching.operator()) })
}

/// What a strategy runs on: its η, the task, and the reference the wearer is shown (its start
/// posture is where every trial waits for the arm).
pub struct RunOn {
    pub eta: f64,
    pub task: ExoTask,
    pub reference: Reference,
}

/// Runs a learned strategy on the device for `trials` trials, each kept as
/// `trial-run-NNN.json` (or `incomplete-run-NNN.json`) the moment it ends. A trial a fault
/// stops is kept and the next one waits for the operator's clear; the operator's stop ends the
/// run.
pub fn run(
    device: &DeviceSpec,
    strategy: &Path,
    on: RunOn,
    trials: usize,
    out: &Path,
    (recovery, watching): (Recovery, &Watching),
) -> Result<()> {
    let RunOn { eta, task, reference } = on;
    if !(eta.is_finite() && eta > 0.0) {
        bail!("--eta {eta}: must be a positive number");
    }
    let s: Strategy = serde_json::from_str(
        &std::fs::read_to_string(strategy).with_context(|| format!("reading {}", strategy.display()))?,
    )
    .with_context(|| format!("{}", strategy.display()))?;
    mtpilco_exo_elbow::scenarios::experiment::check_strategy(&s)?;
    let outcome = (|| {
        let mut d = prepare(device, out, watching, "run", &reference)?;
        let mvc = mvc_of(&mut d, out, 0, watching)?;
        let driver: SharedDriver = Arc::new(Mutex::new(d));
        let mut system = DeviceSystem::new(driver.clone(), "run", task, mvc, false);
        system.start_angle = Some(reference.start_rad);
        system.reference = reference.clone();
        system.countdown = watching.countdown();
        system.trial_dir = Some(out.to_path_buf());
        system.recovery = recovery;
        let mut rng = rand::rngs::StdRng::seed_from_u64(rand::random());
        let mut ctrl = s.controller(eta);
        let ran = (|| -> Result<()> {
            for k in 0..trials {
                watching.progress(Progress { task: "run".into(), trial: k + 1, trials, ..Progress::default() });
                let trial = system.run_device_trial(&mut ctrl, 10, &mut rng)?;
                // A trial a fault stopped before its first period ended has no state after x_0.
                let after = trial.trajectory.states.get(1..).unwrap_or_default();
                let end = trial.fault.as_ref().map(|f| format!(", stopped: {f}")).unwrap_or_default();
                if after.is_empty() {
                    println!("trial {}: no period ended{end}", k + 1);
                } else {
                    let n = after.len() as f64;
                    let (b, t) = after.iter().fold((0.0, 0.0), |(b, t), x| (b + x[2], t + x[3]));
                    println!(
                        "trial {}: biceps {:.1} %MVC, triceps {:.1} %MVC{end}",
                        k + 1,
                        100.0 * b / n,
                        100.0 * t / n
                    );
                }
                if watching.operator().stopping() {
                    bail!("stopped by the operator after trial {}", k + 1);
                }
            }
            Ok(())
        })();
        print!("{}", write_timing(&driver, out, watching)?);
        ran
    })();
    watching.end(&outcome);
    outcome
}

/// Measures the loop's timing for `seconds` at 50 Hz: armed, a constant `pressure` from a
/// 5 Hz policy, trial after trial (10 s each).
pub fn timing(device: &DeviceSpec, seconds: f64, pressure: f64, out: &Path, watching: &Watching) -> Result<()> {
    let d = prepare(device, out, watching, "timing", &Reference::default())?;
    let driver: SharedDriver = Arc::new(Mutex::new(d));
    let task = ExoTask { load_kg: 1.0, amplitude_rad: 2.0 * std::f64::consts::PI / 3.0 };
    let mut system = DeviceSystem::new(driver.clone(), "timing", task, [1.0, 1.0], false);
    // The loop is measured, not a wearer's trials: no wait for the start posture.
    system.start_angle = None;
    system.trial_dir = Some(out.join("device"));
    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    let steps = 50;
    let trials = (seconds / (steps as f64 * 0.2)).ceil().max(1.0) as usize;
    let mut ctrl = |_: usize, _: &nalgebra::DVector<f64>| nalgebra::DVector::from_element(1, pressure);
    let start = std::time::Instant::now();
    for k in 0..trials {
        system.run_trial(&mut ctrl, steps, &mut rng).with_context(|| format!("timing trial {k}"))?;
    }
    println!("{:.0} s on {}", start.elapsed().as_secs_f64(), device.link);
    print!("{}", write_timing(&driver, out, watching)?);
    Ok(())
}

/// `exo learn --device`: the session on a device (the MVC recorded once per folder).
pub fn binding(
    device: &DeviceSpec,
    out: &Path,
    seed: u64,
    (recovery, watching): (Recovery, &Watching),
    reference: &Reference,
) -> Result<DeviceBinding> {
    let mut d = prepare(device, out, watching, "learn", reference)?;
    let mvc = mvc_of(&mut d, out, seed, watching)?;
    Ok(DeviceBinding {
        driver: Arc::new(Mutex::new(d)),
        mvc,
        trial_dir: Some(out.join("device")),
        recovery,
        countdown: watching.countdown(),
    })
}

/// Writes the timing of a device session.
pub fn finish(binding: &DeviceBinding, out: &Path, watching: &Watching) -> Result<()> {
    eprint!("{}", write_timing(&binding.driver, out, watching)?);
    Ok(())
}

/// `exo conformance`: every rule of the hardware chapter against the device (`in-process`: the
/// emulator in this process, every fault's cause injected), the table printed, the report
/// written to `json` if asked. An error when a rule fails.
pub fn conformance(device: &str, operator: bool, broken: Option<Broken>, json: Option<&Path>) -> Result<()> {
    let report = if device == "in-process" {
        let mut emulator = Emulator::new(ExoParams::preset("default")?, FaultPlan::default(), 1)?;
        if let Some(b) = broken {
            emulator = emulator.with_broken(b);
        }
        let mut link = mtpilco_exo_elbow::device::in_process::InProcess::new(emulator);
        conformance::run(&mut link, "in-process emulator")
    } else {
        if broken.is_some() {
            bail!("--broken: only with --device in-process (give it to `exo emulate` otherwise)");
        }
        let transport = transport::open(device).with_context(|| format!("opening {device}"))?;
        let udp = device
            .strip_prefix("udp:")
            .map(|a| a.parse())
            .transpose()
            .with_context(|| format!("{device}: not udp:IP:PORT"))?;
        let mut link = conformance::OnLink { transport, operator, udp };
        eprintln!("conformance of {device}: nobody may wear the device, it will be armed and pressurised");
        conformance::run(&mut link, device)
    };
    print!("{}", report.table());
    if let Some(path) = json {
        write_durably(path, serde_json::to_string_pretty(&report)?.as_bytes())?;
    }
    if !report.passed() {
        bail!("{} of {} rules failed: {}", report.failed().len(), report.results.len(), report.failed().join(", "));
    }
    Ok(())
}

/// A broken rule's name as `--broken` takes it (kebab-case, as in the conformance table).
pub fn parse_broken(name: &str) -> std::result::Result<Broken, String> {
    serde_json::from_value(serde_json::Value::String(name.into())).map_err(|_| {
        format!("{name}: not a rule the emulator can break (e.g. hello-while-live, ttl-one-tick, slew, peer-binding)")
    })
}
