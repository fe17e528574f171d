//! Multi-task cart-pole in the spirit of multi-task policy search: every training task swings
//! the pole up above another cart position, the target position is the task parameter η and
//! enters the policy as an input (u = π̄([x; η])), each task is scored by its own tip cost, and
//! the learned policy is tested on targets it never trained on.

use crate::cartpole::{CartPole, CartPoleParams};
use crate::scenario::{CartPoleScenario, swingup_layout, swingup_policy, swung_up, tip_cost};
use mtpilco_core::cost::Cost;
use mtpilco_core::error::{Error, Result};
use mtpilco_core::learn::experiment::Problem;
use mtpilco_core::learn::observer::Silent;
use mtpilco_core::learn::session::Learner;
use mtpilco_core::learn::settings::LearningSettings;
use mtpilco_core::learn::task::LearningTask;
use mtpilco_core::policy::{RbfPolicy, Squash, TaskInput, TaskOffset, TaskParametrization};
use mtpilco_core::rollout::propagate::StateLayout;
use mtpilco_core::system::{Controller, HeldRandomControls, System, Trajectory};
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand::rngs::StdRng;

/// The multi-target cart-pole swing-up (`type = "cartpole-targets"`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CartPoleTargets {
    /// Cart positions of the training targets (m), one task each.
    pub train_targets: Vec<f64>,
    /// RBF basis functions of the policy.
    #[serde(default = "default_basis")]
    pub basis_functions: usize,
    /// Seed of the policy's initial centers and targets.
    #[serde(default = "one")]
    pub policy_seed: u64,
    /// How the target reaches the policy.
    #[serde(default)]
    pub target_as: TargetAs,
    /// Control steps each random control of the initial trials is held for (1: a new draw
    /// every step).
    #[serde(default = "one_step")]
    pub explore_hold: usize,
    /// Variance (m²) of the cart position in the start distribution the policy is optimized
    /// from (the real trials still start as the original's, 0.01). Wider, it asks for a
    /// policy that swings up from cart positions between the training targets.
    #[serde(default = "original_start_var")]
    pub start_x_var: f64,
}

fn one_step() -> usize {
    1
}

fn original_start_var() -> f64 {
    0.01
}

/// How the target position reaches the policy.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TargetAs {
    /// An extra input, u = π̄([x; target]) (multi-task policy search): the policy learns how
    /// the target changes what to do.
    #[default]
    Input,
    /// An offset of the cart position, u = π̄(x − target, …): goal-relative coordinates, in
    /// which every target is the same task for a cart on a uniform rail.
    Offset,
}

fn default_basis() -> usize {
    20
}

fn one() -> u64 {
    1
}

/// Name of the task whose target is `x` (m).
pub fn target_name(x: f64) -> String {
    format!("target {x:.2} m")
}

impl CartPoleTargets {
    fn params() -> CartPoleParams {
        CartPoleParams::default()
    }

    /// A task swinging up above `target` (m), scored by its own tip cost.
    pub fn task(target: f64) -> Result<LearningTask> {
        let params = Self::params();
        let cost = tip_cost(&params, target)?;
        Ok(LearningTask::new(target_name(target), DVector::from_element(1, target), Box::new(CartPole { params }))
            .with_cost(Box::new(cost)))
    }
}

#[typetag::serde(name = "cartpole-targets")]
impl Problem for CartPoleTargets {
    fn validate(&self) -> Result<()> {
        if self.train_targets.is_empty() {
            return Err(Error::Invalid {
                what: "problem.train_targets".into(),
                reason: "needs at least one target".into(),
            });
        }
        for (i, t) in self.train_targets.iter().enumerate() {
            mtpilco_core::error::in_range(&format!("problem.train_targets[{i}]"), *t, -2.0, 2.0)?;
        }
        mtpilco_core::error::in_range("problem.start_x_var", self.start_x_var, 1e-4, 4.0)?;
        mtpilco_core::error::counts_in_range(&[
            ("problem.basis_functions", self.basis_functions, 1, 500),
            ("problem.explore_hold", self.explore_hold, 1, 40),
        ])
    }
    fn layout(&self) -> StateLayout {
        swingup_layout()
    }
    /// The cost of the first target; every task carries its own.
    fn cost(&self) -> Result<Box<dyn Cost>> {
        Ok(Box::new(tip_cost(&Self::params(), self.train_targets[0])?))
    }
    fn parametrization(&self) -> Box<dyn TaskParametrization> {
        match self.target_as {
            TargetAs::Input => Box::new(TaskInput),
            // policy input 0 is the cart position
            TargetAs::Offset => Box::new(TaskOffset { inputs: vec![0] }),
        }
    }
    fn tasks(&self) -> Result<Vec<LearningTask>> {
        self.train_targets.iter().map(|&t| Self::task(t)).collect()
    }
    fn explore(&self, _k: usize, rng: StdRng) -> Result<Box<dyn Controller>> {
        Ok(Box::new(HeldRandomControls::new(DVector::from_element(1, Self::params().u_max), self.explore_hold, rng)))
    }
    /// The swing-up policy's initialization; with offsets, the centers' cart positions are
    /// those of the start seen from each target in turn.
    fn initial_policy(
        &self,
        _tasks: &[LearningTask],
        _seed: u64,
    ) -> Result<Box<dyn mtpilco_core::policy::LearnablePolicy>> {
        let inputs: Vec<Vec<f64>> = self.train_targets.iter().map(|&t| vec![t]).collect();
        let u_max = Self::params().u_max;
        let policy = match self.target_as {
            TargetAs::Input => swingup_policy(self.policy_seed, self.basis_functions, &inputs, u_max, Squash::Sin),
            TargetAs::Offset => {
                let mut p =
                    swingup_policy(self.policy_seed, self.basis_functions, &[], u_max, Squash::Sin)?.data().clone();
                for i in 0..self.basis_functions {
                    p.centers[(i, 0)] -= self.train_targets[i % self.train_targets.len()];
                }
                RbfPolicy::new(p)
            }
        }?;
        Ok(Box::new(policy))
    }
    fn start(&self, _tasks: &[LearningTask]) -> (DVector<f64>, DMatrix<f64>) {
        (DVector::zeros(4), DMatrix::from_diagonal(&DVector::from_vec(vec![self.start_x_var, 0.01, 0.01, 0.01])))
    }
    /// The task toward target η (m), whichever training task `k` names.
    fn task_with(&self, _k: usize, eta: &DVector<f64>) -> Result<LearningTask> {
        mtpilco_core::error::check_dim("--eta of a cartpole-targets task (the target, m)", 1, eta.len())?;
        mtpilco_core::error::in_range("--eta", eta[0], -2.0, 2.0)?;
        Self::task(eta[0])
    }
}

/// The real cost of one trial toward `target`: Σ_t c(x_t), t = 1..H.
pub fn trial_cost(trial: &Trajectory, target: f64) -> Result<f64> {
    let cost = tip_cost(&CartPoleParams::default(), target)?;
    Ok(trial.states[1..].iter().map(|x| cost.instant(&DVector::from_column_slice(x))).sum())
}

/// How a policy did on one target over repeated trials.
#[derive(Clone, Debug, serde::Serialize)]
pub struct TargetResult {
    pub target: f64,
    /// Whether the target was among the policy's training targets.
    pub training: bool,
    pub mean_cost: f64,
    pub sd_cost: f64,
    /// Trials that met the swing-up success test.
    pub successes: usize,
    pub repetitions: usize,
}

/// Runs `repetitions` trials of `policy` toward `target` with `eta` (the task parameter the
/// policy is given) and summarizes their real costs.
pub fn test_target(
    policy: &dyn mtpilco_core::policy::Policy,
    parametrization: &dyn TaskParametrization,
    eta: &DVector<f64>,
    target: f64,
    repetitions: usize,
    rng: &mut StdRng,
) -> Result<TargetResult> {
    let layout = swingup_layout();
    let mut system = CartPole::default();
    let mut costs = Vec::with_capacity(repetitions);
    let mut successes = 0;
    for _ in 0..repetitions {
        let mut ctrl = |_: usize, x: &DVector<f64>| {
            parametrization.act(policy, eta, &mtpilco_core::model::data::policy_input(&layout, x))
        };
        let trial = system.run_trial(&mut ctrl, 40, rng)?;
        successes += usize::from(swung_up(&trial, target));
        costs.push(trial_cost(&trial, target)?);
    }
    let n = costs.len() as f64;
    let mean_cost = costs.iter().sum::<f64>() / n;
    let sd_cost = (costs.iter().map(|c| (c - mean_cost).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
    Ok(TargetResult { target, training: false, mean_cost, sd_cost, successes, repetitions })
}

/// Budgets of a multi-target comparison.
#[derive(Clone, Debug)]
pub struct ComparisonBudget {
    pub iterations: usize,
    pub repetitions: usize,
    pub settings: LearningSettings,
}

/// The multi-task policy against policies trained on each test target alone.
#[derive(Clone, Debug, serde::Serialize)]
pub struct TargetsComparison {
    pub train_targets: Vec<f64>,
    /// The multi-task policy on the training and the test targets.
    pub multi_task: Vec<TargetResult>,
    /// For each test target, a single-task policy trained on it (as in the swing-up bench).
    pub single_target: Vec<TargetResult>,
    pub multi_interaction_s: f64,
    pub single_interaction_s: f64,
    pub wall_s: f64,
}

/// Learns the multi-target policy on `problem.train_targets`, and a single-target policy for
/// every entry of `test_targets`, with the same budget; tests all of them on the test targets
/// (and the multi-task one on its training targets too).
pub fn compare_targets(
    problem: &CartPoleTargets,
    test_targets: &[f64],
    budget: &ComparisonBudget,
    seed: u64,
) -> Result<TargetsComparison> {
    problem.validate()?;
    let t0 = std::time::Instant::now();
    let mut settings = budget.settings.clone();
    settings.session = settings.session.change(|s| (s.iterations, s.seed) = (budget.iterations, seed))?;
    let cost = problem.cost()?;
    let par = problem.parametrization();
    let (m0, s0) = problem.start(&[]);
    let mut learner = Learner::new(
        settings.clone(),
        swingup_layout(),
        cost.as_ref(),
        par.as_ref(),
        problem.initial_policy(&[], seed)?,
        problem.tasks()?,
        m0,
        s0,
    )?;
    learner.initial_trials_with(&mut |k, _, rng| problem.explore(k, rng), &mut Silent)?;
    for it in 0..budget.iterations {
        learner.iterate(it, &mut Silent)?;
    }
    let mut rng = StdRng::seed_from_u64(seed ^ 0x7e57);
    let mut multi_task = Vec::new();
    for &target in problem.train_targets.iter().chain(test_targets) {
        let eta = DVector::from_element(1, target);
        let mut r = test_target(learner.policy(), par.as_ref(), &eta, target, budget.repetitions, &mut rng)?;
        r.training = problem.train_targets.contains(&target);
        multi_task.push(r);
    }
    let multi_interaction_s = learner.interaction_seconds();
    let mut single_target = Vec::new();
    let mut single_interaction_s = 0.0;
    for &target in test_targets {
        let mut sc = CartPoleScenario::new(problem.policy_seed, target)?;
        // Bounded by the sine, as the multi-target policy is (its figures were measured so).
        sc.policy = sc.policy.with_squash(Squash::Sin);
        sc.settings = budget.settings.clone();
        sc.settings.session = sc.settings.session.change(|s| (s.iterations, s.seed) = (budget.iterations, seed))?;
        let mut single = sc.learner()?;
        single.initial_trials_with(&mut |k, _, rng| problem.explore(k, rng), &mut Silent)?;
        for it in 0..budget.iterations {
            single.iterate(it, &mut Silent)?;
        }
        single_interaction_s = single.interaction_seconds();
        let eta = DVector::from_element(1, 1.0);
        let mut r = test_target(single.policy(), single.parametrization(), &eta, target, budget.repetitions, &mut rng)?;
        r.training = true;
        single_target.push(r);
    }
    Ok(TargetsComparison {
        train_targets: problem.train_targets.clone(),
        multi_task,
        single_target,
        multi_interaction_s,
        single_interaction_s,
        wall_s: t0.elapsed().as_secs_f64(),
    })
}
