//! Fixed-step RK4 over one control period with the control held constant.

use nalgebra::DVector;

/// An ODE ẋ = f(x, u).
pub trait Ode {
    fn derivative(&self, x: &DVector<f64>, u: &DVector<f64>) -> DVector<f64>;
}

/// Integrates ẋ = f(x, u) over `period` with `substeps` RK4 steps, u held constant.
pub fn rk4_hold(ode: &dyn Ode, x: &DVector<f64>, u: &DVector<f64>, period: f64, substeps: usize) -> DVector<f64> {
    let h = period / substeps as f64;
    let mut x = x.clone();
    for _ in 0..substeps {
        let k1 = ode.derivative(&x, u);
        let k2 = ode.derivative(&(&x + &k1 * (h / 2.0)), u);
        let k3 = ode.derivative(&(&x + &k2 * (h / 2.0)), u);
        let k4 = ode.derivative(&(&x + &k3 * h), u);
        x += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
    }
    x
}
