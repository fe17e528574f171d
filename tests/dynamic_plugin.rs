//! A system loaded at run time: the example plugin (`plugins/dynamic_example`) is built as a
//! shared library, loaded through its C function table, run, clamped, and learned with from a TOML experiment.

use mtpilco::core::learn::experiment::{Experiment, run_durable};
use mtpilco::core::learn::observer::Silent;
use mtpilco::core::plugin::dynamic::SystemPlugin;
use mtpilco::core::system::System;
use nalgebra::DVector;
use rand::SeedableRng;
use rand::rngs::StdRng;
use std::sync::Arc;

mod common;
use common::build_plugin;

fn plugin() -> Arc<SystemPlugin> {
    SystemPlugin::load(&build_plugin()).unwrap()
}

#[test]
fn the_plugin_runs_trials_within_its_bounds_and_reports_its_errors() {
    let plugin = plugin();
    assert_eq!(plugin.name(), "cart-on-rail");
    assert_eq!(plugin.u_max(), &[2.0]);
    let config = serde_json::json!({"mass": 2.0, "friction": 0.5, "start_std": 0.1});
    let mut sys = plugin.system(&config).unwrap();
    assert_eq!((sys.state_dim(), sys.control_dim(), sys.dt()), (2, 1, 0.1));
    // Wild commands reach the plugin clamped, NaN as zero.
    let wild = [100.0, -7.0, f64::NAN, 0.5];
    let mut ctrl = |k: usize, _: &DVector<f64>| DVector::from_element(1, wild[k % 4]);
    let trial = sys.run_trial(&mut ctrl, 8, &mut StdRng::seed_from_u64(1)).unwrap();
    let applied: Vec<f64> = trial.controls.iter().map(|u| u[0]).collect();
    assert_eq!(applied, vec![2.0, -2.0, 0.0, 0.5, 2.0, -2.0, 0.0, 0.5]);
    // The states are the exact solution of m v̇ = u − b v over each period.
    let (m, b, dt) = (2.0f64, 0.5f64, 0.1f64);
    let (mut p, mut v) = (trial.states[0][0], trial.states[0][1]);
    assert!(p != 0.0 && v == 0.0, "start position drawn from the seed");
    for (k, u) in applied.iter().enumerate() {
        let (kk, vi) = (b / m, u / b);
        let e = (-kk * dt).exp();
        (p, v) = (p + vi * dt + (v - vi) * (1.0 - e) / kk, vi + (v - vi) * e);
        let x = &trial.states[k + 1];
        assert!((x[0] - p).abs() < 1e-12 && (x[1] - v).abs() < 1e-12, "step {}: {x:?} vs ({p}, {v})", k + 1);
    }
    // Same seed, same trial; errors name the plugin and the field.
    let again = plugin.system(&config).unwrap().run_trial(&mut ctrl, 8, &mut StdRng::seed_from_u64(1)).unwrap();
    assert_eq!(again, trial);
    let err = plugin.system(&serde_json::json!({"mass": 1.0, "masss": 2.0})).err().unwrap().to_string();
    assert!(err.contains("cart-on-rail") && err.contains("masss"), "{err}");
    let err = plugin.system(&serde_json::json!({"mass": -1.0})).err().unwrap().to_string();
    assert!(err.contains("mass must be > 0"), "{err}");
    let err = SystemPlugin::load(std::path::Path::new("/nonexistent/libplugin.so")).err().unwrap().to_string();
    assert!(err.contains("/nonexistent/libplugin.so"), "{err}");
    let err = SystemPlugin::load(std::path::Path::new("libm.so.6")).err().unwrap().to_string();
    assert!(err.contains("exports neither mtpilco_system_v2 nor mtpilco_system_v1"), "{err}");
}

/// The bundled way to learn on a library's system: one TOML file, `type = "dynamic-reach"`.
#[test]
fn a_toml_experiment_learns_on_a_loaded_system() {
    let lib = build_plugin();
    let text = format!(
        r#"
[problem]
type = "dynamic-reach"
library = "{}"
target = [1.0, 0.0]
weights = [1.0, 0.1]
basis_functions = 10

[problem.config]
mass = 1.0
friction = 0.5

[session]
initial_trials = 1
iterations = 3
trial_steps = 20
horizon = 20
seed = 2

[optimizer]
type = "lbfgs"
max_iters = 50
max_evaluations = 200
"#,
        lib.display()
    );
    let exp = Experiment::from_toml(&text, "reach.toml").unwrap();
    let root = std::env::temp_dir().join(format!("mtpilco-dynamic-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let (_, reports) = run_durable(&exp, &root, &mut Silent).unwrap();
    assert!(root.join("trials").join("cart-on-rail-0003.json").exists());
    // From rest at 0, standing still costs 20 × c(at rest); the learned policy gets to 1.
    let rest = exp.problem.cost().unwrap().instant(&DVector::zeros(2));
    let last = reports.last().unwrap().trial_costs[0];
    assert!(last < 0.7 * 20.0 * rest, "last trial cost {last} vs standing still {}", 20.0 * rest);
    std::fs::remove_dir_all(&root).ok();
    for (bad, want) in [
        (text.replace("target = [1.0, 0.0]", "target = [1.0]"), "problem.target"),
        (text.replace("weights = [1.0, 0.1]", "weights = [1.0, -0.1]"), "problem.weights[1]"),
        (text.replace("friction = 0.5", "friktion = 0.5"), "friktion"),
        (text.replace(&lib.display().to_string(), "/nonexistent/lib.so"), "problem.library"),
    ] {
        let err = Experiment::from_toml(&bad, "reach.toml").unwrap_err().to_string();
        assert!(err.contains(want), "expected `{want}` in: {err}");
    }
}

/// The plugin chapter's listing (`book/listings/dynamic-reach.toml`) is an experiment once it
/// names the built library.
#[test]
fn the_books_dynamic_reach_listing_parses() {
    let lib = build_plugin();
    let listing = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/book/listings/dynamic-reach.toml"))
        .unwrap()
        .replace("target/release/libmtpilco_dynamic_example.so", &lib.display().to_string().replace('\\', "/"));
    let text =
        format!("{listing}\n[session]\ninitial_trials = 1\niterations = 1\ntrial_steps = 20\nhorizon = 20\nseed = 1\n");
    mtpilco::core::learn::experiment::Experiment::from_toml(&text, "dynamic-reach.toml").unwrap();
}
