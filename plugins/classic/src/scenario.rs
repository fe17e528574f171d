//! The original PILCO's cart-pole swing-up scenario as a learning problem: state layout,
//! tip-distance cost, RBF policy initialization, settings, and the success test of a real
//! trial.

use crate::cartpole::{CartPole, CartPoleParams};
use mtpilco_core::Result;
use mtpilco_core::cost::{AugmentedSaturatingCost, SaturatingCost};
use mtpilco_core::error::Validate;
use mtpilco_core::learn::session::Learner;
use mtpilco_core::learn::settings::LearningSettings;
use mtpilco_core::learn::settings::SessionConfig;
use mtpilco_core::learn::task::LearningTask;
use mtpilco_core::policy::EtaScaling;
use mtpilco_core::policy::{RbfPolicy, RbfPolicyData, Squash};
use mtpilco_core::rollout::propagate::StateLayout;
use mtpilco_core::system::{Trajectory, standard_normal};
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand::rngs::StdRng;

/// Everything a cart-pole learning session needs.
pub struct CartPoleScenario {
    pub system: CartPole,
    pub layout: StateLayout,
    pub cost: AugmentedSaturatingCost,
    pub policy: RbfPolicy,
    pub settings: LearningSettings,
    pub m0: DVector<f64>,
    pub s0: DMatrix<f64>,
    /// Cart target position (m).
    pub target_x: f64,
}

/// Number of RBF basis functions of the original's cart-pole policy.
pub const BASIS_FUNCTIONS: usize = 10;

impl CartPoleScenario {
    /// The original's settings: dt 0.1 s, horizon 4 s, 10 basis functions, |u| ≤ 10 N, cost
    /// width 0.25 on the tip distance to the upright target above `target_x`, sin/cos of θ.
    pub fn new(seed: u64, target_x: f64) -> Result<Self> {
        let params = CartPoleParams::default();
        let cost = tip_cost(&params, target_x)?;
        let m0 = DVector::zeros(4);
        let s0 = DMatrix::from_diagonal_element(4, 4, 0.01);
        let policy = swingup_policy(seed, BASIS_FUNCTIONS, &[], params.u_max, Squash::Sat)?;
        let session = SessionConfig {
            initial_trials: 1,
            iterations: 15,
            trial_steps: 40,
            horizon: 40,
            seed,
            ..Default::default()
        }
        .checked()?;
        let settings = LearningSettings { session, ..Default::default() };
        Ok(Self { system: CartPole { params }, layout: swingup_layout(), cost, policy, settings, m0, s0, target_x })
    }

    /// A single-task learner for this scenario (η = 1), borrowing the scenario's cost.
    pub fn learner(&self) -> Result<Learner<'_, RbfPolicy>> {
        let task = LearningTask::new("cartpole", DVector::from_element(1, 1.0), Box::new(self.system.clone()));
        Learner::new(
            self.settings.clone(),
            self.layout.clone(),
            &self.cost,
            &EtaScaling,
            self.policy.clone(),
            vec![task],
            self.m0.clone(),
            self.s0.clone(),
        )
    }

    /// Swing-up success of a real trial of the full length (see [`swung_up`]): a shorter
    /// trial (under a horizon schedule whose trials follow the horizon) never counts.
    pub fn success(&self, trial: &Trajectory) -> bool {
        trial.steps() >= self.settings.session.trial_steps && swung_up(trial, self.target_x)
    }
}

/// State [x, ẋ, θ̇, θ], augmented [x, ẋ, θ̇, θ, sin θ, cos θ]; the policy and the dynamics see
/// every entry but the raw angle.
pub fn swingup_layout() -> StateLayout {
    StateLayout {
        angles: vec![3],
        policy_inputs: vec![0, 1, 2, 4, 5],
        dynamics_inputs: vec![0, 1, 2, 4, 5],
        differences: vec![0, 1, 2, 3],
        control_copies: vec![],
        context: vec![],
    }
}

/// The saturating cost of width 0.25 on the distance of the pole tip to the upright target
/// above `target_x`.
pub fn tip_cost(params: &CartPoleParams, target_x: f64) -> Result<AugmentedSaturatingCost> {
    let l = params.length;
    // tip − target = C z − (target_x, l) = C (z − z*) with z* = (target_x, 0, 0, 0, 0, −1)
    let c = DMatrix::from_row_slice(2, 6, &[1.0, 0.0, 0.0, 0.0, l, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -l]);
    let z_star = DVector::from_vec(vec![target_x, 0.0, 0.0, 0.0, 0.0, -1.0]);
    Ok(AugmentedSaturatingCost { angles: vec![3], inner: SaturatingCost::new(c.transpose() * &c, 0.25, z_star)? })
}

/// The original's initial cart-pole RBF policy: `basis` centers drawn from the start
/// distribution (augmented), small random targets, length scales (1, 1, 1, 0.7, 0.7), the
/// force bounded by `squash` (the original's: its trigonometric saturation). With task inputs
/// (one list per training task), the policy also sees them: the centers take the tasks'
/// values in turn, with length scale 1.
pub fn swingup_policy(
    seed: u64,
    basis: usize,
    task_inputs: &[Vec<f64>],
    u_max: f64,
    squash: Squash,
) -> Result<RbfPolicy> {
    let start = |rng: &mut StdRng| {
        let x: Vec<f64> = (0..4).map(|_| 0.1 * standard_normal(rng)).collect();
        vec![x[0], x[1], x[2], x[3].sin(), x[3].cos()]
    };
    initial_rbf_policy(seed, basis, start, &[1.0, 1.0, 1.0, 0.7, 0.7], task_inputs, u_max, squash)
}

/// An RBF policy as the original initializes it: `basis` centers drawn by `start` (a policy
/// input from the start distribution), followed by the task inputs in turn; targets
/// 0.1·N(0, 1); length scales `ell`, 1 for the task inputs; outputs bounded by `squash`.
pub fn initial_rbf_policy(
    seed: u64,
    basis: usize,
    mut start: impl FnMut(&mut StdRng) -> Vec<f64>,
    ell: &[f64],
    task_inputs: &[Vec<f64>],
    u_max: f64,
    squash: Squash,
) -> Result<RbfPolicy> {
    let (d, e) = (ell.len(), task_inputs.first().map_or(0, Vec::len));
    let mut rng = StdRng::seed_from_u64(seed ^ 0x5eed_cafe);
    let mut centers = DMatrix::zeros(basis, d + e);
    for i in 0..basis {
        let task = task_inputs.get(i % task_inputs.len().max(1)).into_iter().flatten();
        for (k, v) in start(&mut rng).iter().chain(task).enumerate() {
            centers[(i, k)] = *v;
        }
    }
    let targets = DMatrix::from_fn(basis, 1, |_, _| 0.1 * standard_normal(&mut rng));
    let log_ell = DMatrix::from_iterator(d + e, 1, ell.iter().copied().chain(std::iter::repeat_n(1.0, e)).map(f64::ln));
    RbfPolicy::new(RbfPolicyData { log_ell, centers, targets, u_max: DVector::from_element(1, u_max), squash })
}

/// The cart-pole's initial policy drawn with `seed` and bounded by `squash`, its centers on
/// states of `trials` when given (see [`centers_on_trials`]): a session's first policy or a
/// fresh restart's.
pub fn drawn_swingup_policy(seed: u64, squash: Squash, trials: Option<&[Trajectory]>) -> Result<RbfPolicy> {
    let policy = swingup_policy(seed, BASIS_FUNCTIONS, &[], CartPoleParams::default().u_max, squash)?;
    match trials {
        None => Ok(policy),
        Some(trials) => centers_on_trials(&policy, &swingup_layout(), trials, seed),
    }
}

/// The policy with its centers moved onto states visited by `trials` (policy inputs of
/// randomly chosen steps), so that the basis functions cover where the system went rather
/// than only where it starts.
pub fn centers_on_trials(
    policy: &RbfPolicy,
    layout: &StateLayout,
    trials: &[Trajectory],
    seed: u64,
) -> Result<RbfPolicy> {
    let inputs: Vec<DVector<f64>> = trials
        .iter()
        .flat_map(|t| t.states.iter())
        .map(|x| mtpilco_core::model::data::policy_input(layout, &DVector::from_column_slice(x)))
        .collect();
    let mut data = policy.data().clone();
    let mut rng = StdRng::seed_from_u64(seed ^ 0xce27e5);
    data.centers = mtpilco_core::policy::centers_on(&inputs, data.centers.nrows(), &mut rng);
    RbfPolicy::new(data)
}

/// Swing-up success of a trial toward the target above `target_x`: during the whole last
/// 1.5 s the pole stays within 0.175 rad (10°) of upright and the cart within 0.25 m of the
/// target.
pub fn swung_up(trial: &Trajectory, target_x: f64) -> bool {
    let last = (1.5 / trial.dt).round() as usize;
    let n = trial.states.len();
    trial.states[n.saturating_sub(last)..].iter().all(|x| {
        let up = (x[3] - std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI);
        let dev = up.min(2.0 * std::f64::consts::PI - up);
        dev <= 0.175 && (x[0] - target_x).abs() <= 0.25
    })
}

/// The cart-pole swing-up as an experiment's problem (`type = "cartpole-swingup"`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CartPoleSwingUp {
    /// Cart position of the upright target (m).
    #[serde(default)]
    pub target_x: f64,
    /// Seed of the policy's initial centers and targets.
    #[serde(default = "one")]
    pub policy_seed: u64,
    /// Where the policy's basis functions start.
    #[serde(default)]
    pub centers: Centers,
    /// Control steps each random control of the initial trials is held for (1: the original's
    /// new draw every step).
    #[serde(default = "one_step")]
    pub explore_hold: usize,
}

fn one_step() -> usize {
    1
}

fn one() -> u64 {
    1
}

/// Where an RBF policy's basis functions start.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Centers {
    /// Drawn from the start distribution (the original).
    #[default]
    Start,
    /// On states of the initial random trials.
    Trials,
}

impl CartPoleSwingUp {
    fn scenario(&self) -> Result<CartPoleScenario> {
        CartPoleScenario::new(self.policy_seed, self.target_x)
    }
}

#[typetag::serde(name = "cartpole-swingup")]
impl mtpilco_core::learn::experiment::Problem for CartPoleSwingUp {
    fn validate(&self) -> Result<()> {
        if !(self.target_x.is_finite() && self.target_x.abs() <= 5.0) {
            return Err(mtpilco_core::Error::Invalid {
                what: "problem.target_x".into(),
                reason: format!("must be within [-5, 5] m, got {}", self.target_x),
            });
        }
        mtpilco_core::error::counts_in_range(&[("problem.explore_hold", self.explore_hold, 1, 40)])
    }
    fn layout(&self) -> StateLayout {
        self.scenario().expect("validated").layout
    }
    fn cost(&self) -> Result<Box<dyn mtpilco_core::cost::Cost>> {
        Ok(Box::new(self.scenario()?.cost))
    }
    fn parametrization(&self) -> Box<dyn mtpilco_core::policy::TaskParametrization> {
        Box::new(EtaScaling)
    }
    fn tasks(&self) -> Result<Vec<LearningTask>> {
        let sc = self.scenario()?;
        Ok(vec![LearningTask::new("cartpole", DVector::from_element(1, 1.0), Box::new(sc.system.clone()))])
    }
    fn explore(&self, _k: usize, rng: StdRng) -> Result<Box<dyn mtpilco_core::system::Controller>> {
        let u_max = DVector::from_element(1, CartPoleParams::default().u_max);
        Ok(Box::new(mtpilco_core::system::HeldRandomControls::new(u_max, self.explore_hold, rng)))
    }
    fn initial_policy(
        &self,
        tasks: &[LearningTask],
        _seed: u64,
    ) -> Result<Box<dyn mtpilco_core::policy::LearnablePolicy>> {
        self.fresh_policy(tasks, self.policy_seed)
    }
    fn fresh_policy(
        &self,
        tasks: &[LearningTask],
        seed: u64,
    ) -> Result<Box<dyn mtpilco_core::policy::LearnablePolicy>> {
        let trials = match self.centers {
            Centers::Start => None,
            Centers::Trials => Some(tasks[0].trials.as_slice()),
        };
        Ok(Box::new(drawn_swingup_policy(seed, Squash::Sat, trials)?))
    }
    fn start(&self, _tasks: &[LearningTask]) -> (DVector<f64>, DMatrix<f64>) {
        let sc = self.scenario().expect("validated");
        (sc.m0, sc.s0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A trial of `steps` steps with the pole at `angle` and the cart at `x` throughout.
    fn held(steps: usize, x: f64, angle: f64) -> Trajectory {
        Trajectory { states: vec![vec![x, 0.0, 0.0, angle]; steps + 1], controls: vec![vec![0.0]; steps], dt: 0.1 }
    }

    #[test]
    fn success_needs_the_pole_up_and_the_cart_near_the_target_for_the_last_1_5_s_of_a_full_trial() {
        let sc = CartPoleScenario::new(1, 0.0).unwrap();
        let pi = std::f64::consts::PI;
        assert!(sc.success(&held(40, 0.2, pi + 0.17)));
        assert!(sc.success(&held(40, 0.0, -pi)));
        assert!(!sc.success(&held(40, 0.3, pi)), "cart beyond 0.25 m");
        assert!(!sc.success(&held(40, 0.0, pi - 0.2)), "pole beyond 10°");
        // Upright for its whole length, but a 3 s trial is not the 4 s trial the test asks for.
        assert!(!sc.success(&held(30, 0.0, pi)));
        // One bad step in the last 1.5 s fails it; one before does not.
        let mut t = held(40, 0.0, pi);
        t.states[26][3] = 0.0;
        assert!(!sc.success(&t));
        t.states[26][3] = pi;
        t.states[24][3] = 0.0;
        assert!(sc.success(&t));
    }
}
