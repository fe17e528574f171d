//! Helpers shared by the integration tests.

use std::path::{Path, PathBuf};

/// The bundled weights scenario with one session and small budgets, changed further by
/// `adjust`, written to `<dir>/small.toml`.
pub fn small_weights(dir: &Path, adjust: impl FnOnce(&mut mtpilco_exo_elbow::ScenarioConfig)) -> PathBuf {
    let mut c = mtpilco_exo_elbow::ScenarioConfig::bundled("weights").unwrap();
    c.sessions = 1;
    c.initial_trials = 2;
    adjust(&mut c);
    std::fs::create_dir_all(dir).unwrap();
    let path = dir.join("small.toml");
    std::fs::write(&path, toml::to_string(&c).unwrap()).unwrap();
    path
}

/// An L-BFGS budget.
pub fn lbfgs(max_iters: u64, max_evaluations: usize) -> mtpilco_core::optim::OptimizerChoice {
    mtpilco_core::optim::OptimizerChoice::Lbfgs(mtpilco_core::optim::Lbfgs { max_iters, max_evaluations, memory: 7 })
}
