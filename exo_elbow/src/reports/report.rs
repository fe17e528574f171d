//! The results of a scenario: the %MVC table per method × task × muscle, tracking errors,
//! interaction and wall time, as JSON, CSV, a printed table and grouped bar charts (SVG).

use crate::scenarios::experiment::{TaskTest, learn_strategy, test_on_task, test_seed, test_strategy};
use crate::scenarios::scenario::{ScenarioConfig, TaskVariable};
use mtpilco_core::error::Checked;
use mtpilco_core::learn::task::file_safe;
use mtpilco_core::{Error, Result};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;

/// Mean and sample standard deviation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stat {
    pub mean: f64,
    pub sd: f64,
}

impl Stat {
    pub fn of(v: &[f64]) -> Self {
        let n = v.len().max(1) as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var = if v.len() > 1 { v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0) } else { 0.0 };
        Self { mean, sd: var.sqrt() }
    }
}

/// One strategy on one task.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TaskResult {
    pub name: String,
    pub eta: f64,
    pub load_kg: Option<f64>,
    pub amplitude_rad: Option<f64>,
    /// Whether the method learned on this task.
    pub training: bool,
    /// %MVC (percent) over the test repetitions.
    pub biceps_mvc: Stat,
    pub triceps_mvc: Stat,
    pub max_tracking_error_pct: f64,
    /// Mean real cost of a repetition.
    pub mean_cost: f64,
}

/// One method.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct MethodResult {
    pub name: String,
    pub interaction_s: f64,
    pub accumulated_cost: f64,
    pub session_costs: Vec<f64>,
    pub chosen_session: usize,
    pub tasks: Vec<TaskResult>,
    /// Per session, per training task: the final model's answer to pressure against the
    /// simulator's (absent for no assistance).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sensitivity: Vec<Vec<crate::scenarios::experiment::TaskSensitivity>>,
}

/// The whole scenario (the `results.json` of `mtpilco exo reproduce`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Results {
    pub scenario: String,
    pub seed: u64,
    pub user: String,
    pub wall_s: f64,
    pub methods: Vec<MethodResult>,
}

/// The multi-task strategy on one task against the lowest mean of the other learned
/// strategies, as the paper compares them (the no-assistance baseline is not among them).
#[derive(Clone, Debug)]
pub struct Comparison {
    pub multi: TaskResult,
    pub others_biceps_pct: f64,
    pub others_triceps_pct: f64,
    pub others_cost: f64,
}

impl Comparison {
    /// The task's (biceps, triceps) cells in which the multi-task strategy is lowest.
    pub fn cells_won(&self) -> usize {
        usize::from(self.multi.biceps_mvc.mean < self.others_biceps_pct)
            + usize::from(self.multi.triceps_mvc.mean < self.others_triceps_pct)
    }

    /// Whether it has the lowest EMG cost (the quantity every method optimizes).
    pub fn cost_won(&self) -> bool {
        self.multi.mean_cost < self.others_cost
    }
}

/// One comparison per task of the multi-task strategy, in its order; an error names what
/// the results lack (the multi-task method, another learned one, a task of either).
pub fn compare_multitask(results: &Results) -> Result<Vec<Comparison>> {
    let lacks = |reason: String| Error::Invalid { what: "results.json".into(), reason };
    let multi = results
        .methods
        .iter()
        .find(|m| m.name == "multi-task")
        .ok_or_else(|| lacks("has no method multi-task".into()))?;
    let others: Vec<_> =
        results.methods.iter().filter(|m| m.name != "multi-task" && m.name != "no-assistance").collect();
    if others.is_empty() {
        return Err(lacks("has no learned strategy besides multi-task".into()));
    }
    multi
        .tasks
        .iter()
        .map(|mine| {
            let theirs = others
                .iter()
                .map(|m| {
                    m.tasks
                        .iter()
                        .find(|t| t.name == mine.name)
                        .ok_or_else(|| lacks(format!("method {} has no task {}", m.name, mine.name)))
                })
                .collect::<Result<Vec<_>>>()?;
            let low = |f: fn(&TaskResult) -> f64| theirs.iter().map(|t| f(t)).fold(f64::INFINITY, f64::min);
            Ok(Comparison {
                multi: mine.clone(),
                others_biceps_pct: low(|t| t.biceps_mvc.mean),
                others_triceps_pct: low(|t| t.triceps_mvc.mean),
                others_cost: low(|t| t.mean_cost),
            })
        })
        .collect()
}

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

/// Writes `value` as pretty JSON (temporary file, then rename).
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let err = |e: String| Error::Invalid { what: path.display().to_string(), reason: e };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| err(e.to_string()))?;
    }
    let text = serde_json::to_string_pretty(value).map_err(|e| err(e.to_string()))?;
    write_text(path, &text)
}

/// Writes `text` to `path` durably, naming the file in an error.
pub fn write_text(path: &Path, text: &str) -> Result<()> {
    mtpilco_core::output::persist::write_durably(path, text.as_bytes())
}

/// results.json, results.csv, table.txt and the bar chart (mvc_bars.svg and .png).
pub fn write_outputs(results: &Results, out: &Path) -> Result<()> {
    write_json(&out.join("results.json"), results)?;
    write_text(&out.join("results.csv"), &csv(results))?;
    write_text(&out.join("table.txt"), &table(results))?;
    mtpilco_core::output::plot::svg_and_png(
        &out.join("mvc_bars"),
        (1100, 850),
        &crate::reports::plots::Chart::MvcBars(results),
    )
}

/// One row per method × task × muscle.
pub fn csv(r: &Results) -> String {
    let mut s =
        String::from("method,task,eta,training,muscle,mvc_mean_pct,mvc_sd_pct,max_tracking_error_pct,interaction_s\n");
    for m in &r.methods {
        for t in &m.tasks {
            for (muscle, st) in [("biceps", t.biceps_mvc), ("triceps", t.triceps_mvc)] {
                let _ = writeln!(
                    s,
                    "{},{},{},{},{},{:.4},{:.4},{:.3},{}",
                    m.name,
                    t.name,
                    t.eta,
                    t.training,
                    muscle,
                    st.mean,
                    st.sd,
                    t.max_tracking_error_pct,
                    m.interaction_s
                );
            }
        }
    }
    s
}

/// One block of a table: a title over the task columns (unseen ones starred), then a row
/// per method with its cells; the first column is as wide as the longest method name.
pub fn grid(s: &mut String, title: &str, tasks: &[(String, bool)], rows: &[(String, Vec<String>)]) {
    let width = rows.iter().map(|(m, _)| m.chars().count() + 2).chain([28]).max().unwrap_or(28);
    let _ = write!(s, "\n{title:<width$}");
    for (t, training) in tasks {
        let _ = write!(s, "{:>16}", format!("{t}{}", if *training { "" } else { "*" }));
    }
    s.push('\n');
    for (m, cells) in rows {
        let _ = write!(s, "{m:<width$}");
        for c in cells {
            let _ = write!(s, "{c:>16}");
        }
        s.push('\n');
    }
}

/// One block of the table: a row per method, a column per task.
fn block(s: &mut String, title: &str, r: &Results, cell: impl Fn(&TaskResult) -> String) {
    let Some(first) = r.methods.first() else { return };
    let tasks: Vec<(String, bool)> = first.tasks.iter().map(|t| (t.name.clone(), t.training)).collect();
    let rows: Vec<(String, Vec<String>)> =
        r.methods.iter().map(|m| (m.name.clone(), m.tasks.iter().map(&cell).collect())).collect();
    grid(s, title, &tasks, &rows);
}

/// The printed table: mean ± sd %MVC per method (rows) and task (columns), both muscles.
pub fn table(r: &Results) -> String {
    let mut s = format!("scenario {} (seed {}, user {}), wall {:.1} s\n", r.scenario, r.seed, r.user, r.wall_s);
    if r.methods.is_empty() {
        return s;
    }
    let mvc = |st: Stat| format!("{:.1} ± {:.1}", st.mean, st.sd);
    block(&mut s, "biceps %MVC", r, |t| mvc(t.biceps_mvc));
    block(&mut s, "triceps %MVC", r, |t| mvc(t.triceps_mvc));
    block(&mut s, "EMG cost per repetition", r, |t| format!("{:.3}", t.mean_cost));
    if let Ok(c) = compare_multitask(r) {
        let cells: usize = c.iter().map(Comparison::cells_won).sum();
        let unseen: Vec<_> = c.iter().filter(|c| !c.multi.training).collect();
        let unseen_cells: usize = unseen.iter().map(|c| c.cells_won()).sum();
        let costs = c.iter().filter(|c| c.cost_won()).count();
        let _ = writeln!(
            s,
            "\nmulti-task lowest among the learned strategies: {cells} of {} %MVC cells ({unseen_cells} of {} on \
             unseen tasks); lowest EMG cost on {costs} of {} tasks",
            2 * c.len(),
            2 * unseen.len(),
            c.len()
        );
    }
    s.push_str("\nmax tracking error (% of amplitude), interaction (s)\n");
    for m in &r.methods {
        let worst = m.tasks.iter().map(|t| t.max_tracking_error_pct).fold(0.0, f64::max);
        let _ = writeln!(s, "{:<28}{:>8.1}{:>8.0}", m.name, worst, m.interaction_s);
    }
    let models: Vec<String> = r
        .methods
        .iter()
        .filter(|m| !m.sensitivity.is_empty())
        .map(|m| {
            let per: Vec<String> = m
                .sensitivity
                .iter()
                .map(|session| {
                    session.iter().map(|t| format!("{:.2}", t.response.ratio())).collect::<Vec<_>>().join("/")
                })
                .collect();
            format!("{:<28}{}", m.name, per.join("  "))
        })
        .collect();
    if !models.is_empty() {
        s.push_str("\nfinal models' change of E_b for +0.1 MPa over the simulator's, per session (tasks /)\n");
        for line in models {
            let _ = writeln!(s, "{line}");
        }
    }
    s.push_str("(* = unseen by every learned strategy)\n");
    s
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

#[cfg(test)]
mod tests {
    use super::*;

    fn task(name: &str, training: bool, biceps: f64, triceps: f64, cost: f64) -> TaskResult {
        let stat = |mean| Stat { mean, sd: 0.1 };
        TaskResult {
            name: name.into(),
            eta: 1.0,
            load_kg: Some(2.5),
            amplitude_rad: None,
            training,
            biceps_mvc: stat(biceps),
            triceps_mvc: stat(triceps),
            max_tracking_error_pct: 5.0,
            mean_cost: cost,
        }
    }

    fn method(name: &str, tasks: Vec<TaskResult>) -> MethodResult {
        MethodResult {
            name: name.into(),
            interaction_s: 20.0,
            accumulated_cost: 1.0,
            session_costs: vec![1.0],
            chosen_session: 0,
            tasks,
            sensitivity: vec![],
        }
    }

    #[test]
    fn the_multitask_strategy_is_compared_with_the_lowest_other_learned_strategy_per_cell() {
        let r = Results {
            scenario: "weights".into(),
            seed: 1,
            user: "default".into(),
            wall_s: 1.0,
            methods: vec![
                method("multi-task", vec![task("a", true, 10.0, 3.0, 0.5), task("b", false, 12.0, 2.0, 0.9)]),
                method("single-task a", vec![task("a", true, 11.0, 4.0, 0.6), task("b", false, 20.0, 2.5, 1.0)]),
                method("single-task b", vec![task("a", true, 9.0, 9.0, 0.7), task("b", false, 11.0, 6.0, 0.8)]),
                // The baseline is reported beside them, not compared: it would win every triceps cell.
                method("no-assistance", vec![task("a", true, 30.0, 1.0, 0.1), task("b", false, 40.0, 1.0, 0.1)]),
            ],
        };
        let c = compare_multitask(&r).unwrap();
        // a: biceps 10 vs min(11, 9) lost, triceps 3 vs 4 won, cost 0.5 vs 0.6 won;
        // b: biceps 12 vs 11 lost, triceps 2 vs 2.5 won, cost 0.9 vs 0.8 lost.
        assert_eq!(c.iter().map(Comparison::cells_won).collect::<Vec<_>>(), vec![1, 1]);
        assert_eq!(c.iter().map(Comparison::cost_won).collect::<Vec<_>>(), vec![true, false]);
        let t = table(&r);
        assert!(t.contains("2 of 4 %MVC cells (1 of 2 on unseen tasks); lowest EMG cost on 1 of 2 tasks"), "{t}");
        let mut alone = r.clone();
        alone.methods.retain(|m| m.name == "multi-task" || m.name == "no-assistance");
        assert!(compare_multitask(&alone).unwrap_err().to_string().contains("besides multi-task"));
    }
}
