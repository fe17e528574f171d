//! A system loaded at run time: the example plugin (`plugins/dynamic_example`) is built as a
//! shared library, loaded through its C function table, run, clamped, and learned with.

use mtpilco::core::cost::SaturatingCost;
use mtpilco::core::dynamic::SystemPlugin;
use mtpilco::core::policy::{EtaScaling, RbfPolicy, RbfPolicyData};
use mtpilco::core::propagate::StateLayout;
use mtpilco::core::session::{Learner, LearningSettings, LearningTask, Silent};
use mtpilco::core::system::System;
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand::rngs::StdRng;
use std::path::PathBuf;
use std::sync::Arc;

/// Builds the example plugin in a target folder of its own (the outer build's folder may be
/// locked while tests run) and returns the library's path.
fn build_plugin() -> PathBuf {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let target = root.join("target").join("plugin-test");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let status = std::process::Command::new(cargo)
        .args(["build", "--release", "--quiet", "-p", "mtpilco-dynamic-example", "--target-dir"])
        .arg(&target)
        .current_dir(&root)
        .status()
        .expect("cargo runs");
    assert!(status.success(), "building the example plugin failed");
    let file = format!("{}mtpilco_dynamic_example{}", std::env::consts::DLL_PREFIX, std::env::consts::DLL_SUFFIX);
    target.join("release").join(file)
}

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
    assert!(err.contains("does not export mtpilco_system_v1"), "{err}");
}

#[test]
fn a_session_learns_on_a_loaded_system() {
    let plugin = plugin();
    let sys = plugin.system(&serde_json::json!({"mass": 1.0, "friction": 0.5})).unwrap();
    // Reach position 1 from rest at 0.
    let cost = SaturatingCost::new(
        DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, 0.1])),
        0.5,
        DVector::from_vec(vec![1.0, 0.0]),
    )
    .unwrap();
    let layout = StateLayout::plain(2);
    let policy = RbfPolicy::new(RbfPolicyData {
        log_ell: DMatrix::zeros(2, 1),
        centers: DMatrix::from_fn(5, 2, |i, k| 0.2 * (i as f64 - 2.0) * (k as f64 + 1.0)),
        targets: DMatrix::from_fn(5, 1, |i, _| 0.01 * i as f64),
        u_max: DVector::from_element(1, 2.0),
    })
    .unwrap();
    let settings =
        LearningSettings { initial_trials: 1, iterations: 3, trial_steps: 20, horizon: 20, ..Default::default() };
    let task = LearningTask::new("cart-on-rail", DVector::from_element(1, 1.0), Box::new(sys));
    let (m0, s0) = (DVector::zeros(2), DMatrix::from_diagonal_element(2, 2, 1e-4));
    let mut l = Learner::new(settings, layout, &cost, &EtaScaling, policy, vec![task], m0, s0).unwrap();
    let reports = l.run(&DVector::from_element(1, 2.0), &mut Silent).unwrap();
    assert_eq!(l.tasks[0].trials.len(), 4);
    // Standing still costs 20 × c(at rest) ≈ 17.2; the learned policy gets there.
    let last = reports.last().unwrap().trial_costs[0];
    assert!(
        last < 0.7 * 20.0 * mtpilco::core::cost::Cost::instant(&cost, &DVector::zeros(2)),
        "last trial cost {last}"
    );
}
