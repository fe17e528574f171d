//! Checkpoints of a learning session: everything a session needs to continue exactly as if it
//! had not stopped — the trials of every task, the models' warm starts (a GP's hyperparameters, or what another model keeps)
//! for the next fit, the policy parameters, the start distribution, the systems' trial-to-trial memory and
//! the number of iterations done. Random numbers are drawn from a generator reseeded at each
//! iteration from the session seed, so no generator state needs saving.

use crate::error::{Error, Result};
use crate::system::Trajectory;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The saved state of one task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TaskCheckpoint {
    pub name: String,
    pub trials: Vec<Trajectory>,
    /// The warm start of the last fitted model ([`crate::model::FittedModel::warm_start`]:
    /// a GP's log hyperparameters); the next fit starts from it. Checkpoints written before
    /// models chose its form call it `loghyp`.
    #[serde(alias = "loghyp")]
    pub model_warm_start: Option<crate::model::WarmStart>,
    /// What the task's system carries from trial to trial (e.g. a simulated user's adaptation).
    pub system_memory: Option<serde_json::Value>,
}

/// The saved state of a session after `iterations_done` learning iterations.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// Learning iterations completed (0: only the initial trials).
    pub iterations_done: usize,
    pub seed: u64,
    pub policy_params: Vec<f64>,
    pub m0: DVector<f64>,
    pub s0: DMatrix<f64>,
    /// The horizon reached under a horizon schedule (absent without one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub horizon: Option<usize>,
    pub tasks: Vec<TaskCheckpoint>,
}

/// The checkpoint file of a session folder.
pub const CHECKPOINT_FILE: &str = "checkpoint.json";

impl Checkpoint {
    /// Writes `<dir>/checkpoint.json` durably ([`crate::output::persist::write_durably`]): a crash
    /// leaves the previous checkpoint intact.
    pub fn save(&self, dir: &Path) -> Result<()> {
        let err = |e: String| Error::Invalid { what: format!("checkpoint in {}", dir.display()), reason: e };
        let text = serde_json::to_string(self).map_err(|e| err(e.to_string()))?;
        crate::output::persist::write_durably(&dir.join(CHECKPOINT_FILE), text.as_bytes())
    }

    /// Reads `<dir>/checkpoint.json`; `None` when the session has none yet.
    pub fn load(dir: &Path) -> Result<Option<Self>> {
        let path = dir.join(CHECKPOINT_FILE);
        if !path.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&path)
            .map_err(|e| Error::Invalid { what: path.display().to_string(), reason: e.to_string() })?;
        let c = serde_json::from_str(&text).map_err(|e| Error::Invalid {
            what: path.display().to_string(),
            reason: format!("not a checkpoint: {e}"),
        })?;
        Ok(Some(c))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_checkpoint_written_with_loghyp_reads_as_the_models_warm_start() {
        let old = r#"{"name": "a", "trials": [], "loghyp": [[0.5, 1.5], 2, 1], "system_memory": null}"#;
        let t: TaskCheckpoint = serde_json::from_str(old).unwrap();
        let warm: DMatrix<f64> = serde_json::from_value(t.model_warm_start.unwrap()).unwrap();
        assert_eq!(warm, DMatrix::from_column_slice(2, 1, &[0.5, 1.5]));
    }
}
