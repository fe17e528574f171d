//! What a run writes: durable files, trials exported for Python, and charts.

pub mod export;
pub mod persist;
pub mod plot;
