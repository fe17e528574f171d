//! A saturating cost on the state augmented with the sine and cosine of its angles, e.g. the
//! distance of a pendulum tip to its target: c(x) = 1 − exp(−½ (z−z*)ᵀ W (z−z*)),
//! z = [x; sin x_a; cos x_a; …]. The expectation goes through exact trigonometric moment
//! matching, then the saturating cost.

use super::{Cost, ExpectedCost, SaturatingCost};
use crate::error::Result;
use crate::model::data::augment;
use crate::rollout::propagate::{GaussianState, StateLayout, augment_gaussian};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// Saturating cost on the augmented state.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct AugmentedSaturatingCost {
    /// Angle entries of x.
    pub angles: Vec<usize>,
    /// The cost on z (its weight and target have the augmented dimension).
    pub inner: SaturatingCost,
}

impl AugmentedSaturatingCost {
    fn layout(&self) -> StateLayout {
        StateLayout { angles: self.angles.clone(), ..Default::default() }
    }
}

impl Cost for AugmentedSaturatingCost {
    fn state_dim(&self) -> usize {
        self.inner.z.len() - 2 * self.angles.len()
    }

    fn expected(&self, m: &DVector<f64>, s: &DMatrix<f64>) -> Result<ExpectedCost> {
        let d = m.len();
        let k = d + d * d;
        let mut x = GaussianState::fixed(m.clone(), s.clone(), k);
        for a in 0..d {
            x.tmean[(a, a)] = 1.0;
        }
        for a in 0..d * d {
            x.tcov[(d + a, a)] = 1.0;
        }
        let z = augment_gaussian(&x, &self.angles)?;
        let e = self.inner.expected(&z.mean, &z.cov)?;
        let g = &z.tmean * &e.d_m + &z.tcov * DVector::from_column_slice(e.d_s.as_slice());
        let d_s = DMatrix::from_column_slice(d, d, g.rows(d, d * d).as_slice());
        Ok(ExpectedCost { value: e.value, d_m: g.rows(0, d).into_owned(), d_s: (&d_s + d_s.transpose()) * 0.5 })
    }

    fn instant(&self, x: &DVector<f64>) -> f64 {
        self.inner.instant(&augment(&self.layout(), x))
    }
}
