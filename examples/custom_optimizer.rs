//! A policy optimizer defined outside core: Adam (Kingma & Ba 2015), named `adam` in an
//! experiment's `[optimizer]` table. Registering it is the `#[typetag::serde]` line; the
//! session, its checkpoints and its health report use it like the built-in L-BFGS.
//!
//! `cargo run --release --example custom_optimizer` runs `examples/custom_optimizer.toml`;
//! `cargo test --release --example custom_optimizer` checks it.

mod common;

use mtpilco::core::optim::{Minimum, Objective, Optimizer, ProbeFailure, count_failures};
use mtpilco::core::{Error, Result};
use serde::{Deserialize, Serialize};

// ANCHOR: optimizer
/// Adam: steps of `learning_rate` along the gradient's running mean over its running root
/// mean square, one evaluation per iteration; the best point seen is the result.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Adam {
    pub max_iters: usize,
    pub learning_rate: f64,
    #[serde(default = "beta1")]
    pub beta1: f64,
    #[serde(default = "beta2")]
    pub beta2: f64,
}

fn beta1() -> f64 {
    0.9
}
fn beta2() -> f64 {
    0.999
}

fn invalid(field: &str, reason: String) -> Error {
    Error::Invalid { what: format!("optimizer.{field}"), reason }
}

#[typetag::serde(name = "adam")]
impl Optimizer for Adam {
    fn validate(&self) -> Result<()> {
        if self.max_iters == 0 {
            return Err(invalid("max_iters", "must be at least 1".into()));
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return Err(invalid("learning_rate", format!("must be positive, got {}", self.learning_rate)));
        }
        for (field, b) in [("beta1", self.beta1), ("beta2", self.beta2)] {
            if !(0.0..1.0).contains(&b) {
                return Err(invalid(field, format!("must be within [0, 1), got {b}")));
            }
        }
        Ok(())
    }

    fn minimize(&self, f: &Objective, x0: Vec<f64>) -> Result<Minimum> {
        let (v0, g0) = f(&x0)?;
        let mut best = (x0.clone(), v0, g0.clone());
        let (mut x, mut g) = (x0, g0);
        let (mut mean, mut square) = (vec![0.0; x.len()], vec![0.0; x.len()]);
        let mut rate = self.learning_rate;
        let (mut failed_probes, mut probe_failures) = (0, Vec::<ProbeFailure>::new());
        for t in 1..=self.max_iters as i32 {
            let (c1, c2) = (1.0 - self.beta1.powi(t), 1.0 - self.beta2.powi(t));
            for i in 0..x.len() {
                mean[i] = self.beta1 * mean[i] + (1.0 - self.beta1) * g[i];
                square[i] = self.beta2 * square[i] + (1.0 - self.beta2) * g[i] * g[i];
                x[i] -= rate * (mean[i] / c1) / ((square[i] / c2).sqrt() + 1e-8);
            }
            let cause = match f(&x) {
                Ok((v, grad)) if v.is_finite() && grad.iter().all(|g| g.is_finite()) => {
                    if v < best.1 {
                        best = (x.clone(), v, grad.clone());
                    }
                    g = grad;
                    continue;
                }
                Ok(_) => "the objective or its gradient is not finite".to_string(),
                Err(e) => e.to_string(),
            };
            // A point the objective cannot be evaluated at (a policy far from anything the
            // model knows): counted for the session's health report, and backed off from.
            failed_probes += 1;
            count_failures(&mut probe_failures, &cause, 1);
            (x, g) = (best.0.clone(), best.2.clone());
            rate *= 0.5;
        }
        let status = format!("{} iterations, learning rate {rate}", self.max_iters);
        let evaluations = self.max_iters + 1;
        Ok(Minimum { x: best.0, value: best.1, evaluations, status, failed_probes, probe_failures })
    }
}
// ANCHOR_END: optimizer

const CONFIG: &str = include_str!("custom_optimizer.toml");

fn main() -> anyhow::Result<()> {
    common::run(CONFIG, "examples/custom_optimizer.toml", "mtpilco-custom-optimizer")?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use mtpilco::core::learn::experiment::Experiment;

    #[test]
    fn it_finds_the_minimum_of_a_bowl_and_refuses_bad_settings() {
        let bowl = |x: &[f64]| Ok((x[0] * x[0] + 10.0 * x[1] * x[1], vec![2.0 * x[0], 20.0 * x[1]]));
        let adam = Adam { max_iters: 500, learning_rate: 0.05, beta1: 0.9, beta2: 0.999 };
        let m = adam.minimize(&bowl, vec![3.0, -2.0]).unwrap();
        assert!(m.value < 1e-3, "{m:?}");
        let err =
            Experiment::from_toml(&CONFIG.replace("learning_rate = 0.05", "learning_rate = -1"), "bad").unwrap_err();
        assert!(err.to_string().contains("optimizer.learning_rate"), "{err}");
    }

    #[test]
    fn a_session_of_its_toml_file_runs_on_it_and_lowers_the_predicted_cost() {
        let exp = common::experiment(CONFIG, "examples/custom_optimizer.toml").unwrap();
        assert!(exp.to_toml().unwrap().contains("type = \"adam\""));
        let (before, report) = common::first_iteration(&exp, |_| ());
        assert!(report.predicted_cost < before - 0.01 * before.abs(), "{} from {before}", report.predicted_cost);
        assert!(report.evaluations > 1);
    }
}
