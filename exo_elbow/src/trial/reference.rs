//! The bell-shaped reference on the monitor: a minimum-jerk excursion up by the displayed
//! amplitude and back, then a hold (model notes §5).

use serde::{Deserialize, Serialize};

/// The reference shown on the monitor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Reference {
    /// Joint angle at the start and end of a trial (rad).
    pub start_rad: f64,
    /// Joint excursion per rad of task amplitude.
    pub display_gain: f64,
    /// Rise time of the min-jerk excursion (s); the return takes as long.
    pub rise_s: f64,
}

impl Default for Reference {
    fn default() -> Self {
        Self { start_rad: 0.1, display_gain: 0.8, rise_s: 1.0 }
    }
}

/// Reference angle, velocity and acceleration at time t (s) for task amplitude `amplitude`.
pub fn reference(r: &Reference, amplitude: f64, t: f64) -> (f64, f64, f64) {
    let a = r.display_gain * amplitude;
    let (sign, tau) = if t < r.rise_s { (1.0, t / r.rise_s) } else { (-1.0, (t - r.rise_s) / r.rise_s) };
    if !(0.0..=1.0).contains(&tau) || t < 0.0 {
        return (r.start_rad, 0.0, 0.0);
    }
    let s = 10.0 * tau.powi(3) - 15.0 * tau.powi(4) + 6.0 * tau.powi(5);
    let ds = (30.0 * tau.powi(2) - 60.0 * tau.powi(3) + 30.0 * tau.powi(4)) / r.rise_s;
    let dds = (60.0 * tau - 180.0 * tau.powi(2) + 120.0 * tau.powi(3)) / (r.rise_s * r.rise_s);
    let up = if sign > 0.0 { s } else { 1.0 - s };
    (r.start_rad + a * up, sign * a * ds, sign * a * dds)
}

/// The excursion the user is shown for task amplitude `amplitude` (rad).
pub fn shown_excursion(r: &Reference, amplitude: f64) -> f64 {
    r.display_gain * amplitude
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rises_to_the_shown_amplitude_and_returns() {
        let r = Reference::default();
        let a = 2.0;
        assert!((reference(&r, a, 0.0).0 - r.start_rad).abs() < 1e-12);
        assert!((reference(&r, a, r.rise_s).0 - (r.start_rad + 0.8 * a)).abs() < 1e-12);
        assert!((reference(&r, a, 2.0 * r.rise_s).0 - r.start_rad).abs() < 1e-12);
        // Velocity is the derivative of the angle.
        let (t, h) = (0.37, 1e-6);
        let d = (reference(&r, a, t + h).0 - reference(&r, a, t - h).0) / (2.0 * h);
        assert!((d - reference(&r, a, t).1).abs() < 1e-6);
        let (t, h) = (1.41, 1e-6);
        let dd = (reference(&r, a, t + h).1 - reference(&r, a, t - h).1) / (2.0 * h);
        assert!((dd - reference(&r, a, t).2).abs() < 1e-5);
    }
}
