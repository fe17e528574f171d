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

/// The book's reference page of the exoskeleton's results (book/src/reference-results.md)
/// against a two-seed run and its frontier: every file the page names is there, and the keys
/// of every JSON file are exactly those its tables list; results.csv has the page's columns.
#[test]
fn the_results_folders_are_what_the_reference_page_says() {
    use common::reference_page::{files_exist, json, names, same_keys, table, tables};
    use mtpilco::core::learn::task::file_safe;
    let page =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("book/src/reference-results.md")).unwrap();
    let all = tables(&page);
    let root = std::env::temp_dir().join(format!("mtpilco-exo-reference-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let config = small_config(&root);
    let out = root.join("seeds");
    let mtpilco = |args: &[&str]| {
        let run = Command::new(env!("CARGO_BIN_EXE_mtpilco")).args(args).output().unwrap();
        assert!(run.status.success(), "{args:?}: {}", String::from_utf8_lossy(&run.stderr));
    };
    let (config, out_str) = (config.to_str().unwrap(), out.to_str().unwrap());
    mtpilco(&[
        "exo",
        "reproduce",
        "--config",
        config,
        "--seeds",
        "2",
        "--first-seed",
        "5",
        "--out",
        out_str,
        "--quiet",
    ]);
    mtpilco(&["exo", "frontier", out_str, "--levels", "2", "--sweeps", "1"]);

    let seed = out.join("seed-5");
    let results = json(&seed.join("results.json"));
    let multi = &results["methods"][0];
    let task = multi["tasks"][0]["name"].as_str().unwrap();
    let concrete = |name: &str| {
        name.replace("<method>", &file_safe(multi["name"].as_str().unwrap()))
            .replace("<task>", &file_safe(task))
            .replace("<k>", "0")
            .replace("<S>", "5")
    };
    let run_files = table(&all, "## Files of one scenario run");
    assert!(run_files.rows.len() >= 10, "{} rows", run_files.rows.len());
    files_exist(&seed, run_files, &concrete);
    files_exist(&out, table(&all, "## Files of a run over seeds"), &concrete);

    same_keys("results.json", &results, table(&all, "## `results.json`"));
    let no_assistance = results["methods"].as_array().unwrap().iter().find(|m| m["name"] == "no-assistance").unwrap();
    for method in [multi, no_assistance] {
        same_keys("a method of results.json", method, table(&all, "A method of `methods`:"));
        same_keys("a task of results.json", &method["tasks"][0], table(&all, "A task of `tasks`:"));
    }
    same_keys("a sensitivity entry", &multi["sensitivity"][0][0], table(&all, "An entry of `sensitivity`:"));
    let csv = std::fs::read_to_string(seed.join("results.csv")).unwrap();
    let header: std::collections::BTreeSet<String> =
        csv.lines().next().unwrap().split(',').map(str::to_string).collect();
    assert_eq!(header, names(table(&all, "One row per method, task and muscle")), "results.csv's columns");

    let strategy = json(&seed.join(concrete("<method>.strategy.json")));
    same_keys("a strategy", &strategy, table(&all, "## `<method>.strategy.json`"));
    let test = json(&seed.join(concrete("tests/<method>--<task>.json")));
    same_keys("a test", &test, table(&all, "## A test"));
    same_keys("a log of a test", &test["logs"][0], table(&all, "A log of `logs`"));

    let summary = json(&out.join("summary.json"));
    same_keys("summary.json", &summary, table(&all, "## `summary.json`"));
    same_keys("a cell of the summary", &summary["cells"][0], table(&all, "A cell of `cells`:"));
    same_keys("a seed of the summary", &summary["per_seed"][0], table(&all, "A seed of `per_seed`:"));

    let frontier = json(&seed.join("frontier.json"));
    same_keys("a task of frontier.json", &frontier[0], table(&all, "`[folder, tasks]`"));
    same_keys("a schedule of frontier.json", &frontier[0]["dominating"], table(&all, "A schedule:"));
    assert_eq!(json(&out.join("frontier.json"))[1][1], json(&out.join("seed-6").join("frontier.json")));
    std::fs::remove_dir_all(&root).ok();
}
