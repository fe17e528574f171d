//! A training task of a session: its task parameter η, the system that runs its trials, the
//! trials so far, its dynamics model and, when it wants something else, its own cost.

use crate::cost::Cost;
use crate::model::FittedModel;
use crate::system::{System, Trajectory};
use nalgebra::DVector;
use std::sync::Arc;

/// A training task: its parameter η, the system that runs its trials, its data and model.
pub struct LearningTask {
    pub name: String,
    pub eta: DVector<f64>,
    pub system: Box<dyn System>,
    pub trials: Vec<Trajectory>,
    /// The fitted dynamics model (shared with the other tasks under `shared_model`).
    pub model: Option<Arc<dyn FittedModel>>,
    /// The task's own cost (e.g. another target); `None` uses the session's.
    pub cost: Option<Box<dyn Cost>>,
}

impl LearningTask {
    /// A task with no data yet, scored by the session's cost.
    pub fn new(name: impl Into<String>, eta: DVector<f64>, system: Box<dyn System>) -> Self {
        Self { name: name.into(), eta, system, trials: vec![], model: None, cost: None }
    }

    /// The same task scored by its own cost.
    pub fn with_cost(mut self, cost: Box<dyn Cost>) -> Self {
        self.cost = Some(cost);
        self
    }
}

/// `name` with every character that is not safe in a file name (anything but letters,
/// digits, `-`, `_` and `.`) replaced by `_`: task names such as "2pi/3 rad" become paths.
pub fn file_safe(name: &str) -> String {
    name.chars().map(|c| if c.is_ascii_alphanumeric() || "-_.".contains(c) { c } else { '_' }).collect()
}
