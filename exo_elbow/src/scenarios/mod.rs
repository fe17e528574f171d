//! The paper's experiments: scenario configs and the methods compared (`scenario`), learning
//! and testing strategies (`experiment`), independent seeds (`seeds`), and the best open-loop
//! schedules any assistance could reach (`frontier`).

pub mod experiment;
pub mod frontier;
pub mod scenario;
pub mod seeds;
