//! Durable sessions: a learning session killed in the middle of a policy optimization and
//! resumed from its folder ends with the same policy, bit for bit, as one run straight through.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

mod common;

fn small_config(dir: &Path) -> PathBuf {
    common::small_weights(dir, |c| {
        c.learning_trials = 4;
        c.basis_functions = 20;
        c.optimizer = common::lbfgs(80, 120);
    })
}

fn mtpilco() -> Command {
    Command::new(env!("CARGO_BIN_EXE_mtpilco"))
}

fn iterations_done(dir: &Path) -> Option<usize> {
    let text = std::fs::read_to_string(dir.join("checkpoint.json")).ok()?;
    let c: mtpilco_core::learn::checkpoint::Checkpoint = serde_json::from_str(&text).ok()?;
    Some(c.iterations_done)
}

fn policy_of(dir: &Path) -> serde_json::Value {
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("strategy.json")).unwrap()).unwrap();
    s["policy"].clone()
}

#[test]
fn a_session_killed_mid_optimization_resumes_to_the_same_policy() {
    let root = std::env::temp_dir().join(format!("mtpilco-resume-{}", std::process::id()));
    let config = small_config(&root);
    let (straight, killed) = (root.join("straight"), root.join("killed"));
    let learn = |out: &Path| {
        let mut c = mtpilco();
        c.args(["exo", "learn", "--config"]).arg(&config).args(["--method", "multi-task", "--out"]).arg(out);
        c
    };
    assert!(learn(&straight).status().unwrap().success());

    // Kill the second run while it optimizes after its first checkpointed iteration.
    let mut child = learn(&killed).spawn().unwrap();
    let t0 = Instant::now();
    while iterations_done(&killed).is_none_or(|k| k < 1) {
        assert!(t0.elapsed() < Duration::from_secs(120), "no checkpoint appeared");
        assert!(child.try_wait().unwrap().is_none(), "the session ended before it could be killed");
        std::thread::sleep(Duration::from_millis(5));
    }
    std::thread::sleep(Duration::from_millis(30));
    child.kill().unwrap();
    child.wait().unwrap();
    let done = iterations_done(&killed).unwrap();
    assert!(done < 4, "the kill came too late to test anything ({done} iterations done)");
    assert!(!killed.join("strategy.json").exists());

    let out = mtpilco().args(["exo", "resume"]).arg(&killed).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(policy_of(&killed), policy_of(&straight), "resumed after {done} iterations: the policies differ");
    assert_eq!(iterations_done(&killed), Some(4));

    // A folder of another experiment is refused, naming the folder.
    let other = mtpilco()
        .args(["exo", "learn", "--scenario", "trajectories", "--method", "multi-task", "--out"])
        .arg(&killed)
        .output()
        .unwrap();
    assert!(!other.status.success());
    assert!(String::from_utf8_lossy(&other.stderr).contains("holds another experiment"));
    std::fs::remove_dir_all(&root).ok();
}

/// Every file of a session folder is whole: JSON and TOML files parse, every line of a log
/// parses. Names starting with `.` are the temporaries of durable writes (never read).
fn assert_whole(dir: &Path, when: &str) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if name.starts_with('.') {
            continue;
        }
        if path.is_dir() {
            assert_whole(&path, when);
            continue;
        }
        let bytes = std::fs::read(&path).unwrap();
        let text = || String::from_utf8(bytes.clone()).unwrap_or_default();
        let whole = match path.extension().and_then(|e| e.to_str()) {
            Some("json") => serde_json::from_str::<serde_json::Value>(&text()).is_ok(),
            Some("toml") => text().parse::<toml::Table>().is_ok(),
            Some("jsonl") => text().lines().all(|l| serde_json::from_str::<serde_json::Value>(l).is_ok()),
            Some("npy") => npy_is_whole(&bytes),
            Some("csv") => text().ends_with('\n'),
            _ => true,
        };
        assert!(whole, "{when}: {} is truncated or corrupt", path.display());
    }
}

/// A `.npy` file (version 1, little-endian f64) holds as many values as its header's shape.
fn npy_is_whole(bytes: &[u8]) -> bool {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return false;
    }
    let header_len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let Some(header) = bytes.get(10..10 + header_len).and_then(|h| std::str::from_utf8(h).ok()) else { return false };
    let Some(shape) = header.split("'shape': (").nth(1).and_then(|r| r.split(')').next()) else { return false };
    let values: usize = shape.split(',').filter_map(|d| d.trim().parse::<usize>().ok()).product();
    bytes.len() == 10 + header_len + 8 * values
}

/// The bytes of every file under `dir/trials`, by name.
fn trials(dir: &Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir.join("trials"))
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path();
            (p.file_name().unwrap().to_string_lossy().into_owned(), std::fs::read(&p).unwrap())
        })
        .filter(|(n, _)| !n.starts_with('.'))
        .collect()
}

/// Kills `learn` (SIGKILL) at `kills` random moments and starts it again on the same folder
/// each time: a moment is drawn uniformly within what is left of the run (a straight run's
/// duration times the share of iterations not yet checkpointed), and no phase of the session
/// takes more than its share of the kills, so they fall across the whole session. A session that finishes before its kill ends a round, and the next
/// round starts on a fresh folder. After every kill no file may be truncated; at the end of
/// every round the policy files, every trial and the log must be byte for byte those of a run
/// straight through. Returns the straight run's duration and the rounds.
fn killed_at_random_moments(
    root: &Path,
    learn: &dyn Fn(&Path) -> Command,
    outputs: &[&str],
    iterations: usize,
    kills: usize,
) -> (Duration, usize, Vec<usize>) {
    use rand::{Rng, SeedableRng};
    let straight = root.join("straight");
    let t0 = Instant::now();
    let out = learn(&straight).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let duration = t0.elapsed();
    let mut rng = rand::rngs::StdRng::seed_from_u64(kills as u64);
    let (mut hits, mut rounds) = (0, 0);
    // Per kill, the iterations the folder had checkpointed when it came.
    let mut at = vec![0; iterations + 1];
    while hits < kills {
        rounds += 1;
        let killed = root.join(format!("killed-{rounds}"));
        loop {
            let mut child = learn(&killed).stdout(std::process::Stdio::null()).spawn().unwrap();
            if hits == kills {
                assert!(child.wait().unwrap().success(), "the last run after {hits} kills failed");
                break;
            }
            // No phase (before the first checkpoint, or within an iteration) takes more than
            // its share of the kills: once it has, the run goes on past its next checkpoint.
            let share = kills.div_ceil(iterations + 1);
            let mut phase = iterations_done(&killed).unwrap_or(0);
            while at[phase.min(iterations)] >= share && child.try_wait().unwrap().is_none() {
                std::thread::sleep(Duration::from_millis(5));
                phase = iterations_done(&killed).unwrap_or(0);
            }
            let left = 1.0 - phase as f64 / iterations as f64;
            std::thread::sleep(duration.mul_f64(rng.random_range(0.0..left.max(0.1))));
            if child.try_wait().unwrap().is_some() {
                break;
            }
            child.kill().unwrap();
            child.wait().unwrap();
            hits += 1;
            at[iterations_done(&killed).unwrap_or(0)] += 1;
            assert_whole(&killed, &format!("after kill {hits}"));
        }
        for file in outputs {
            let read = |d: &Path| std::fs::read(d.join(file)).unwrap();
            assert!(read(&killed) == read(&straight), "{file} differs after {hits} kills");
        }
        let (a, b) = (trials(&killed), trials(&straight));
        assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>(), "the trials kept differ");
        assert!(a == b, "a trial differs after {hits} kills");
        let log = |d: &Path| serde_json::to_value(mtpilco_core::learn::experiment::read_log(d).unwrap()).unwrap();
        assert_eq!(log(&killed), log(&straight));
    }
    (duration, rounds, at)
}

/// Kills per session kind: `MTPILCO_SESSION_KILLS` (30 for the full count; CI runs 4).
fn kills() -> usize {
    std::env::var("MTPILCO_SESSION_KILLS").ok().and_then(|v| v.parse().ok()).unwrap_or(4)
}

#[test]
fn sessions_killed_at_random_moments_end_as_if_never_stopped() {
    let root = std::env::temp_dir().join(format!("mtpilco-kills-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    // The cart-pole through the generic runner.
    let cartpole = mtpilco::registry()
        .config("cartpole")
        .unwrap()
        .1
        .replace("iterations = 15", "iterations = 3")
        .replace("max_iters = 300", "max_iters = 40");
    std::fs::create_dir_all(&root).unwrap();
    let config = root.join("cartpole.toml");
    std::fs::write(&config, cartpole).unwrap();
    let learn = |out: &Path| {
        let mut c = mtpilco();
        c.arg("learn").arg(&config).args(["--quiet", "--out"]).arg(out);
        c
    };
    let n = kills();
    let (t, rounds, at) =
        killed_at_random_moments(&root.join("cartpole"), &learn, &["policy.json", "checkpoint.json"], 3, n);
    eprintln!(
        "cart-pole ({t:.1?} straight): {n} kills in {rounds} rounds (by iterations checkpointed: {at:?}); \
         every round the same policy and trials"
    );
    // The exoskeleton's multi-task session.
    let exo = small_config(&root);
    let learn = |out: &Path| {
        let mut c = mtpilco();
        c.args(["exo", "learn", "--config"]).arg(&exo).args(["--method", "multi-task", "--out"]).arg(out);
        c
    };
    let (t, rounds, at) = killed_at_random_moments(&root.join("exo"), &learn, &["strategy.json", "policy.json"], 4, n);
    eprintln!(
        "exoskeleton ({t:.1?} straight): {n} kills in {rounds} rounds (by iterations checkpointed: {at:?}); \
         every round the same strategy and trials"
    );
    std::fs::remove_dir_all(&root).ok();
}
