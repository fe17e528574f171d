//! A whole scenario: every method's strategy learned and tested on every task, the results
//! written as they come; and a learned strategy tested on any task and user.

use crate::reports::report::{write_json, write_outputs, write_text};
use crate::scenarios::experiment::{TaskTest, learn_strategy, test_on_task, test_seed, test_strategy};
use crate::scenarios::results::{MethodResult, Results, Stat, TaskResult};
use crate::scenarios::scenario::{ScenarioConfig, TaskVariable};
use mtpilco_core::error::Checked;
use mtpilco_core::learn::task::file_safe;
use mtpilco_core::{Error, Result};
use std::path::Path;

/// Learns every method's strategy and tests it on every task; trials, strategies, results
/// and charts go to `out`. `progress` hears one line per finished step.
pub fn reproduce(config: &Checked<ScenarioConfig>, out: &Path, progress: &mut dyn FnMut(&str)) -> Result<Results> {
    let t0 = std::time::Instant::now();
    let io = |what: &str, e: std::io::Error| Error::Invalid { what: what.to_string(), reason: e.to_string() };
    std::fs::create_dir_all(out).map_err(|e| io(&out.display().to_string(), e))?;
    // A folder of another experiment is refused before anything in it is written; the
    // config is written last, once every session in the folder has agreed with it (each
    // session refuses a folder of another experiment), so that `evaluate` and `frontier`
    // never read a config beside results it did not make.
    check_folder(config, out)?;
    let mut methods = vec![];
    for method in config.methods() {
        let strategy = learn_strategy(config, &method, Some(out))?;
        let name = strategy.method.clone();
        write_json(&out.join(format!("{}.strategy.json", file_safe(&name))), &strategy)?;
        progress(&format!(
            "{name}: learned with {:.0} s of interaction (session costs {:?}, chose {})",
            strategy.interaction_s, strategy.session_costs, strategy.chosen_session
        ));
        let training = method.training_tasks(config);
        let mut tasks = vec![];
        for (index, (spec, is_train)) in config.all_tasks().into_iter().enumerate() {
            let eta = method.eta(&spec);
            let test = test_on_task(config, &spec, index, &mut strategy.controller(eta))?;
            let learned_here = is_train && training.iter().any(|&k| config.train[k].name == spec.name);
            tasks.push(task_result(config, &spec, eta, learned_here, &test));
            let stem = format!("{}--{}", file_safe(&name), file_safe(&spec.name));
            write_json(&out.join("tests").join(format!("{stem}.json")), &test)?;
            let title = format!("{name} on {} (η = {eta})", spec.name);
            mtpilco_core::output::plot::svg_and_png(
                &out.join("plots").join(stem),
                (900, 900),
                &crate::reports::plots::Chart::Trials(&title, &test),
            )?;
        }
        methods.push(MethodResult {
            name,
            interaction_s: strategy.interaction_s,
            accumulated_cost: strategy.accumulated_cost,
            session_costs: strategy.session_costs.clone(),
            chosen_session: strategy.chosen_session,
            tasks,
            sensitivity: strategy.sensitivity.clone(),
        });
    }
    let results = Results {
        scenario: config.name.clone(),
        seed: config.seed,
        user: config.user.clone(),
        wall_s: t0.elapsed().as_secs_f64(),
        methods,
    };
    write_outputs(&results, out)?;
    claim_folder(config, out)?;
    Ok(results)
}

fn task_result(
    config: &ScenarioConfig,
    spec: &crate::scenarios::scenario::TaskSpec,
    eta: f64,
    training: bool,
    t: &TaskTest,
) -> TaskResult {
    TaskResult {
        name: spec.name.clone(),
        eta,
        load_kg: (config.task_variable == TaskVariable::Load).then_some(spec.load_kg),
        amplitude_rad: (config.task_variable == TaskVariable::Amplitude).then_some(spec.amplitude_rad),
        training,
        biceps_mvc: Stat::of(&t.biceps_pct),
        triceps_mvc: Stat::of(&t.triceps_pct),
        max_tracking_error_pct: t.max_tracking_error_pct,
        mean_cost: t.costs.iter().sum::<f64>() / t.costs.len().max(1) as f64,
    }
}

/// Writes `config` to `<out>/config.toml`, refusing a folder that holds another experiment
/// (its checkpoints would otherwise be continued with the wrong settings).
pub fn claim_folder(config: &ScenarioConfig, out: &Path) -> Result<()> {
    let text = check_folder(config, out)?;
    let path = out.join("config.toml");
    std::fs::create_dir_all(out)
        .map_err(|e| Error::Invalid { what: path.display().to_string(), reason: e.to_string() })?;
    write_text(&path, &text)
}

/// Refuses a folder whose `config.toml` is another experiment's; returns the config's text.
pub fn check_folder(config: &ScenarioConfig, out: &Path) -> Result<String> {
    let text = toml::to_string(config).map_err(|e| Error::Invalid { what: "config".into(), reason: e.to_string() })?;
    if let Ok(old) = std::fs::read_to_string(out.join("config.toml"))
        && old != text
    {
        return Err(Error::Invalid {
            what: format!("output folder {}", out.display()),
            reason: "holds another experiment (its config.toml differs); choose another folder or remove it".into(),
        });
    }
    Ok(text)
}

/// Tests a learned strategy on one task with task parameter `eta` and the simulated user
/// `params` (any preset or a user's own parameter file), with the budgets of `config`.
pub fn evaluate(
    config: &ScenarioConfig,
    strategy: &crate::scenarios::experiment::Strategy,
    task: &crate::scenarios::scenario::TaskSpec,
    params: mtpilco_core::error::Checked<crate::ExoParams>,
    user: &str,
) -> Result<Results> {
    let t0 = std::time::Instant::now();
    crate::scenarios::experiment::check_strategy(strategy)?;
    task.validate(&params, config.u_max, "evaluated task")?;
    let mut sim = crate::ExoSim::new(params, task.exo_task(), config.seed)?;
    let test = test_strategy(
        strategy,
        task.eta,
        &mut sim,
        config.horizon_steps,
        config.familiarization_trials,
        config.test_repetitions,
        test_seed(config, 0),
    )?;
    let training = config.train.iter().any(|t| t.name == task.name);
    Ok(Results {
        scenario: config.name.clone(),
        seed: config.seed,
        user: user.to_string(),
        wall_s: t0.elapsed().as_secs_f64(),
        methods: vec![MethodResult {
            name: strategy.method.clone(),
            interaction_s: strategy.interaction_s,
            accumulated_cost: strategy.accumulated_cost,
            session_costs: strategy.session_costs.clone(),
            chosen_session: strategy.chosen_session,
            sensitivity: vec![],
            tasks: vec![TaskResult {
                name: task.name.clone(),
                eta: task.eta,
                load_kg: Some(task.load_kg),
                amplitude_rad: Some(task.amplitude_rad),
                training,
                biceps_mvc: Stat::of(&test.biceps_pct),
                triceps_mvc: Stat::of(&test.triceps_pct),
                max_tracking_error_pct: test.max_tracking_error_pct,
                mean_cost: test.costs.iter().sum::<f64>() / test.costs.len().max(1) as f64,
            }],
        }],
    })
}
