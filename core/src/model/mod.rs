//! The dynamics-model interfaces: what propagation asks of a model ([`DynamicsModel`]), what
//! a learner keeps per task ([`FittedModel`]), and how a model is fitted to a task's data
//! ([`ModelLearner`], named in an experiment's `[model]` table). The GP (full, or FITC past a
//! size) is the bundled learner.

pub mod data;

use crate::error::{Checked, Error, Result, Validate};
use crate::gp::{GpModel, GpPosterior, SparseGpModel, SparseOptions, TrainOptions};
use crate::math::moments::MomentsWithJacobians;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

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

/// What a fitted model hands to the next fit of its task, in whatever form its learner
/// chooses (a GP's log hyperparameters as a matrix); checkpoints keep it as it is, so that a
/// resumed session fits exactly as an uninterrupted one.
pub type WarmStart = serde_json::Value;

/// A model fitted to one task's data, as the learner keeps it.
pub trait FittedModel: DynamicsModel {
    /// What warm-starts the next fit of the task; `None` when nothing carries over.
    fn warm_start(&self) -> Option<WarmStart> {
        None
    }
    /// The model as a GP posterior, for tools that look inside one.
    fn as_gp(&self) -> Option<&GpPosterior> {
        None
    }
    /// The largest jitter (relative to the mean diagonal) the fit needed to factor its kernel
    /// matrices; 0 when they factored as they are. Sessions log it.
    fn jitter(&self) -> f64 {
        self.as_gp().map_or(0.0, GpPosterior::jitter)
    }
}

impl FittedModel for GpPosterior {
    fn warm_start(&self) -> Option<WarmStart> {
        serde_json::to_value(&self.loghyp).ok()
    }
    fn as_gp(&self) -> Option<&GpPosterior> {
        Some(self)
    }
}

/// Fits a task's dynamics model to its data; an experiment names one by `type` in `[model]`.
#[typetag::serde(tag = "type")]
pub trait ModelLearner: Send + Sync + std::fmt::Debug {
    /// Refuses bad settings; errors name the field as `model.<field>`.
    fn validate(&self) -> Result<()>;
    /// A model of the targets `y` (n×E) at the inputs `x` (n×D), starting from `warm` (what
    /// the task's previous model or checkpoint left, [`FittedModel::warm_start`]) when given.
    /// `name` names the model in errors.
    fn fit(
        &self,
        x: DMatrix<f64>,
        y: &DMatrix<f64>,
        warm: Option<&WarmStart>,
        name: &str,
    ) -> Result<Box<dyn FittedModel>>;
}

/// `type = "gp"`: one GP per output with squared-exponential kernels, hyperparameters by
/// penalized marginal likelihood; past `sparse_above` points a FITC model on `inducing`
/// inputs (the original switches at 300), placed by `inducing_iters` L-BFGS iterations on the
/// FITC marginal likelihood.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GpLearner {
    pub sparse_above: usize,
    pub inducing: usize,
    pub inducing_iters: u64,
    pub train: TrainOptions,
}

impl Default for GpLearner {
    fn default() -> Self {
        Self { sparse_above: 300, inducing: 300, inducing_iters: 500, train: TrainOptions::default() }
    }
}

impl GpLearner {
    /// Every bounded count as (name, value, lowest, highest), for `validate` and the book's
    /// configuration reference.
    pub fn count_ranges(&self) -> [(&'static str, usize, usize, usize); 4] {
        [
            ("model.sparse_above", self.sparse_above, 1, 1_000_000),
            ("model.inducing", self.inducing, 1, 100_000),
            ("model.inducing_iters", self.inducing_iters as usize, 0, 100_000),
            ("model.train.max_iters", self.train.max_iters as usize, 1, 100_000),
        ]
    }

    /// The settings that must be positive.
    pub fn positive(&self) -> [(&'static str, f64); 3] {
        [
            ("model.train.snr", self.train.snr),
            ("model.train.ls", self.train.ls),
            ("model.train.noise_floor", self.train.noise_floor),
        ]
    }
}

/// A model learner as a session holds it: shared, and checked once.
pub type CheckedModelLearner = Checked<Arc<dyn ModelLearner>>;

impl Validate for Arc<dyn ModelLearner> {
    fn validate(&self) -> Result<()> {
        ModelLearner::validate(self.as_ref())
    }
}

/// The model learner of a session that names none: a GP with its default settings.
pub fn default_model() -> CheckedModelLearner {
    let gp: Arc<dyn ModelLearner> = Arc::new(GpLearner::default());
    gp.checked().expect("the default GP learner is valid")
}

#[typetag::serde(name = "gp")]
impl ModelLearner for GpLearner {
    fn validate(&self) -> Result<()> {
        crate::error::counts_in_range(&self.count_ranges())?;
        match self.positive().iter().find(|(_, v)| !(*v > 0.0 && v.is_finite())) {
            Some((what, v)) => {
                Err(Error::Invalid { what: what.to_string(), reason: format!("must be positive, got {v}") })
            }
            None => Ok(()),
        }
    }

    fn fit(
        &self,
        x: DMatrix<f64>,
        y: &DMatrix<f64>,
        warm: Option<&WarmStart>,
        name: &str,
    ) -> Result<Box<dyn FittedModel>> {
        let warm = warm.map(|w| serde_json::from_value::<DMatrix<f64>>(w.clone())).transpose().map_err(|e| {
            Error::Invalid {
                what: format!("{name}: warm start"),
                reason: format!("not a GP's log hyperparameters: {e}"),
            }
        })?;
        let warm = warm.as_ref();
        Ok(Box::new(if x.nrows() > self.sparse_above {
            let opts = SparseOptions {
                inducing: self.inducing,
                train: self.train.clone(),
                inducing_iters: self.inducing_iters,
            };
            SparseGpModel::fit(x, y, &opts, name, warm)?.posterior
        } else {
            GpModel::fit_from(x, y, &self.train, name, warm)?.posterior
        }))
    }
}
