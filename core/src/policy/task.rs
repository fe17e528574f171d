//! How a task parameter η enters the policy.

use super::Policy;
use crate::error::Result;
use crate::moments::{MomentsWithJacobians, VjpPoint};
use nalgebra::{DMatrix, DVector};

/// Maps a base policy and a task parameter η to the task's controls and control moments.
pub trait TaskParametrization: Send + Sync {
    /// The control at a deterministic state for task parameter `eta`.
    fn act(&self, policy: &dyn Policy, eta: &DVector<f64>, x: &DVector<f64>) -> DVector<f64>;
    /// The control moments at N(m, s) for task parameter `eta`, with Jacobians w.r.t. m and s,
    /// and w.r.t. θ when `params` is set.
    fn moments(
        &self,
        policy: &dyn Policy,
        eta: &DVector<f64>,
        m: &DVector<f64>,
        s: &DMatrix<f64>,
        params: bool,
    ) -> Result<MomentsWithJacobians>;
    /// Maps a point of the task's control moments (input moments and output adjoints) to
    /// the corresponding point of the base policy, so that gradients w.r.t. θ go through
    /// [`Policy::param_vjp_sum`].
    fn base_point(&self, eta: &DVector<f64>, point: VjpPoint) -> VjpPoint;
}

/// The paper's task parametrization: u = η · π̄(x, θ) with a scalar η.
#[derive(Clone, Copy, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct EtaScaling;

impl TaskParametrization for EtaScaling {
    fn act(&self, policy: &dyn Policy, eta: &DVector<f64>, x: &DVector<f64>) -> DVector<f64> {
        policy.act(x) * eta[0]
    }

    /// u = η·π̄: the adjoints of π̄'s moments are those of u scaled by η (mean, cross) and η².
    fn base_point(&self, eta: &DVector<f64>, mut point: VjpPoint) -> VjpPoint {
        let e = eta[0];
        point.bar.mean *= e;
        point.bar.cov *= e * e;
        point.bar.cross *= e;
        point
    }

    fn moments(
        &self,
        policy: &dyn Policy,
        eta: &DVector<f64>,
        m: &DVector<f64>,
        s: &DMatrix<f64>,
        params: bool,
    ) -> Result<MomentsWithJacobians> {
        let mut out = policy.moments(m, s, params)?;
        let (e1, e2) = (eta[0], eta[0] * eta[0]);
        out.moments.mean *= e1;
        out.moments.cov *= e2;
        out.moments.cross *= e1;
        let j = &mut out.input;
        j.mean_m *= e1;
        j.mean_s *= e1;
        j.cov_m *= e2;
        j.cov_s *= e2;
        j.cross_m *= e1;
        j.cross_s *= e1;
        if let Some(p) = out.params.as_mut() {
            p.mean_p *= e1;
            p.cov_p *= e2;
            p.cross_p *= e1;
        }
        Ok(out)
    }
}
