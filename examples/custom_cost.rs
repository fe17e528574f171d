//! A cost defined outside core: reach a target while keeping away from a region,
//! c(x) = sat(x; target) + w·(1 − sat(x; avoid)), with sat the saturating cost
//! 1 − exp(−½ (x − z)ᵀ W (x − z)) (W diagonal, 1/width²). Its expectation under a Gaussian
//! state and the derivatives are those of core's saturating cost, combined; named
//! `reach-avoid` in an experiment's `[cost]` table.
//!
//! `cargo run --release --example custom_cost` runs `examples/custom_cost.toml`;
//! `cargo test --release --example custom_cost` checks it.

mod common;

use mtpilco::core::cost::{Cost, ExpectedCost, SaturatingCost};
use mtpilco::core::learn::components::CostConfig;
use mtpilco::core::{Error, Result};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

// ANCHOR: cost
/// sat(x; target) + avoid_weight·(1 − sat(x; avoid)).
pub struct ReachAvoid {
    reach: SaturatingCost,
    avoid: SaturatingCost,
    avoid_weight: f64,
}

impl Cost for ReachAvoid {
    fn state_dim(&self) -> usize {
        self.reach.state_dim()
    }
    fn expected(&self, m: &DVector<f64>, s: &DMatrix<f64>) -> Result<ExpectedCost> {
        let (r, a) = (self.reach.expected(m, s)?, self.avoid.expected(m, s)?);
        let w = self.avoid_weight;
        Ok(ExpectedCost { value: r.value + w * (1.0 - a.value), d_m: r.d_m - a.d_m * w, d_s: r.d_s - a.d_s * w })
    }
    fn instant(&self, x: &DVector<f64>) -> f64 {
        self.reach.instant(x) + self.avoid_weight * (1.0 - self.avoid.instant(x))
    }
}
// ANCHOR_END: cost

// ANCHOR: config
/// `[cost] type = "reach-avoid"`: the two centers and their widths per state entry, and the
/// weight of the region to avoid.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReachAvoidConfig {
    pub target: Vec<f64>,
    pub target_width: Vec<f64>,
    pub avoid: Vec<f64>,
    pub avoid_width: Vec<f64>,
    pub avoid_weight: f64,
}

fn saturating(center: &[f64], width: &[f64], field: &str, n: usize) -> Result<SaturatingCost> {
    let invalid = |reason: String| Error::Invalid { what: format!("cost.{field}"), reason };
    if center.len() != n || width.len() != n {
        return Err(invalid(format!("needs {n} entries and {n} widths, got {} and {}", center.len(), width.len())));
    }
    if let Some(w) = width.iter().find(|w| !(w.is_finite() && **w > 0.0)) {
        return Err(invalid(format!("widths must be positive, got {w}")));
    }
    let q = DMatrix::from_diagonal(&DVector::from_iterator(n, width.iter().map(|w| 1.0 / (w * w))));
    SaturatingCost::new(q, 1.0, DVector::from_column_slice(center))
}

#[typetag::serde(name = "reach-avoid")]
impl CostConfig for ReachAvoidConfig {
    fn build(&self, state_dim: usize) -> Result<Box<dyn Cost>> {
        if !(self.avoid_weight >= 0.0 && self.avoid_weight.is_finite()) {
            let reason = format!("must be ≥ 0, got {}", self.avoid_weight);
            return Err(Error::Invalid { what: "cost.avoid_weight".into(), reason });
        }
        Ok(Box::new(ReachAvoid {
            reach: saturating(&self.target, &self.target_width, "target", state_dim)?,
            avoid: saturating(&self.avoid, &self.avoid_width, "avoid", state_dim)?,
            avoid_weight: self.avoid_weight,
        }))
    }
}
// ANCHOR_END: config

const CONFIG: &str = include_str!("custom_cost.toml");

fn main() -> anyhow::Result<()> {
    common::run(CONFIG, "examples/custom_cost.toml", "mtpilco-custom-cost")?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use mtpilco::core::check::{check_cost, monte_carlo_cost};
    use mtpilco::core::cost::saturating_moments;
    use mtpilco::core::learn::experiment::Experiment;
    use num_dual::Dual64;

    /// The expected cost's derivatives along random directions of (m, s), against the same
    /// forward code (core's generic saturating moments) evaluated with dual numbers, by core's
    /// derivative checker.
    #[test]
    fn its_derivatives_are_those_of_dual_numbers() {
        let _ = mtpilco::registry();
        let config: Box<dyn CostConfig> = toml::from_str(&CONFIG[CONFIG.find("[cost]").unwrap() + 7..]).unwrap();
        let cost = config.build(2).unwrap();
        let c = ReachAvoidConfig {
            target: vec![std::f64::consts::PI, 0.0],
            target_width: vec![1.0, 4.0],
            avoid: vec![0.0, 8.0],
            avoid_width: vec![1.0, 2.0],
            avoid_weight: 0.5,
        };
        // ANCHOR: check
        // The forward code, written once for any scalar; here with dual numbers.
        let forward = |m: &DVector<Dual64>, s: &DMatrix<Dual64>| {
            let w = |widths: &[f64]| {
                DMatrix::from_fn(2, 2, |i, j| Dual64::from(if i == j { 1.0 / (widths[i] * widths[i]) } else { 0.0 }))
            };
            let z = |c: &[f64]| DVector::from_fn(2, |i, _| Dual64::from(c[i]));
            let bump = |widths: &[f64], at: &[f64]| {
                saturating_moments(&w(widths), &z(at), m, s)
                    .map(|e| e.mean)
                    .ok_or_else(|| mtpilco::core::Error::NotFinite { what: "a bump's moments".into() })
            };
            let (reach, avoid) = (bump(&c.target_width, &c.target)?, bump(&c.avoid_width, &c.avoid)?);
            Ok(reach + (Dual64::from(1.0) - avoid) * c.avoid_weight)
        };
        let s = DMatrix::from_row_slice(2, 2, &[0.2, 0.05, 0.05, 0.3]);
        for (k, m) in [[2.0, 1.0], [0.5, 6.0]].into_iter().enumerate() {
            check_cost(cost.as_ref(), forward, &DVector::from_row_slice(&m), &s, 5, k as u64).unwrap();
        }
        // ANCHOR_END: check
        // The expectation itself, against samples of the pointwise cost: the dual check proves
        // the derivatives of the forward code, this that the forward code is this cost's.
        for (k, m) in [[2.0, 1.0], [0.5, 6.0]].into_iter().enumerate() {
            monte_carlo_cost(cost.as_ref(), &DVector::from_row_slice(&m), &s, 20_000, k as u64).unwrap();
        }
        // A cost whose derivative is wrong is caught: the file's cost against another target.
        let other = |m: &DVector<Dual64>, s: &DMatrix<Dual64>| forward(&m.add_scalar(Dual64::from(0.1)), s);
        assert!(check_cost(cost.as_ref(), other, &DVector::from_row_slice(&[2.0, 1.0]), &s, 1, 0).is_err());
    }

    #[test]
    fn a_session_of_its_toml_file_is_scored_by_it() {
        let exp = common::experiment(CONFIG, "examples/custom_cost.toml").unwrap();
        let cost = exp.cost().unwrap();
        // Fast through the bottom costs the avoid weight on top of being far from upright.
        let spin = cost.instant(&DVector::from_vec(vec![0.0, 8.0]));
        let up = cost.instant(&DVector::from_vec(vec![std::f64::consts::PI, 0.0]));
        assert!(up < 1e-5 && spin > 1.45, "up {up}, spinning {spin}");
        let (before, report) = common::first_iteration(&exp, |_| ());
        assert!(report.predicted_cost < before, "{} from {before}", report.predicted_cost);
        let bad = CONFIG.replace("avoid_width = [1.0, 2.0]", "avoid_width = [1.0]");
        let err = Experiment::from_toml(&bad, "bad").unwrap_err().to_string();
        assert!(err.contains("cost.avoid"), "{err}");
    }
}
