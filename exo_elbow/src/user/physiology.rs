//! The user's lumped elbow muscles: force–length and force–velocity curves, passive torque,
//! activation dynamics, and the EMG–activation relation (model notes §2).

use crate::user::params::{Body, Muscles};

/// Flexor force–length factor: broad around 1.4 rad, never below 0.3 in the range of motion.
pub fn flexor_length_factor(q: f64) -> f64 {
    (-((q - 1.4) / 1.0).powi(2)).exp().max(0.3)
}

/// Extensor force–length factor: rises from 0.55 at full extension to 1 at 1.2 rad.
pub fn extensor_length_factor(q: f64) -> f64 {
    0.55 + 0.45 * (q / 1.2).clamp(0.0, 1.0)
}

/// De Groote et al. (2016) force–velocity curve; ṽ = v/v_max in [−1, 1], negative when the
/// muscle shortens. f_V(0) = 1, f_V(−1) = 0, eccentric plateau ≈ 1.79.
pub fn force_velocity(v: f64) -> f64 {
    const D1: f64 = -0.321_134_612_798_980_8;
    const D2: f64 = -8.149;
    const D3: f64 = -0.374;
    const D4: f64 = 0.882_532_773_324_991_2;
    let x = D2 * v.clamp(-1.0, 1.0) + D3;
    (D1 * (x + (x * x + 1.0).sqrt()).ln() + D4).max(0.0)
}

/// Passive joint torque of the stretched tissues (flexing near full extension, extending in
/// deep flexion), N·m.
pub fn passive_torque(body: &Body, q: f64) -> f64 {
    2.0 * (-5.0 * (q - body.q_min)).exp() - (1.5 * (q - 1.57)).exp()
}

/// Torque capacities at full activation (flexor ≥ 0, extensor ≥ 0 as a magnitude) at angle q
/// and velocity q̇: the flexors shorten when q̇ > 0, the extensors when q̇ < 0.
pub fn capacities(m: &Muscles, q: f64, qdot: f64) -> (f64, f64) {
    let flex = m.strength * m.flexor_max_torque * flexor_length_factor(q) * force_velocity(-qdot / m.omega_max);
    let ext = m.strength * m.extensor_max_torque * extensor_length_factor(q) * force_velocity(qdot / m.omega_max);
    (flex, ext)
}

/// The short-range impedance factors of the flexors' and the extensors' force when the arm is
/// `error` rad (and `error_rate` rad/s) ahead of the plan in flexion: a muscle stretched by
/// the error pulls harder, up to the yield, one shortened by it pulls less, down to nothing.
/// Each factor multiplies that muscle's own active force, so resisting a push takes the
/// activation of the muscle that resists it.
pub fn impedance_factors(m: &Muscles, error: f64, error_rate: f64) -> (f64, f64) {
    let x = m.short_range_stiffness * (error + m.short_range_damping * error_rate);
    ((1.0 - x).clamp(0.0, m.short_range_yield), (1.0 + x).clamp(0.0, m.short_range_yield))
}

/// One step of first-order activation dynamics (Thelen): faster activation than deactivation,
/// both depending on the current activation.
pub fn activation_step(m: &Muscles, a: f64, e: f64, dt: f64) -> f64 {
    let tau = if e > a { m.tau_act * (0.5 + 1.5 * a) } else { m.tau_deact / (0.5 + 1.5 * a) };
    // Exact for a constant e over the step, so stable for any dt.
    e + (a - e) * (-dt / tau).exp()
}

/// EMG amplitude (fraction of the MVC amplitude) that goes with activation a: the inverse of
/// Lloyd & Besier's a = (e^{Au} − 1)/(e^A − 1).
pub fn emg_amplitude(m: &Muscles, a: f64) -> f64 {
    let big_a = m.emg_shape;
    ((1.0 + a.clamp(0.0, 1.0) * (big_a.exp() - 1.0)).ln() / big_a).clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn force_velocity_has_its_landmarks() {
        assert!((force_velocity(0.0) - 1.0).abs() < 1e-3);
        assert!(force_velocity(-1.0) < 1e-3);
        assert!(force_velocity(1.0) > 1.7);
        assert!(force_velocity(-0.3) < force_velocity(-0.1));
    }

    #[test]
    fn emg_amplitude_inverts_the_activation_curve() {
        let m = Muscles::default();
        for a in [0.0, 0.1, 0.5, 1.0] {
            let u = emg_amplitude(&m, a);
            let back = ((m.emg_shape * u).exp() - 1.0) / (m.emg_shape.exp() - 1.0);
            assert!((back - a).abs() < 1e-12);
        }
    }

    #[test]
    fn a_stretch_resists_through_the_stretched_muscle_only() {
        let m = Muscles::default();
        for error in [-1.0, -0.2, -0.01, 0.0, 0.01, 0.2, 1.0] {
            for rate in [-3.0, 0.0, 3.0] {
                let (b, t) = impedance_factors(&m, error, rate);
                // Factors within [0, yield]: a muscle's torque is zero without its activation,
                // so extending against a push always takes the triceps.
                assert!((0.0..=m.short_range_yield).contains(&b) && (0.0..=m.short_range_yield).contains(&t));
            }
        }
        // Ahead in flexion: the triceps is stretched and pulls harder, the biceps less.
        let (b, t) = impedance_factors(&m, 0.02, 0.0);
        assert!(t > 1.0 && b < 1.0 && ((t - 1.0) - m.short_range_stiffness * 0.02).abs() < 1e-12);
        assert_eq!(impedance_factors(&m, 0.0, 0.0), (1.0, 1.0));
    }

    #[test]
    fn activation_rises_faster_than_it_falls() {
        let m = Muscles::default();
        let up = activation_step(&m, 0.0, 1.0, 0.01);
        let down = 1.0 - activation_step(&m, 1.0, 0.0, 0.01);
        assert!(up > down, "up {up}, down {down}");
    }
}
