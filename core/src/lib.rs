//! # mtpilco-core
//!
//! The numerics of multi-task PILCO: Gaussian-process dynamics models with exact moment
//! matching, RBF and linear policies with sine squashing, saturating and quadratic costs,
//! propagation of the state distribution over a horizon, and the long-term cost averaged over
//! tasks with its analytic gradient.
//!
//! Forward code is generic over [`Scalar`] so that dual numbers check the analytic
//! derivatives; the f64 paths compute values and derivatives together.

// The folders follow the data flow: trials of a `system` become `model` data; `gp` models
// the dynamics; `rollout` propagates the state distribution through `policy` and `model` and
// sums the `cost`; `optim` minimizes it; `learn` runs sessions and experiments from configs;
// `plugin` is how components from outside core come in; `output` is what a run writes.
pub mod check;
pub mod cost;
pub mod error;
pub mod gp;
pub mod learn;
pub mod math;
pub mod model;
pub mod optim;
pub mod output;
pub mod plugin;
pub mod policy;
pub mod rollout;
pub mod system;

pub use error::{Error, Result};
pub use math::scalar::{self, Scalar};
