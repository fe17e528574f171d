//! The host process killed (SIGKILL) while it drives the emulator over a pseudo-terminal with
//! pressure on: the emulated device vents within its watchdog time, every time. CI runs 5
//! kills; `MTPILCO_KILL_RUNS=100 cargo test --release --test device_kill -- --nocapture`
//! runs the full count.

use rand::{Rng, SeedableRng};
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn mtpilco() -> Command {
    // MTPILCO_BIN: a copy of the binary, for a long run while the tree is rebuilt.
    Command::new(std::env::var("MTPILCO_BIN").unwrap_or_else(|_| env!("CARGO_BIN_EXE_mtpilco").into()))
}

/// The emulator's event lines: (time, text).
fn events(path: &std::path::Path) -> Vec<(f64, String)> {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| {
            let rest = l.strip_prefix("t=")?;
            let (t, text) = rest.split_once(' ')?;
            Some((t.parse().ok()?, text.to_string()))
        })
        .collect()
}

/// Serves an emulated device on a pseudo-terminal for 60 s, its events to `log`: the process
/// and the device path to connect to.
fn emulator_on_pty(log: &std::path::Path) -> (std::process::Child, String) {
    let mut emulator = mtpilco()
        .args(["exo", "emulate", "--link", "pty", "--seconds", "60"])
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(log).unwrap())
        .spawn()
        .unwrap();
    let mut device = String::new();
    BufReader::new(emulator.stdout.take().unwrap()).read_line(&mut device).unwrap();
    (emulator, device.trim().to_string())
}

#[test]
fn a_killed_host_leaves_the_emulated_device_vented_within_its_watchdog() {
    let runs: usize = std::env::var("MTPILCO_KILL_RUNS").ok().and_then(|v| v.parse().ok()).unwrap_or(5);
    let dir = std::env::temp_dir().join(format!("mtpilco-kill-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let mut latencies = vec![];
    let mut pressurised = 0;
    for run in 0..runs {
        let log = dir.join(format!("emulator-{run}.log"));
        let (mut emulator, device) = emulator_on_pty(&log);
        let out = dir.join(format!("host-{run}"));
        let host_log = dir.join(format!("host-{run}.log"));
        let mut host = mtpilco()
            .args(["exo", "timing", "--device", &device, "--seconds", "60", "--pressure", "0.2", "--out"])
            .arg(&out)
            .stdout(std::fs::File::create(&host_log).unwrap())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Wait until the device is armed and pressurising, then kill the host at a random moment.
        let start = Instant::now();
        while !events(&log).iter().any(|(_, e)| e == "armed") {
            if start.elapsed() > Duration::from_secs(20) || host.try_wait().unwrap().is_some() {
                let _ = host.kill();
                let out = host.wait_with_output().unwrap();
                panic!(
                    "run {run}: the device never armed; host: {} {}; emulator: {:?}",
                    std::fs::read_to_string(&host_log).unwrap_or_default(),
                    String::from_utf8_lossy(&out.stderr),
                    events(&log)
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        // The first second of a trial is its pre-roll at rest; the muscle is pressurised after it.
        std::thread::sleep(Duration::from_millis(rng.random_range(1300..6000)));
        host.kill().unwrap(); // SIGKILL
        host.wait().unwrap();
        let killed_at = Instant::now();
        // The device latches its watchdog and vents.
        let vent = loop {
            let ev = events(&log);
            let armed = ev.iter().rposition(|(_, e)| e == "armed");
            let latch = ev.iter().skip(armed.unwrap_or(0)).find(|(_, e)| e.starts_with("fault 0x01 latched")).cloned();
            if let Some(l) = latch {
                break l;
            }
            assert!(killed_at.elapsed() < Duration::from_secs(2), "run {run}: no watchdog 2 s after the kill: {ev:?}");
            std::thread::sleep(Duration::from_millis(10));
        };
        emulator.kill().unwrap();
        emulator.wait().unwrap();
        let detail: u64 = vent
            .1
            .split("detail ")
            .nth(1)
            .and_then(|s| s.split(')').next())
            .and_then(|s| s.parse().ok())
            .unwrap_or(u64::MAX);
        assert!(vent.1.contains("vented"), "run {run}: {}", vent.1);
        // The watchdog fires at its deadline, 100 ms after the last valid command (the
        // emulator's loop wakes for it; a few ms of scheduling on a loaded machine allowed).
        assert!((100..=105).contains(&detail), "run {run}: latched {detail} ms after the last command");
        latencies.push(detail);
        let target: f64 = vent
            .1
            .split("target was ")
            .nth(1)
            .and_then(|s| s.split(' ').next())
            .and_then(|s| s.parse().ok())
            .unwrap_or(0.0);
        pressurised += (target > 0.0) as usize;
    }
    latencies.sort();
    eprintln!(
        "{runs} kills ({pressurised} with pressure on): vented {}–{} ms after the last command (median {})",
        latencies[0],
        latencies[runs - 1],
        latencies[runs / 2]
    );
    assert!(pressurised * 2 >= runs, "most kills should land while the muscle is pressurised: {pressurised} of {runs}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The host's process stopped (SIGSTOP) for 300 ms while it drives the emulator with pressure
/// on — a control thread preempted — then let go on (SIGCONT): the device vents at its
/// watchdog, and the host, when it runs again, stops the trial at a fault and keeps it.
#[test]
fn a_host_preempted_for_300_ms_finds_the_device_vented_and_stops_at_the_fault() {
    let dir = std::env::temp_dir().join(format!("mtpilco-preempt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("emulator.log");
    let (mut emulator, device) = emulator_on_pty(&log);
    let out = dir.join("host");
    let mut host = mtpilco()
        .args(["exo", "timing", "--device", &device, "--seconds", "30", "--pressure", "0.2", "--out"])
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !events(&log).iter().any(|(_, e)| e == "armed") {
        assert!(start.elapsed() < Duration::from_secs(20), "the device never armed: {:?}", events(&log));
        std::thread::sleep(Duration::from_millis(20));
    }
    // Past the pre-roll: the muscle is pressurised.
    std::thread::sleep(Duration::from_millis(2500));
    let pid = host.id().to_string();
    assert!(Command::new("kill").args(["-STOP", &pid]).status().unwrap().success());
    std::thread::sleep(Duration::from_millis(300));
    assert!(Command::new("kill").args(["-CONT", &pid]).status().unwrap().success());
    let resumed = Instant::now();
    while host.try_wait().unwrap().is_none() {
        if resumed.elapsed() > Duration::from_secs(10) {
            host.kill().ok();
            panic!("the host went on after a 300 ms stop: {:?}", events(&log));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let result = host.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&result.stderr);
    emulator.kill().ok();
    emulator.wait().ok();
    assert!(!result.status.success() && stderr.contains("stopped by the supervisor"), "{stderr}");
    let ev = events(&log);
    let armed = ev.iter().rposition(|(_, e)| e == "armed").unwrap();
    let latch = ev[armed..].iter().find(|(_, e)| e.starts_with("fault 0x01 latched")).expect("the watchdog fired");
    assert!(latch.1.contains("vented"), "{}", latch.1);
    let kept = std::fs::read_dir(out.join("device"))
        .unwrap()
        .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().starts_with("incomplete-"))
        .count();
    assert_eq!(kept, 1, "the interrupted trial is kept");
    eprintln!("preempted host: {}; device: {}", stderr.lines().find(|l| l.contains("stopped")).unwrap_or(""), latch.1);
    std::fs::remove_dir_all(&dir).ok();
}
