//! The results of a scenario as data: the %MVC per method × task × muscle, tracking errors,
//! interaction and wall time, and the paper's comparison of the multi-task strategy with the
//! other learned strategies.

use crate::scenarios::scenario::{MULTI_TASK, is_paper_learned};
use mtpilco_core::{Error, Result};
use serde::{Deserialize, Serialize};

/// Mean and sample standard deviation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stat {
    pub mean: f64,
    pub sd: f64,
}

impl Stat {
    pub fn of(v: &[f64]) -> Self {
        let n = v.len().max(1) as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var = if v.len() > 1 { v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0) } else { 0.0 };
        Self { mean, sd: var.sqrt() }
    }
}

/// One strategy on one task.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TaskResult {
    pub name: String,
    pub eta: f64,
    pub load_kg: Option<f64>,
    pub amplitude_rad: Option<f64>,
    /// Whether the method learned on this task.
    pub training: bool,
    /// %MVC (percent) over the test repetitions.
    pub biceps_mvc: Stat,
    pub triceps_mvc: Stat,
    pub max_tracking_error_pct: f64,
    /// Mean real cost of a repetition.
    pub mean_cost: f64,
}

/// One method.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct MethodResult {
    pub name: String,
    pub interaction_s: f64,
    pub accumulated_cost: f64,
    pub session_costs: Vec<f64>,
    pub chosen_session: usize,
    pub tasks: Vec<TaskResult>,
    /// Per session, per training task: the final model's answer to pressure against the
    /// simulator's (absent for no assistance).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sensitivity: Vec<Vec<crate::scenarios::experiment::TaskSensitivity>>,
}

/// The whole scenario (the `results.json` of `mtpilco exo reproduce`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Results {
    pub scenario: String,
    pub seed: u64,
    pub user: String,
    pub wall_s: f64,
    pub methods: Vec<MethodResult>,
}

/// The multi-task strategy on one task against the lowest mean of the other learned
/// strategies, as the paper compares them (the no-assistance baseline is not among them).
#[derive(Clone, Debug)]
pub struct Comparison {
    pub multi: TaskResult,
    pub others_biceps_pct: f64,
    pub others_triceps_pct: f64,
    pub others_cost: f64,
}

impl Comparison {
    /// The task's (biceps, triceps) cells in which the multi-task strategy is lowest.
    pub fn cells_won(&self) -> usize {
        usize::from(self.multi.biceps_mvc.mean < self.others_biceps_pct)
            + usize::from(self.multi.triceps_mvc.mean < self.others_triceps_pct)
    }

    /// Whether it has the lowest EMG cost (the quantity every method optimizes).
    pub fn cost_won(&self) -> bool {
        self.multi.mean_cost < self.others_cost
    }
}

/// One comparison per task of the multi-task strategy, in its order; an error names what
/// the results lack (the multi-task method, another learned one, a task of either).
pub fn compare_multitask(results: &Results) -> Result<Vec<Comparison>> {
    let lacks = |reason: String| Error::Invalid { what: "results.json".into(), reason };
    let multi = results
        .methods
        .iter()
        .find(|m| m.name == MULTI_TASK)
        .ok_or_else(|| lacks("has no method multi-task".into()))?;
    let others: Vec<_> = results.methods.iter().filter(|m| m.name != MULTI_TASK && is_paper_learned(&m.name)).collect();
    if others.is_empty() {
        return Err(lacks("has no learned strategy besides multi-task".into()));
    }
    multi
        .tasks
        .iter()
        .map(|mine| {
            let theirs = others
                .iter()
                .map(|m| {
                    m.tasks
                        .iter()
                        .find(|t| t.name == mine.name)
                        .ok_or_else(|| lacks(format!("method {} has no task {}", m.name, mine.name)))
                })
                .collect::<Result<Vec<_>>>()?;
            let low = |f: fn(&TaskResult) -> f64| theirs.iter().map(|t| f(t)).fold(f64::INFINITY, f64::min);
            Ok(Comparison {
                multi: mine.clone(),
                others_biceps_pct: low(|t| t.biceps_mvc.mean),
                others_triceps_pct: low(|t| t.triceps_mvc.mean),
                others_cost: low(|t| t.mean_cost),
            })
        })
        .collect()
}
