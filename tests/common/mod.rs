//! Helpers shared by the integration tests (each test binary uses some of them).
#![allow(dead_code)]

use std::path::{Path, PathBuf};

pub mod reference_page;

/// The bundled weights scenario with one session and small budgets, changed further by
/// `adjust`, written to `<dir>/small.toml`.
pub fn small_weights(dir: &Path, adjust: impl FnOnce(&mut mtpilco_exo_elbow::ScenarioConfig)) -> PathBuf {
    let c = mtpilco_exo_elbow::ScenarioConfig::bundled("weights")
        .unwrap()
        .change(|c| {
            c.sessions = 1;
            c.initial_trials = 2;
            adjust(c);
        })
        .unwrap();
    std::fs::create_dir_all(dir).unwrap();
    let path = dir.join("small.toml");
    std::fs::write(&path, toml::to_string(&c).unwrap()).unwrap();
    path
}

/// The bundled cart-pole experiment cut to one learning iteration, trials and horizon of
/// `steps` steps and an L-BFGS of `max_iters`: a whole session in seconds.
pub fn short_cartpole(steps: usize, max_iters: u64) -> String {
    mtpilco::registry()
        .config("cartpole")
        .expect("the classic plugin ships cartpole")
        .1
        .replace("iterations = 15", "iterations = 1")
        .replace("trial_steps = 40", &format!("trial_steps = {steps}"))
        .replace("horizon = 40", &format!("horizon = {steps}"))
        .replace("max_iters = 300", &format!("max_iters = {max_iters}"))
}

/// An L-BFGS budget.
pub fn lbfgs(max_iters: u64, max_evaluations: usize) -> mtpilco_core::optim::CheckedOptimizer {
    mtpilco_core::optim::checked_optimizer(mtpilco_core::optim::Lbfgs {
        max_iters,
        max_evaluations,
        ..Default::default()
    })
    .unwrap()
}

/// Builds the example system plugin in a target folder of its own (the outer build's folder
/// may be locked while tests run) and returns the library's path.
pub fn build_plugin() -> PathBuf {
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

/// The C compiler the `cc` crate finds for this build's target (outside a build script, it
/// must be told the target), with `-O2` and warnings as errors.
pub fn c_compiler() -> std::process::Command {
    let target = match std::env::consts::OS {
        "linux" => format!("{}-unknown-linux-gnu", std::env::consts::ARCH),
        "macos" => format!("{}-apple-darwin", std::env::consts::ARCH),
        other => panic!("these tests compile C with the system's compiler; no recipe for {other}"),
    };
    let tool =
        cc::Build::new().target(&target).host(&target).opt_level(2).cargo_metadata(false).warnings(true).get_compiler();
    let mut command = tool.to_command();
    command.args(["-Wall", "-Werror"]);
    command
}

/// The built `mtpilco`.
pub fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_mtpilco")
}

/// `mtpilco ARGS`, run to its end.
pub fn mtpilco(args: &[&str]) -> std::process::Output {
    std::process::Command::new(bin()).args(args).output().unwrap()
}

/// What a command printed, standard output then standard error.
pub fn text(o: &std::process::Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// `mtpilco exo emulate` on a UDP port of its choosing for `seconds`, with `extra` arguments:
/// the child and the device to connect to (the line it prints).
pub fn udp_emulator(seconds: u32, extra: &[&str]) -> (std::process::Child, String) {
    use std::io::BufRead;
    let mut child = std::process::Command::new(bin())
        .args(["exo", "emulate", "--link", "udp:127.0.0.1:0", "--seconds", &seconds.to_string()])
        .args(extra)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut device = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap()).read_line(&mut device).unwrap();
    (child, device.trim().to_string())
}
