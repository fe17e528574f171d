//! A cost of the carriage's own: arrive at the target, and pay for the predicted spread of
//! where the carriage is. The saturating cost alone rewards uncertainty far from the target (a
//! wide prediction costs less than a narrow one that misses); the quadratic term's expectation
//! grows with the position's variance, so a policy cannot lower its predicted cost by making
//! the prediction vaguer.

// ANCHOR: cost
use mtpilco::core::cost::{Cost, ExpectedCost, SaturatingCost};
use mtpilco::core::learn::components::CostConfig;
use mtpilco::core::{Error, Result};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// c(x) = 1 − exp(−((x − target)² + v·ẋ²)/(2·width²)) + spread_weight·(x − target)².
pub struct ArrivalCost {
    arrive: SaturatingCost,
    target: f64,
    spread_weight: f64,
}

impl Cost for ArrivalCost {
    /// The raw state [x, ẋ]: a cost never sees the sin/cos-augmented one.
    fn state_dim(&self) -> usize {
        2
    }
    /// E[c] under N(m, s): the saturating part's, plus spread_weight·((m_x − target)² + s_xx).
    /// `d_m` has the raw state's 2 entries; `d_s` treats s_ij and s_ji as separate entries and
    /// is symmetric (here the quadratic part adds spread_weight at (0, 0) only).
    fn expected(&self, m: &DVector<f64>, s: &DMatrix<f64>) -> Result<ExpectedCost> {
        let mut e = self.arrive.expected(m, s)?;
        let miss = m[0] - self.target;
        e.value += self.spread_weight * (miss * miss + s[(0, 0)]);
        e.d_m[0] += 2.0 * self.spread_weight * miss;
        e.d_s[(0, 0)] += self.spread_weight;
        Ok(e)
    }
    fn instant(&self, x: &DVector<f64>) -> f64 {
        self.arrive.instant(x) + self.spread_weight * (x[0] - self.target).powi(2)
    }
}

/// `[cost] type = "arrival"`: where to arrive, how wide the saturating part is, how much the
/// velocity counts in it, and the price of the squared miss (and so of the spread).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArrivalConfig {
    pub target: f64,
    pub width: f64,
    pub velocity_weight: f64,
    pub spread_weight: f64,
}

#[typetag::serde(name = "arrival")]
impl CostConfig for ArrivalConfig {
    fn build(&self, state_dim: usize) -> Result<Box<dyn Cost>> {
        let invalid = |field: &str, reason: String| Error::Invalid { what: format!("cost.{field}"), reason };
        if state_dim != 2 {
            return Err(invalid(
                "type",
                format!("the arrival cost is the carriage's, [x, ẋ]; the state has {state_dim}"),
            ));
        }
        for (field, v) in [("width", self.width), ("velocity_weight", self.velocity_weight)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(invalid(field, format!("must be a positive number, got {v}")));
            }
        }
        if !(self.spread_weight.is_finite() && self.spread_weight >= 0.0) {
            return Err(invalid("spread_weight", format!("must be a number ≥ 0, got {}", self.spread_weight)));
        }
        let weights = DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, self.velocity_weight]));
        let arrive = SaturatingCost::new(weights, self.width, DVector::from_vec(vec![self.target, 0.0]))?;
        Ok(Box::new(ArrivalCost { arrive, target: self.target, spread_weight: self.spread_weight }))
    }
}
// ANCHOR_END: cost

#[cfg(test)]
mod tests {
    use super::*;
    use mtpilco::core::check::{check_cost, monte_carlo_cost};
    use mtpilco::core::cost::saturating_moments;
    use num_dual::Dual64;

    fn config() -> ArrivalConfig {
        ArrivalConfig { target: 0.5, width: 0.25, velocity_weight: 0.1, spread_weight: 2.0 }
    }

    // ANCHOR: check
    /// The expected cost's derivatives along random symmetric directions of (m, s), against
    /// the same forward code (core's generic saturating moments, plus the quadratic part)
    /// evaluated with dual numbers; and its value against samples of `instant`.
    #[test]
    fn its_derivatives_are_those_of_dual_numbers_and_its_value_that_of_samples() {
        let c = config();
        let cost = c.build(2).unwrap();
        let forward = |m: &DVector<Dual64>, s: &DMatrix<Dual64>| {
            let w = 1.0 / (c.width * c.width);
            let q =
                DMatrix::from_diagonal(&DVector::from_vec(vec![Dual64::from(w), Dual64::from(w * c.velocity_weight)]));
            let z = DVector::from_vec(vec![Dual64::from(c.target), Dual64::from(0.0)]);
            let sat = saturating_moments(&q, &z, m, s).ok_or_else(|| Error::NotFinite { what: "arrival".into() })?;
            let miss = m[0] - c.target;
            Ok(sat.mean + (miss * miss + s[(0, 0)]) * c.spread_weight)
        };
        let s = DMatrix::from_row_slice(2, 2, &[0.02, 0.01, 0.01, 0.05]);
        for (k, m) in [[0.0, 0.0], [0.45, 0.2], [0.8, -0.3]].into_iter().enumerate() {
            let m = DVector::from_row_slice(&m);
            check_cost(cost.as_ref(), forward, &m, &s, 5, k as u64).unwrap();
            monte_carlo_cost(cost.as_ref(), &m, &s, 20_000, k as u64).unwrap();
        }
    }
    // ANCHOR_END: check

    /// What it is for: at a mean far from the target, a wider prediction costs the saturating
    /// cost less, and the arrival cost more.
    #[test]
    fn a_vaguer_prediction_no_longer_pays() {
        let c = config();
        let arrival = c.build(2).unwrap();
        let mut plain = c.clone();
        plain.spread_weight = 0.0;
        let saturating = plain.build(2).unwrap();
        let m = DVector::from_vec(vec![0.0, 0.0]);
        let (narrow, wide) = (DMatrix::from_diagonal_element(2, 2, 1e-4), DMatrix::from_diagonal_element(2, 2, 0.1));
        let value = |cost: &dyn Cost, s: &DMatrix<f64>| cost.expected(&m, s).unwrap().value;
        assert!(value(saturating.as_ref(), &wide) < value(saturating.as_ref(), &narrow));
        assert!(value(arrival.as_ref(), &wide) > value(arrival.as_ref(), &narrow));
        let bad = ArrivalConfig { width: 0.0, ..config() };
        assert!(bad.build(2).err().unwrap().to_string().contains("cost.width"));
    }
}
