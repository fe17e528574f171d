//! The pneumatic artificial muscle: pressure dynamics behind a valve delay, and the
//! Tondu–Lopez static force on a pulley, flexion only (model notes §4).

use crate::user::params::{Body, Mount, Pam};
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

/// The moment arm of the muscle about the elbow (m) at joint angle q.
///
/// Pulley: constant radius. Lever: the muscle's cable runs from the upper-arm frame (at
/// `lever_upper_m` from the elbow) to the forearm link (at `lever_forearm_m`), so its length is
/// ℓ(q) = √(d₁² + d₂² + 2d₁d₂ cos q) and its moment arm d₁d₂ sin q / ℓ(q): small near full
/// extension and largest near 90°, like the gravity torque it assists.
pub fn moment_arm(pam: &Pam, q: f64) -> f64 {
    match pam.mount {
        Mount::Pulley => pam.pulley_radius_m,
        Mount::Lever => {
            let (d1, d2) = (pam.lever_upper_m, pam.lever_forearm_m);
            d1 * d2 * q.sin() / lever_length(pam, q)
        }
    }
}

fn lever_length(pam: &Pam, q: f64) -> f64 {
    let (d1, d2) = (pam.lever_upper_m, pam.lever_forearm_m);
    (d1 * d1 + d2 * d2 + 2.0 * d1 * d2 * q.cos()).sqrt()
}

/// Contraction ε of the muscle at joint angle q: flexing the elbow shortens its path.
pub fn contraction(pam: &Pam, body: &Body, q: f64) -> f64 {
    let shortening = match pam.mount {
        Mount::Pulley => pam.pulley_radius_m * (q - body.q_min),
        Mount::Lever => lever_length(pam, body.q_min) - lever_length(pam, q),
    };
    pam.pre_contraction + shortening / pam.rest_length_m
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
    let arm = moment_arm(pam, q);
    // Braid friction opposes the contraction rate ε̇ = r(q) q̇ / L0.
    let eps_rate = arm * qdot / pam.rest_length_m;
    let f = f_static * (1.0 - pam.friction * (eps_rate / 0.01).tanh());
    arm * f.max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn force_matches_the_fitted_dmsp20_table() {
        // Model notes §4.1: 750 / 410 N at 0.3 MPa and ε = 0 / 0.10 (no dead pressure).
        let pam = Pam { dead_pressure: 0.0, pre_contraction: 0.0, mount: Mount::Pulley, ..Pam::default() };
        let body = Body::default();
        let q_of = |eps: f64| eps * pam.rest_length_m / pam.pulley_radius_m;
        let f0 = torque(&pam, &body, 0.3, q_of(0.0), 0.0) / pam.pulley_radius_m;
        let f10 = torque(&pam, &body, 0.3, q_of(0.10), 0.0) / pam.pulley_radius_m;
        assert!((f0 - 750.0).abs() < 5.0, "{f0}");
        assert!((f10 - 410.0).abs() < 5.0, "{f10}");
    }

    #[test]
    fn the_lever_moment_arm_is_the_derivative_of_the_path_length() {
        let pam = Pam { mount: Mount::Lever, ..Pam::default() };
        let body = Body::default();
        for q in [0.3, 1.0, 1.6, 2.3] {
            let h = 1e-6;
            let d = (contraction(&pam, &body, q + h) - contraction(&pam, &body, q - h)) / (2.0 * h) * pam.rest_length_m;
            assert!((d - moment_arm(&pam, q)).abs() < 1e-8, "q {q}: {d} vs {}", moment_arm(&pam, q));
        }
        assert!(moment_arm(&pam, 0.1) < 0.3 * moment_arm(&pam, 1.5));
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
