//! The safety supervisor between any controller and the muscle: whatever the policy computes,
//! the pressure sent to the valve stays within [0, limit] and changes no faster than the slew
//! limit. The simulator and the hardware driver both go through it.

use crate::params::Safety;

/// Clamps and slew-limits pressure commands.
#[derive(Clone, Debug)]
pub struct Supervisor {
    limit: f64,
    max_step: f64,
    last: f64,
}

impl Supervisor {
    /// For commands issued every `dt` seconds.
    pub fn new(safety: &Safety, dt: f64) -> Self {
        Self { limit: safety.pressure_limit, max_step: safety.slew_limit * dt, last: 0.0 }
    }

    /// The set point the supervisor lets through for a request: within [0, limit], 0 for NaN
    /// (the pressure a trial records as applied; the valve reaches it at the slew limit).
    pub fn target(&self, requested: f64) -> f64 {
        if requested.is_finite() { requested.clamp(0.0, self.limit) } else { 0.0 }
    }

    /// The pressure to send for the requested one (NaN or negative requests give 0).
    pub fn command(&mut self, requested: f64) -> f64 {
        let target = self.target(requested);
        let next = target.clamp(self.last - self.max_step, self.last + self.max_step).clamp(0.0, self.limit);
        self.last = next;
        next
    }

    /// Vents: the next commands start from 0.
    pub fn vent(&mut self) -> f64 {
        self.last = 0.0;
        0.0
    }

    /// The pressure limit (MPa).
    pub fn limit(&self) -> f64 {
        self.limit
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_request_leaves_the_limits() {
        let mut s = Supervisor::new(&Safety::default(), 0.001);
        let mut last = 0.0;
        for r in [5.0, f64::NAN, -3.0, f64::INFINITY, 0.79, 1e9, 0.2] {
            for _ in 0..300 {
                let c = s.command(r);
                assert!((0.0..=0.8).contains(&c), "{r} → {c}");
                assert!((c - last).abs() <= 8.0 * 0.001 + 1e-12);
                last = c;
            }
        }
    }
}
