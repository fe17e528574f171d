//! The pneumatic artificial muscle: pressure dynamics behind a valve delay, and the
//! Tondu–Lopez static force on a pulley, flexion only (model notes §4).

use crate::params::{Body, Pam};
use std::collections::VecDeque;

/// Pressure state of the muscle with its valve delay line.
#[derive(Clone, Debug)]
pub struct PamState {
    /// Pressure in the muscle (MPa).
    pub pressure: f64,
    delay: VecDeque<f64>,
}

impl PamState {
    /// A vented muscle; the valve delay is `delay_steps` integration steps.
    pub fn vented(delay_steps: usize) -> Self {
        Self { pressure: 0.0, delay: VecDeque::from(vec![0.0; delay_steps]) }
    }

    /// Advances by `dt` with the supervised command `command` (MPa) entering the valve now.
    pub fn step(&mut self, pam: &Pam, command: f64, dt: f64) {
        self.delay.push_back(command);
        let target = self.delay.pop_front().unwrap_or(command);
        let tau = if target > self.pressure { pam.tau_fill } else { pam.tau_exhaust };
        self.pressure = target + (self.pressure - target) * (-dt / tau).exp();
    }
}

/// Contraction ε of the muscle at joint angle q: the cable on the pulley shortens it as the
/// elbow flexes.
pub fn contraction(pam: &Pam, body: &Body, q: f64) -> f64 {
    pam.pre_contraction + pam.pulley_radius_m * (q - body.q_min) / pam.rest_length_m
}

/// Flexion torque (N·m, ≥ 0) at pressure `p` (MPa), angle q and velocity q̇.
pub fn torque(pam: &Pam, body: &Body, p: f64, q: f64, qdot: f64) -> f64 {
    let alpha = pam.braid_angle_deg.to_radians();
    let a = 3.0 / alpha.tan().powi(2);
    let b = 1.0 / alpha.sin().powi(2);
    let eps = contraction(pam, body, q);
    let shape = (a * (1.0 - pam.k * eps).max(0.0).powi(2) - b).max(0.0);
    let area = std::f64::consts::PI * pam.radius_m * pam.radius_m;
    let f_static = area * (p - pam.dead_pressure).max(0.0) * 1e6 * shape;
    // Braid friction opposes the contraction rate ε̇ = r_p q̇ / L0.
    let eps_rate = pam.pulley_radius_m * qdot / pam.rest_length_m;
    let f = f_static * (1.0 - pam.friction * (eps_rate / 0.01).tanh());
    pam.pulley_radius_m * f.max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn force_matches_the_fitted_dmsp20_table() {
        // Model notes §4.1: 750 / 410 N at 0.3 MPa and ε = 0 / 0.10 (no dead pressure).
        let pam = Pam { dead_pressure: 0.0, pre_contraction: 0.0, ..Pam::default() };
        let body = Body::default();
        let q_of = |eps: f64| eps * pam.rest_length_m / pam.pulley_radius_m;
        let f0 = torque(&pam, &body, 0.3, q_of(0.0), 0.0) / pam.pulley_radius_m;
        let f10 = torque(&pam, &body, 0.3, q_of(0.10), 0.0) / pam.pulley_radius_m;
        assert!((f0 - 750.0).abs() < 5.0, "{f0}");
        assert!((f10 - 410.0).abs() < 5.0, "{f10}");
    }

    #[test]
    fn pressure_follows_the_command_after_the_delay() {
        let pam = Pam::default();
        let mut s = PamState::vented(20);
        for _ in 0..20 {
            s.step(&pam, 0.5, 0.001);
        }
        assert!(s.pressure < 0.03, "still inside the delay: {}", s.pressure);
        for _ in 0..1000 {
            s.step(&pam, 0.5, 0.001);
        }
        assert!((s.pressure - 0.5).abs() < 1e-3);
    }
}
