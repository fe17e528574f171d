//! The exoskeleton commands end to end: `mtpilco exo reproduce` and `mtpilco exo evaluate`
//! write results.json with the fields the README documents; `mtpilco exo frontier` reads it.

use serde_json::Value;
use std::path::Path;
use std::process::Command;

mod common;

fn small_config(dir: &Path) -> std::path::PathBuf {
    common::small_weights(dir, |c| {
        c.learning_trials = 1;
        c.basis_functions = 10;
        c.test_repetitions = 2;
        c.optimizer = common::lbfgs(10, 15);
    })
}

/// The fields of results.json the issue and the README promise.
fn check_schema(r: &Value, scenario: &str) {
    assert_eq!(r["scenario"], scenario);
    assert!(r["wall_s"].as_f64().unwrap() > 0.0);
    for m in r["methods"].as_array().unwrap() {
        let name = m["name"].as_str().unwrap();
        assert!(name == "multi-task" || name == "no-assistance" || name.starts_with("single-task "), "{name}");
        assert!(m["interaction_s"].as_f64().is_some());
        for t in m["tasks"].as_array().unwrap() {
            assert!(t["eta"].as_f64().is_some());
            assert!(t["load_kg"].is_f64() || t["load_kg"].is_null());
            assert!(t["amplitude_rad"].is_f64() || t["amplitude_rad"].is_null());
            assert!(t["training"].is_boolean());
            for muscle in ["biceps_mvc", "triceps_mvc"] {
                let mean = t[muscle]["mean"].as_f64().unwrap();
                assert!((0.0..100.0).contains(&mean), "{muscle} {mean} %MVC");
                assert!(t[muscle]["sd"].as_f64().unwrap() >= 0.0);
            }
            assert!(t["max_tracking_error_pct"].as_f64().unwrap() >= 0.0);
        }
    }
}

#[test]
fn reproduce_and_evaluate_write_the_documented_results() {
    let root = std::env::temp_dir().join(format!("mtpilco-exo-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let config = small_config(&root);
    let out = root.join("weights");
    let run = Command::new(env!("CARGO_BIN_EXE_mtpilco"))
        .args(["exo", "reproduce", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&out)
        .arg("--json")
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let printed: Value = serde_json::from_slice(&run.stdout).unwrap();
    let written: Value = serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    check_schema(&written, "weights");
    assert_eq!(printed["methods"], written["methods"]);
    let loads: Vec<f64> =
        written["methods"][0]["tasks"].as_array().unwrap().iter().map(|t| t["load_kg"].as_f64().unwrap()).collect();
    assert_eq!(loads, [2.5, 3.75, 1.25, 3.0, 5.0]);

    // A learned strategy on a new task and a weaker simulated user.
    let eval = root.join("eval");
    let run = Command::new(env!("CARGO_BIN_EXE_mtpilco"))
        .args(["exo", "evaluate"])
        .arg(&out)
        .args(["--method", "multi-task", "--eta", "1.6", "--load", "4", "--user", "weak", "--out"])
        .arg(&eval)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let r: Value = serde_json::from_str(&std::fs::read_to_string(eval.join("results.json")).unwrap()).unwrap();
    check_schema(&r, "weights");
    assert_eq!(r["user"], "weak");
    assert_eq!(r["methods"][0]["tasks"][0]["load_kg"], 4.0);
    assert_eq!(r["methods"][0]["tasks"][0]["eta"], 1.6);
    // A user file that names a wrong field is refused, naming it.
    let bad = root.join("bad-user.toml");
    std::fs::write(&bad, "[muscles]\nstrenght = 0.5\n").unwrap();
    let run = Command::new(env!("CARGO_BIN_EXE_mtpilco"))
        .args(["exo", "evaluate"])
        .arg(&out)
        .args(["--eta", "1.0", "--user"])
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!run.status.success());
    assert!(String::from_utf8_lossy(&run.stderr).contains("strenght"));

    // The yardstick of the finished folder: one row per task, the cap η·u_max, files written.
    let run = Command::new(env!("CARGO_BIN_EXE_mtpilco"))
        .args(["exo", "frontier"])
        .arg(&out)
        .args(["--levels", "3", "--sweeps", "1", "--json"])
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let rows: Value = serde_json::from_str(&std::fs::read_to_string(out.join("frontier.json")).unwrap()).unwrap();
    assert_eq!(serde_json::from_slice::<Value>(&run.stdout).unwrap(), rows);
    let caps: Vec<f64> = rows.as_array().unwrap().iter().map(|r| r["cap_mpa"].as_f64().unwrap()).collect();
    let expected = [0.3, 0.45, 0.15, 0.36, 0.6];
    assert!(caps.iter().zip(expected).all(|(c, e)| (c - e).abs() < 1e-12), "{caps:?}");
    assert!(std::fs::read_to_string(out.join("frontier.txt")).unwrap().contains("cells a strategy under the cap"));
    std::fs::remove_dir_all(&root).ok();
}
