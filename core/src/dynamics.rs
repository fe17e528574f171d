//! The dynamics-model interface used by propagation.

use crate::error::Result;
use crate::gp::GpPosterior;
use crate::moments::MomentsWithJacobians;
use nalgebra::{DMatrix, DVector};

/// A probabilistic model of a task's dynamics that can propagate a Gaussian input
/// (augmented state and control) to the Gaussian of its outputs (state differences or next
/// states), with derivatives w.r.t. the input moments.
pub trait DynamicsModel: Send + Sync {
    /// Input dimension (selected state entries plus controls).
    fn input_dim(&self) -> usize;
    /// Output dimension (the state dimension).
    fn output_dim(&self) -> usize;
    /// Measurement-noise variance per output; the policy sees the state through it.
    fn noise_variances(&self) -> DVector<f64>;
    /// Output moments at N(m, s) with Jacobians w.r.t. m and s.
    fn moments(&self, m: &DVector<f64>, s: &DMatrix<f64>) -> Result<MomentsWithJacobians>;
}

impl DynamicsModel for GpPosterior {
    fn input_dim(&self) -> usize {
        GpPosterior::input_dim(self)
    }
    fn output_dim(&self) -> usize {
        GpPosterior::output_dim(self)
    }
    fn noise_variances(&self) -> DVector<f64> {
        GpPosterior::noise_variances(self)
    }
    fn moments(&self, m: &DVector<f64>, s: &DMatrix<f64>) -> Result<MomentsWithJacobians> {
        GpPosterior::moments(self, m, s, false)
    }
}
