//! What a scenario writes: results.json, CSV, the table, the bar chart and the plots.

pub mod plots;
pub mod report;
