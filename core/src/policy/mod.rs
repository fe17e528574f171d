//! Policies: deterministic controls for real trials, and control moments under a Gaussian
//! state (with derivatives) for policy evaluation.

mod linear;
mod rbf;
mod squash;
mod task;

pub use linear::LinearPolicy;
pub use rbf::{RbfPolicy, RbfPolicyData, centers_on};
pub use squash::{Squash, squash_adjoint, squash_moments};
pub use task::{EtaScaling, ScaledTaskInput, TaskInput, TaskOffset, TaskParametrization};

use crate::error::Result;
use crate::moments::{Moments, MomentsWithJacobians, VjpPoint};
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
