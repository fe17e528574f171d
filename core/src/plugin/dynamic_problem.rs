//! A learning problem on a system loaded at run time (`type = "dynamic-reach"`): drive the
//! library's system to a target state under a saturating cost, from one TOML file, so that a
//! driver built apart from mtpilco is learned on with `mtpilco learn`.

use crate::cost::{Cost, SaturatingCost};
use crate::error::{Error, Result, check_dim};
use crate::learn::experiment::Problem;
use crate::learn::task::LearningTask;
use crate::plugin::dynamic::SystemPlugin;
use crate::policy::{EtaScaling, LearnablePolicy, RbfPolicy, RbfPolicyData, TaskParametrization};
use crate::rollout::propagate::StateLayout;
use crate::system::{Controller, UniformRandomControls, standard_normal};
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand::rngs::StdRng;
use std::path::PathBuf;
use std::sync::Arc;

/// Reach `target` with the system of the library at `library`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DynamicReach {
    /// The shared library exporting `mtpilco_system_v2` (or `_v1`).
    pub library: PathBuf,
    /// The system's own settings, handed to the library as JSON.
    #[serde(default = "empty")]
    pub config: serde_json::Value,
    /// The target state.
    pub target: Vec<f64>,
    /// Diagonal of the cost's weight matrix (one per state entry).
    pub weights: Vec<f64>,
    /// Width of the saturating cost.
    #[serde(default = "half")]
    pub width: f64,
    /// RBF basis functions of the policy.
    #[serde(default = "twenty")]
    pub basis_functions: usize,
    /// Seed of the policy's initial centers and targets.
    #[serde(default = "one")]
    pub policy_seed: u64,
    /// The library, loaded once (validation, tasks, exploration and the policy all read the
    /// same table; a device behind it is opened by `create` only when a task needs it).
    #[serde(skip)]
    loaded: LoadedPlugin,
}

/// A problem's plugin once loaded; not part of the config (equal, cloned and printed as
/// nothing).
#[derive(Clone, Default)]
struct LoadedPlugin(std::sync::OnceLock<Arc<SystemPlugin>>);

impl PartialEq for LoadedPlugin {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl std::fmt::Debug for LoadedPlugin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("LoadedPlugin")
    }
}

fn empty() -> serde_json::Value {
    serde_json::Value::Object(Default::default())
}
fn half() -> f64 {
    0.5
}
fn twenty() -> usize {
    20
}
fn one() -> u64 {
    1
}

impl DynamicReach {
    fn plugin(&self) -> Result<Arc<SystemPlugin>> {
        if let Some(p) = self.loaded.0.get() {
            return Ok(p.clone());
        }
        let p = SystemPlugin::load(&self.library)
            .map_err(|e| Error::Invalid { what: "problem.library".into(), reason: e.to_string() })?;
        Ok(self.loaded.0.get_or_init(|| p).clone())
    }

    fn state_dim(&self) -> usize {
        self.target.len()
    }
}

#[typetag::serde(name = "dynamic-reach")]
impl Problem for DynamicReach {
    fn validate(&self) -> Result<()> {
        let d = self.plugin()?.state_dim();
        check_dim("problem.target (one entry per state of the plugin's system)", d, self.target.len())?;
        check_dim("problem.weights (one entry per state of the plugin's system)", d, self.weights.len())?;
        for (i, w) in self.weights.iter().enumerate() {
            crate::error::in_range(&format!("problem.weights[{i}]"), *w, 0.0, 1e6)?;
        }
        crate::error::in_range("problem.width", self.width, 1e-6, 1e6)?;
        crate::error::counts_in_range(&[("problem.basis_functions", self.basis_functions, 1, 1000)])
    }
    fn layout(&self) -> StateLayout {
        StateLayout::plain(self.state_dim())
    }
    fn cost(&self) -> Result<Box<dyn Cost>> {
        let w = DMatrix::from_diagonal(&DVector::from_column_slice(&self.weights));
        Ok(Box::new(SaturatingCost::new(w, self.width, DVector::from_column_slice(&self.target))?))
    }
    fn parametrization(&self) -> Box<dyn TaskParametrization> {
        Box::new(EtaScaling)
    }
    fn tasks(&self) -> Result<Vec<LearningTask>> {
        let plugin = self.plugin()?;
        let name = plugin.name().to_string();
        Ok(vec![LearningTask::new(name, DVector::from_element(1, 1.0), Box::new(plugin.system(&self.config)?))])
    }
    /// Uniform controls within the plugin's bounds.
    fn explore(&self, _k: usize, rng: StdRng) -> Result<Box<dyn Controller>> {
        let u_max = DVector::from_column_slice(self.plugin()?.u_max());
        Ok(Box::new(UniformRandomControls { u_max, rng }))
    }
    /// Centers on visited states, length scales at the states' spreads or their distance to
    /// the target, whichever is larger, small targets.
    fn initial_policy(&self, tasks: &[LearningTask], _seed: u64) -> Result<Box<dyn LearnablePolicy>> {
        let states = crate::learn::experiment::visited_states(tasks);
        let (n, d) = (states.len().max(1) as f64, self.state_dim());
        let mean = states.iter().fold(DVector::zeros(d), |a, x| a + x) / n;
        let sd = states.iter().fold(DVector::zeros(d), |a, x| a + (x - &mean).map(|v| v * v)) / n;
        let mut rng = StdRng::seed_from_u64(self.policy_seed ^ 0x706f_6c69_6379);
        let centers = crate::policy::centers_on(&states, self.basis_functions, &mut rng);
        let targets = DMatrix::from_fn(self.basis_functions, 1, |_, _| 0.1 * standard_normal(&mut rng));
        // Wide enough to reach from the visited states to the target.
        let log_ell = DMatrix::from_fn(d, 1, |k, _| sd[k].sqrt().max((self.target[k] - mean[k]).abs()).max(1e-3).ln());
        let u_max = DVector::from_vec(self.plugin()?.u_max().to_vec());
        Ok(Box::new(RbfPolicy::new(RbfPolicyData { log_ell, centers, targets, u_max, squash: Default::default() })?))
    }
    fn start(&self, tasks: &[LearningTask]) -> (DVector<f64>, DMatrix<f64>) {
        crate::learn::experiment::start_distribution(tasks)
    }
}
