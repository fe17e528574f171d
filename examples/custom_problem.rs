//! A new plugin in one file: a damped point mass that must reach x = 1, as a system and an
//! experiment problem that a TOML config can name (`type = "point-mass"`), run durably by the
//! framework. The book's "Writing a plugin" chapter walks through it.
//!
//! `cargo run --release --example custom_problem`

// ANCHOR: system
use mtpilco::core::Result;
use mtpilco::core::cost::{Cost, SaturatingCost};
use mtpilco::core::learn::experiment::{Experiment, Problem, run_durable};
use mtpilco::core::learn::observer::Silent;
use mtpilco::core::learn::task::LearningTask;
use mtpilco::core::policy::{EtaScaling, LearnablePolicy, RbfPolicy, RbfPolicyData, Squash, TaskParametrization};
use mtpilco::core::rollout::propagate::StateLayout;
use mtpilco::core::system::{Controller, System, Trajectory, UniformRandomControls};
use nalgebra::{DMatrix, DVector};
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};

/// x'' = u − c·x', state [x, x'], control u ∈ [−1, 1], dt 0.1 s.
#[derive(Clone)]
struct PointMass {
    damping: f64,
}

impl System for PointMass {
    fn state_dim(&self) -> usize {
        2
    }
    fn control_dim(&self) -> usize {
        1
    }
    fn dt(&self) -> f64 {
        0.1
    }
    fn run_trial(&mut self, controller: &mut dyn Controller, steps: usize, _rng: &mut StdRng) -> Result<Trajectory> {
        let (mut x, mut v) = (0.0, 0.0);
        let mut states = vec![vec![x, v]];
        let mut controls = vec![];
        for k in 0..steps {
            let u = controller.control(k, &DVector::from_vec(vec![x, v]))[0].clamp(-1.0, 1.0);
            for _ in 0..10 {
                v += 0.01 * (u - self.damping * v);
                x += 0.01 * v;
            }
            states.push(vec![x, v]);
            controls.push(vec![u]);
        }
        Ok(Trajectory { states, controls, dt: 0.1 })
    }
}
// ANCHOR_END: system

// ANCHOR: problem
/// The problem a config names with `type = "point-mass"`.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PointMassProblem {
    damping: f64,
}

#[typetag::serde(name = "point-mass")]
impl Problem for PointMassProblem {
    fn validate(&self) -> Result<()> {
        if self.damping >= 0.0 {
            Ok(())
        } else {
            Err(mtpilco::core::Error::Invalid { what: "problem.damping".into(), reason: "must be ≥ 0".into() })
        }
    }
    fn layout(&self) -> StateLayout {
        StateLayout::plain(2)
    }
    fn cost(&self) -> Result<Box<dyn Cost>> {
        // Saturating cost on the distance to x = 1.
        let q = DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, 0.0]));
        Ok(Box::new(SaturatingCost::new(q, 0.5, DVector::from_vec(vec![1.0, 0.0]))?))
    }
    fn parametrization(&self) -> Box<dyn TaskParametrization> {
        Box::new(EtaScaling)
    }
    fn tasks(&self) -> Result<Vec<LearningTask>> {
        let system = Box::new(PointMass { damping: self.damping });
        Ok(vec![LearningTask::new("reach", DVector::from_element(1, 1.0), system)])
    }
    fn explore(&self, _k: usize, rng: StdRng) -> Result<Box<dyn Controller>> {
        Ok(Box::new(UniformRandomControls { u_max: DVector::from_element(1, 1.0), rng }))
    }
    fn initial_policy(&self, _tasks: &[LearningTask], _seed: u64) -> Result<Box<dyn LearnablePolicy>> {
        let n = 10;
        let policy = RbfPolicy::new(RbfPolicyData {
            log_ell: DMatrix::from_element(2, 1, 0.0),
            centers: DMatrix::from_fn(n, 2, |i, k| if k == 0 { i as f64 / n as f64 } else { 0.0 }),
            targets: DMatrix::zeros(n, 1),
            u_max: DVector::from_element(1, 1.0),
            squash: Squash::Sin,
        })?;
        Ok(Box::new(policy))
    }
    fn start(&self, _tasks: &[LearningTask]) -> (DVector<f64>, DMatrix<f64>) {
        (DVector::zeros(2), DMatrix::identity(2, 2) * 1e-4)
    }
}
// ANCHOR_END: problem

// ANCHOR: run
const CONFIG: &str = r#"
[problem]
type = "point-mass"
damping = 0.5

[session]
initial_trials = 1
iterations = 4
trial_steps = 30
horizon = 30
seed = 7

[optimizer]
type = "lbfgs"
max_iters = 50
"#;

fn main() -> anyhow::Result<()> {
    let experiment = Experiment::from_toml(CONFIG, "point-mass example")?;
    let dir = std::env::temp_dir().join("mtpilco-point-mass");
    let _ = std::fs::remove_dir_all(&dir);
    let (_policy, reports) = run_durable(&experiment, &dir, &mut Silent)?;
    for (i, r) in reports.iter().enumerate() {
        println!("iteration {i}: predicted {:.3}, real {:.3}", r.predicted_cost, r.trial_costs[0]);
    }
    println!("session folder: {}", dir.display());
    Ok(())
}
// ANCHOR_END: run
