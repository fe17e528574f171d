//! The scalar type of the forward numerics.
//!
//! Every forward function (kernel, moment matching, squashing, cost, one propagation step) is
//! written once for any `T: Scalar`. Evaluated with `f64` it gives values; evaluated with
//! `num_dual::Dual64` it gives exact directional derivatives, which is how the hand-written
//! analytic derivatives are tested.

use nalgebra::RealField;
use num_dual::{Dual64, HyperDual64};

/// A real scalar that the forward numerics can run on: `f64`, or a dual (or hyper-dual)
/// number over `f64`.
pub trait Scalar: RealField + Copy + From<f64> {
    /// The `f64` value (the real part of a dual number).
    fn value(self) -> f64;
}

impl Scalar for f64 {
    fn value(self) -> f64 {
        self
    }
}

impl Scalar for Dual64 {
    fn value(self) -> f64 {
        self.re
    }
}

/// Second derivatives: uᵀ H v is the `eps1eps2` part of f(x + ε₁u + ε₂v).
impl Scalar for HyperDual64 {
    fn value(self) -> f64 {
        self.re
    }
}

/// Shorthand for turning an `f64` constant into `T`.
pub fn c<T: Scalar>(x: f64) -> T {
    T::from(x)
}
