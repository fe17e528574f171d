//! `mtpilco evaluate --out`: every trial of the evaluation on disk as it ends, and the state
//! each one ended in reported, so that reaching a target can be read off the printout.

mod common;

use mtpilco::core::system::Trajectory;
use std::process::Command;

#[test]
fn evaluate_keeps_its_trials_and_reports_where_they_ended() {
    let dir = std::env::temp_dir().join(format!("mtpilco-evaluate-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("pendulum.toml");
    let short = "[problem]\ntype = \"pendulum-swingup\"\nbasis_functions = 10\npolicy_seed = 1\n\
                 [session]\ninitial_trials = 1\niterations = 1\ntrial_steps = 20\nhorizon = 20\nseed = 1\n\
                 [optimizer]\ntype = \"lbfgs\"\nmax_iters = 10\n";
    std::fs::write(&config, short).unwrap();
    let session = dir.join("session");
    let learned =
        Command::new(common::bin()).arg("learn").arg(&config).arg("--out").arg(&session).arg("--quiet").output();
    let learned = learned.unwrap();
    assert!(learned.status.success(), "{}", String::from_utf8_lossy(&learned.stderr));

    let trials = dir.join("evaluation");
    let out = Command::new(common::bin())
        .args(["evaluate"])
        .arg(&session)
        .args(["--repetitions", "3", "--json", "--out"])
        .arg(&trials)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let on_disk: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(trials.join("evaluation.json")).unwrap()).unwrap();
    assert_eq!(report, on_disk, "the printed report is the one kept");
    let finals = report["final_states"].as_array().unwrap();
    assert_eq!(finals.len(), 3);
    assert_eq!(report["costs"].as_array().unwrap().len(), 3);
    let name = report["name"].as_str().unwrap();
    for (i, last) in finals.iter().enumerate() {
        let stem = format!("{}-{i:04}", mtpilco::core::learn::task::file_safe(name));
        let text = std::fs::read_to_string(trials.join(format!("{stem}.json"))).unwrap();
        let trial: Trajectory = serde_json::from_str(&text).unwrap();
        assert_eq!(trial.steps(), 20);
        let last: Vec<f64> = serde_json::from_value(last.clone()).unwrap();
        assert_eq!(&last, trial.states.last().unwrap(), "trial {i}'s final state");
        assert!(trials.join(format!("{stem}.csv")).exists() && trials.join(format!("{stem}_states.npy")).exists());
    }
    let mean: Vec<f64> = serde_json::from_value(report["final_state_mean"].clone()).unwrap();
    let first: Vec<f64> = serde_json::from_value(finals[0].clone()).unwrap();
    assert_eq!(mean.len(), first.len());

    // The sentence form names the task and every trial's final state.
    let text = Command::new(common::bin()).arg("evaluate").arg(&session).args(["--repetitions", "2"]).output().unwrap();
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(text.contains(&format!("task 0 ({name}")) && text.contains("trial 1: real cost"), "{text}");
    assert!(text.contains("final state mean"), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}
