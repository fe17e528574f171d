//! A policy defined outside core: u = u_max·sat(K (x* − x)), a gain K (the parameters) toward
//! a fixed set point x* of the policy inputs, named `set-point` in an experiment's `[policy]`
//! table. It takes the problem's bounds, is saved in `policy.json` with its type, and
//! reuses core's squashed linear policy for its moments: only the parameter Jacobians are its
//! own, and its test checks them against dual numbers.
//!
//! `cargo run --release --example custom_policy` runs `examples/custom_policy.toml`;
//! `cargo test --release --example custom_policy` checks it.

mod common;

use mtpilco::core::learn::components::PolicyConfig;
use mtpilco::core::math::moments::MomentsWithJacobians;
use mtpilco::core::policy::{BoundedLinearPolicy, LearnablePolicy, LinearPolicy, Policy, Squash};
use mtpilco::core::{Error, Result};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

// ANCHOR: policy
/// u = u_max·squash(K (x* − x)); θ = vec(K), column-major (F×d).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SetPointPolicy {
    pub gain: DMatrix<f64>,
    pub set_point: DVector<f64>,
    pub u_max: DVector<f64>,
    pub squash: Squash,
}

impl SetPointPolicy {
    /// The same control as a squashed linear policy: A = −K, b = K x*.
    fn as_linear(&self) -> BoundedLinearPolicy {
        let linear = LinearPolicy { a: -&self.gain, b: &self.gain * &self.set_point };
        BoundedLinearPolicy { linear, u_max: self.u_max.clone(), squash: self.squash }
    }

    /// d/dK from d/dA and d/db (A = −K, b = K x*): column i + F·k of K is
    /// −(column i + F·k of A) + x*_k (column F·d + i, that of b_i).
    fn gain_columns(&self, jac: &DMatrix<f64>) -> DMatrix<f64> {
        let (f, d) = self.gain.shape();
        DMatrix::from_fn(jac.nrows(), f * d, |r, c| {
            let (i, k) = (c % f, c / f);
            -jac[(r, c)] + self.set_point[k] * jac[(r, f * d + i)]
        })
    }
}

impl Policy for SetPointPolicy {
    fn input_dim(&self) -> usize {
        self.gain.ncols()
    }
    fn control_dim(&self) -> usize {
        self.gain.nrows()
    }
    fn num_params(&self) -> usize {
        self.gain.len()
    }
    fn params(&self) -> DVector<f64> {
        DVector::from_column_slice(self.gain.as_slice())
    }
    fn set_params(&mut self, theta: &DVector<f64>) -> Result<()> {
        mtpilco::core::error::check_dim("set-point policy: parameters", self.gain.len(), theta.len())?;
        self.gain.copy_from_slice(theta.as_slice());
        Ok(())
    }
    fn act(&self, x: &DVector<f64>) -> DVector<f64> {
        self.as_linear().act(x)
    }
    fn moments(&self, m: &DVector<f64>, s: &DMatrix<f64>, params: bool) -> Result<MomentsWithJacobians> {
        let mut out = self.as_linear().moments(m, s, params)?;
        if let Some(p) = out.params.as_mut() {
            p.mean_p = self.gain_columns(&p.mean_p);
            p.cov_p = self.gain_columns(&p.cov_p);
            p.cross_p = self.gain_columns(&p.cross_p);
        }
        Ok(out)
    }
}

#[typetag::serde(name = "set-point")]
impl LearnablePolicy for SetPointPolicy {
    fn boxed_clone(&self) -> Box<dyn LearnablePolicy> {
        Box::new(self.clone())
    }
    fn control_bounds(&self) -> DVector<f64> {
        self.u_max.clone()
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}
// ANCHOR_END: policy

// ANCHOR: config
/// `[policy] type = "set-point"`: the set point of the policy inputs, and the spread of the
/// initial gains (K ~ N(0, gain_sd²)).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetPoint {
    pub set_point: Vec<f64>,
    pub gain_sd: f64,
    #[serde(default)]
    pub squash: Squash,
}

#[typetag::serde(name = "set-point")]
impl PolicyConfig for SetPoint {
    fn validate(&self) -> Result<()> {
        if !(self.gain_sd >= 0.0 && self.gain_sd.is_finite()) {
            let reason = format!("must be ≥ 0, got {}", self.gain_sd);
            return Err(Error::Invalid { what: "policy.gain_sd".into(), reason });
        }
        Ok(())
    }

    fn build(
        &self,
        own: &dyn LearnablePolicy,
        _visited: &[DVector<f64>],
        seed: u64,
    ) -> Result<Box<dyn LearnablePolicy>> {
        use rand::{Rng, SeedableRng};
        mtpilco::core::error::check_dim("policy.set_point (the policy inputs)", own.input_dim(), self.set_point.len())?;
        let u_max = own.control_bounds();
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        // A sum of uniforms is near enough a normal draw for a starting point.
        let mut normal = || (0..12).map(|_| rng.random::<f64>()).sum::<f64>() - 6.0;
        let gain = DMatrix::from_fn(u_max.len(), self.set_point.len(), |_, _| self.gain_sd * normal());
        let set_point = DVector::from_vec(self.set_point.clone());
        Ok(Box::new(SetPointPolicy { gain, set_point, u_max, squash: self.squash }))
    }
}
// ANCHOR_END: config

const CONFIG: &str = include_str!("custom_policy.toml");

fn main() -> anyhow::Result<()> {
    let policy = common::run(CONFIG, "examples/custom_policy.toml", "mtpilco-custom-policy")?;
    println!("gain K = {:?}", policy.params().as_slice());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use mtpilco::core::check::{check_policy, monte_carlo_policy};
    use mtpilco::core::learn::experiment::{Experiment, run_durable};
    use mtpilco::core::learn::observer::Silent;
    use mtpilco::core::math::moments::Moments;
    use num_dual::Dual64;

    /// The moments' derivatives along random directions of (m, s, θ) and the adjoint
    /// product, against the same forward code evaluated with dual numbers, by core's
    /// derivative checker.
    #[test]
    fn its_derivatives_are_those_of_dual_numbers() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let mut r = |n: usize| (0..n).map(|_| rng.random::<f64>() - 0.5).collect::<Vec<_>>();
        let (f, d) = (2, 3);
        for squash in [Squash::Sin, Squash::Sat] {
            let policy = SetPointPolicy {
                gain: DMatrix::from_vec(f, d, r(f * d)),
                set_point: DVector::from_vec(r(d)),
                u_max: DVector::from_vec(vec![1.0, 2.5]),
                squash,
            };
            // ANCHOR: check
            // The forward code with dual numbers: u = squash(K (x* − x)), θ = vec(K).
            let forward = |m: &DVector<Dual64>, s: &DMatrix<Dual64>, theta: &DVector<Dual64>| {
                let k = DMatrix::from_column_slice(f, d, theta.as_slice());
                let xs = policy.set_point.map(Dual64::from);
                let (mean, cov) = (&k * (xs - m), &k * s * k.transpose());
                let sq = squash.moments(&mean, &cov, policy.u_max.as_slice());
                Ok(Moments { mean: sq.mean, cov: sq.cov, cross: -k.transpose() * &sq.cross })
            };
            let m = DVector::from_vec(r(d));
            let l = DMatrix::from_vec(d, d, r(d * d));
            let s = &l * l.transpose() * 0.2;
            check_policy(&policy, forward, &m, &s, 3, 7).unwrap_or_else(|e| panic!("{squash:?}: {e}"));
            // ANCHOR_END: check
            // The moments themselves against samples of `act`: exact for a linear map of a
            // Gaussian, squashed in closed form.
            monte_carlo_policy(&policy, &m, &s, 20_000, 0.0, 11).unwrap_or_else(|e| panic!("{squash:?}: {e}"));
        }
    }

    #[test]
    fn a_session_of_its_toml_file_learns_and_saves_it() {
        let exp = common::experiment(CONFIG, "examples/custom_policy.toml").unwrap();
        let (before, report) =
            common::first_iteration(&exp, |l| assert_eq!(l.policy().num_params(), 3, "one gain per policy input"));
        assert!(report.predicted_cost < before - 0.01 * before.abs(), "{} from {before}", report.predicted_cost);
        let dir = std::env::temp_dir().join(format!("mtpilco-custom-policy-{}", std::process::id()));
        std::fs::remove_dir_all(&dir).ok();
        run_durable(&exp, &dir, &mut Silent).unwrap();
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("policy.json")).unwrap()).unwrap();
        assert_eq!(json["type"], "set-point", "{json}");
        let back = mtpilco::core::policy::policy_from_json(json).unwrap();
        assert_eq!(back.control_bounds().as_slice(), &[2.5]);
        let bad = CONFIG.replace("set_point = [0.0, 0.0, -1.0]", "set_point = [0.0, -1.0]");
        let exp = Experiment::from_toml(&bad, "bad").unwrap();
        let err = run_durable(&exp, &dir.join("bad"), &mut Silent).unwrap_err().to_string();
        assert!(err.contains("policy.set_point"), "{err}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
