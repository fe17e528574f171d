//! The RBF policy of PILCO: the posterior mean of a GP with N pseudo-training points
//! (centers and targets are parameters), squashed to ±u_max by a sine (the original's
//! conCat(congp, gSin)) or by its trigonometric saturation (conCat(congp, gSat)).
//!
//! Parameters θ = [vec(log ℓ) (d×F); vec(centers) (N×d); vec(targets) (N×F)], column-major.
//! The GP's signal and noise are fixed (sf = 1, sn = 0.01) as in the original; its layout kept
//! them in θ with zero gradient, this one leaves them out.

use super::{Policy, Squash, squash_adjoint, squash_moments};
use crate::error::{Error, Result, check_dim};
use crate::gp::{GpPosterior, Variant};
use crate::math::moments::{Moments, MomentsWithJacobians, ParamJacobians, VjpPoint};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// Fixed log signal standard deviation of the policy GP.
pub const LOG_SF: f64 = 0.0;
/// Fixed log noise standard deviation of the policy GP (sn = 0.01).
pub const LOG_SN: f64 = -4.605_170_185_988_091;

/// RBF policy with a bounded (squashed) output.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(try_from = "RbfPolicyData", into = "RbfPolicyData")]
pub struct RbfPolicy {
    data: RbfPolicyData,
    posterior: GpPosterior,
}

/// The serializable content of an [`RbfPolicy`].
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RbfPolicyData {
    /// Log length scales (d×F).
    pub log_ell: DMatrix<f64>,
    /// Basis-function centers (N×d).
    pub centers: DMatrix<f64>,
    /// Pseudo targets (N×F).
    pub targets: DMatrix<f64>,
    /// Control amplitude u_max (F).
    pub u_max: DVector<f64>,
    /// How the GP mean is bounded to ±u_max (a sine unless said).
    #[serde(default)]
    pub squash: Squash,
}

impl TryFrom<RbfPolicyData> for RbfPolicy {
    type Error = Error;
    fn try_from(data: RbfPolicyData) -> Result<Self> {
        let (n, d) = data.centers.shape();
        let f = data.u_max.len();
        check_dim("RBF policy: log_ell rows (input dimension)", d, data.log_ell.nrows())?;
        check_dim("RBF policy: log_ell columns (controls)", f, data.log_ell.ncols())?;
        check_dim("RBF policy: targets rows (basis functions)", n, data.targets.nrows())?;
        check_dim("RBF policy: targets columns (controls)", f, data.targets.ncols())?;
        let posterior = Self::posterior(&data)?;
        Ok(Self { data, posterior })
    }
}

impl From<RbfPolicy> for RbfPolicyData {
    fn from(p: RbfPolicy) -> Self {
        p.data
    }
}

/// `n` basis-function centers picked at random (with repetition) among `inputs`: a policy that
/// starts where the system went.
pub fn centers_on(inputs: &[DVector<f64>], n: usize, rng: &mut rand::rngs::StdRng) -> DMatrix<f64> {
    use rand::RngCore;
    let d = inputs.first().map_or(0, |x| x.len());
    let mut centers = DMatrix::zeros(n, d);
    for i in 0..n {
        let x = &inputs[(rng.next_u64() % inputs.len() as u64) as usize];
        centers.set_row(i, &x.transpose());
    }
    centers
}

impl RbfPolicy {
    /// Builds the policy; fails when the shapes disagree or the basis Gram matrix is singular.
    pub fn new(data: RbfPolicyData) -> Result<Self> {
        Self::try_from(data)
    }

    /// The same policy bounded by another squashing (the GP, solved once, is shared).
    pub fn with_squash(&self, squash: Squash) -> Self {
        Self { data: RbfPolicyData { squash, ..self.data.clone() }, posterior: self.posterior.clone() }
    }

    /// The policy's content.
    pub fn data(&self) -> &RbfPolicyData {
        &self.data
    }

    /// The full GP log-hyperparameter matrix ((d+2)×F) with the fixed sf and sn rows.
    pub fn gp_loghyp(log_ell: &DMatrix<f64>) -> DMatrix<f64> {
        let (d, f) = log_ell.shape();
        DMatrix::from_fn(d + 2, f, |r, a| {
            if r < d {
                log_ell[(r, a)]
            } else if r == d {
                LOG_SF
            } else {
                LOG_SN
            }
        })
    }

    fn posterior(data: &RbfPolicyData) -> Result<GpPosterior> {
        GpPosterior::new(
            data.centers.clone(),
            &data.targets,
            Self::gp_loghyp(&data.log_ell),
            Variant::MeanOnly,
            "RBF policy",
        )
    }

    /// Moments of the unsquashed control ũ with Jacobians w.r.t. m, s and (with `params`) θ.
    pub fn unsquashed_moments(&self, m: &DVector<f64>, s: &DMatrix<f64>, params: bool) -> Result<MomentsWithJacobians> {
        let mut out = self.posterior.moments(m, s, params)?;
        out.params = out.params.map(|gp| ParamJacobians {
            mean_p: self.reorder_gp_columns(&gp.mean_p),
            cov_p: self.reorder_gp_columns(&gp.cov_p),
            cross_p: self.reorder_gp_columns(&gp.cross_p),
        });
        Ok(out)
    }

    /// Reorders the columns of a Jacobian over the GP's parameters [vec(inputs) (N·d);
    /// vec(targets) (N·F); vec(loghyp) ((d+2)·F)] into this policy's θ layout, dropping the
    /// fixed sf and sn.
    fn reorder_gp_columns(&self, jac: &DMatrix<f64>) -> DMatrix<f64> {
        let (n, d) = self.data.centers.shape();
        let f = self.control_dim();
        let mut o = DMatrix::zeros(jac.nrows(), self.num_params());
        for a in 0..f {
            for k in 0..d {
                o.set_column(k + d * a, &jac.column(n * d + n * f + k + (d + 2) * a));
            }
        }
        for c in 0..n * d + n * f {
            o.set_column(d * f + c, &jac.column(c));
        }
        o
    }
}

impl Policy for RbfPolicy {
    fn input_dim(&self) -> usize {
        self.data.centers.ncols()
    }

    fn control_dim(&self) -> usize {
        self.data.u_max.len()
    }

    fn num_params(&self) -> usize {
        let (n, d) = self.data.centers.shape();
        let f = self.control_dim();
        d * f + n * d + n * f
    }

    fn params(&self) -> DVector<f64> {
        let mut v = Vec::with_capacity(self.num_params());
        v.extend_from_slice(self.data.log_ell.as_slice());
        v.extend_from_slice(self.data.centers.as_slice());
        v.extend_from_slice(self.data.targets.as_slice());
        DVector::from_vec(v)
    }

    fn set_params(&mut self, theta: &DVector<f64>) -> Result<()> {
        check_dim("RBF policy: parameter vector", self.num_params(), theta.len())?;
        if let Some(i) = theta.iter().position(|x| !x.is_finite()) {
            return Err(Error::NotFinite { what: format!("RBF policy parameter {i}") });
        }
        let (n, d) = self.data.centers.shape();
        let f = self.control_dim();
        let t = theta.as_slice();
        let mut data = self.data.clone();
        data.log_ell.copy_from_slice(&t[..d * f]);
        data.centers.copy_from_slice(&t[d * f..d * f + n * d]);
        data.targets.copy_from_slice(&t[d * f + n * d..]);
        self.posterior = Self::posterior(&data)?;
        self.data = data;
        Ok(())
    }

    fn act(&self, x: &DVector<f64>) -> DVector<f64> {
        let (mean, _) = self.posterior.predict(x);
        mean.zip_map(&self.data.u_max, |v, um| self.data.squash.apply(v, um))
    }

    fn moments(&self, m: &DVector<f64>, s: &DMatrix<f64>, params: bool) -> Result<MomentsWithJacobians> {
        Ok(squash_moments(&self.unsquashed_moments(m, s, params)?, &self.data.u_max, self.data.squash))
    }

    /// Reverse through the squashing, then one adjoint product through the GP.
    fn param_vjp(&self, m: &DVector<f64>, s: &DMatrix<f64>, bar: &Moments) -> Result<DVector<f64>> {
        self.param_vjp_sum(&[VjpPoint { m: m.clone(), s: s.clone(), bar: bar.clone() }])
    }

    /// One pass through the GP per point (in parallel), reversing the squashing there, and one
    /// solve per control for the whole sum.
    fn param_vjp_sum(&self, points: &[VjpPoint]) -> Result<DVector<f64>> {
        let inputs: Vec<(DVector<f64>, DMatrix<f64>)> = points.iter().map(|p| (p.m.clone(), p.s.clone())).collect();
        let adjoint =
            |k: usize, inner: &Moments| squash_adjoint(inner, &self.data.u_max, self.data.squash, &points[k].bar);
        let g = self.posterior.param_vjp_sum_with(&inputs, &adjoint)?;
        let row = self.reorder_gp_columns(&DMatrix::from_row_slice(1, g.len(), g.as_slice()));
        Ok(DVector::from_row_slice(row.as_slice()))
    }
}

#[typetag::serde(name = "rbf")]
impl super::LearnablePolicy for RbfPolicy {
    fn boxed_clone(&self) -> Box<dyn super::LearnablePolicy> {
        Box::new(self.clone())
    }
    fn control_bounds(&self) -> DVector<f64> {
        self.data.u_max.clone()
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}
