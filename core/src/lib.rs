//! # mtpilco-core
//!
//! The numerics of multi-task PILCO: Gaussian-process dynamics models with exact moment
//! matching, RBF and linear policies with sine squashing, saturating and quadratic costs,
//! propagation of the state distribution over a horizon, and the long-term cost averaged over
//! tasks with its analytic gradient.
//!
//! Forward code is generic over [`Scalar`] so that dual numbers check the analytic
//! derivatives; the f64 paths compute values and derivatives together.

pub mod check;
pub mod checkpoint;
pub mod components;
pub mod cost;
pub mod data;
pub mod dynamic;
pub mod dynamic_problem;
pub mod dynamics;
pub mod error;
pub mod experiment;
pub mod exploration;
pub mod export;
pub mod gp;
pub mod linalg;
pub mod moments;
pub mod objective;
pub mod optim;
pub mod persist;
pub mod plot;
pub mod policy;
pub mod propagate;
pub mod reference;
pub mod registry;
pub mod scalar;
pub mod session;
pub mod stats;
pub mod system;
pub mod trig;
pub mod vexp;

pub use error::{Error, Result};
pub use scalar::Scalar;
