//! A task parametrization defined outside core: an affine task scaling,
//! u = (offset + (1 − offset)·η)·π̄(x), named `affine-scaling` in an experiment's
//! `[parametrization]` table. The paper's u = η·π̄ assumes the help a task needs is
//! proportional to its parameter; when part of the demand does not change with the task (the
//! forearm and the exoskeleton's own link, whatever the load in the hand), the scale is
//! affine in η, and `offset` is the share that stays. It delegates to the built-in η scaling
//! with the effective scale, so its moments and adjoints are that one's, already checked.
//!
//! `cargo run --release --example custom_parametrization` runs
//! `examples/custom_parametrization.toml`; `cargo test --release --example
//! custom_parametrization` checks it.

mod common;

use mtpilco::core::Result;
use mtpilco::core::math::moments::{MomentsWithJacobians, VjpPoint};
use mtpilco::core::policy::{EtaScaling, Policy, TaskParametrization};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

// ANCHOR: parametrization
/// u = (offset + (1 − offset)·η)·π̄(x), for a scalar η; η = 1 gives π̄ itself.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AffineScaling {
    /// The share of the η = 1 task's control that does not scale with η, in [0, 1).
    pub offset: f64,
}

impl AffineScaling {
    /// The built-in η scaling with the effective scale offset + (1 − offset)·η.
    fn scale(&self, eta: &DVector<f64>) -> DVector<f64> {
        DVector::from_element(1, self.offset + (1.0 - self.offset) * eta[0])
    }
}

#[typetag::serde(name = "affine-scaling")]
impl TaskParametrization for AffineScaling {
    /// Also where the settings are checked: every experiment asks it before a session.
    fn base_input_dim(&self, state_inputs: usize, eta_dim: usize) -> Result<usize> {
        if !(0.0..1.0).contains(&self.offset) {
            return Err(mtpilco::core::Error::Invalid {
                what: "parametrization.offset".into(),
                reason: format!("must be within [0, 1), got {}", self.offset),
            });
        }
        EtaScaling.base_input_dim(state_inputs, eta_dim)
    }

    fn base_input(&self, eta: &DVector<f64>, x: &DVector<f64>) -> DVector<f64> {
        EtaScaling.base_input(&self.scale(eta), x)
    }

    fn act(&self, policy: &dyn Policy, eta: &DVector<f64>, x: &DVector<f64>) -> DVector<f64> {
        EtaScaling.act(policy, &self.scale(eta), x)
    }

    fn moments(
        &self,
        policy: &dyn Policy,
        eta: &DVector<f64>,
        m: &DVector<f64>,
        s: &DMatrix<f64>,
        params: bool,
    ) -> Result<MomentsWithJacobians> {
        EtaScaling.moments(policy, &self.scale(eta), m, s, params)
    }

    fn base_point(&self, eta: &DVector<f64>, point: VjpPoint) -> VjpPoint {
        EtaScaling.base_point(&self.scale(eta), point)
    }
}
// ANCHOR_END: parametrization

const CONFIG: &str = include_str!("custom_parametrization.toml");

fn main() -> anyhow::Result<()> {
    common::run(CONFIG, "examples/custom_parametrization.toml", "mtpilco-custom-parametrization")?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use mtpilco::core::learn::experiment::Experiment;

    #[test]
    fn its_toml_file_learns_through_it_and_a_task_parameter_scales_the_control_affinely() {
        let exp = common::experiment(CONFIG, "examples/custom_parametrization.toml").unwrap();
        let par = exp.parametrization().unwrap();
        let (_, report) = common::first_iteration(&exp, |l| {
            let policy = l.policy();
            let n = policy.input_dim();
            let x = DVector::from_fn(n, |i, _| 0.3 - 0.2 * i as f64);
            let base = policy.act(&x)[0];
            assert!(base.abs() > 1e-6, "a policy that does something: {base}");
            // η = 1: the base policy itself; η = 2: 0.4 + 0.6·2 = 1.6 times it; η = 0: the offset.
            for (eta, scale) in [(1.0, 1.0), (2.0, 1.6), (0.0, 0.4)] {
                let u = par.act(policy, &DVector::from_element(1, eta), &x)[0];
                assert!((u - scale * base).abs() < 1e-12, "η = {eta}: {u} against {} × {base}", scale);
            }
            // The moments scale the same way (mean by the scale, variance by its square).
            let (m, s) = (x.clone(), DMatrix::from_diagonal_element(n, n, 0.01));
            let one = par.moments(policy, &DVector::from_element(1, 1.0), &m, &s, false).unwrap();
            let two = par.moments(policy, &DVector::from_element(1, 2.0), &m, &s, false).unwrap();
            assert!((two.moments.mean[0] - 1.6 * one.moments.mean[0]).abs() < 1e-12);
            assert!((two.moments.cov[(0, 0)] - 2.56 * one.moments.cov[(0, 0)]).abs() < 1e-12);
        });
        assert!(report.predicted_cost.is_finite());
        // A share outside [0, 1) is refused by name before any trial.
        let bad = CONFIG.replace("offset = 0.4", "offset = 1.5");
        let err = Experiment::from_toml(&bad, "bad").unwrap_err().to_string();
        assert!(err.contains("parametrization.offset"), "{err}");
    }
}
