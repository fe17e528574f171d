//! The original PILCO's pendulum swing-up as a learning problem (`type = "pendulum-swingup"`):
//! state [θ, θ̇] with sin/cos of θ, a saturating cost of width 0.5 on the distance of the tip
//! to the upright position, |u| ≤ 2.5 N m, an RBF policy, dt 0.1 s and 4 s trials.

use crate::pendulum::{Pendulum, PendulumParams};
use crate::scenario::initial_rbf_policy;
use mtpilco_core::cost::{AugmentedSaturatingCost, Cost, SaturatingCost};
use mtpilco_core::error::Result;
use mtpilco_core::learn::experiment::Problem;
use mtpilco_core::learn::task::LearningTask;
use mtpilco_core::policy::{EtaScaling, LearnablePolicy, Squash, TaskParametrization};
use mtpilco_core::rollout::propagate::StateLayout;
use mtpilco_core::system::{Controller, Trajectory, UniformRandomControls, standard_normal};
use nalgebra::{DMatrix, DVector};
use rand::rngs::StdRng;
use std::f64::consts::PI;

/// The pendulum swing-up problem.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PendulumSwingUp {
    /// RBF basis functions of the policy (the original: 100).
    #[serde(default = "hundred")]
    pub basis_functions: usize,
    /// Seed of the policy's initial centers and targets.
    #[serde(default = "one")]
    pub policy_seed: u64,
}

fn hundred() -> usize {
    100
}

fn one() -> u64 {
    1
}

/// State [θ, θ̇]; augmented [θ, θ̇, sin θ, cos θ]; the policy and the dynamics see θ̇, sin θ,
/// cos θ.
pub fn pendulum_layout() -> StateLayout {
    StateLayout {
        angles: vec![0],
        policy_inputs: vec![1, 2, 3],
        dynamics_inputs: vec![1, 2, 3],
        differences: vec![0, 1],
        control_copies: vec![],
        context: vec![],
    }
}

/// Width 0.5 on the distance of the tip (l sin θ, −l cos θ) to the upright position (0, l).
pub fn pendulum_cost(params: &PendulumParams) -> Result<AugmentedSaturatingCost> {
    let l = params.length;
    // tip − target = C (z − z*) with z* = (·, ·, 0, −1)
    let c = DMatrix::from_row_slice(2, 4, &[0.0, 0.0, l, 0.0, 0.0, 0.0, 0.0, -l]);
    let z_star = DVector::from_vec(vec![0.0, 0.0, 0.0, -1.0]);
    Ok(AugmentedSaturatingCost { angles: vec![0], inner: SaturatingCost::new(c.transpose() * &c, 0.5, z_star)? })
}

/// Swing-up success: during the whole last 1.5 s the pendulum stays within 0.175 rad (10°)
/// of upright.
pub fn pendulum_up(trial: &Trajectory) -> bool {
    let last = (1.5 / trial.dt).round() as usize;
    let n = trial.states.len();
    trial.states[n.saturating_sub(last)..].iter().all(|x| {
        let up = (x[0] - PI).rem_euclid(2.0 * PI);
        up.min(2.0 * PI - up) <= 0.175
    })
}

#[typetag::serde(name = "pendulum-swingup")]
impl Problem for PendulumSwingUp {
    fn validate(&self) -> Result<()> {
        mtpilco_core::error::counts_in_range(&[("problem.basis_functions", self.basis_functions, 1, 1000)])
    }
    fn layout(&self) -> StateLayout {
        pendulum_layout()
    }
    fn cost(&self) -> Result<Box<dyn Cost>> {
        Ok(Box::new(pendulum_cost(&PendulumParams::default())?))
    }
    fn parametrization(&self) -> Box<dyn TaskParametrization> {
        Box::new(EtaScaling)
    }
    fn tasks(&self) -> Result<Vec<LearningTask>> {
        Ok(vec![LearningTask::new("pendulum", DVector::from_element(1, 1.0), Box::new(Pendulum::default()))])
    }
    fn explore(&self, _k: usize, rng: StdRng) -> Result<Box<dyn Controller>> {
        Ok(Box::new(UniformRandomControls { u_max: DVector::from_element(1, PendulumParams::default().u_max), rng }))
    }
    /// Centers from the start distribution N(0, 0.1²) (augmented), length scales (1, 0.7, 0.7).
    fn initial_policy(&self, tasks: &[LearningTask], _seed: u64) -> Result<Box<dyn LearnablePolicy>> {
        self.fresh_policy(tasks, self.policy_seed)
    }
    fn fresh_policy(&self, _tasks: &[LearningTask], seed: u64) -> Result<Box<dyn LearnablePolicy>> {
        let start = |rng: &mut StdRng| {
            let (th, thd) = (0.1 * standard_normal(rng), 0.1 * standard_normal(rng));
            vec![thd, th.sin(), th.cos()]
        };
        let u_max = PendulumParams::default().u_max;
        Ok(Box::new(initial_rbf_policy(seed, self.basis_functions, start, &[1.0, 0.7, 0.7], &[], u_max, Squash::Sin)?))
    }
    fn start(&self, _tasks: &[LearningTask]) -> (DVector<f64>, DMatrix<f64>) {
        (DVector::zeros(2), DMatrix::from_diagonal_element(2, 2, 0.01))
    }
}
