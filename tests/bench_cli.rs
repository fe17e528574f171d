//! `mtpilco bench cartpole --json`: the one-line summary the framework issue specifies, with a
//! failed seed counting its whole budget of interaction.

use std::process::Command;

#[test]
fn the_cartpole_bench_prints_one_json_line_per_run() {
    // One learning iteration is too few to swing up: the seed fails after its budget, the
    // random trial and one policy trial (8 s).
    let out = Command::new(env!("CARGO_BIN_EXE_mtpilco"))
        .args(["bench", "cartpole", "--seeds", "1", "--first-seed", "3", "--iterations", "1", "--json"])
        .output()
        .expect("runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(text.lines().count(), 1, "{text}");
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!((v["seeds"].as_u64(), v["successes"].as_u64()), (Some(1), Some(0)), "{v}");
    assert_eq!(v["median_interaction_s"].as_f64(), Some(8.0));
    assert!(v["wall_s"].as_f64().is_some_and(|w| w > 0.0));
    let run = &v["runs"][0];
    assert_eq!(
        (run["seed"].as_u64(), run["success"].as_bool(), run["interaction_s"].as_f64()),
        (Some(3), Some(false), Some(8.0))
    );
}

#[test]
fn the_scaling_bench_times_every_sweep_and_fits_its_exponent() {
    let golden = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/golden/value.json");
    let out = Command::new(env!("CARGO_BIN_EXE_mtpilco"))
        .args(["bench", "scaling", golden, "--quick", "--runs", "1", "--json"])
        .output()
        .expect("runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let sweeps: Vec<serde_json::Value> = serde_json::from_slice(&out.stdout).unwrap();
    let names: Vec<&str> = sweeps.iter().map(|s| s["what"].as_str().unwrap()).collect();
    for what in ["training points", "tasks", "basis functions", "horizon", "GP training"] {
        assert!(names.iter().any(|n| n.contains(what)), "no sweep of {what}: {names:?}");
    }
    for s in &sweeps {
        let times: Vec<f64> = s["median_ms"].as_array().unwrap().iter().map(|t| t.as_f64().unwrap()).collect();
        assert_eq!(times.len(), s["sizes"].as_array().unwrap().len(), "{s}");
        assert!(times.iter().all(|t| t.is_finite() && *t > 0.0), "{s}");
        assert!(s["exponent"].as_f64().is_some_and(f64::is_finite), "{s}");
    }
}
