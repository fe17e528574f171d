//! The quadratic cost c(x) = (x−z)ᵀ W (x−z).

use super::{Cost, ExpectedCost};
use crate::error::Result;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// Quadratic cost with weight `w` and target `z`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct QuadraticCost {
    pub w: DMatrix<f64>,
    pub z: DVector<f64>,
}

impl Cost for QuadraticCost {
    fn state_dim(&self) -> usize {
        self.z.len()
    }

    /// E\[c\] = tr(W s) + (m−z)ᵀ W (m−z).
    fn expected(&self, m: &DVector<f64>, s: &DMatrix<f64>) -> Result<ExpectedCost> {
        let u = m - &self.z;
        let wu = &self.w * &u;
        Ok(ExpectedCost {
            value: (&self.w * s).trace() + u.dot(&wu),
            d_m: &wu * 2.0,
            d_s: (&self.w + self.w.transpose()) * 0.5,
        })
    }

    fn instant(&self, x: &DVector<f64>) -> f64 {
        let u = x - &self.z;
        u.dot(&(&self.w * &u))
    }
}
