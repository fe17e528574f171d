//! State costs: their expectation under a Gaussian state, with derivatives, and their value
//! at a deterministic state for real trials.

mod augmented;
mod quadratic;
mod saturating;

pub use augmented::AugmentedSaturatingCost;
pub use quadratic::QuadraticCost;
pub use saturating::{CostMoments, SaturatingCost, saturating_moments};

use crate::error::Result;
use nalgebra::{DMatrix, DVector};

/// Expected cost under x ~ N(m, s) with its derivatives.
#[derive(Clone, Debug)]
pub struct ExpectedCost {
    /// E[c(x)].
    pub value: f64,
    /// dE/dm (D).
    pub d_m: DVector<f64>,
    /// dE/ds (D×D), symmetric.
    pub d_s: DMatrix<f64>,
}

/// A state cost c(x).
pub trait Cost: Send + Sync {
    /// The state dimension the cost expects.
    fn state_dim(&self) -> usize;
    /// E[c(x)] under x ~ N(m, s), with derivatives w.r.t. m and s; an error when it cannot
    /// be computed at this distribution (the objective names the task and step).
    fn expected(&self, m: &DVector<f64>, s: &DMatrix<f64>) -> Result<ExpectedCost>;
    /// c(x) at a deterministic state (for real trials).
    fn instant(&self, x: &DVector<f64>) -> f64;
}
