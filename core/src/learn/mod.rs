//! Learning from configs: the session loop of multi-task PILCO (`session`), what it runs with
//! (`settings`), on (`task`) and who hears it (`observer`); the experiment file that describes
//! one, the components a config can name, the exploration of the initial trials and the
//! checkpoints that let a session resume.

pub mod checkpoint;
pub mod components;
pub mod experiment;
pub mod exploration;
pub mod observer;
pub mod session;
pub mod settings;
pub mod task;
