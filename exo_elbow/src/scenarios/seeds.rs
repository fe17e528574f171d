//! Seeds as the unit of evidence: a scenario run with several independent seeds (each its
//! own `seed-<S>/` folder with the usual outputs) and the summary over them — per (task,
//! muscle) cell and per task's EMG cost, the mean over seeds and in how many seeds each
//! learned method is lowest; per seed, what the paper's comparison gives.

use crate::reports::report::write_json;
use crate::scenarios::reproduce::reproduce;
use crate::scenarios::results::{MethodResult, Results, Stat, TaskResult, compare_multitask};
use crate::scenarios::scenario::ScenarioConfig;
use mtpilco_core::error::Checked;
use mtpilco_core::{Error, Result};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// One (method, task) over the seeds.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CellSummary {
    pub method: String,
    pub task: String,
    pub training: bool,
    /// Mean over seeds of the seed's mean %MVC, and the spread across seeds.
    pub biceps_mvc: Stat,
    pub triceps_mvc: Stat,
    pub cost: Stat,
    /// Seeds in which this method is the lowest of the learned strategies.
    pub biceps_lowest: usize,
    pub triceps_lowest: usize,
    pub cost_lowest: usize,
    /// Largest tracking error over the seeds (% of the amplitude).
    pub max_tracking_error_pct: f64,
}

/// What the paper's comparison gives in one seed.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SeedComparison {
    pub seed: u64,
    /// (task, muscle) cells where multi-task has the lowest mean %MVC of the learned strategies.
    pub multi_cells: usize,
    pub cells: usize,
    /// Tasks where multi-task has the lowest EMG cost of the learned strategies.
    pub multi_cost_tasks: usize,
    pub tasks: usize,
    /// Learned (method, training task) pairs whose EMG cost is below no assistance's.
    pub below_no_assistance: usize,
    pub learned_pairs: usize,
    /// The final models' answer to pressure over the simulator's, every session and
    /// training task of every learned method ("method / session / task" and the ratio).
    pub sensitivity: Vec<(String, f64)>,
    pub wall_s: f64,
}

/// The `summary.json` of `mtpilco exo reproduce --seeds N`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Summary {
    pub scenario: String,
    pub seeds: Vec<u64>,
    pub cells: Vec<CellSummary>,
    pub per_seed: Vec<SeedComparison>,
    /// Medians over seeds of the per-seed comparison.
    pub median_multi_cells: f64,
    pub median_multi_cost_tasks: f64,
    pub wall_s: f64,
}

fn median(mut v: Vec<f64>) -> f64 {
    mtpilco_core::math::stats::median(&mut v)
}

/// The folder of seed `seed` under `out`.
pub fn seed_folder(out: &Path, seed: u64) -> PathBuf {
    out.join(format!("seed-{seed}"))
}

/// Runs `config` with seeds `first, first + 1, …` (`count` of them, two at a time: one per
/// core), each into its own folder, then summarizes. Seed k is the k-th subject drawn about
/// the scenario's user ([`crate::user::params::ExoParams::drawn`]; its `[user_params]` in the
/// folder's config, and as `user.toml`). `progress` hears one line per seed.
pub fn reproduce_seeds(
    config: &Checked<ScenarioConfig>,
    first: u64,
    count: usize,
    out: &Path,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<Summary> {
    use rayon::prelude::*;
    let t0 = std::time::Instant::now();
    let seeds: Vec<u64> = (0..count as u64).map(|i| first + i).collect();
    let results: Vec<Results> = seeds
        .par_iter()
        .map(|&seed| {
            let subject = config.user_params()?.drawn(seed)?;
            let c = config.clone().change(|c| {
                c.seed = seed;
                c.user_params = Some(subject);
            })?;
            let folder = seed_folder(out, seed);
            std::fs::create_dir_all(&folder)
                .map_err(|e| Error::Invalid { what: folder.display().to_string(), reason: e.to_string() })?;
            let user = toml::to_string(&*c.user_params()?)
                .map_err(|e| Error::Invalid { what: "simulated user".into(), reason: e.to_string() })?;
            crate::reports::report::write_text(&folder.join("user.toml"), &user)?;
            let r = reproduce(&c, &folder, &mut |_| {})?;
            progress(&format!("seed {seed}: done in {:.0} s", r.wall_s));
            Ok(r)
        })
        .collect::<Result<_>>()?;
    let s = summarize(&config.name, &results, t0.elapsed().as_secs_f64())?;
    write_json(&out.join("summary.json"), &s)?;
    crate::reports::report::write_text(&out.join("summary.txt"), &table(&s))?;
    mtpilco_core::output::plot::svg_and_png(
        &out.join("summary_bars"),
        (1100, 850),
        &crate::reports::plots::Chart::MvcBars(&means(&s)),
    )?;
    Ok(s)
}

/// The summary of finished seeds (every one with the same methods and tasks).
pub fn summarize(scenario: &str, results: &[Results], wall_s: f64) -> Result<Summary> {
    let first = results.first().ok_or_else(|| Error::Invalid { what: "summary".into(), reason: "no seeds".into() })?;
    let learned = |m: &MethodResult| m.name != "no-assistance";
    let find = |r: &Results, method: &str, task: &str| -> Result<TaskResult> {
        r.methods
            .iter()
            .find(|m| m.name == method)
            .and_then(|m| m.tasks.iter().find(|t| t.name == task))
            .cloned()
            .ok_or_else(|| Error::Invalid {
                what: format!("seed {} results", r.seed),
                reason: format!("lack method {method} on task {task}"),
            })
    };
    // Per seed, per task: the lowest of the learned strategies for each figure.
    let lowest = |r: &Results, task: &str, f: fn(&TaskResult) -> f64| -> Result<String> {
        let mut best: Option<(f64, String)> = None;
        for m in r.methods.iter().filter(|m| learned(m)) {
            let v = f(&find(r, &m.name, task)?);
            if best.as_ref().is_none_or(|(b, _)| v < *b) {
                best = Some((v, m.name.clone()));
            }
        }
        Ok(best.map(|b| b.1).unwrap_or_default())
    };
    let mut cells = vec![];
    for m in &first.methods {
        for t in &m.tasks {
            let per: Vec<TaskResult> = results.iter().map(|r| find(r, &m.name, &t.name)).collect::<Result<_>>()?;
            let count = |f: fn(&TaskResult) -> f64| -> Result<usize> {
                let mut n = 0;
                for r in results {
                    n += usize::from(learned(m) && lowest(r, &t.name, f)? == m.name);
                }
                Ok(n)
            };
            cells.push(CellSummary {
                method: m.name.clone(),
                task: t.name.clone(),
                training: t.training,
                biceps_mvc: Stat::of(&per.iter().map(|x| x.biceps_mvc.mean).collect::<Vec<_>>()),
                triceps_mvc: Stat::of(&per.iter().map(|x| x.triceps_mvc.mean).collect::<Vec<_>>()),
                cost: Stat::of(&per.iter().map(|x| x.mean_cost).collect::<Vec<_>>()),
                biceps_lowest: count(|x| x.biceps_mvc.mean)?,
                triceps_lowest: count(|x| x.triceps_mvc.mean)?,
                cost_lowest: count(|x| x.mean_cost)?,
                max_tracking_error_pct: per.iter().map(|x| x.max_tracking_error_pct).fold(0.0, f64::max),
            });
        }
    }
    let mut per_seed = vec![];
    for r in results {
        let c = compare_multitask(r)?;
        let none = r.methods.iter().find(|m| m.name == "no-assistance");
        let (mut below, mut pairs) = (0, 0);
        for m in r.methods.iter().filter(|m| learned(m)) {
            for t in m.tasks.iter().filter(|t| t.training) {
                pairs += 1;
                if let Some(n) = none.and_then(|n| n.tasks.iter().find(|x| x.name == t.name)) {
                    below += usize::from(t.mean_cost < n.mean_cost);
                }
            }
        }
        let mut sensitivity = vec![];
        for m in r.methods.iter().filter(|m| learned(m)) {
            for (k, session) in m.sensitivity.iter().enumerate() {
                for t in session {
                    sensitivity.push((format!("{} / {k} / {}", m.name, t.task), t.response.ratio()));
                }
            }
        }
        per_seed.push(SeedComparison {
            sensitivity,
            seed: r.seed,
            multi_cells: c.iter().map(|c| c.cells_won()).sum(),
            cells: 2 * c.len(),
            multi_cost_tasks: c.iter().filter(|c| c.cost_won()).count(),
            tasks: c.len(),
            below_no_assistance: below,
            learned_pairs: pairs,
            wall_s: r.wall_s,
        });
    }
    Ok(Summary {
        scenario: scenario.to_string(),
        seeds: results.iter().map(|r| r.seed).collect(),
        median_multi_cells: median(per_seed.iter().map(|s| s.multi_cells as f64).collect()),
        median_multi_cost_tasks: median(per_seed.iter().map(|s| s.multi_cost_tasks as f64).collect()),
        cells,
        per_seed,
        wall_s,
    })
}

/// The means over seeds as a results set (for the grouped bar chart; sd = across seeds).
pub fn means(s: &Summary) -> Results {
    let mut methods: Vec<MethodResult> = vec![];
    for c in &s.cells {
        let task = TaskResult {
            name: c.task.clone(),
            eta: f64::NAN,
            load_kg: None,
            amplitude_rad: None,
            training: c.training,
            biceps_mvc: c.biceps_mvc,
            triceps_mvc: c.triceps_mvc,
            max_tracking_error_pct: c.max_tracking_error_pct,
            mean_cost: c.cost.mean,
        };
        match methods.iter_mut().find(|m| m.name == c.method) {
            Some(m) => m.tasks.push(task),
            None => methods.push(MethodResult {
                name: c.method.clone(),
                interaction_s: 0.0,
                accumulated_cost: 0.0,
                session_costs: vec![],
                chosen_session: 0,
                tasks: vec![task],
                sensitivity: vec![],
            }),
        }
    }
    Results {
        scenario: s.scenario.clone(),
        seed: s.seeds.first().copied().unwrap_or(0),
        user: String::new(),
        wall_s: s.wall_s,
        methods,
    }
}

/// The printed summary.
pub fn table(s: &Summary) -> String {
    let mut out = format!(
        "scenario {} over {} seeds ({}), wall {:.0} s\nmean over seeds (in how many seeds lowest of the learned strategies)\n",
        s.scenario,
        s.seeds.len(),
        s.seeds.iter().map(u64::to_string).collect::<Vec<_>>().join(", "),
        s.wall_s
    );
    let tasks: Vec<(String, bool)> = {
        let mut v: Vec<(String, bool)> = vec![];
        for c in &s.cells {
            if !v.iter().any(|(t, _)| *t == c.task) {
                v.push((c.task.clone(), c.training));
            }
        }
        v
    };
    let methods: Vec<String> = {
        let mut v: Vec<String> = vec![];
        for c in &s.cells {
            if !v.contains(&c.method) {
                v.push(c.method.clone());
            }
        }
        v
    };
    let block = |out: &mut String, title: &str, cell: &dyn Fn(&CellSummary) -> String| {
        let rows: Vec<(String, Vec<String>)> = methods
            .iter()
            .map(|m| {
                let cells = tasks
                    .iter()
                    .map(|(t, _)| s.cells.iter().find(|c| c.method == *m && c.task == *t).map(cell).unwrap_or_default())
                    .collect();
                (m.clone(), cells)
            })
            .collect();
        crate::reports::report::grid(out, title, &tasks, &rows);
    };
    let n = |k: usize, m: &str| if m == "no-assistance" { String::new() } else { format!(" ({k})") };
    block(&mut out, "biceps %MVC", &|c| format!("{:.1}{}", c.biceps_mvc.mean, n(c.biceps_lowest, &c.method)));
    block(&mut out, "triceps %MVC", &|c| format!("{:.1}{}", c.triceps_mvc.mean, n(c.triceps_lowest, &c.method)));
    block(&mut out, "EMG cost per repetition", &|c| format!("{:.3}{}", c.cost.mean, n(c.cost_lowest, &c.method)));
    block(&mut out, "max tracking error %", &|c| format!("{:.1}", c.max_tracking_error_pct));
    out.push_str("\nper seed: multi-task lowest in cells / lowest EMG cost on tasks / learned strategies below no assistance on their training tasks\n");
    for p in &s.per_seed {
        let _ = writeln!(
            out,
            "seed {:>4}: {:>2} of {} cells, {} of {} tasks, {} of {} below no assistance ({:.0} s)",
            p.seed,
            p.multi_cells,
            p.cells,
            p.multi_cost_tasks,
            p.tasks,
            p.below_no_assistance,
            p.learned_pairs,
            p.wall_s
        );
    }
    let _ = writeln!(
        out,
        "median seed: multi-task lowest in {} cells, lowest EMG cost on {} tasks",
        s.median_multi_cells, s.median_multi_cost_tasks
    );
    let ratios: Vec<f64> = s.per_seed.iter().flat_map(|p| p.sensitivity.iter().map(|x| x.1)).collect();
    if !ratios.is_empty() {
        let seeing = ratios.iter().filter(|r| **r >= 0.5).count();
        let _ = writeln!(
            out,
            "final models' change of E_b for +0.1 MPa over the simulator's: ≥ 0.5 in {seeing} of {} sessions × tasks, median {:.2}",
            ratios.len(),
            median(ratios.clone())
        );
    }
    out.push_str("(* = unseen by every learned strategy)\n");
    out
}
