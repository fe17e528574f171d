//! Components an experiment can name in its own tables, in place of what its problem chooses:
//! `[cost]` (a [`CostConfig`]), `[policy]` (a [`PolicyConfig`]) and `[parametrization]` (a
//! [`TaskParametrization`](crate::policy::TaskParametrization)). All are typetag traits, so a
//! plugin adds a type without touching the core, and a session writes back what it ran.

use crate::cost::{AugmentedSaturatingCost, Cost, QuadraticCost, SaturatingCost};
use crate::error::{Error, Result};
use crate::policy::{RbfPolicy, RbfPolicyData, Squash, centers_on};
use crate::system::standard_normal;
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use serde::{Deserialize, Serialize};

/// A cost described in a config; builds the cost for the problem's state.
#[typetag::serde(tag = "type")]
pub trait CostConfig: Send + Sync + std::fmt::Debug {
    /// The cost for states of `state_dim` entries; errors name the field as `cost.<field>`.
    fn build(&self, state_dim: usize) -> Result<Box<dyn Cost>>;
}

fn invalid(field: &str, reason: String) -> Error {
    Error::Invalid { what: format!("cost.{field}"), reason }
}

/// The weight matrix of a config: `weights` (rows) or `diagonal`, exactly one, of size `n`.
fn weight_matrix(weights: &Option<Vec<Vec<f64>>>, diagonal: &Option<Vec<f64>>, n: usize) -> Result<DMatrix<f64>> {
    let w = match (weights, diagonal) {
        (Some(rows), None) => {
            if rows.len() != n {
                return Err(invalid("weights", format!("needs {n} rows, got {}", rows.len())));
            }
            if let Some((i, r)) = rows.iter().enumerate().find(|(_, r)| r.len() != n) {
                return Err(invalid(&format!("weights[{i}]"), format!("needs {n} entries, got {}", r.len())));
            }
            DMatrix::from_fn(n, n, |i, j| rows[i][j])
        }
        (None, Some(d)) => {
            if d.len() != n {
                return Err(invalid("diagonal", format!("needs {n} entries, got {}", d.len())));
            }
            DMatrix::from_diagonal(&DVector::from_column_slice(d))
        }
        _ => return Err(invalid("weights", "give either `weights` (rows of a matrix) or `diagonal`, not both".into())),
    };
    if let Some(v) = w.iter().find(|v| !v.is_finite()) {
        return Err(invalid("weights", format!("must be finite, got {v}")));
    }
    if (&w - w.transpose()).amax() > 1e-12 * w.amax().max(1.0) {
        return Err(invalid("weights", "must be symmetric".into()));
    }
    if w.clone().symmetric_eigenvalues().min() < -1e-12 * w.amax().max(1.0) {
        return Err(invalid("weights", "must be positive semi-definite".into()));
    }
    Ok(w)
}

/// The vector `target` of a config, of length `n`.
fn target_vector(target: &[f64], n: usize) -> Result<DVector<f64>> {
    if target.len() != n {
        return Err(invalid("target", format!("needs {n} entries, got {}", target.len())));
    }
    if let Some(v) = target.iter().find(|v| !v.is_finite()) {
        return Err(invalid("target", format!("must be finite, got {v}")));
    }
    Ok(DVector::from_column_slice(target))
}

/// `type = "saturating"`: c = 1 − exp(−½ (z−z*)ᵀ W (z−z*)/width²), the original's lossSat.
/// With `angles`, z is the state followed by the sine and cosine of each listed entry (the
/// original's augmented cost, e.g. a pendulum tip's distance), and `weights` and `target` have
/// that augmented size. `exploration` is the original's `cost.expl` b (E[c] + b·sd[c]; b < 0
/// explores), 0 by default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Saturating {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weights: Option<Vec<Vec<f64>>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diagonal: Option<Vec<f64>>,
    pub width: f64,
    pub target: Vec<f64>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub angles: Vec<usize>,
    #[serde(default)]
    pub exploration: f64,
}

#[typetag::serde(name = "saturating")]
impl CostConfig for Saturating {
    fn build(&self, state_dim: usize) -> Result<Box<dyn Cost>> {
        if let Some((i, a)) = self.angles.iter().enumerate().find(|(_, a)| **a >= state_dim) {
            return Err(invalid(&format!("angles[{i}]"), format!("{a} is not an entry of a state of {state_dim}")));
        }
        let n = state_dim + 2 * self.angles.len();
        if !(self.width > 0.0 && self.width.is_finite()) {
            return Err(invalid("width", format!("must be positive, got {}", self.width)));
        }
        if !(self.exploration.is_finite() && self.exploration.abs() <= 1.0) {
            return Err(invalid("exploration", format!("must be within [-1, 1], got {}", self.exploration)));
        }
        let inner = SaturatingCost::new(
            weight_matrix(&self.weights, &self.diagonal, n)?,
            self.width,
            target_vector(&self.target, n)?,
        )?
        .with_exploration(self.exploration);
        Ok(if self.angles.is_empty() {
            Box::new(inner)
        } else {
            Box::new(AugmentedSaturatingCost { angles: self.angles.clone(), inner })
        })
    }
}

/// `type = "quadratic"`: c = (x−x*)ᵀ W (x−x*) (unbounded; for regulation tasks).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Quadratic {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weights: Option<Vec<Vec<f64>>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diagonal: Option<Vec<f64>>,
    pub target: Vec<f64>,
}

#[typetag::serde(name = "quadratic")]
impl CostConfig for Quadratic {
    fn build(&self, state_dim: usize) -> Result<Box<dyn Cost>> {
        let w = weight_matrix(&self.weights, &self.diagonal, state_dim)?;
        Ok(Box::new(QuadraticCost { w, z: target_vector(&self.target, state_dim)? }))
    }
}

/// A policy described in a config. It is built once the initial trials exist, from the
/// problem's own policy (which fixes the inputs, their length scales and the control bounds)
/// and the base-policy inputs the trials visited.
#[typetag::serde(tag = "type")]
pub trait PolicyConfig: Send + Sync + std::fmt::Debug {
    /// Refuses bad settings; errors name the field as `policy.<field>`.
    fn validate(&self) -> Result<()>;
    fn build(&self, problem_policy: &RbfPolicy, visited: &[DVector<f64>], seed: u64) -> Result<RbfPolicy>;
}

/// `type = "rbf"`: the RBF policy with `basis_functions` centers drawn among the visited
/// inputs and pseudo-targets ~ N(0, target_sd²) (the original's initialization, 0.1), keeping
/// the problem's length scales and bounds, and its squashing unless `squash` ("sin" or "sat")
/// is given.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rbf {
    pub basis_functions: usize,
    #[serde(default = "tenth")]
    pub target_sd: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub squash: Option<Squash>,
}

fn tenth() -> f64 {
    0.1
}

#[typetag::serde(name = "rbf")]
impl PolicyConfig for Rbf {
    fn validate(&self) -> Result<()> {
        crate::error::counts_in_range(&[("policy.basis_functions", self.basis_functions, 1, 2000)])?;
        if !(self.target_sd >= 0.0 && self.target_sd.is_finite()) {
            return Err(Error::Invalid {
                what: "policy.target_sd".into(),
                reason: format!("must be ≥ 0, got {}", self.target_sd),
            });
        }
        Ok(())
    }

    fn build(&self, problem_policy: &RbfPolicy, visited: &[DVector<f64>], seed: u64) -> Result<RbfPolicy> {
        if visited.is_empty() {
            return Err(Error::Invalid {
                what: "policy".into(),
                reason: "no visited states to place centers on".into(),
            });
        }
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed ^ 0x7262_6670);
        let own = problem_policy.data();
        let centers = centers_on(visited, self.basis_functions, &mut rng);
        let f = own.u_max.len();
        let targets = DMatrix::from_fn(self.basis_functions, f, |_, _| self.target_sd * standard_normal(&mut rng));
        RbfPolicy::new(RbfPolicyData {
            log_ell: own.log_ell.clone(),
            centers,
            targets,
            u_max: own.u_max.clone(),
            squash: self.squash.unwrap_or(own.squash),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn saturating(text: &str) -> Result<Box<dyn Cost>> {
        let c: Box<dyn CostConfig> = toml::from_str(text).expect("parses");
        c.build(2)
    }

    #[test]
    fn a_saturating_config_is_the_saturating_cost() {
        let c = saturating("type = 'saturating'\ndiagonal = [1.0, 4.0]\nwidth = 0.5\ntarget = [1.0, 0.0]").unwrap();
        let x = DVector::from_vec(vec![0.5, 0.25]);
        let want = 1.0 - (-0.5 * (0.25 + 4.0 * 0.0625) / 0.25f64).exp();
        assert!((c.instant(&x) - want).abs() < 1e-15, "{} vs {want}", c.instant(&x));
    }

    #[test]
    fn with_angles_the_cost_sees_sine_and_cosine() {
        // Weight on cos θ only: the cost of θ = 0 is that of cos θ = 1 away from the target −1.
        let c =
            saturating("type = 'saturating'\ndiagonal = [0, 0, 0, 1]\nwidth = 1\ntarget = [0, 0, 0, -1]\nangles = [1]")
                .unwrap();
        assert_eq!(c.state_dim(), 2);
        let down = c.instant(&DVector::from_vec(vec![0.3, 0.0]));
        assert!((down - (1.0 - (-2.0f64).exp())).abs() < 1e-15, "{down}");
        assert!(c.instant(&DVector::from_vec(vec![0.3, std::f64::consts::PI])) < 1e-15);
    }

    #[test]
    fn bad_cost_configs_name_their_field() {
        let cases = [
            ("type = 'saturating'\ndiagonal = [1.0]\nwidth = 1\ntarget = [0, 0]", "cost.diagonal"),
            ("type = 'saturating'\nweights = [[1, 0], [0]]\nwidth = 1\ntarget = [0, 0]", "cost.weights[1]"),
            ("type = 'saturating'\nweights = [[1, 1], [0, 1]]\nwidth = 1\ntarget = [0, 0]", "symmetric"),
            ("type = 'saturating'\ndiagonal = [1, -1]\nwidth = 1\ntarget = [0, 0]", "positive semi-definite"),
            ("type = 'saturating'\ndiagonal = [1, 1]\nwidth = 0\ntarget = [0, 0]", "cost.width"),
            ("type = 'saturating'\ndiagonal = [1, 1]\nwidth = 1\ntarget = [0]", "cost.target"),
            (
                "type = 'saturating'\ndiagonal = [1, 1, 1, 1]\nwidth = 1\ntarget = [0, 0, 0, 0]\nangles = [2]",
                "cost.angles[0]",
            ),
            ("type = 'saturating'\nwidth = 1\ntarget = [0, 0]", "either `weights`"),
            ("type = 'quadratic'\ndiagonal = [1, 1]\ntarget = [0, 0, 0]", "cost.target"),
        ];
        for (text, want) in cases {
            let err = saturating(text).err().unwrap_or_else(|| panic!("accepted {text}")).to_string();
            assert!(err.contains(want), "{text}: {err}");
        }
    }
}
