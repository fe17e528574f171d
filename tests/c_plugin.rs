//! A system written in C (`plugins/c_example/spring_mass.c`), compiled by this test with the
//! `cc` crate into a shared library, loaded through the v1 table, checked against the same
//! dynamics integrated here, and learned on from a TOML file.

use mtpilco::core::learn::experiment::{Experiment, run_durable};
use mtpilco::core::learn::observer::Silent;
use mtpilco::core::plugin::dynamic::SystemPlugin;
use mtpilco::core::system::System;
use nalgebra::DVector;
use std::path::PathBuf;

mod common;

/// Compiles the C plugin into `target/c-plugin-test/`, returning the library's path.
fn build_c_plugin() -> PathBuf {
    build_c_plugin_with("spring_mass", &[])
}

/// Compiles the C plugin as library `name` with extra compiler arguments.
fn build_c_plugin_with(name: &str, defines: &[&str]) -> PathBuf {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let out = root.join("target").join("c-plugin-test");
    std::fs::create_dir_all(&out).unwrap();
    let source = root.join("plugins").join("c_example").join("spring_mass.c");
    let lib = out.join(format!("{}{name}{}", std::env::consts::DLL_PREFIX, std::env::consts::DLL_SUFFIX));
    let shared = if std::env::consts::OS == "macos" { "-dynamiclib" } else { "-shared" };
    let status = common::c_compiler()
        .args([shared, "-fPIC"])
        .args(defines)
        .arg("-o")
        .arg(&lib)
        .arg(&source)
        .status()
        .expect("the C compiler runs");
    assert!(status.success(), "compiling {} failed", source.display());
    lib
}

/// The plugin's dynamics, integrated here the same way (RK4, 10 substeps of 0.01 s).
fn reference_step(x: [f64; 2], u: f64, (m, k, c): (f64, f64, f64)) -> [f64; 2] {
    let f = |x: [f64; 2]| [x[1], (u - k * x[0] - c * x[1]) / m];
    let h = 0.01;
    let mut x = x;
    for _ in 0..10 {
        let k1 = f(x);
        let k2 = f([x[0] + 0.5 * h * k1[0], x[1] + 0.5 * h * k1[1]]);
        let k3 = f([x[0] + 0.5 * h * k2[0], x[1] + 0.5 * h * k2[1]]);
        let k4 = f([x[0] + h * k3[0], x[1] + h * k3[1]]);
        for j in 0..2 {
            x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
        }
    }
    x
}

#[test]
fn a_system_written_in_c_is_loaded_checked_and_learned_on() {
    let lib = build_c_plugin();
    let plugin = SystemPlugin::load(&lib).unwrap();
    assert_eq!((plugin.name(), plugin.u_max()), ("spring-mass", &[3.0][..]));
    // Its trials are its dynamics; commands beyond ±3 are clamped before C sees them.
    let mut system = plugin.system(&serde_json::json!({"mass": 2.0, "stiffness": 1.0, "damping": 0.3})).unwrap();
    let commands = [1.0, 5.0, -2.0, -9.0, 0.5];
    let mut k = 0;
    let mut ctrl = |_: usize, _: &DVector<f64>| {
        k += 1;
        DVector::from_element(1, commands[(k - 1) % commands.len()])
    };
    let mut rng: rand::rngs::StdRng = rand::SeedableRng::seed_from_u64(1);
    let trial = system.run_trial(&mut ctrl, 10, &mut rng).unwrap();
    let mut x = [0.0, 0.0];
    for (t, u) in trial.controls.iter().enumerate() {
        assert!(u[0].abs() <= 3.0, "step {t}: {u:?} not clamped");
        x = reference_step(x, u[0], (2.0, 1.0, 0.3));
        let got = &trial.states[t + 1];
        assert!((got[0] - x[0]).abs() < 1e-12 && (got[1] - x[1]).abs() < 1e-12, "step {t}: {got:?} vs {x:?}");
    }
    // Its own config errors come back with its name.
    let err = plugin.system(&serde_json::json!({"stifness": 1.0})).err().expect("refused").to_string();
    assert!(err.contains("spring-mass") && err.contains("stifness"), "{err}");

    // Learned on from the book's TOML file: from rest at 0 to rest at 1 against the spring.
    let file = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("plugins/c_example/spring-mass.toml");
    let text = std::fs::read_to_string(&file).unwrap();
    assert!(text.contains("\"./libspring_mass.so\""), "{} names the library the tutorial builds", file.display());
    let text = text.replace("\"./libspring_mass.so\"", &format!("{:?}", lib.display().to_string()));
    let exp = Experiment::from_toml(&text, "spring.toml").unwrap();
    let root = std::env::temp_dir().join(format!("mtpilco-c-plugin-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let (_, reports) = run_durable(&exp, &root, &mut Silent).unwrap();
    let rest = exp.problem.cost().unwrap().instant(&DVector::zeros(2));
    let last = reports.last().unwrap().trial_costs[0];
    assert!(last < 0.7 * 25.0 * rest, "last trial cost {last} vs staying at rest {}", 25.0 * rest);
    std::fs::remove_dir_all(&root).ok();
}

/// A version-2 table declares its size: shorter than version 2's is refused by name, before
/// any field is read; larger (a newer plugin's, fields appended) loads.
#[test]
fn a_table_shorter_than_version_two_is_refused_and_a_longer_one_loads() {
    let short = build_c_plugin_with("spring_mass_short", &["-DMTPILCO_TABLE_SIZE=16"]);
    let err = SystemPlugin::load(&short).unwrap_err().to_string();
    assert!(err.contains("declares 16 bytes") && err.contains("version-2 table has"), "{err}");
    let long = build_c_plugin_with("spring_mass_long", &["-DMTPILCO_TABLE_SIZE=(sizeof(SystemTableV2) + 16)"]);
    assert_eq!(SystemPlugin::load(&long).unwrap().name(), "spring-mass");
}
