//! An exploration defined outside core: a sine sweep (chirp) of the controls, named `chirp`
//! in an experiment's `[exploration]` table — a safe, repeatable excitation of the kind used
//! on hardware instead of white noise. Each initial trial gets its own phase from the
//! session's draw, so trials differ while the session stays reproducible.
//!
//! `cargo run --release --example custom_exploration` runs `examples/custom_exploration.toml`;
//! `cargo test --release --example custom_exploration` checks it.

mod common;

use mtpilco::core::learn::exploration::Exploration;
use mtpilco::core::system::Controller;
use mtpilco::core::{Error, Result};
use nalgebra::DVector;
use rand::Rng;
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};

// ANCHOR: exploration
/// u_i(k) = a_i sin(φ + 2π (f₀ k + (f₁ − f₀) k²/(2K))) over the K steps of a sweep from f₀ to f₁
/// cycles per control step, repeated.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Chirp {
    pub amplitude: Vec<f64>,
    pub start_cycles_per_step: f64,
    pub end_cycles_per_step: f64,
    /// Steps of one sweep (the trial's length is not known here).
    #[serde(default = "forty")]
    pub sweep_steps: usize,
}

fn forty() -> usize {
    40
}

fn invalid(field: &str, reason: String) -> Error {
    Error::Invalid { what: format!("exploration.{field}"), reason }
}

#[typetag::serde(name = "chirp")]
impl Exploration for Chirp {
    fn validate(&self, control_dim: usize) -> Result<()> {
        if self.amplitude.len() != control_dim {
            let reason = format!("has {} entries, the system takes {control_dim} controls", self.amplitude.len());
            return Err(invalid("amplitude", reason));
        }
        if let Some(a) = self.amplitude.iter().find(|a| !(a.is_finite() && **a > 0.0)) {
            return Err(invalid("amplitude", format!("must be positive, got {a}")));
        }
        for (field, f) in
            [("start_cycles_per_step", self.start_cycles_per_step), ("end_cycles_per_step", self.end_cycles_per_step)]
        {
            // Above half a cycle per step the samples alias.
            if !(f > 0.0 && f <= 0.5) {
                return Err(invalid(field, format!("must be within (0, 0.5], got {f}")));
            }
        }
        if self.sweep_steps == 0 {
            return Err(invalid("sweep_steps", "must be at least 1".into()));
        }
        Ok(())
    }

    fn controller(&self, _trial: usize, mut rng: StdRng) -> Box<dyn Controller> {
        let phase = rng.random::<f64>() * std::f64::consts::TAU;
        Box::new(ChirpControls { chirp: self.clone(), phase })
    }
}

struct ChirpControls {
    chirp: Chirp,
    phase: f64,
}

impl Controller for ChirpControls {
    fn control(&mut self, step: usize, _x: &DVector<f64>) -> DVector<f64> {
        let c = &self.chirp;
        let k = (step % c.sweep_steps) as f64;
        let (f0, f1, n) = (c.start_cycles_per_step, c.end_cycles_per_step, c.sweep_steps as f64);
        let angle = self.phase + std::f64::consts::TAU * (f0 * k + (f1 - f0) * k * k / (2.0 * n));
        DVector::from_iterator(c.amplitude.len(), c.amplitude.iter().map(|a| a * angle.sin()))
    }
}
// ANCHOR_END: exploration

const CONFIG: &str = include_str!("custom_exploration.toml");

fn main() -> anyhow::Result<()> {
    common::run(CONFIG, "examples/custom_exploration.toml", "mtpilco-custom-exploration")?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use mtpilco::core::learn::experiment::Experiment;

    /// The first controls of a trial are the sweep at some phase (its sine's two solutions).
    fn is_the_sweep(controls: &[f64]) -> bool {
        let sweep = |phase: f64, k: f64| 2.0 * (phase + std::f64::consts::TAU * (0.02 * k + 0.18 * k * k / 80.0)).sin();
        let first = (controls[0] / 2.0).clamp(-1.0, 1.0).asin();
        [first, std::f64::consts::PI - first]
            .iter()
            .any(|&phase| controls.iter().take(3).enumerate().all(|(k, u)| (u - sweep(phase, k as f64)).abs() < 1e-9))
    }

    #[test]
    fn the_initial_trial_of_its_toml_file_is_the_sweep() {
        let exp = common::experiment(CONFIG, "examples/custom_exploration.toml").unwrap();
        let (_, report) = common::first_iteration(&exp, |l| {
            let controls: Vec<f64> = l.tasks()[0].trials[0].controls.iter().map(|u| u[0]).collect();
            // Within the sweep's amplitude (and the pendulum's 2.5 N·m).
            assert!(controls.iter().all(|u| u.abs() <= 2.0 + 1e-12), "{controls:?}");
            assert!(is_the_sweep(&controls), "{controls:?}");
        });
        assert!(report.predicted_cost.is_finite());
        for (bad, want) in [
            (CONFIG.replace("amplitude = [2.0]", "amplitude = [2.0, 1.0]"), "exploration.amplitude"),
            (
                CONFIG.replace("end_cycles_per_step = 0.2", "end_cycles_per_step = 0.7"),
                "exploration.end_cycles_per_step",
            ),
        ] {
            let err = Experiment::from_toml(&bad, "bad").unwrap_err().to_string();
            assert!(err.contains(want), "expected `{want}` in: {err}");
        }
    }
}
