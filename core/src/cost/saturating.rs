//! The saturating cost c(x) = 1 − exp(−½ (x−z)ᵀ W (x−z)) (the original's lossSat).
//!
//! The paper's EMG cost is this cost with W = diag(0, 0, T_v)/σ_c²: zero weight on the
//! joint angle and velocity, so only muscle effort is penalized.

use super::{Cost, ExpectedCost};
use crate::error::{Error, Result, check_dim};
use crate::math::linalg::put_sym_row;
use crate::math::scalar::{Scalar, c};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// Saturating cost with weight `w` and target `z`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SaturatingCost {
    /// Weight matrix W = Q / width² (D×D, symmetric PSD).
    pub w: DMatrix<f64>,
    /// Target state z (D).
    pub z: DVector<f64>,
    /// The original's `cost.expl` b: the expected cost becomes E[c] + b·sd[c], so b < 0 makes
    /// uncertain predictions look cheaper (exploration); 0 is the plain expectation.
    #[serde(default)]
    pub exploration: f64,
}

impl SaturatingCost {
    /// From a weight matrix Q and a width: W = Q / width².
    pub fn new(q: DMatrix<f64>, width: f64, z: DVector<f64>) -> Result<Self> {
        check_dim("saturating cost: target length", q.nrows(), z.len())?;
        check_dim("saturating cost: weight columns", q.nrows(), q.ncols())?;
        if !(width > 0.0 && width.is_finite()) {
            return Err(Error::Invalid {
                what: "saturating cost: width".into(),
                reason: format!("must be positive, got {width}"),
            });
        }
        Ok(Self { w: q / (width * width), z, exploration: 0.0 })
    }

    /// The same cost scored as E[c] + b·sd[c].
    pub fn with_exploration(self, b: f64) -> Self {
        Self { exploration: b, ..self }
    }
}

/// Mean, variance and input–output covariance of the saturating cost under N(m, s).
#[derive(Clone, Debug)]
pub struct CostMoments<T = f64> {
    /// E[c].
    pub mean: T,
    /// Var[c].
    pub var: T,
    /// s⁻¹ cov(x, c) (D).
    pub cross: DVector<T>,
}

/// Generic forward code for the saturating cost moments.
pub fn saturating_moments<T: Scalar>(
    w: &DMatrix<T>,
    z: &DVector<T>,
    m: &DVector<T>,
    s: &DMatrix<T>,
) -> Option<CostMoments<T>> {
    let d = m.len();
    let eye = DMatrix::<T>::identity(d, d);
    let u = m - z;
    let b1 = &eye + s * w;
    let b2 = &eye + s * w * c::<T>(2.0);
    let isw = w * b1.clone().try_inverse()?;
    let i2sw = w * b2.clone().try_inverse()?;
    let e1 = ((u.transpose() * &isw * &u)[(0, 0)] * c::<T>(-0.5)).exp() / b1.determinant().sqrt();
    let e2 = (-(u.transpose() * &i2sw * &u)[(0, 0)]).exp() / b2.determinant().sqrt();
    let mut var = e2 - e1 * e1;
    if var.value() < 1e-12 {
        var = T::zero();
    }
    Some(CostMoments { mean: T::one() - e1, var, cross: &isw * &u * e1 })
}

/// Analytic derivatives of the saturating cost moments.
#[derive(Clone, Debug)]
pub struct CostMomentJacobians {
    pub mean_m: DVector<f64>,
    /// d mean / ds_kl (D×D).
    pub mean_s: DMatrix<f64>,
    pub var_m: DVector<f64>,
    pub var_s: DMatrix<f64>,
    /// d cross / dm (D×D).
    pub cross_m: DMatrix<f64>,
    /// d cross / ds (D×D², symmetrized columns).
    pub cross_s: DMatrix<f64>,
}

impl SaturatingCost {
    /// W(I + k·sW)⁻¹ (symmetric; symmetrized against rounding) and det(I + k·sW), or an
    /// error when I + k·sW cannot be inverted (s far from a covariance).
    fn weighted_inverse(&self, s: &DMatrix<f64>, k: f64) -> Result<(DMatrix<f64>, f64)> {
        let d = s.nrows();
        let b = DMatrix::identity(d, d) + s * &self.w * k;
        let det = b.determinant();
        let inv = b.try_inverse().filter(|_| det > 0.0).ok_or_else(|| Error::Singular {
            what: format!("saturating cost: I + {k}·ΣW (determinant {det:.3e}) at this predicted covariance"),
        })?;
        let isw = &self.w * inv;
        Ok(((&isw + isw.transpose()) * 0.5, det))
    }

    fn factors(&self, m: &DVector<f64>, s: &DMatrix<f64>) -> Result<(DVector<f64>, DMatrix<f64>, f64)> {
        let u = m - &self.z;
        let (isw, det) = self.weighted_inverse(s, 1.0)?;
        let e1 = (-0.5 * (u.transpose() * &isw * &u)[(0, 0)]).exp() / det.sqrt();
        Ok((u, isw, e1))
    }

    /// Mean, variance and cross-covariance of the cost with analytic derivatives.
    pub fn moments_jac(&self, m: &DVector<f64>, s: &DMatrix<f64>) -> Result<(CostMoments, CostMomentJacobians)> {
        let d = m.len();
        let (u, isw, e1) = self.factors(m, s)?;
        let g = &isw * &u;
        // mean = 1 − e1
        let mean_m = &g * e1;
        let mean_s = (&g * g.transpose() - &isw) * (-0.5 * e1);
        // second moment of exp(−½ uᵀWu): W → 2W
        let (i2sw, det2) = self.weighted_inverse(s, 2.0)?;
        let e2 = (-(u.transpose() * &i2sw * &u)[(0, 0)]).exp() / det2.sqrt();
        let g2 = &i2sw * &u;
        let mut var = e2 - e1 * e1;
        let de1_dm = -&mean_m;
        let de1_ds = -&mean_s;
        let mut var_m = &g2 * (-2.0 * e2) - &de1_dm * (2.0 * e1);
        let mut var_s = (&g2 * g2.transpose() * 2.0 - &i2sw) * e2 - &de1_ds * (2.0 * e1);
        if var < 1e-12 {
            var = 0.0;
            var_m.fill(0.0);
            var_s.fill(0.0);
        }
        // cross = e1 · g; d cross/dm = e1 (W(I+sW)⁻¹ − g gᵀ)... with de1/dm = −e1 g
        let cross = &g * e1;
        let cross_m = (&isw - &g * g.transpose()) * e1;
        let mut cross_s = DMatrix::zeros(d, d * d);
        for r in 0..d {
            let mut gr = DMatrix::zeros(d, d);
            for l in 0..d {
                for k in 0..d {
                    gr[(k, l)] = de1_ds[(k, l)] * g[r] - e1 * isw[(r, k)] * g[l];
                }
            }
            put_sym_row(&mut cross_s, r, &gr);
        }
        Ok((
            CostMoments { mean: 1.0 - e1, var, cross },
            CostMomentJacobians { mean_m, mean_s, var_m, var_s, cross_m, cross_s },
        ))
    }
}

impl SaturatingCost {
    /// E[c] + b·sd[c] with its derivatives (sd's taken as 0 where the variance vanishes).
    fn explored(&self, m: &DVector<f64>, s: &DMatrix<f64>) -> Result<ExpectedCost> {
        let (mo, jac) = self.moments_jac(m, s)?;
        let b = self.exploration;
        if mo.var <= 0.0 {
            return Ok(ExpectedCost { value: mo.mean, d_m: jac.mean_m, d_s: jac.mean_s });
        }
        let sd = mo.var.sqrt();
        let k = b / (2.0 * sd);
        Ok(ExpectedCost { value: mo.mean + b * sd, d_m: jac.mean_m + jac.var_m * k, d_s: jac.mean_s + jac.var_s * k })
    }
}

impl Cost for SaturatingCost {
    fn state_dim(&self) -> usize {
        self.z.len()
    }

    fn expected(&self, m: &DVector<f64>, s: &DMatrix<f64>) -> Result<ExpectedCost> {
        if self.exploration != 0.0 {
            return self.explored(m, s);
        }
        let (u, isw, e1) = self.factors(m, s)?;
        let g = &isw * &u;
        Ok(ExpectedCost { value: 1.0 - e1, d_m: &g * e1, d_s: (&g * g.transpose() - &isw) * (-0.5 * e1) })
    }

    fn instant(&self, x: &DVector<f64>) -> f64 {
        let u = x - &self.z;
        1.0 - (-0.5 * (u.transpose() * &self.w * &u)[(0, 0)]).exp()
    }
}
