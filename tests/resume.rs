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
    let c: mtpilco_core::checkpoint::Checkpoint = serde_json::from_str(&text).ok()?;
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
