//! Every TOML listing of the book is a file under `book/listings/`, and this test parses each
//! one where it belongs: the experiment fragments merged into the bundled cart-pole experiment,
//! the fault plan as a fault plan, the sweep as a sweep, the device config as a driver
//! config, the practice strategy as a strategy (the dynamic-reach problem is parsed by
//! `tests/dynamic_plugin.rs`, which builds its library).

use mtpilco::core::learn::experiment::Experiment;
use std::path::Path;

fn listing(name: &str) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("book/listings").join(name);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// `fragment`'s tables and keys laid over `base`'s.
fn merge(base: &mut toml::Table, fragment: toml::Table) {
    for (key, value) in fragment {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(f)) => merge(b, f),
            (_, v) => {
                base.insert(key, v);
            }
        }
    }
}

fn cartpole_with(name: &str) -> Experiment {
    let base =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/plugins/classic/experiments/cartpole.toml"))
            .unwrap();
    let mut table: toml::Table = base.parse().unwrap();
    let fragment: toml::Table = listing(name).parse().unwrap_or_else(|e| panic!("{name}: {e}"));
    merge(&mut table, fragment);
    Experiment::from_toml(&toml::to_string(&table).unwrap(), name).unwrap_or_else(|e| panic!("{name}: {e}"))
}

#[test]
fn every_experiment_fragment_parses_into_an_experiment() {
    for name in [
        "cost-policy-parametrization.toml",
        "model.toml",
        "exploration-uniform.toml",
        "exploration-prescribed.toml",
        "horizon-schedule.toml",
        "fresh-restarts.toml",
    ] {
        let exp = cartpole_with(name);
        // What the listing names is what the experiment holds.
        let back: toml::Table = exp.to_toml().unwrap().parse().unwrap();
        let fragment: toml::Table = listing(name).parse().unwrap();
        for table in fragment.keys() {
            assert!(back.contains_key(table), "{name}: [{table}] is not in the experiment as read back");
        }
    }
}

#[test]
fn the_model_listing_is_what_a_default_session_writes_back() {
    let default = cartpole_with("fresh-restarts.toml");
    let back: toml::Table = default.to_toml().unwrap().parse().unwrap();
    let fragment: toml::Table = listing("model.toml").parse().unwrap();
    assert_eq!(back.get("model"), fragment.get("model"), "book/listings/model.toml is not the default model");
}

#[test]
fn the_fault_plan_listing_is_a_fault_plan() {
    let plan = mtpilco_exo_elbow::device::faults::FaultPlan::from_toml(&listing("fault-plan.toml")).unwrap();
    assert_eq!(plan.fault.len(), 1);
}

#[test]
fn the_sweep_listing_is_a_sweep_of_eighty_runs_and_the_device_config_a_driver_config() {
    let sweep =
        mtpilco_exo_elbow::scenarios::sweep::SweepFile::from_toml(&listing("sweep.toml"), "sweep.toml").unwrap();
    assert_eq!(sweep.scenarios.len() * sweep.variants().len() * sweep.subjects, 80);
    let driver = mtpilco_exo_elbow::host::driver::DriverConfig::from_toml(&listing("device-config.toml")).unwrap();
    assert_eq!(driver.watchdog_ms, 80);
}

/// The lab procedure's practice strategy is a strategy `exo run` takes, and it commands no
/// pressure whatever the state and the task parameter.
#[test]
fn the_no_assistance_strategy_is_a_strategy_that_assists_nowhere() {
    use mtpilco_exo_elbow::scenarios::experiment::{Strategy, check_strategy};
    let strategy: Strategy = serde_json::from_str(&listing("no-assistance.strategy.json")).unwrap();
    check_strategy(&strategy).unwrap();
    let x = nalgebra::DVector::from_vec(vec![1.0, -0.5, 0.3, 0.1]);
    for eta in [0.5, 1.0, 2.0] {
        assert_eq!(strategy.act(eta, &x), 0.0);
    }
}
