//! The paper's experiments: scenario configs and the methods compared (`scenario`), learning
//! and testing strategies (`experiment`), what a fitted model knows of the pressure
//! (`sensitivity`), a whole scenario run (`reproduce`) and its results as data (`results`),
//! independent seeds (`seeds`), and the best open-loop schedules any assistance could reach
//! (`frontier`); sweeps of many runs on this machine or a Slurm cluster, merged back (`sweep`).

pub mod experiment;
pub mod frontier;
pub mod reproduce;
pub mod results;
pub mod scenario;
pub mod seeds;
pub mod sensitivity;
pub mod sweep;
