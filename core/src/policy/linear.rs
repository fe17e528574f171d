//! Linear policies: u = A x + b (unsquashed), θ = [vec(A); b], and the same squashed to ±u_max.

use super::{Policy, Squash, squash_moments};
use crate::error::{Result, check_dim};
use crate::math::moments::{InputJacobians, Moments, MomentsWithJacobians, ParamJacobians};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// Linear policy u = A x + b.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LinearPolicy {
    /// Gain (F×d).
    pub a: DMatrix<f64>,
    /// Offset (F).
    pub b: DVector<f64>,
}

impl Policy for LinearPolicy {
    fn input_dim(&self) -> usize {
        self.a.ncols()
    }

    fn control_dim(&self) -> usize {
        self.a.nrows()
    }

    fn num_params(&self) -> usize {
        self.a.len() + self.b.len()
    }

    fn params(&self) -> DVector<f64> {
        DVector::from_iterator(self.num_params(), self.a.iter().chain(self.b.iter()).copied())
    }

    fn set_params(&mut self, theta: &DVector<f64>) -> Result<()> {
        check_dim("linear policy: parameter vector", self.num_params(), theta.len())?;
        let na = self.a.len();
        self.a.copy_from_slice(&theta.as_slice()[..na]);
        self.b.copy_from_slice(&theta.as_slice()[na..]);
        Ok(())
    }

    fn act(&self, x: &DVector<f64>) -> DVector<f64> {
        &self.a * x + &self.b
    }

    /// Mean A m + b, covariance A s Aᵀ, s⁻¹cov(x, u) = Aᵀ.
    fn moments(&self, m: &DVector<f64>, s: &DMatrix<f64>, params: bool) -> Result<MomentsWithJacobians> {
        let (f, d) = self.a.shape();
        check_dim("linear policy: input mean", d, m.len())?;
        let a = &self.a;
        let moments = Moments { mean: a * m + &self.b, cov: a * s * a.transpose(), cross: a.transpose() };
        let mut jac = InputJacobians::zeros(d, f);
        jac.mean_m.copy_from(a);
        for i in 0..f {
            for j in 0..f {
                for k in 0..d {
                    for l in 0..d {
                        jac.cov_s[(i + f * j, k + d * l)] = 0.5 * (a[(i, k)] * a[(j, l)] + a[(i, l)] * a[(j, k)]);
                    }
                }
            }
        }
        let np = self.num_params();
        let mut pj = ParamJacobians::zeros(d, f, np);
        let sa = s * a.transpose(); // d×F
        for k in 0..d {
            for i in 0..f {
                let col = i + f * k; // dA_ik
                pj.mean_p[(i, col)] = m[k];
                for j in 0..f {
                    // d(A s Aᵀ)_ij/dA_ik' = s_k'· A_j· ; symmetric counterpart
                    pj.cov_p[(i + f * j, col)] += sa[(k, j)];
                    pj.cov_p[(j + f * i, col)] += sa[(k, j)];
                }
                pj.cross_p[(k + d * i, col)] = 1.0;
            }
        }
        for i in 0..f {
            pj.mean_p[(i, f * d + i)] = 1.0;
        }
        Ok(MomentsWithJacobians { moments, input: jac, params: params.then_some(pj) })
    }
}

/// A linear policy squashed to ±u_max, u = squash(A x + b): the original's
/// conCat(conlin, gSat) (or gSin), so that a linear policy a session runs on a system keeps
/// its bounds. θ is the linear policy's.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoundedLinearPolicy {
    pub linear: LinearPolicy,
    /// Control amplitude u_max (F).
    pub u_max: DVector<f64>,
    #[serde(default)]
    pub squash: Squash,
}

impl BoundedLinearPolicy {
    /// Refuses a bound per control that does not match the gain's rows.
    pub fn new(linear: LinearPolicy, u_max: DVector<f64>, squash: Squash) -> Result<Self> {
        check_dim("bounded linear policy: u_max (controls)", linear.a.nrows(), u_max.len())?;
        check_dim("bounded linear policy: b (controls)", linear.a.nrows(), linear.b.len())?;
        Ok(Self { linear, u_max, squash })
    }
}

impl Policy for BoundedLinearPolicy {
    fn input_dim(&self) -> usize {
        self.linear.input_dim()
    }
    fn control_dim(&self) -> usize {
        self.linear.control_dim()
    }
    fn num_params(&self) -> usize {
        self.linear.num_params()
    }
    fn params(&self) -> DVector<f64> {
        self.linear.params()
    }
    fn set_params(&mut self, theta: &DVector<f64>) -> Result<()> {
        self.linear.set_params(theta)
    }
    fn act(&self, x: &DVector<f64>) -> DVector<f64> {
        self.linear.act(x).zip_map(&self.u_max, |v, um| self.squash.apply(v, um))
    }
    fn moments(&self, m: &DVector<f64>, s: &DMatrix<f64>, params: bool) -> Result<MomentsWithJacobians> {
        Ok(squash_moments(&self.linear.moments(m, s, params)?, &self.u_max, self.squash))
    }
}

#[typetag::serde(name = "linear")]
impl super::LearnablePolicy for BoundedLinearPolicy {
    fn boxed_clone(&self) -> Box<dyn super::LearnablePolicy> {
        Box::new(self.clone())
    }
    fn control_bounds(&self) -> DVector<f64> {
        self.u_max.clone()
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}
