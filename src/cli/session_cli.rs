//! `mtpilco learn | resume | evaluate | plot | list`: generic experiments from TOML files.

use super::session_plots::{CostChart, PredictionChart};
use crate::core::learn::checkpoint::Checkpoint;
use crate::core::learn::experiment::{self, Experiment, POLICY_FILE};
use crate::core::learn::observer::{Observer, Silent, TrialWriter};
use crate::core::math::stats::mean_and_variance;
use crate::core::optim::Minimum;
use crate::core::output::plot::svg_and_png;
use crate::core::plugin::registry::Registry;
use crate::core::policy::{LearnablePolicy, TaskParametrization, policy_from_json};
use crate::core::system::{System, Trajectory};
use anyhow::{Context, Result, bail};
use nalgebra::DVector;
use std::path::{Path, PathBuf};

/// Progress of a session: trials and optimizations with the current predicted cost.
struct Progress {
    bar: indicatif::ProgressBar,
}

impl Observer for Progress {
    fn trial_done(&mut self, task: &str, index: usize, trial: &Trajectory) -> crate::core::Result<()> {
        self.bar.set_message(format!("trial {index} of {task} ({:.1} s)", trial.duration()));
        Ok(())
    }
    fn optimized(&mut self, iteration: usize, restart: usize, m: &Minimum) {
        self.bar.set_position(iteration as u64 + 1);
        let failed = if m.failed_probes > 0 { format!(", {} failed probes", m.failed_probes) } else { String::new() };
        self.bar.set_message(format!(
            "iteration {iteration}, restart {restart}: J = {:.4} ({} evaluations{failed})",
            m.value, m.evaluations
        ));
    }
    fn restart_failed(&mut self, iteration: usize, restart: usize, error: &crate::core::Error) {
        self.bar.println(format!("iteration {iteration}: restart {restart} could not run: {error}"));
    }
}

/// A config file, or the name of a bundled one (`mtpilco list` shows them).
fn read_experiment(config: &str, registry: &Registry) -> Result<Experiment> {
    let path = Path::new(config);
    if path.exists() {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {config}"))?;
        return Ok(Experiment::from_toml(&text, config)?);
    }
    if let Some((_, text)) = registry.config(config) {
        return Ok(Experiment::from_toml(text, &format!("bundled config {config}"))?);
    }
    let scenario = registry.plugins().iter().find_map(|p| p.scenarios().iter().find(|(n, _)| *n == config));
    match scenario {
        Some((_, command)) => bail!("{config} is a bundled scenario, not an experiment: run `{command}`"),
        None => bail!("{config}: neither a file nor a bundled experiment (see `mtpilco list`)"),
    }
}

/// The progress bar of the CLI: `len` steps of `unit`, hidden when `hidden`.
pub fn progress_bar(len: u64, unit: &str, hidden: bool) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len);
    if hidden {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let template = format!("{{elapsed:>4}} [{{bar:30}}] {{pos}}/{{len}} {unit}  {{msg}}");
    bar.set_style(indicatif::ProgressStyle::with_template(&template).expect("a valid template").progress_chars("=> "));
    bar
}

fn run(exp: &Experiment, dir: &Path, quiet: bool, json: bool) -> Result<()> {
    let bar = progress_bar(exp.session.iterations as u64, "iterations", quiet || json);
    let t0 = std::time::Instant::now();
    let (_, _) = experiment::run_durable(exp, dir, &mut Progress { bar: bar.clone() })?;
    bar.finish_and_clear();
    let log = experiment::read_log(dir)?;
    let summary = serde_json::json!({
        "session": dir.display().to_string(),
        "iterations": log.len(),
        "wall_s": t0.elapsed().as_secs_f64(),
        "last_trial_costs": log.last().map(|l| l.trial_costs.clone()),
        "last_predicted_cost": log.last().map(|l| l.predicted_cost),
    });
    if json {
        println!("{summary}");
    } else if !quiet {
        for l in &log {
            println!("iteration {:>3}: predicted {:.4}, real {:.4?}", l.iteration, l.predicted_cost, l.trial_costs);
        }
        println!("session in {} ({:.1} s this run)", dir.display(), t0.elapsed().as_secs_f64());
    }
    Ok(())
}

fn load_policy(dir: &Path) -> Result<Box<dyn LearnablePolicy>> {
    let path = dir.join(POLICY_FILE);
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("{}: the session has not finished", path.display()))?;
    let value = serde_json::from_str(&text).with_context(|| format!("{}", path.display()))?;
    policy_from_json(value).with_context(|| format!("{}", path.display()))
}

pub fn learn(config: &str, registry: &Registry, out: &Path, quiet: bool, json: bool) -> Result<()> {
    run(&read_experiment(config, registry)?, out, quiet, json)
}

pub fn resume(dir: &Path, quiet: bool, json: bool) -> Result<()> {
    run(&experiment::read_experiment(dir)?, dir, quiet, json)
}

/// What `mtpilco evaluate` reports: per trial its real cost and the state it ended in (the
/// last recorded state, as the sensors saw it), so that reaching a target can be read off.
#[derive(serde::Serialize)]
struct EvaluationReport {
    task: usize,
    name: String,
    eta: Vec<f64>,
    costs: Vec<f64>,
    mean_cost: f64,
    final_states: Vec<Vec<f64>>,
    final_state_mean: Vec<f64>,
    final_state_sd: Vec<f64>,
}

impl EvaluationReport {
    fn of(task: usize, evaluation: experiment::Evaluation) -> Self {
        let costs: Vec<f64> = evaluation.runs.iter().map(|r| r.1).collect();
        let final_states: Vec<Vec<f64>> = evaluation.runs.iter().filter_map(|r| r.0.states.last().cloned()).collect();
        let d = final_states.first().map_or(0, Vec::len);
        let entry = |i: usize| mean_and_variance(&final_states.iter().map(|x| x[i]).collect::<Vec<_>>());
        let (final_state_mean, final_state_sd) = (0..d).map(entry).map(|(m, v)| (m, v.sqrt())).unzip();
        Self {
            task,
            name: evaluation.task,
            eta: evaluation.eta.as_slice().to_vec(),
            mean_cost: costs.iter().sum::<f64>() / costs.len().max(1) as f64,
            costs,
            final_states,
            final_state_mean,
            final_state_sd,
        }
    }

    fn print(&self) {
        println!("task {} ({}, η {:?}): {} trials", self.task, self.name, self.eta, self.costs.len());
        for (i, (c, x)) in self.costs.iter().zip(&self.final_states).enumerate() {
            println!("  trial {i}: real cost {c:.4}, final state {x:.4?}");
        }
        println!(
            "mean real cost {:.4}; final state mean {:.4?}, sd {:.4?}",
            self.mean_cost, self.final_state_mean, self.final_state_sd
        );
    }
}

pub fn evaluate(
    dir: &Path,
    task: usize,
    eta: Option<Vec<f64>>,
    repetitions: usize,
    out: Option<&Path>,
    json: bool,
) -> Result<()> {
    let exp = experiment::read_experiment(dir)?;
    let policy = load_policy(dir)?;
    let eta = eta.map(DVector::from_vec);
    let mut observer: Box<dyn Observer> = match out {
        Some(dir) => Box::new(TrialWriter { dir: dir.to_path_buf(), export: true }),
        None => Box::new(Silent),
    };
    let seed = exp.session.seed ^ 0xe7a1;
    let evaluation = experiment::evaluate(&exp, &policy, task, eta.as_ref(), repetitions, seed, observer.as_mut())?;
    let report = EvaluationReport::of(task, evaluation);
    if let Some(out) = out {
        let text = serde_json::to_string_pretty(&report)?;
        crate::core::output::persist::write_durably(&out.join("evaluation.json"), text.as_bytes())?;
    }
    if json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        report.print();
    }
    Ok(())
}

/// The two files [`svg_and_png`] writes for `stem`.
fn both_files(stem: &Path) -> [PathBuf; 2] {
    ["svg", "png"].map(|ext| PathBuf::from(format!("{}.{ext}", stem.display())))
}

/// Plots a session into `<dir>/plots`; returns every file written (each figure as SVG and PNG).
pub fn plot(dir: &Path) -> Result<Vec<PathBuf>> {
    let exp = experiment::read_experiment(dir)?;
    let log = experiment::read_log(dir)?;
    let out = dir.join("plots");
    let mut written = vec![];
    svg_and_png(&out.join("costs"), (800, 500), &CostChart(&log))?;
    written.extend(both_files(&out.join("costs")));
    let checkpoint = Checkpoint::load(dir)?.context("the session has no checkpoint yet")?;
    let cost = exp.cost()?;
    let par = exp.parametrization()?;
    let (mut learner, _) = experiment::learner(&exp, cost.as_ref(), par.as_ref(), Some(&checkpoint), &mut Silent)?;
    learner.fit_models(&mut Silent)?;
    let policy = learner.policy().clone();
    let predictions = learner.predictions(&policy)?;
    for (task, prediction) in learner.tasks().iter().zip(&predictions) {
        let Some(trial) = task.trials.last() else { continue };
        let stem = out.join(format!("prediction-{}", crate::core::learn::task::file_safe(&task.name)));
        let chart =
            PredictionChart { title: format!("task {}: prediction vs last trial", task.name), prediction, trial };
        svg_and_png(&stem, (900, 220 * trial.states[0].len() as u32), &chart)?;
        written.extend(both_files(&stem));
    }
    Ok(written)
}

pub fn list(registry: &Registry, libraries: &[PathBuf]) -> Result<()> {
    println!("plugins:");
    for p in registry.plugins() {
        println!("  {} — {}", p.name(), p.description());
        for (name, what) in p.systems() {
            println!("    system  {name}: {what}");
        }
        for name in p.problems() {
            println!("    problem type = \"{name}\"");
        }
        for (name, _) in p.configs() {
            println!("    bundled config {name} (mtpilco learn {name})");
        }
        for (name, command) in p.scenarios() {
            println!("    bundled scenario {name} ({command})");
        }
    }
    // What this build registered (typetag), plugins included: the names a config can give.
    use crate::core::plugin::registry::registered;
    let points = [
        ("problems ([problem] type = …)", registered::<dyn crate::core::learn::experiment::Problem>()),
        ("costs ([cost] type = …)", registered::<dyn crate::core::learn::components::CostConfig>()),
        ("policies ([policy] type = …)", registered::<dyn crate::core::learn::components::PolicyConfig>()),
        ("saved policies (policy.json type)", registered::<dyn LearnablePolicy>()),
        ("task parametrizations ([parametrization] type = …)", registered::<dyn TaskParametrization>()),
        ("dynamics models ([model] type = …)", registered::<dyn crate::core::model::ModelLearner>()),
        ("optimizers ([optimizer] type = …)", registered::<dyn crate::core::optim::Optimizer>()),
        ("explorations ([exploration] type = …)", registered::<dyn crate::core::learn::exploration::Exploration>()),
    ];
    println!("registered components:");
    for (point, names) in points {
        println!("  {point}: {}", names.join(", "));
    }
    for path in libraries {
        let plugin = crate::core::plugin::dynamic::SystemPlugin::load(path)?;
        let sys = plugin.system(&serde_json::json!({}))?;
        println!(
            "loaded system {} from {}: state {}, control {} within ±{:?}, dt {} s",
            plugin.name(),
            path.display(),
            sys.state_dim(),
            sys.control_dim(),
            plugin.u_max(),
            sys.dt()
        );
    }
    Ok(())
}
