//! A dynamics model defined outside core: linear-Gaussian, Δ = Wᵀ[x; u] + b + ε, fitted by
//! ridge regression, named `linear-gaussian` in an experiment's `[model]` table. Its moments
//! under a Gaussian input are exact (mean Wᵀm + b, covariance Wᵀ s W, input–output
//! covariance s W), so it reuses core's linear map and its dual-checked Jacobians; the
//! residual variance of each output is its noise, as a GP's σ_n².
//!
//! `cargo run --release --example custom_model` runs `examples/custom_model.toml`;
//! `cargo test --release --example custom_model` checks it.

mod common;

use mtpilco::core::math::moments::MomentsWithJacobians;
use mtpilco::core::model::{DynamicsModel, FittedModel, ModelLearner};
use mtpilco::core::policy::{LinearPolicy, Policy};
use mtpilco::core::{Error, Result};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

// ANCHOR: model
/// `[model] type = "linear-gaussian"`: least squares with a ridge penalty on the weights.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinearGaussian {
    pub ridge: f64,
}

/// The fitted map and the residual variance of each output.
pub struct LinearModel {
    map: LinearPolicy,
    noise: DVector<f64>,
}

#[typetag::serde(name = "linear-gaussian")]
impl ModelLearner for LinearGaussian {
    fn validate(&self) -> Result<()> {
        if !(self.ridge >= 0.0 && self.ridge.is_finite()) {
            return Err(Error::Invalid {
                what: "model.ridge".into(),
                reason: format!("must be ≥ 0, got {}", self.ridge),
            });
        }
        Ok(())
    }

    fn fit(
        &self,
        x: DMatrix<f64>,
        y: &DMatrix<f64>,
        _warm: Option<&mtpilco::core::model::WarmStart>,
        name: &str,
    ) -> Result<Box<dyn FittedModel>> {
        let (n, d) = x.shape();
        // [x, 1] β = y, β = (XᵀX + λI)⁻¹ Xᵀ y (the bias unpenalized).
        let xa = DMatrix::from_fn(n, d + 1, |i, j| if j < d { x[(i, j)] } else { 1.0 });
        let mut gram = xa.tr_mul(&xa);
        for j in 0..d {
            gram[(j, j)] += self.ridge * n as f64;
        }
        let singular = || Error::Invalid {
            what: format!("{name}: linear model"),
            reason: "the inputs do not span the space (raise model.ridge)".into(),
        };
        let beta = gram.cholesky().ok_or_else(singular)?.solve(&xa.tr_mul(y));
        let residual = y - &xa * &beta;
        let noise = DVector::from_fn(y.ncols(), |e, _| {
            residual.column(e).norm_squared() / n.saturating_sub(d + 1).max(1) as f64
        });
        let map = LinearPolicy { a: beta.rows(0, d).transpose(), b: beta.row(d).transpose() };
        Ok(Box::new(LinearModel { map, noise }))
    }
}

impl DynamicsModel for LinearModel {
    fn input_dim(&self) -> usize {
        self.map.input_dim()
    }
    fn output_dim(&self) -> usize {
        self.map.control_dim()
    }
    fn noise_variances(&self) -> DVector<f64> {
        self.noise.clone()
    }
    fn moments(&self, m: &DVector<f64>, s: &DMatrix<f64>) -> Result<MomentsWithJacobians> {
        self.map.moments(m, s, false)
    }
}

/// Nothing carries from one fit to the next (the fit is exact): the default warm start, none.
impl FittedModel for LinearModel {}
// ANCHOR_END: model

const CONFIG: &str = include_str!("custom_model.toml");

fn main() -> anyhow::Result<()> {
    common::run(CONFIG, "examples/custom_model.toml", "mtpilco-custom-model")?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use mtpilco::core::learn::experiment::Experiment;

    #[test]
    fn it_recovers_a_linear_map_and_its_noise() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(2);
        let n = 2000;
        let x = DMatrix::from_fn(n, 3, |_, _| rng.random::<f64>() * 2.0 - 1.0);
        let w = DMatrix::from_row_slice(3, 2, &[0.5, -1.0, 2.0, 0.0, 0.1, 0.3]);
        // Uniform noise of half-width 0.1: variance 0.01/3.
        let y = DMatrix::from_fn(n, 2, |i, e| {
            (x.row(i) * w.column(e))[0] + [1.0, -2.0][e] + 0.2 * (rng.random::<f64>() - 0.5)
        });
        let model = LinearGaussian { ridge: 0.0 }.fit(x, &y, None, "test").unwrap();
        let m = DVector::from_vec(vec![0.2, -0.1, 0.4]);
        let s = DMatrix::from_diagonal_element(3, 3, 0.01);
        let out = model.moments(&m, &s).unwrap();
        let want = w.transpose() * &m + DVector::from_vec(vec![1.0, -2.0]);
        assert!((&out.moments.mean - &want).amax() < 0.01, "{} vs {want}", out.moments.mean);
        let cov = w.transpose() * &s * &w;
        assert!((&out.moments.cov - &cov).amax() < 1e-3, "{} vs {cov}", out.moments.cov);
        for v in model.noise_variances().iter() {
            assert!((v / (0.01 / 3.0) - 1.0).abs() < 0.1, "noise {v}");
        }
        let err = Experiment::from_toml(&CONFIG.replace("ridge = 1e-6", "ridge = -1"), "bad").unwrap_err();
        assert!(err.to_string().contains("model.ridge"), "{err}");
    }

    #[test]
    fn a_session_of_its_toml_file_learns_on_it() {
        let exp = common::experiment(CONFIG, "examples/custom_model.toml").unwrap();
        let (before, report) = common::first_iteration(&exp, |l| {
            assert!(l.tasks()[0].model.as_ref().unwrap().as_gp().is_none(), "the model is the linear one")
        });
        assert!(report.predicted_cost < before, "{} from {before}", report.predicted_cost);
    }
}
