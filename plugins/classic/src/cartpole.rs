//! Cart-pole swing-up (the original PILCO's `dynamics_cp`): state [x, ẋ, θ̇, θ], θ = 0 with the
//! pole hanging down, θ = π upright; the control is the force on the cart.

use crate::integrate::{Ode, simulate};
use crate::trial_spec;
use mtpilco_core::Result;
use mtpilco_core::system::{Controller, System, Trajectory};
use nalgebra::DVector;
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};

/// Physical and trial parameters (defaults: the original's cart-pole scenario).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CartPoleParams {
    /// Pole length (m).
    pub length: f64,
    /// Pole mass (kg).
    pub pole_mass: f64,
    /// Cart mass (kg).
    pub cart_mass: f64,
    /// Friction between cart and ground (N/(m/s)).
    pub friction: f64,
    /// Gravity (m/s²).
    pub gravity: f64,
    /// Control period (s).
    pub dt: f64,
    /// Largest force |u| (N); larger commands are clipped.
    pub u_max: f64,
    /// Start-state mean and standard deviations.
    pub start_mean: [f64; 4],
    pub start_std: [f64; 4],
    /// Standard deviation of the measurement noise on every recorded state.
    pub noise_std: f64,
    /// RK4 steps per control period.
    pub substeps: usize,
}

impl Default for CartPoleParams {
    fn default() -> Self {
        Self {
            length: 0.5,
            pole_mass: 0.5,
            cart_mass: 0.5,
            friction: 0.1,
            gravity: 9.82,
            dt: 0.1,
            u_max: 10.0,
            start_mean: [0.0; 4],
            start_std: [0.1; 4],
            noise_std: 0.01,
            substeps: 10,
        }
    }
}

/// The simulated cart-pole.
#[derive(Clone, Debug, Default)]
pub struct CartPole {
    pub params: CartPoleParams,
}

impl Ode for CartPoleParams {
    fn derivative(&self, z: &DVector<f64>, u: &DVector<f64>) -> DVector<f64> {
        let (l, m, mc, b, g) = (self.length, self.pole_mass, self.cart_mass, self.friction, self.gravity);
        let f = u[0].clamp(-self.u_max, self.u_max);
        let (s, c) = z[3].sin_cos();
        let xdd = (2.0 * m * l * z[2] * z[2] * s + 3.0 * m * g * s * c + 4.0 * f - 4.0 * b * z[1])
            / (4.0 * (mc + m) - 3.0 * m * c * c);
        let thdd = (-3.0 * m * l * z[2] * z[2] * s * c - 6.0 * (mc + m) * g * s - 6.0 * (f - b * z[1]) * c)
            / (4.0 * l * (m + mc) - 3.0 * m * l * c * c);
        DVector::from_vec(vec![z[1], xdd, thdd, z[2]])
    }
}

impl CartPole {
    /// Distance of the pole tip, at (x + l sin θ, −l cos θ), from the upright target (0, l).
    pub fn tip_distance(&self, x: &DVector<f64>) -> f64 {
        let l = self.params.length;
        let (tx, ty) = (x[0] + l * x[3].sin(), -l * x[3].cos());
        (tx * tx + (ty - l) * (ty - l)).sqrt()
    }
}

impl System for CartPole {
    fn state_dim(&self) -> usize {
        4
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
    fn frictionless_cart_pole_conserves_energy() {
        let p = CartPoleParams { friction: 0.0, ..Default::default() };
        let (l, m, mc, g) = (p.length, p.pole_mass, p.cart_mass, p.gravity);
        // Uniform rod of length l hinged on the cart, centre of mass at (x + l/2 sin θ, −l/2 cos θ).
        let energy = |z: &DVector<f64>| {
            0.5 * (mc + m) * z[1] * z[1] + 0.5 * m * l * z[1] * z[2] * z[3].cos() + m * l * l / 6.0 * z[2] * z[2]
                - 0.5 * m * g * l * z[3].cos()
        };
        let mut x = DVector::from_vec(vec![0.0, 0.3, 1.0, 2.0]);
        let e0 = energy(&x);
        let zero = DVector::zeros(1);
        for _ in 0..100 {
            x = rk4_hold(&p, &x, &zero, 0.1, 20);
        }
        assert!((energy(&x) - e0).abs() < 1e-6 * e0.abs().max(1.0), "energy drift {}", energy(&x) - e0);
    }

    #[test]
    fn tip_distance_is_zero_upright_and_twice_the_length_hanging() {
        let c = CartPole::default();
        let up = DVector::from_vec(vec![0.0, 0.0, 0.0, std::f64::consts::PI]);
        let down = DVector::from_vec(vec![0.0, 0.0, 0.0, 0.0]);
        assert!(c.tip_distance(&up) < 1e-12);
        assert!((c.tip_distance(&down) - 2.0 * c.params.length).abs() < 1e-12);
    }
}
