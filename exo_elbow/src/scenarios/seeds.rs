//! Seeds as the unit of evidence: a scenario run with several independent seeds, each one
//! simulated subject (its own `seed-<S>/` folder with the usual outputs), and the summary over
//! them — per (task, muscle) cell and per task's EMG cost, the mean over subjects with its
//! bootstrap interval and in how many subjects each of the paper's learned strategies is
//! lowest; the paper's comparison on those means; the paired difference of multi-task to each
//! single-task strategy over subjects; per subject, what the paper's comparison gives. Methods
//! beyond the paper are reported beside the paper's and counted apart.

use crate::reports::report::write_json;
use crate::scenarios::reproduce::reproduce;
use crate::scenarios::results::{MethodResult, Results, Stat, TaskResult, compare_multitask};
use crate::scenarios::scenario::{MULTI_TASK, NO_ASSISTANCE, ScenarioConfig, is_paper_learned};
use mtpilco_core::error::Checked;
use mtpilco_core::math::stats::bootstrap_mean_interval;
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
    /// 90 % bootstrap intervals of the mean %MVC over subjects.
    #[serde(default)]
    pub biceps_interval: (f64, f64),
    #[serde(default)]
    pub triceps_interval: (f64, f64),
    /// Seeds in which this method is the lowest of the paper's learned strategies (0 for the
    /// baseline and the methods beyond the paper).
    pub biceps_lowest: usize,
    pub triceps_lowest: usize,
    pub cost_lowest: usize,
    /// Largest tracking error over the seeds (% of the amplitude).
    pub max_tracking_error_pct: f64,
    /// Mean over the seeds of each seed's largest tracking error (% of the amplitude).
    #[serde(default)]
    pub mean_max_tracking_error_pct: f64,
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

/// Multi-task less one other of the paper's learned strategies over the subjects, on one task
/// and figure: negative where multi-task needs less.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PairedDifference {
    pub task: String,
    pub training: bool,
    /// `biceps %MVC`, `triceps %MVC` or `EMG cost`.
    pub figure: String,
    pub other: String,
    /// Mean over subjects of the per-subject difference, and its 90 % bootstrap interval.
    pub mean: f64,
    pub interval: (f64, f64),
    /// Subjects in which multi-task is lower.
    pub multi_lower: usize,
}

/// The paper's comparison made on the means over subjects: in how many (task, muscle) cells
/// and tasks multi-task has the lowest mean of the paper's learned strategies.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct OnMeans {
    pub multi_cells: usize,
    pub cells: usize,
    pub multi_unseen_cells: usize,
    pub unseen_cells: usize,
    pub multi_cost_tasks: usize,
    pub tasks: usize,
}

/// The level of every interval of the summary.
pub const INTERVAL_LEVEL: f64 = 0.9;
/// Bootstrap resamples per interval; each interval draws from its own fixed seed, so the same
/// seeds' results give the same summary.
const RESAMPLES: usize = 10_000;

/// The `summary.json` of `mtpilco exo reproduce --seeds N`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Summary {
    pub scenario: String,
    pub seeds: Vec<u64>,
    pub cells: Vec<CellSummary>,
    pub per_seed: Vec<SeedComparison>,
    #[serde(default)]
    pub on_means: OnMeans,
    #[serde(default)]
    pub paired: Vec<PairedDifference>,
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
    write_summary(out, &s)?;
    Ok(s)
}

/// Writes a summary into `out`: `summary.json`, `summary.txt` and the chart of the means.
pub fn write_summary(out: &Path, s: &Summary) -> Result<()> {
    write_json(&out.join("summary.json"), s)?;
    crate::reports::report::write_text(&out.join("summary.txt"), &table(s))?;
    mtpilco_core::output::plot::svg_and_png(
        &out.join("summary_bars"),
        (1100, 1200),
        &crate::reports::plots::Chart::MvcMeans(
            &means(s),
            &|method: &str, task: &str, muscle: usize| {
                s.cells
                    .iter()
                    .find(|c| c.method == method && c.task == task)
                    .map_or((f64::NAN, f64::NAN), |c| if muscle == 0 { c.biceps_interval } else { c.triceps_interval })
            },
            "mean over subjects, 90 % bootstrap interval",
        ),
    )?;
    Ok(())
}

/// The summary of finished seeds (every one with the same methods and tasks).
pub fn summarize(scenario: &str, results: &[Results], wall_s: f64) -> Result<Summary> {
    let first = results.first().ok_or_else(|| Error::Invalid { what: "summary".into(), reason: "no seeds".into() })?;
    let learned = |m: &MethodResult| is_paper_learned(&m.name);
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
    let interval = |v: &[f64], k: usize| bootstrap_mean_interval(v, INTERVAL_LEVEL, RESAMPLES, 0x5eed_0000 + k as u64);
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
            let biceps: Vec<f64> = per.iter().map(|x| x.biceps_mvc.mean).collect();
            let triceps: Vec<f64> = per.iter().map(|x| x.triceps_mvc.mean).collect();
            cells.push(CellSummary {
                method: m.name.clone(),
                task: t.name.clone(),
                training: t.training,
                biceps_mvc: Stat::of(&biceps),
                triceps_mvc: Stat::of(&triceps),
                biceps_interval: interval(&biceps, 2 * cells.len()),
                triceps_interval: interval(&triceps, 2 * cells.len() + 1),
                cost: Stat::of(&per.iter().map(|x| x.mean_cost).collect::<Vec<_>>()),
                biceps_lowest: count(|x| x.biceps_mvc.mean)?,
                triceps_lowest: count(|x| x.triceps_mvc.mean)?,
                cost_lowest: count(|x| x.mean_cost)?,
                max_tracking_error_pct: per.iter().map(|x| x.max_tracking_error_pct).fold(0.0, f64::max),
                mean_max_tracking_error_pct: Stat::of(
                    &per.iter().map(|x| x.max_tracking_error_pct).collect::<Vec<_>>(),
                )
                .mean,
            });
        }
    }
    let mut paired = vec![];
    type Figure = (&'static str, fn(&TaskResult) -> f64);
    let figures: [Figure; 3] = [
        ("biceps %MVC", |x| x.biceps_mvc.mean),
        ("triceps %MVC", |x| x.triceps_mvc.mean),
        ("EMG cost", |x| x.mean_cost),
    ];
    if let Some(multi) = first.methods.iter().find(|m| m.name == MULTI_TASK) {
        for t in &multi.tasks {
            for (figure, f) in figures {
                for other in first.methods.iter().filter(|m| m.name != MULTI_TASK && learned(m)) {
                    let d: Vec<f64> = results
                        .iter()
                        .map(|r| Ok(f(&find(r, MULTI_TASK, &t.name)?) - f(&find(r, &other.name, &t.name)?)))
                        .collect::<Result<_>>()?;
                    paired.push(PairedDifference {
                        task: t.name.clone(),
                        training: t.training,
                        figure: figure.to_string(),
                        other: other.name.clone(),
                        mean: d.iter().sum::<f64>() / d.len() as f64,
                        interval: interval(&d, 1_000_000 + paired.len()),
                        multi_lower: d.iter().filter(|x| **x < 0.0).count(),
                    });
                }
            }
        }
    }
    let mut per_seed = vec![];
    for r in results {
        let c = compare_multitask(r)?;
        let none = r.methods.iter().find(|m| m.name == NO_ASSISTANCE);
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
    let mut summary = Summary {
        scenario: scenario.to_string(),
        seeds: results.iter().map(|r| r.seed).collect(),
        median_multi_cells: median(per_seed.iter().map(|s| s.multi_cells as f64).collect()),
        median_multi_cost_tasks: median(per_seed.iter().map(|s| s.multi_cost_tasks as f64).collect()),
        cells,
        per_seed,
        on_means: OnMeans::default(),
        paired,
        wall_s,
    };
    summary.on_means = on_means(&summary)?;
    Ok(summary)
}

/// The paper's comparison on the means over subjects (what [`compare_multitask`] gives on the
/// summary's means).
fn on_means(s: &Summary) -> Result<OnMeans> {
    let c = compare_multitask(&means(s))?;
    let unseen: Vec<_> = c.iter().filter(|c| !c.multi.training).collect();
    Ok(OnMeans {
        multi_cells: c.iter().map(|c| c.cells_won()).sum(),
        cells: 2 * c.len(),
        multi_unseen_cells: unseen.iter().map(|c| c.cells_won()).sum(),
        unseen_cells: 2 * unseen.len(),
        multi_cost_tasks: c.iter().filter(|c| c.cost_won()).count(),
        tasks: c.len(),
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

/// The distinct items, in the order they first appear.
fn first_seen<T: PartialEq>(items: impl Iterator<Item = T>) -> Vec<T> {
    let mut v = vec![];
    for x in items {
        if !v.contains(&x) {
            v.push(x);
        }
    }
    v
}

/// The printed summary.
pub fn table(s: &Summary) -> String {
    let mut out = format!(
        "scenario {} over {} seeds ({}), wall {:.0} s\nmean over subjects [90 % bootstrap interval] (in how many subjects lowest of the paper's learned strategies)\n",
        s.scenario,
        s.seeds.len(),
        s.seeds.iter().map(u64::to_string).collect::<Vec<_>>().join(", "),
        s.wall_s
    );
    // Each task with the training flag of its first cell (the multi-task strategy's).
    let tasks: Vec<(String, bool)> = first_seen(s.cells.iter().map(|c| c.task.clone()))
        .into_iter()
        .map(|t| {
            let training = s.cells.iter().find(|c| c.task == t).is_some_and(|c| c.training);
            (t, training)
        })
        .collect();
    let methods = first_seen(s.cells.iter().map(|c| c.method.clone()));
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
    let n = |k: usize, m: &str| if is_paper_learned(m) { format!(" ({k})") } else { String::new() };
    let mvc =
        |st: Stat, (lo, hi): (f64, f64), k: usize, m: &str| format!("{:.1} [{lo:.1}, {hi:.1}]{}", st.mean, n(k, m));
    block(&mut out, "biceps %MVC", &|c| mvc(c.biceps_mvc, c.biceps_interval, c.biceps_lowest, &c.method));
    block(&mut out, "triceps %MVC", &|c| mvc(c.triceps_mvc, c.triceps_interval, c.triceps_lowest, &c.method));
    block(&mut out, "EMG cost per repetition", &|c| format!("{:.3}{}", c.cost.mean, n(c.cost_lowest, &c.method)));
    block(&mut out, "max tracking error %: mean over subjects (worst subject)", &|c| {
        format!("{:.1} ({:.1})", c.mean_max_tracking_error_pct, c.max_tracking_error_pct)
    });
    let m = &s.on_means;
    let _ = writeln!(
        out,
        "\non the means over subjects: multi-task lowest of the paper's learned strategies in {} of {} %MVC cells ({} of {} on unseen tasks), lowest EMG cost on {} of {} tasks",
        m.multi_cells, m.cells, m.multi_unseen_cells, m.unseen_cells, m.multi_cost_tasks, m.tasks
    );
    let others = first_seen(s.paired.iter().map(|p| p.other.clone()));
    for figure in ["biceps %MVC", "triceps %MVC", "EMG cost"] {
        let rows: Vec<(String, Vec<String>)> = others
            .iter()
            .map(|o| {
                let cells = tasks
                    .iter()
                    .map(|(t, _)| {
                        s.paired.iter().find(|p| p.figure == figure && p.other == *o && p.task == *t).map_or_else(
                            String::new,
                            |p| {
                                let d = if figure == "EMG cost" { 3 } else { 1 };
                                format!(
                                    "{:+.d$} [{:+.d$}, {:+.d$}] {}/{}",
                                    p.mean,
                                    p.interval.0,
                                    p.interval.1,
                                    p.multi_lower,
                                    s.seeds.len()
                                )
                            },
                        )
                    })
                    .collect();
                (format!("multi-task − {o}"), cells)
            })
            .collect();
        crate::reports::report::grid(
            &mut out,
            &format!(
                "paired over subjects, {figure}: mean difference [90 % bootstrap interval] subjects where multi-task is lower"
            ),
            &tasks,
            &rows,
        );
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn task(name: &str, training: bool, biceps: f64, cost: f64) -> TaskResult {
        TaskResult {
            name: name.into(),
            eta: 1.0,
            load_kg: None,
            amplitude_rad: None,
            training,
            biceps_mvc: Stat { mean: biceps, sd: 0.0 },
            triceps_mvc: Stat { mean: 5.0, sd: 0.0 },
            max_tracking_error_pct: 5.0,
            mean_cost: cost,
        }
    }

    fn method(name: &str, tasks: Vec<TaskResult>) -> MethodResult {
        MethodResult {
            name: name.into(),
            interaction_s: 1.0,
            accumulated_cost: 1.0,
            session_costs: vec![1.0],
            chosen_session: 0,
            tasks,
            sensitivity: vec![],
        }
    }

    /// Subject k: multi-task's biceps 10 + k, single-task's 12 + 2k on task a (multi lower in
    /// every subject), and on task b multi 20, single 19 (multi higher); the row beyond the
    /// paper is lowest everywhere and must count for nothing.
    fn subject(k: u64) -> Results {
        let x = k as f64;
        Results {
            scenario: "s".into(),
            seed: k,
            user: "default".into(),
            wall_s: 1.0,
            methods: vec![
                method(MULTI_TASK, vec![task("a", true, 10.0 + x, 0.5), task("b", false, 20.0, 0.9)]),
                method("single-task a", vec![task("a", true, 12.0 + 2.0 * x, 0.6), task("b", false, 19.0, 0.8)]),
                method(NO_ASSISTANCE, vec![task("a", true, 30.0, 1.0), task("b", false, 40.0, 1.0)]),
                method("other (beyond the paper)", vec![task("a", true, 1.0, 0.1), task("b", false, 1.0, 0.1)]),
            ],
        }
    }

    #[test]
    fn the_summary_pairs_multi_task_with_each_single_task_strategy_over_subjects() {
        let results: Vec<Results> = (1..=6).map(subject).collect();
        let s = summarize("s", &results, 1.0).unwrap();
        let pick = |task: &str, figure: &str| {
            s.paired.iter().find(|p| p.task == task && p.figure == figure && p.other == "single-task a").unwrap()
        };
        let a = pick("a", "biceps %MVC");
        // Differences −2 − k for k = 1..6: mean −5.5, every subject lower.
        assert!((a.mean + 5.5).abs() < 1e-12, "{a:?}");
        assert_eq!(a.multi_lower, 6);
        assert!(a.interval.0 < a.mean && a.mean < a.interval.1 && a.interval.1 < 0.0, "{a:?}");
        let b = pick("b", "EMG cost");
        assert!((b.mean - 0.1).abs() < 1e-12 && b.multi_lower == 0 && b.interval == (b.mean, b.mean), "{b:?}");
        // Nothing is paired with the baseline or the row beyond the paper.
        assert!(s.paired.iter().all(|p| p.other == "single-task a"));
        // On the means: a's biceps and triceps (5 = 5 is not lower) and cost; b lost.
        assert_eq!(
            s.on_means,
            OnMeans { multi_cells: 1, cells: 4, multi_unseen_cells: 0, unseen_cells: 2, multi_cost_tasks: 1, tasks: 2 }
        );
        // The row beyond the paper is never counted lowest, and the same results give the same summary.
        assert!(s.cells.iter().filter(|c| c.method.ends_with(BEYOND)).all(|c| c.biceps_lowest == 0));
        assert_eq!(
            serde_json::to_string(&s).unwrap(),
            serde_json::to_string(&summarize("s", &results, 1.0).unwrap()).unwrap()
        );
        let text = table(&s);
        assert!(text.contains("multi-task − single-task a"), "{text}");
    }

    const BEYOND: &str = crate::scenarios::scenario::BEYOND_THE_PAPER;
}
