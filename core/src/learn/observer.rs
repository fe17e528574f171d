//! Hooks into a learning session: progress displays, logs and the files every trial is
//! written to the moment it ends are observers of the loop, not part of it.

use crate::error::{Error, Result};
use crate::learn::task::file_safe;
use crate::model::FittedModel;
use crate::optim::Minimum;
use crate::system::Trajectory;

/// Hooks into a session, all no-ops by default: progress bars, logs and files are observers.
pub trait Observer {
    /// A trial of `task` ended (the `index`-th of that task). Returning an error stops the
    /// session: use it to refuse to go on when a trial cannot be stored.
    fn trial_done(&mut self, _task: &str, _index: usize, _trial: &Trajectory) -> Result<()> {
        Ok(())
    }
    /// The dynamics model of `task` was fitted.
    fn model_fitted(&mut self, _task: &str, _model: &dyn FittedModel) {}
    /// A policy optimization (one restart of an iteration) ended: its best predicted cost,
    /// evaluations, why it stopped and the probes it could not evaluate.
    fn optimized(&mut self, _iteration: usize, _restart: usize, _minimum: &Minimum) {}
    /// A restart could not run at all (when none can, the session keeps its policy or stops:
    /// see [`Learner::optimize_policy`](crate::learn::session::Learner::optimize_policy)).
    fn restart_failed(&mut self, _iteration: usize, _restart: usize, _error: &Error) {}
}

/// Passes every event to two observers (e.g. a progress display and a trial writer).
pub struct Tee<'a> {
    pub first: &'a mut dyn Observer,
    pub second: &'a mut dyn Observer,
}

impl Observer for Tee<'_> {
    fn trial_done(&mut self, task: &str, index: usize, trial: &Trajectory) -> Result<()> {
        self.second.trial_done(task, index, trial)?;
        self.first.trial_done(task, index, trial)
    }
    fn model_fitted(&mut self, task: &str, model: &dyn FittedModel) {
        self.first.model_fitted(task, model);
        self.second.model_fitted(task, model);
    }
    fn optimized(&mut self, iteration: usize, restart: usize, minimum: &Minimum) {
        self.first.optimized(iteration, restart, minimum);
        self.second.optimized(iteration, restart, minimum);
    }
    fn restart_failed(&mut self, iteration: usize, restart: usize, error: &Error) {
        self.first.restart_failed(iteration, restart, error);
        self.second.restart_failed(iteration, restart, error);
    }
}

/// The observer that does nothing.
pub struct Silent;
impl Observer for Silent {}

/// An observer that writes every trial to `<dir>/<task>-<index>.json` the moment it ends
/// (durably: a crash never leaves half a trial),
/// and with `export`, also as `.npy` arrays and CSV for other tools.
pub struct TrialWriter {
    pub dir: std::path::PathBuf,
    pub export: bool,
}

impl Observer for TrialWriter {
    fn trial_done(&mut self, task: &str, index: usize, trial: &Trajectory) -> Result<()> {
        let io = |e: std::io::Error| Error::Invalid {
            what: format!("trial {index} of task {task}"),
            reason: format!("could not be stored: {e}"),
        };
        std::fs::create_dir_all(&self.dir).map_err(io)?;
        let stem = format!("{}-{index:04}", file_safe(task));
        let path = self.dir.join(format!("{stem}.json"));
        let text = serde_json::to_string(trial)
            .map_err(|e| Error::Invalid { what: format!("trial {index} of task {task}"), reason: e.to_string() })?;
        crate::output::persist::write_durably(&path, text.as_bytes())?;
        if self.export {
            crate::output::export::write_trial_npy(&self.dir, &stem, trial)?;
            crate::output::export::write_trial_csv(&self.dir, &stem, trial)?;
        }
        Ok(())
    }
}
