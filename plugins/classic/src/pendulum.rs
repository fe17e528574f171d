//! Pendulum swing-up (the original PILCO's `dynamics_pendulum`): state [θ, θ̇], θ = 0 hanging
//! down; the control is the torque at the pivot.

use crate::integrate::{Ode, simulate};
use crate::trial_spec;
use mtpilco_core::Result;
use mtpilco_core::system::{Controller, System, Trajectory};
use nalgebra::DVector;
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};

/// Physical and trial parameters (defaults: the original's pendulum scenario).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PendulumParams {
    /// Length (m) and mass (kg) of the rod.
    pub length: f64,
    pub mass: f64,
    /// Viscous friction at the pivot (N m s).
    pub friction: f64,
    pub gravity: f64,
    pub dt: f64,
    /// Largest torque |u| (N m).
    pub u_max: f64,
    pub start_mean: [f64; 2],
    pub start_std: [f64; 2],
    pub noise_std: f64,
    pub substeps: usize,
}

impl Default for PendulumParams {
    fn default() -> Self {
        Self {
            length: 1.0,
            mass: 1.0,
            friction: 0.01,
            gravity: 9.82,
            dt: 0.1,
            u_max: 2.5,
            start_mean: [0.0; 2],
            start_std: [0.1; 2],
            noise_std: 0.01,
            substeps: 10,
        }
    }
}

/// The simulated pendulum.
#[derive(Clone, Debug, Default)]
pub struct Pendulum {
    pub params: PendulumParams,
}

impl Ode for PendulumParams {
    fn derivative(&self, z: &DVector<f64>, u: &DVector<f64>) -> DVector<f64> {
        let (l, m, b, g) = (self.length, self.mass, self.friction, self.gravity);
        let tau = u[0].clamp(-self.u_max, self.u_max);
        let thdd = (tau - b * z[1] - m * g * l * z[0].sin() / 2.0) / (m * l * l / 3.0);
        DVector::from_vec(vec![z[1], thdd])
    }
}

impl System for Pendulum {
    fn state_dim(&self) -> usize {
        2
    }
    fn control_dim(&self) -> usize {
        1
    }
    fn dt(&self) -> f64 {
        self.params.dt
    }

    fn run_trial(&mut self, controller: &mut dyn Controller, steps: usize, rng: &mut StdRng) -> Result<Trajectory> {
        Ok(simulate(&self.params, &trial_spec!(self.params), controller, steps, rng))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrate::rk4_hold;

    #[test]
    fn frictionless_pendulum_conserves_energy_and_has_the_small_angle_period() {
        let p = PendulumParams { friction: 0.0, ..Default::default() };
        let (l, m, g) = (p.length, p.mass, p.gravity);
        let energy = |z: &DVector<f64>| m * l * l / 6.0 * z[1] * z[1] - m * g * l / 2.0 * z[0].cos();
        let mut x = DVector::from_vec(vec![1.0, 0.0]);
        let e0 = energy(&x);
        let zero = DVector::zeros(1);
        for _ in 0..100 {
            x = rk4_hold(&p, &x, &zero, 0.1, 10);
        }
        assert!((energy(&x) - e0).abs() < 1e-6 * e0.abs(), "energy drift {}", energy(&x) - e0);
        // small oscillation: period 2π √(2l/(3g)); after half a period θ ≈ −θ0
        let period = 2.0 * std::f64::consts::PI * (2.0 * l / (3.0 * g)).sqrt();
        let x0 = DVector::from_vec(vec![1e-3, 0.0]);
        let half = rk4_hold(&p, &x0, &zero, period / 2.0, 200);
        assert!((half[0] + 1e-3).abs() < 1e-8, "θ after half a period: {}", half[0]);
    }
}
