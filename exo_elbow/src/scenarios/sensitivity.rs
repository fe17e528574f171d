//! Whether a fitted dynamics model knows what the pressure does: its predicted answer to a
//! pressure change against the simulator's.

use crate::scenarios::scenario::{ScenarioConfig, TaskSpec};
use crate::trial::STEPS;
use crate::user::sim::ExoSim;
use mtpilco_core::Result;
use mtpilco_core::rollout::propagate::{StateLayout, context_values};
use mtpilco_core::system::{System, Trajectory};
use nalgebra::DVector;
use rand::SeedableRng;
use rand::rngs::StdRng;
use serde::Serialize;

/// A fitted model's answer to a pressure change against the simulator's.
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct ControlSensitivity {
    /// Mean over the steps of a trial of the change of E_b over the next two steps (%MVC).
    pub model_pct: f64,
    pub simulator_pct: f64,
}

impl ControlSensitivity {
    /// Model over simulator: 1 = the model knows what pressure does (the acceptance wants
    /// ≥ 0.5: the same sign and at least half the size).
    pub fn ratio(&self) -> f64 {
        self.model_pct / self.simulator_pct
    }
}

/// For each step k of an unassisted trial of `task` (a fresh user), the change of E_b over the
/// next two steps when the pressure of step k alone is `du` MPa instead of 0: by the
/// simulator (the same noise with and without), and by `model` (its predicted means, two
/// steps, the model state's previous pressure following the control when the scenario keeps
/// it, each entry a change or a level as `layout` says, the layout's context inputs read from
/// the task parameter `eta` and the step). Both averaged over the steps.
pub fn control_sensitivity(
    config: &ScenarioConfig,
    task: &TaskSpec,
    model: &mtpilco_core::gp::GpPosterior,
    layout: &StateLayout,
    eta: &[f64],
    du: f64,
) -> Result<ControlSensitivity> {
    let params = config.user_params()?;
    let with_previous = config.model_previous_pressure;
    let trial = |k_on: Option<usize>| -> Result<Trajectory> {
        let mut sim = ExoSim::new(params.clone(), task.exo_task(), config.seed)?;
        sim.previous_control_in_state = with_previous;
        let mut c = move |k: usize, _: &DVector<f64>| DVector::from_element(1, if Some(k) == k_on { du } else { 0.0 });
        sim.run_trial(&mut c, STEPS, &mut StdRng::seed_from_u64(config.seed ^ 0x5e75))
    };
    let base = trial(None)?;
    // Two model steps from x_k with controls (u_k, 0): the predicted E_b at k + 2.
    let predict = |x: &[f64], u: f64, k: usize| -> f64 {
        let step = |x: &[f64], u: f64, t: usize| -> Vec<f64> {
            let mut input = x.to_vec();
            input.push(u);
            input.extend(context_values(layout, eta, t));
            let (m, _) = model.predict(&DVector::from_vec(input));
            let mut next: Vec<f64> =
                (0..4).map(|d| if layout.differences.contains(&d) { x[d] + m[d] } else { m[d] }).collect();
            if with_previous {
                next.push(u);
            }
            next
        };
        step(&step(x, u, k), 0.0, k + 1)[2]
    };
    let (mut m, mut s) = (0.0, 0.0);
    let steps = STEPS - 1;
    for k in 0..steps {
        let x = &base.states[k];
        m += 100.0 * (predict(x, du, k) - predict(x, 0.0, k)) / steps as f64;
        let on = trial(Some(k))?;
        let end = (k + 2).min(STEPS);
        s += 100.0 * (on.states[end][2] - base.states[end][2]) / steps as f64;
    }
    Ok(ControlSensitivity { model_pct: m, simulator_pct: s })
}
