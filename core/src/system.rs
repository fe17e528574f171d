//! Systems that run trials: simulators and hardware drivers alike.

use crate::error::Result;
use nalgebra::DVector;
use rand::Rng;
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};

/// One trial: states x_0..x_T and the controls u_0..u_{T−1} applied at the control period.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// x_0..x_T.
    pub states: Vec<Vec<f64>>,
    /// u_0..u_{T−1}.
    pub controls: Vec<Vec<f64>>,
    /// Control period (s).
    pub dt: f64,
}

impl Trajectory {
    /// Number of control steps T.
    pub fn steps(&self) -> usize {
        self.controls.len()
    }

    /// Seconds of interaction the trial took.
    pub fn duration(&self) -> f64 {
        self.steps() as f64 * self.dt
    }

    /// State t as a vector.
    pub fn state(&self, t: usize) -> DVector<f64> {
        DVector::from_column_slice(&self.states[t])
    }

    /// Control t as a vector.
    pub fn control(&self, t: usize) -> DVector<f64> {
        DVector::from_column_slice(&self.controls[t])
    }
}

/// Chooses the control at each step of a real trial.
pub trait Controller {
    /// The control at step `step` in state `x`.
    fn control(&mut self, step: usize, x: &DVector<f64>) -> DVector<f64>;
}

impl<F: FnMut(usize, &DVector<f64>) -> DVector<f64>> Controller for F {
    fn control(&mut self, step: usize, x: &DVector<f64>) -> DVector<f64> {
        self(step, x)
    }
}

/// Something that runs trials of a task: a simulator, or a hardware driver in real time.
pub trait System: Send {
    /// State dimension.
    fn state_dim(&self) -> usize;
    /// Control dimension.
    fn control_dim(&self) -> usize;
    /// Control period (s).
    fn dt(&self) -> f64;
    /// Runs one trial of `steps` control periods; randomness (start state, noise) from `rng`.
    fn run_trial(&mut self, controller: &mut dyn Controller, steps: usize, rng: &mut StdRng) -> Result<Trajectory>;
    /// What the system carries from one trial to the next (a simulated user's adaptation),
    /// for checkpoints; `None` for a system without memory.
    fn memory(&self) -> Option<serde_json::Value> {
        None
    }
    /// Restores what [`System::memory`] returned.
    fn restore_memory(&mut self, _memory: &serde_json::Value) -> Result<()> {
        Ok(())
    }
}

/// A standard normal sample (Box–Muller), so that systems need no extra dependency.
pub fn standard_normal(rng: &mut StdRng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// Controls drawn uniformly in [−u_max, u_max] at every step: the usual exploration of the
/// first trials.
pub struct UniformRandomControls {
    pub u_max: DVector<f64>,
    pub rng: StdRng,
}

impl Controller for UniformRandomControls {
    fn control(&mut self, _step: usize, _x: &DVector<f64>) -> DVector<f64> {
        self.u_max.map(|u| u * (2.0 * self.rng.random::<f64>() - 1.0))
    }
}

/// Uniform random controls, each held for `hold_steps` control steps: slower pushes that move
/// a system farther from its start than a new draw every step (which mostly cancel), so the
/// first model sees more of the state space. With `hold_steps = 1` these are exactly
/// [`UniformRandomControls`].
pub struct HeldRandomControls {
    draw: UniformRandomControls,
    hold_steps: usize,
    current: DVector<f64>,
}

impl HeldRandomControls {
    pub fn new(u_max: DVector<f64>, hold_steps: usize, rng: StdRng) -> Self {
        let current = DVector::zeros(u_max.len());
        Self { draw: UniformRandomControls { u_max, rng }, hold_steps: hold_steps.max(1), current }
    }
}

impl Controller for HeldRandomControls {
    fn control(&mut self, step: usize, x: &DVector<f64>) -> DVector<f64> {
        if step.is_multiple_of(self.hold_steps) {
            self.current = self.draw.control(step, x);
        }
        self.current.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn held_random_controls_hold_each_draw_and_reduce_to_uniform_ones() {
        let u_max = DVector::from_vec(vec![10.0, 2.0]);
        let x = DVector::zeros(1);
        let mut held = HeldRandomControls::new(u_max.clone(), 3, StdRng::seed_from_u64(7));
        let u: Vec<DVector<f64>> = (0..9).map(|t| held.control(t, &x)).collect();
        for t in 0..9 {
            assert_eq!(u[t], u[t - t % 3], "step {t}");
            assert!(u[t][0].abs() <= 10.0 && u[t][1].abs() <= 2.0);
        }
        assert_ne!(u[0], u[3]);
        let mut every = HeldRandomControls::new(u_max.clone(), 1, StdRng::seed_from_u64(7));
        let mut uniform = UniformRandomControls { u_max, rng: StdRng::seed_from_u64(7) };
        for t in 0..5 {
            assert_eq!(every.control(t, &x), uniform.control(t, &x));
        }
    }
}
