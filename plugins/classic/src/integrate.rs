//! Fixed-step RK4 over one control period with the control held constant, and the trial
//! loop every simulated system shares.

use mtpilco_core::system::{Controller, Trajectory, standard_normal};
use nalgebra::DVector;
use rand::rngs::StdRng;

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

/// The [`TrialSpec`] of a parameter struct with the fields `start_mean`, `start_std`,
/// `noise_std`, `dt`, `substeps` and `u_max` (every simulator's parameters have them).
#[macro_export]
macro_rules! trial_spec {
    ($p:expr) => {
        $crate::TrialSpec {
            start_mean: &$p.start_mean,
            start_std: &$p.start_std,
            noise_std: $p.noise_std,
            dt: $p.dt,
            substeps: $p.substeps,
            u_max: $p.u_max,
        }
    };
}

/// How a simulated trial runs: start distribution, noise, timing, control limit.
pub struct TrialSpec<'a> {
    pub start_mean: &'a [f64],
    pub start_std: &'a [f64],
    /// Standard deviation of the noise on every recorded state.
    pub noise_std: f64,
    pub dt: f64,
    pub substeps: usize,
    /// Commands are clipped to [−u_max, u_max].
    pub u_max: f64,
}

/// Runs `steps` control periods of `ode` from a start state drawn from the spec; the
/// controller sees the noisy measurements, the recorded trajectory holds them.
pub fn simulate(
    ode: &dyn Ode,
    spec: &TrialSpec,
    controller: &mut dyn Controller,
    steps: usize,
    rng: &mut StdRng,
) -> Trajectory {
    let d = spec.start_mean.len();
    let mut x = DVector::from_fn(d, |i, _| spec.start_mean[i] + spec.start_std[i] * standard_normal(rng));
    let observe = |x: &DVector<f64>, rng: &mut StdRng| -> Vec<f64> {
        x.iter().map(|v| v + spec.noise_std * standard_normal(rng)).collect()
    };
    let mut states = vec![observe(&x, rng)];
    let mut controls = Vec::with_capacity(steps);
    for t in 0..steps {
        let y = DVector::from_column_slice(&states[t]);
        let u = controller.control(t, &y).map(|v| v.clamp(-spec.u_max, spec.u_max));
        x = rk4_hold(ode, &x, &u, spec.dt, spec.substeps);
        controls.push(u.as_slice().to_vec());
        states.push(observe(&x, rng));
    }
    Trajectory { states, controls, dt: spec.dt }
}
