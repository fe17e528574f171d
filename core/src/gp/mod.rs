//! Gaussian-process regression with the SE-ARD kernel, several outputs sharing one input set,
//! one log-hyperparameter column per output; moment matching at uncertain inputs.

mod fitc;
mod kernel;
mod nlml;
mod pair_kernel;
mod sparse;
mod train;
mod uncertain;
mod uncertain_jac;

pub use fitc::{INDUCING_JITTER, fitc_nlml, fitc_nlml_generic};
pub use kernel::{SeHyper, se_kernel};
pub use nlml::{Curb, nlml, nlml_generic, nlml_with_curb, nlml_with_curb_hessian};
pub use sparse::{SparseGpModel, SparseOptions, farthest_points, place_inducing};
pub use train::{GpModel, TrainMethod, TrainOptions, train_output};
pub use uncertain::{MEAN_ONLY_JITTER, Variant, uncertain_moments};
pub use uncertain_jac::GpPosterior;
