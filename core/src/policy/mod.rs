//! Policies: deterministic controls for real trials, and control moments under a Gaussian
//! state (with derivatives) for policy evaluation.

mod linear;
mod rbf;
mod squash;
mod task;

pub use linear::{BoundedLinearPolicy, LinearPolicy};
pub use rbf::{RbfPolicy, RbfPolicyData, centers_on};
pub use squash::{Squash, squash_adjoint, squash_moments};
pub use task::{EtaScaling, ScaledTaskInput, TaskInput, TaskOffset, TaskParametrization};

use crate::error::Result;
use crate::math::moments::{Moments, MomentsWithJacobians, VjpPoint};
use nalgebra::{DMatrix, DVector};

/// A parametrized policy u = π(x, θ) with a flat parameter vector θ.
pub trait Policy: Send + Sync {
    /// Dimension of the policy input.
    fn input_dim(&self) -> usize;
    /// Dimension of the control.
    fn control_dim(&self) -> usize;
    /// Number of parameters P.
    fn num_params(&self) -> usize;
    /// The parameters θ.
    fn params(&self) -> DVector<f64>;
    /// Replaces the parameters; fails if the length is wrong or the policy cannot be built.
    fn set_params(&mut self, theta: &DVector<f64>) -> Result<()>;
    /// The control at a deterministic input.
    fn act(&self, x: &DVector<f64>) -> DVector<f64>;
    /// The control moments at x ~ N(m, s), with Jacobians w.r.t. m and s, and w.r.t. θ when
    /// `params` is set.
    fn moments(&self, m: &DVector<f64>, s: &DMatrix<f64>, params: bool) -> Result<MomentsWithJacobians>;

    /// The adjoint product Σ bar · ∂(control moments)/∂θ at N(m, s), where `bar` holds the
    /// adjoints of the control mean, covariance and input–output covariance. This is all a
    /// policy gradient needs; the default forms the whole parameter Jacobian.
    fn param_vjp(&self, m: &DVector<f64>, s: &DMatrix<f64>, bar: &Moments) -> Result<DVector<f64>> {
        let out = self.moments(m, s, true)?;
        let p = out.params.expect("moments(.., true) returns parameter Jacobians");
        Ok(p.mean_p.tr_mul(&bar.mean)
            + p.cov_p.tr_mul(&DVector::from_column_slice(bar.cov.as_slice()))
            + p.cross_p.tr_mul(&DVector::from_column_slice(bar.cross.as_slice())))
    }

    /// Σ_k of the adjoint products at several points (the steps of a horizon), which a
    /// policy may compute in one go; by default one [`Policy::param_vjp`] per point.
    fn param_vjp_sum(&self, points: &[VjpPoint]) -> Result<DVector<f64>> {
        let mut g = DVector::zeros(self.num_params());
        for p in points {
            g += self.param_vjp(&p.m, &p.s, &p.bar)?;
        }
        Ok(g)
    }
}

/// A policy a session can learn, checkpoint and save (`policy.json`), and a config can name:
/// a [`Policy`] with a serialized form tagged by `type`. Core has `rbf` and `linear`; a plugin
/// adds one with `#[typetag::serde(name = "…")]` and a
/// [`PolicyConfig`](crate::learn::components::PolicyConfig) that builds it (see
/// `examples/custom_policy.rs`).
#[typetag::serde(tag = "type")]
pub trait LearnablePolicy: Policy + std::fmt::Debug {
    fn boxed_clone(&self) -> Box<dyn LearnablePolicy>;
    /// The bound of each control (|u_i| ≤ u_max_i), which a policy a session runs on a
    /// system keeps whatever its parameters.
    fn control_bounds(&self) -> DVector<f64>;
    /// For configs that reuse what a problem's own policy knows (an RBF's length scales).
    fn as_any(&self) -> &dyn std::any::Any;
}

impl Clone for Box<dyn LearnablePolicy> {
    fn clone(&self) -> Self {
        self.boxed_clone()
    }
}

/// A boxed policy is the policy it holds (so a session runs any of them).
impl Policy for Box<dyn LearnablePolicy> {
    fn input_dim(&self) -> usize {
        (**self).input_dim()
    }
    fn control_dim(&self) -> usize {
        (**self).control_dim()
    }
    fn num_params(&self) -> usize {
        (**self).num_params()
    }
    fn params(&self) -> DVector<f64> {
        (**self).params()
    }
    fn set_params(&mut self, theta: &DVector<f64>) -> Result<()> {
        (**self).set_params(theta)
    }
    fn act(&self, x: &DVector<f64>) -> DVector<f64> {
        (**self).act(x)
    }
    fn moments(&self, m: &DVector<f64>, s: &DMatrix<f64>, params: bool) -> Result<MomentsWithJacobians> {
        (**self).moments(m, s, params)
    }
    fn param_vjp(&self, m: &DVector<f64>, s: &DMatrix<f64>, bar: &Moments) -> Result<DVector<f64>> {
        (**self).param_vjp(m, s, bar)
    }
    fn param_vjp_sum(&self, points: &[VjpPoint]) -> Result<DVector<f64>> {
        (**self).param_vjp_sum(points)
    }
}

/// A saved policy from its JSON: tagged by `type`, or, untagged, an RBF policy (the only kind
/// sessions saved before policies were named).
pub fn policy_from_json(value: serde_json::Value) -> std::result::Result<Box<dyn LearnablePolicy>, serde_json::Error> {
    if value.get("type").is_none() {
        return serde_json::from_value::<RbfPolicy>(value).map(|p| Box::new(p) as Box<dyn LearnablePolicy>);
    }
    serde_json::from_value(value)
}

/// [`policy_from_json`] for serde's `deserialize_with` on an optional policy field.
pub fn deserialize_optional_policy<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> std::result::Result<Option<Box<dyn LearnablePolicy>>, D::Error> {
    use serde::Deserialize;
    match Option::<serde_json::Value>::deserialize(d)? {
        Some(v) => policy_from_json(v).map(Some).map_err(serde::de::Error::custom),
        None => Ok(None),
    }
}
