//! The book's robot tutorial: a carriage on a rail that moves a load to a stop, learned with
//! multi-task PILCO on two loads and evaluated on loads it never carried. A binary of its own
//! that runs mtpilco's command line with this plugin added, so every subcommand (`learn`,
//! `plot`, `evaluate`, `list`) knows the `carriage` problem.

mod cost;
mod rig;
mod scaling;

// ANCHOR: system
use mtpilco::core::cost::{Cost, SaturatingCost};
use mtpilco::core::error::{counts_in_range, in_range};
use mtpilco::core::learn::experiment::{Problem, start_distribution, visited_states};
use mtpilco::core::learn::task::LearningTask;
use mtpilco::core::policy::{EtaScaling, LearnablePolicy, RbfPolicy, RbfPolicyData, TaskParametrization, centers_on};
use mtpilco::core::rollout::propagate::StateLayout;
use mtpilco::core::system::{Controller, HeldRandomControls, System, Trajectory, standard_normal};
use mtpilco::core::{Error, Result};
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};

/// Control period (s) and integration steps per period.
const DT: f64 = 0.1;
const SUBSTEPS: usize = 10;

/// A carriage with its load, `mass` kg in all, on a horizontal rail with viscous `friction`
/// (N·s/m), pushed by a motor's force within ±`force_limit` N. State [x, ẋ] (m, m/s),
/// measured with sensor noise of standard deviations `sensor_sd`.
#[derive(Clone, Debug)]
struct Carriage {
    mass: f64,
    friction: f64,
    force_limit: f64,
    sensor_sd: [f64; 2],
}

impl System for Carriage {
    fn state_dim(&self) -> usize {
        2
    }
    fn control_dim(&self) -> usize {
        1
    }
    fn dt(&self) -> f64 {
        DT
    }
    /// Every trial starts at rest at x = 0; the force is held over each period. The
    /// controller and the recorded trial see what the sensors measure.
    fn run_trial(&mut self, controller: &mut dyn Controller, steps: usize, rng: &mut StdRng) -> Result<Trajectory> {
        let (mut x, mut v) = (0.0, 0.0);
        let sd = self.sensor_sd;
        let mut measure = |x: f64, v: f64| vec![x + sd[0] * standard_normal(rng), v + sd[1] * standard_normal(rng)];
        let mut states = vec![measure(x, v)];
        let mut controls = vec![];
        for k in 0..steps {
            let requested = controller.control(k, &DVector::from_column_slice(&states[k]))[0];
            // Whatever the policy computes, the motor gets a force within its limits.
            let u = if requested.is_finite() { requested.clamp(-self.force_limit, self.force_limit) } else { 0.0 };
            let h = DT / SUBSTEPS as f64;
            for _ in 0..SUBSTEPS {
                v += h * (u - self.friction * v) / self.mass;
                x += h * v;
            }
            states.push(measure(x, v));
            controls.push(vec![u]);
        }
        Ok(Trajectory { states, controls, dt: DT })
    }
}
// ANCHOR_END: system

// ANCHOR: problem
/// `[problem] type = "carriage"`: bring the carriage to rest at `target` m, for each of the
/// training `loads` (kg, carriage included). The task parameter is η = load /
/// `reference_load`, and the policy's force is η·π̄(x): twice the load, twice the force.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CarriageProblem {
    loads: Vec<f64>,
    reference_load: f64,
    target: f64,
    friction: f64,
    /// Largest force per kg of load (N/kg).
    force_per_kg: f64,
    /// Standard deviations of the position and velocity sensors (m, m/s).
    sensor_sd: [f64; 2],
    basis_functions: usize,
    /// The carriage on a rig in real time instead of the simulator (the chapter on your own
    /// robot on hardware).
    #[serde(default)]
    rig: Option<rig::RigSettings>,
}

impl CarriageProblem {
    fn carriage(&self, mass: f64) -> Box<dyn System> {
        let force_limit = self.force_per_kg * mass;
        match &self.rig {
            None => Box::new(Carriage { mass, friction: self.friction, force_limit, sensor_sd: self.sensor_sd }),
            Some(settings) => Box::new(self.on_rig(mass, settings.clone())),
        }
    }
    fn task(&self, mass: f64) -> LearningTask {
        let eta = DVector::from_element(1, mass / self.reference_load);
        LearningTask::new(format!("{mass} kg"), eta, self.carriage(mass))
    }
}

#[typetag::serde(name = "carriage")]
impl Problem for CarriageProblem {
    /// Errors name the field, as `problem.<field>`.
    fn validate(&self) -> Result<()> {
        if self.loads.is_empty() {
            return Err(Error::Invalid { what: "problem.loads".into(), reason: "needs at least one load".into() });
        }
        for (i, m) in self.loads.iter().enumerate() {
            in_range(&format!("problem.loads[{i}]"), *m, 0.01, 1000.0)?;
        }
        in_range("problem.reference_load", self.reference_load, 0.01, 1000.0)?;
        in_range("problem.target", self.target, 0.01, 10.0)?;
        in_range("problem.friction", self.friction, 0.0, 1000.0)?;
        in_range("problem.force_per_kg", self.force_per_kg, 0.01, 1000.0)?;
        in_range("problem.sensor_sd[0]", self.sensor_sd[0], 0.0, 1.0)?;
        in_range("problem.sensor_sd[1]", self.sensor_sd[1], 0.0, 10.0)?;
        counts_in_range(&[("problem.basis_functions", self.basis_functions, 1, 1000)])
    }
    fn layout(&self) -> StateLayout {
        StateLayout::plain(2)
    }
    /// 1 − exp(−d²/(2·0.25²)) on the distance to the target at rest (velocity weighted 0.1).
    fn cost(&self) -> Result<Box<dyn Cost>> {
        let weights = DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, 0.1]));
        Ok(Box::new(SaturatingCost::new(weights, 0.25, DVector::from_vec(vec![self.target, 0.0]))?))
    }
    fn parametrization(&self) -> Box<dyn TaskParametrization> {
        Box::new(EtaScaling)
    }
    fn tasks(&self) -> Result<Vec<LearningTask>> {
        Ok(self.loads.iter().map(|&m| self.task(m)).collect())
    }
    /// An unseen load: the one η says.
    fn task_with(&self, _k: usize, eta: &DVector<f64>) -> Result<LearningTask> {
        Ok(self.task(eta[0] * self.reference_load))
    }
    /// Random forces within the load's limits, each held for 0.3 s so the carriage travels.
    fn explore(&self, k: usize, rng: StdRng) -> Result<Box<dyn Controller>> {
        let limit = self.force_per_kg * self.loads[k];
        Ok(Box::new(HeldRandomControls::new(DVector::from_element(1, limit), 3, rng)))
    }
    /// Basis functions centred on visited states, wide enough to reach the target, with
    /// bounds ±force_per_kg·reference_load (η scales them per task).
    fn initial_policy(&self, tasks: &[LearningTask], seed: u64) -> Result<Box<dyn LearnablePolicy>> {
        let states = visited_states(tasks);
        let mut rng = StdRng::seed_from_u64(seed);
        let policy = RbfPolicy::new(RbfPolicyData {
            log_ell: DMatrix::from_column_slice(2, 1, &[self.target.ln(), 0.0]),
            centers: centers_on(&states, self.basis_functions, &mut rng),
            targets: DMatrix::zeros(self.basis_functions, 1),
            u_max: DVector::from_element(1, self.force_per_kg * self.reference_load),
            squash: Default::default(),
        })?;
        Ok(Box::new(policy))
    }
    fn start(&self, tasks: &[LearningTask]) -> (DVector<f64>, DMatrix<f64>) {
        start_distribution(tasks)
    }
}
// ANCHOR_END: problem

// ANCHOR: on-rig
impl CarriageProblem {
    /// The task's carriage on a rig. Here the rig is simulated in real time; a lab's driver
    /// of its own rig goes where `SimulatedRig` is.
    fn on_rig(&self, mass: f64, settings: rig::RigSettings) -> rig::RigSystem {
        let rig = rig::SimulatedRig {
            mass,
            friction: self.friction,
            sensor_sd: self.sensor_sd,
            state: [0.0, 0.0],
            force: 0.0,
            last: None,
            noise: StdRng::seed_from_u64(mass.to_bits()),
        };
        let supervisor = rig::Supervisor { force_limit: self.force_per_kg * mass, mass, period: DT, settings };
        rig::RigSystem { rig: Box::new(rig), supervisor, task: format!("{mass} kg"), dt: DT, trials: 0 }
    }
}
// ANCHOR_END: on-rig

// ANCHOR: plugin
/// What `mtpilco list` shows of this crate.
struct CarriagePlugin;

impl mtpilco::core::plugin::registry::Plugin for CarriagePlugin {
    fn name(&self) -> &'static str {
        "carriage"
    }
    fn description(&self) -> &'static str {
        "a carriage moving loads on a rail (the book's tutorial)"
    }
    fn problems(&self) -> &'static [&'static str] {
        &["carriage"]
    }
    fn systems(&self) -> &'static [(&'static str, &'static str)] {
        &[("carriage", "carriage and load on a rail [x, ẋ], force within ±force_per_kg·load, dt 0.1 s")]
    }
    fn configs(&self) -> &'static [(&'static str, &'static str)] {
        &[("carriage", include_str!("../carriage.toml")), ("carriage-rig", include_str!("../carriage-rig.toml"))]
    }
}

/// mtpilco's command line, with the bundled plugins and this one. A failed command prints its
/// error and exits 1.
fn main() -> std::process::ExitCode {
    let mut registry = mtpilco::registry();
    if let Err(e) = registry.register(&CarriagePlugin) {
        eprintln!("Error: {e}");
        return std::process::ExitCode::FAILURE;
    }
    mtpilco::cli::run(registry)
}
// ANCHOR_END: plugin
