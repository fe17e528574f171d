//! `mtpilco exo emulate | selftest | run | timing`, and `exo learn --device`: the exoskeleton
//! on a device (the real one, or its emulator on a pseudo-terminal or UDP).

use anyhow::{Context, Result, bail};
use mtpilco_core::error::Checked;
use mtpilco_core::output::persist::write_durably;
use mtpilco_core::system::System;
use mtpilco_exo_elbow::device::emulator::Emulator;
use mtpilco_exo_elbow::device::faults::FaultPlan;
use mtpilco_exo_elbow::device::serve::{ServeLink, serve};
use mtpilco_exo_elbow::host::driver::{Driver, DriverConfig, SelfTestReport};
use mtpilco_exo_elbow::host::system::{DeviceSystem, Operator, Recovery, SharedDriver};
use mtpilco_exo_elbow::host::transport;
use mtpilco_exo_elbow::scenarios::experiment::{DeviceBinding, Strategy};
use mtpilco_exo_elbow::{ExoParams, ExoTask};
use rand::SeedableRng;
use std::path::Path;
use std::sync::{Arc, Mutex};

/// Serves an emulated device until killed (or `seconds`).
pub fn emulate(
    link: &str,
    params: Checked<ExoParams>,
    faults: Option<&Path>,
    seed: u64,
    seconds: Option<f64>,
) -> Result<()> {
    let plan = match faults {
        Some(p) => {
            FaultPlan::from_toml(&std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?)?
        }
        None => FaultPlan::default(),
    };
    let emulator = Emulator::new(params, plan, seed)?;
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
    serve(emulator, link, seconds).context("serving the emulated device")
}

/// Connects to `device` with the default driver settings.
pub fn connect(device: &str) -> Result<Driver> {
    let link = transport::open(device).with_context(|| format!("opening {device}"))?;
    let session = rand::random::<u32>() | 1;
    Ok(Driver::connect(link, DriverConfig::default(), session)?)
}

fn print_report(r: &SelfTestReport) {
    for c in &r.checks {
        println!("{:<26} {}  {}", c.name, if c.passed { "pass" } else { "FAIL" }, c.detail);
    }
    println!("self-test {}", if r.passed { "passed" } else { "FAILED" });
}

/// Runs the self-test and prints its report; an error when it fails.
pub fn selftest(device: &str, out: Option<&Path>) -> Result<()> {
    let mut d = connect(device)?;
    let r = d.self_test()?;
    print_report(&r);
    if let Some(out) = out {
        write_durably(&out.join("selftest.json"), serde_json::to_string_pretty(&r)?.as_bytes())?;
    }
    if !r.passed {
        bail!("self-test failed on {device}");
    }
    Ok(())
}

fn mvc_of(driver: &mut Driver, out: &Path, seed: u64) -> Result<[f64; 2]> {
    let file = out.join("device").join("mvc.json");
    if let Ok(text) = std::fs::read_to_string(&file) {
        return serde_json::from_str(&text).with_context(|| format!("{}", file.display()));
    }
    eprintln!("MVC calibration: 3 s of maximal biceps, then 3 s of maximal triceps contraction");
    let mvc = driver.calibrate_mvc(seed)?;
    write_durably(&file, serde_json::to_string(&mvc)?.as_bytes())?;
    Ok(mvc)
}

fn prepare(device: &str, out: &Path) -> Result<Driver> {
    let mut d = connect(device)?;
    let dir = out.join("device");
    std::fs::create_dir_all(&dir)?;
    let n = std::fs::read_dir(&dir)?
        .filter(|e| e.as_ref().is_ok_and(|e| e.file_name().to_string_lossy().starts_with("sensors-")))
        .count();
    d.log_batches_to(&dir.join(format!("sensors-{n:03}.csv")))?;
    let r = d.self_test()?;
    print_report(&r);
    write_durably(&dir.join(format!("selftest-{n:03}.json")), serde_json::to_string_pretty(&r)?.as_bytes())?;
    if !r.passed {
        bail!("self-test failed on {device}: not arming");
    }
    Ok(d)
}

fn write_timing(driver: &SharedDriver, out: &Path) -> Result<String> {
    let d = driver.lock().map_err(|_| anyhow::anyhow!("the driver's thread panicked"))?;
    let t = d.timing.summary(d.counters());
    write_durably(&out.join("device").join("timing.json"), serde_json::to_string_pretty(&t)?.as_bytes())?;
    Ok(t.to_string())
}

/// The operator at the terminal: told the fault on standard error, answers on standard input.
/// Without a terminal there is nobody to check the wearer, so nothing is cleared.
struct TerminalOperator;

impl Operator for TerminalOperator {
    fn clear(&self, fault: &str) -> bool {
        use std::io::IsTerminal;
        eprintln!("fault latched: {fault}");
        if !std::io::stdin().is_terminal() {
            eprintln!("no operator at a terminal to clear it");
            return false;
        }
        eprint!("check the wearer and the device, then type `clear` (anything else stops the session): ");
        let mut line = String::new();
        std::io::stdin().read_line(&mut line).is_ok() && line.trim() == "clear"
    }
}

/// What a device session does with faults and lost links (`--learn-from-incomplete`,
/// `--reconnect-within`), the operator being at the terminal.
pub fn recovery(learn_from_incomplete: bool, reconnect_within: f64) -> Result<Recovery> {
    if !(reconnect_within.is_finite() && (0.0..=3600.0).contains(&reconnect_within)) {
        bail!("--reconnect-within {reconnect_within}: must be within [0, 3600] s");
    }
    Ok(Recovery { learn_from_incomplete, reconnect_within, operator: Some(Arc::new(TerminalOperator)) })
}

/// What a strategy runs on: its η, the task, and the start posture (rad) every trial waits
/// for.
pub struct RunOn {
    pub eta: f64,
    pub task: ExoTask,
    pub start_angle: f64,
}

/// Runs a learned strategy on the device for `trials` trials (each on disk as it ends).
pub fn run(device: &str, strategy: &Path, on: RunOn, trials: usize, out: &Path, recovery: Recovery) -> Result<()> {
    let RunOn { eta, task, start_angle } = on;
    if !(eta.is_finite() && eta > 0.0) {
        bail!("--eta {eta}: must be a positive number");
    }
    let s: Strategy = serde_json::from_str(
        &std::fs::read_to_string(strategy).with_context(|| format!("reading {}", strategy.display()))?,
    )
    .with_context(|| format!("{}", strategy.display()))?;
    mtpilco_exo_elbow::scenarios::experiment::check_strategy(&s)?;
    let mut d = prepare(device, out)?;
    let mvc = mvc_of(&mut d, out, 0)?;
    let driver: SharedDriver = Arc::new(Mutex::new(d));
    let mut system = DeviceSystem::new(driver.clone(), "run", task, mvc, false);
    system.start_angle = Some(start_angle);
    system.incomplete_dir = Some(out.join("device"));
    system.recovery = recovery;
    let mut rng = rand::rngs::StdRng::seed_from_u64(rand::random());
    let mut ctrl = s.controller(eta);
    for k in 0..trials {
        let trial = system.run_trial(&mut ctrl, 10, &mut rng)?;
        let n = trial.states.len().saturating_sub(1).max(1) as f64;
        let (b, t) = trial.states[1..].iter().fold((0.0, 0.0), |(b, t), x| (b + x[2], t + x[3]));
        write_durably(&out.join(format!("trial-{k:03}.json")), serde_json::to_string(&trial)?.as_bytes())?;
        println!("trial {k}: biceps {:.1} %MVC, triceps {:.1} %MVC", 100.0 * b / n, 100.0 * t / n);
    }
    print!("{}", write_timing(&driver, out)?);
    Ok(())
}

/// Measures the loop's timing for `seconds` at 50 Hz: armed, a constant `pressure` from a
/// 5 Hz policy, trial after trial (10 s each).
pub fn timing(device: &str, seconds: f64, pressure: f64, out: &Path) -> Result<()> {
    let d = prepare(device, out)?;
    let driver: SharedDriver = Arc::new(Mutex::new(d));
    let task = ExoTask { load_kg: 1.0, amplitude_rad: 2.0 * std::f64::consts::PI / 3.0 };
    let mut system = DeviceSystem::new(driver.clone(), "timing", task, [1.0, 1.0], false);
    // The loop is measured, not a wearer's trials: no wait for the start posture.
    system.start_angle = None;
    system.incomplete_dir = Some(out.join("device"));
    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    let steps = 50;
    let trials = (seconds / (steps as f64 * 0.2)).ceil().max(1.0) as usize;
    let mut ctrl = |_: usize, _: &nalgebra::DVector<f64>| nalgebra::DVector::from_element(1, pressure);
    let start = std::time::Instant::now();
    for k in 0..trials {
        system.run_trial(&mut ctrl, steps, &mut rng).with_context(|| format!("timing trial {k}"))?;
    }
    println!("{:.0} s on {device}", start.elapsed().as_secs_f64());
    print!("{}", write_timing(&driver, out)?);
    Ok(())
}

/// `exo learn --device`: the session on a device (the MVC recorded once per folder).
pub fn binding(device: &str, out: &Path, seed: u64, recovery: Recovery) -> Result<DeviceBinding> {
    let mut d = prepare(device, out)?;
    let mvc = mvc_of(&mut d, out, seed)?;
    Ok(DeviceBinding { driver: Arc::new(Mutex::new(d)), mvc, incomplete_dir: Some(out.join("device")), recovery })
}

/// Writes the timing of a device session.
pub fn finish(binding: &DeviceBinding, out: &Path) -> Result<()> {
    eprint!("{}", write_timing(&binding.driver, out)?);
    Ok(())
}
