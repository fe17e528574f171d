//! The loader's refusals of broken function tables, on the example plugin's deliberately
//! broken ones (`MTPILCO_EXAMPLE_TABLE`). A binary of its own: the variable is process-wide.
#![allow(unsafe_code)] // setting the environment (one test, one thread)

mod common;

use mtpilco::core::learn::experiment::Experiment;
use mtpilco::core::plugin::dynamic::SystemPlugin;
use mtpilco::core::system::System;
use nalgebra::DVector;
use rand::SeedableRng;
use rand::rngs::StdRng;

fn load_with(table: &str) -> String {
    let lib = common::build_plugin();
    // SAFETY: this binary has one test, so no other thread reads the environment meanwhile.
    unsafe { std::env::set_var("MTPILCO_EXAMPLE_TABLE", table) };
    let result = SystemPlugin::load(&lib);
    // SAFETY: as above.
    unsafe { std::env::remove_var("MTPILCO_EXAMPLE_TABLE") };
    match result {
        Ok(_) => "loaded".into(),
        Err(e) => e.to_string(),
    }
}

#[test]
fn broken_tables_short_commands_and_unreadable_bounds_are_refused_by_name() {
    // A version-1 symbol with another version's table, shorter than version 1's: only its
    // version is read.
    let e = load_with("version-2");
    assert!(e.contains("mtpilco_system_v1 speaks system API version 2") && e.contains("expected 1"), "{e}");
    // A null function is refused at load, not called.
    let e = load_with("null-step");
    assert!(e.contains("null functions: step"), "{e}");
    assert_eq!(load_with("proper"), "loaded");

    // A controller that returns fewer commands than the plugin takes: an error, not zeros.
    let plugin = SystemPlugin::load(&common::build_plugin()).unwrap();
    let mut sys = plugin.system(&serde_json::json!({})).unwrap();
    let mut short = |_: usize, _: &DVector<f64>| DVector::<f64>::zeros(0);
    let e = sys.run_trial(&mut short, 3, &mut StdRng::seed_from_u64(1)).unwrap_err().to_string();
    assert!(e.contains("cart-on-rail") && e.contains("step 1") && e.contains("expected 1, got 0"), "{e}");

    // An experiment on a library that cannot be loaded is refused when it is read, naming
    // the field; it never runs trials at u = 0.
    let text = r#"
[problem]
type = "dynamic-reach"
library = "/nonexistent/libplugin.so"
target = [1.0, 0.0]
weights = [1.0, 0.1]

[session]
initial_trials = 1
iterations = 1
trial_steps = 5
horizon = 5
seed = 1
"#;
    let e = Experiment::from_toml(text, "reach.toml").unwrap_err().to_string();
    assert!(e.contains("problem.library") && e.contains("/nonexistent/libplugin.so"), "{e}");
    // A missing field is named as it is, not blamed on another key of the problem.
    let e = Experiment::from_toml(&text.replace("target = [1.0, 0.0]\n", ""), "reach.toml").unwrap_err().to_string();
    assert!(e.contains("missing field `target`") && !e.contains("problem.library"), "{e}");
}
