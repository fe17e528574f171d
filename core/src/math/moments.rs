//! Gaussian moments of the output of a map applied to a Gaussian input, and their Jacobians.
//!
//! Every moment-matching map in the crate (GP, sine squashing, trigonometric augmentation, the
//! policy) takes x ~ N(m, s) in D dimensions and returns the mean, covariance and
//! input–output covariance `cross = s⁻¹ cov(x, y)` (D×E) of its E-dimensional output y.
//! Jacobians use the layout of the original PILCO: rows vec(output), columns vec(input),
//! column-major, and the s-columns (i,j) and (j,i) hold the same (symmetrized) value, so that
//! `J · vec(ds)` is right for every symmetric `ds`.

use nalgebra::{DMatrix, DVector};

/// The Gaussian moments of a map's output.
#[derive(Clone, Debug)]
pub struct Moments<T = f64> {
    /// Output mean (E).
    pub mean: DVector<T>,
    /// Output covariance (E×E).
    pub cov: DMatrix<T>,
    /// `s⁻¹ cov(x, y)` (D×E).
    pub cross: DMatrix<T>,
}

/// Derivatives of [`Moments`] with respect to the input mean m (D) and covariance s (D×D).
#[derive(Clone, Debug)]
pub struct InputJacobians {
    /// d mean / dm (E×D).
    pub mean_m: DMatrix<f64>,
    /// d mean / ds (E×D²).
    pub mean_s: DMatrix<f64>,
    /// d vec(cov) / dm (E²×D).
    pub cov_m: DMatrix<f64>,
    /// d vec(cov) / ds (E²×D²).
    pub cov_s: DMatrix<f64>,
    /// d vec(cross) / dm (DE×D).
    pub cross_m: DMatrix<f64>,
    /// d vec(cross) / ds (DE×D²).
    pub cross_s: DMatrix<f64>,
}

impl InputJacobians {
    /// All-zero Jacobians for input dimension `d` and output dimension `e`.
    pub fn zeros(d: usize, e: usize) -> Self {
        Self {
            mean_m: DMatrix::zeros(e, d),
            mean_s: DMatrix::zeros(e, d * d),
            cov_m: DMatrix::zeros(e * e, d),
            cov_s: DMatrix::zeros(e * e, d * d),
            cross_m: DMatrix::zeros(d * e, d),
            cross_s: DMatrix::zeros(d * e, d * d),
        }
    }
}

/// Derivatives of [`Moments`] with respect to a flat parameter vector (P).
#[derive(Clone, Debug)]
pub struct ParamJacobians {
    /// d mean / dθ (E×P).
    pub mean_p: DMatrix<f64>,
    /// d vec(cov) / dθ (E²×P).
    pub cov_p: DMatrix<f64>,
    /// d vec(cross) / dθ (DE×P).
    pub cross_p: DMatrix<f64>,
}

impl ParamJacobians {
    /// All-zero Jacobians for input dimension `d`, output dimension `e` and `p` parameters.
    pub fn zeros(d: usize, e: usize, p: usize) -> Self {
        Self { mean_p: DMatrix::zeros(e, p), cov_p: DMatrix::zeros(e * e, p), cross_p: DMatrix::zeros(d * e, p) }
    }
}

/// A moment-matching result with its input (and, where the map has parameters, parameter)
/// Jacobians.
#[derive(Clone, Debug)]
pub struct MomentsWithJacobians {
    pub moments: Moments,
    pub input: InputJacobians,
    pub params: Option<ParamJacobians>,
}

/// A Gaussian input N(m, s) with the adjoints of a map's output moments there: one term of a
/// sum of adjoint products Σ_k bar_k · ∂moments(m_k, s_k)/∂θ (a gradient over a horizon).
#[derive(Clone, Debug)]
pub struct VjpPoint {
    pub m: DVector<f64>,
    pub s: DMatrix<f64>,
    /// Adjoints of the output mean, covariance and input–output covariance.
    pub bar: Moments,
}
