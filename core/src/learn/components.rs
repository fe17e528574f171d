//! Components an experiment can name in its own tables, in place of what its problem chooses:
//! `[cost]` (a [`CostConfig`]), `[policy]` (a [`PolicyConfig`]) and `[parametrization]` (a
//! [`TaskParametrization`](crate::policy::TaskParametrization)). All are typetag traits, so a
//! plugin adds a type without touching the core, and a session writes back what it ran.

use crate::cost::{AugmentedSaturatingCost, Cost, QuadraticCost, SaturatingCost};
use crate::error::{Error, Result};
use crate::policy::{BoundedLinearPolicy, LearnablePolicy, LinearPolicy, RbfPolicy, RbfPolicyData, Squash, centers_on};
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
/// that augmented size. `exploration` is the original's `cost.expl` b (E\[c\] + b·sd\[c\]; b < 0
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
/// problem's own policy (which fixes the inputs and the control bounds, and may carry what the
/// problem knows of the inputs, such as an RBF's length scales) and the base-policy inputs the
/// trials visited.
#[typetag::serde(tag = "type")]
pub trait PolicyConfig: Send + Sync + std::fmt::Debug {
    /// Refuses bad settings; errors name the field as `policy.<field>`.
    fn validate(&self) -> Result<()>;
    fn build(
        &self,
        problem_policy: &dyn LearnablePolicy,
        visited: &[DVector<f64>],
        seed: u64,
    ) -> Result<Box<dyn LearnablePolicy>>;
}

impl crate::error::Validate for Box<dyn PolicyConfig> {
    fn validate(&self) -> Result<()> {
        PolicyConfig::validate(self.as_ref())
    }
}

fn policy_field(field: &str, reason: String) -> Error {
    Error::Invalid { what: format!("policy.{field}"), reason }
}

fn non_negative(field: &str, value: f64) -> Result<()> {
    if value >= 0.0 && value.is_finite() {
        Ok(())
    } else {
        Err(policy_field(field, format!("must be ≥ 0, got {value}")))
    }
}

fn some_visited(visited: &[DVector<f64>]) -> Result<()> {
    match visited.is_empty() {
        true => Err(Error::Invalid { what: "policy".into(), reason: "no visited states to start from".into() }),
        false => Ok(()),
    }
}

/// The standard deviation of each entry of the visited inputs (at least 1e-3, so that an
/// input the trials held constant still has a scale).
fn input_spread(visited: &[DVector<f64>]) -> DVector<f64> {
    let n = visited.len() as f64;
    let mean = visited.iter().fold(DVector::zeros(visited[0].len()), |a, x| a + x) / n;
    let var = visited.iter().fold(DVector::zeros(mean.len()), |a, x| a + (x - &mean).map(|v| v * v)) / n;
    var.map(|v| v.sqrt().max(1e-3))
}

/// `type = "rbf"`: the RBF policy with `basis_functions` centers drawn among the visited
/// inputs and pseudo-targets ~ N(0, target_sd²) (the original's initialization, 0.1), keeping
/// the problem's bounds, its length scales when the problem's policy is an RBF (else the
/// spread of the visited inputs), and its squashing unless `squash` ("sin" or "sat") is given.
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
        non_negative("target_sd", self.target_sd)
    }

    fn build(
        &self,
        problem_policy: &dyn LearnablePolicy,
        visited: &[DVector<f64>],
        seed: u64,
    ) -> Result<Box<dyn LearnablePolicy>> {
        some_visited(visited)?;
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed ^ 0x7262_6670);
        let u_max = problem_policy.control_bounds();
        let f = u_max.len();
        let own = problem_policy.as_any().downcast_ref::<RbfPolicy>().map(|p| p.data());
        let log_ell = match own {
            Some(own) => own.log_ell.clone(),
            None => {
                let spread = input_spread(visited);
                DMatrix::from_fn(spread.len(), f, |i, _| spread[i].ln())
            }
        };
        let centers = centers_on(visited, self.basis_functions, &mut rng);
        let targets = DMatrix::from_fn(self.basis_functions, f, |_, _| self.target_sd * standard_normal(&mut rng));
        let squash = self.squash.or(own.map(|o| o.squash)).unwrap_or_default();
        Ok(Box::new(RbfPolicy::new(RbfPolicyData { log_ell, centers, targets, u_max, squash })?))
    }
}

/// `type = "linear"`: u = squash(A x + b) within the problem's bounds, the original's
/// conCat(conlin, gSat) by default (`squash = "sin"` for gSin). A starts at
/// N(0, weight_sd²) per entry divided by the spread of its input over the visited states (so
/// every input moves the control alike), b at 0.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Linear {
    #[serde(default = "hundredth")]
    pub weight_sd: f64,
    #[serde(default = "saturation")]
    pub squash: Squash,
}

fn hundredth() -> f64 {
    0.01
}

fn saturation() -> Squash {
    Squash::Sat
}

#[typetag::serde(name = "linear")]
impl PolicyConfig for Linear {
    fn validate(&self) -> Result<()> {
        non_negative("weight_sd", self.weight_sd)
    }

    fn build(
        &self,
        problem_policy: &dyn LearnablePolicy,
        visited: &[DVector<f64>],
        seed: u64,
    ) -> Result<Box<dyn LearnablePolicy>> {
        some_visited(visited)?;
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed ^ 0x6c69_6e65);
        let u_max = problem_policy.control_bounds();
        let spread = input_spread(visited);
        let a =
            DMatrix::from_fn(u_max.len(), spread.len(), |_, j| self.weight_sd * standard_normal(&mut rng) / spread[j]);
        let linear = LinearPolicy { a, b: DVector::zeros(u_max.len()) };
        Ok(Box::new(BoundedLinearPolicy::new(linear, u_max, self.squash)?))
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
