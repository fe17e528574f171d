//! Which of a method's sessions gets tested matters: `reproduce` tests the session with the
//! lowest accumulated cost of its learning trials. This tests *every* session's final policy on
//! every task (the table's user, budgets and noise) in a finished folder of `exo reproduce
//! [--seeds N]`, and prints per seed and method each session's accumulated cost, last learning
//! trial's cost and tested EMG cost per task, then for three rules — the lowest accumulated
//! cost (today's), the lowest last learning trial, the mean over the sessions — the multi-task
//! strategy's count of tasks with the lowest EMG cost and the number of learned strategies
//! below no assistance on their training tasks.
//! `cargo run --release -p mtpilco-exo-elbow --example session_choice -- RESULTS_DIR` (or
//! `--short SCENARIO`: a run on the CI budget in a temporary folder, as CI runs it).
mod common;

use mtpilco_core::learn::experiment::{POLICY_FILE, read_log};
use mtpilco_core::learn::task::file_safe;
use mtpilco_core::policy::LearnablePolicy;
use mtpilco_exo_elbow::scenarios::experiment::test_on_task;
use mtpilco_exo_elbow::{Method, Strategy};
use std::path::{Path, PathBuf};

/// One session of a method: its learning trials' costs and its final policy's tested costs.
struct Session {
    accumulated: f64,
    last_trial: f64,
    tested: Vec<f64>,
}

const RULES: [&str; 3] = ["lowest accumulated", "lowest last trial", "mean of sessions"];

fn main() -> mtpilco_core::Result<()> {
    let (folder, _) = common::results_folder("session-choice")?;
    let dir = folder.path.clone();
    let mut seeds: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("the results folder")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.file_name().is_some_and(|n| n.to_string_lossy().starts_with("seed-")))
        .collect();
    seeds.sort_by_key(|p| p.file_name().and_then(|n| n.to_str()?.strip_prefix("seed-")?.parse::<u64>().ok()));
    if seeds.is_empty() {
        seeds.push(dir.clone());
    }
    // Per rule, per seed: (tasks the multi-task strategy is lowest on, strategies below none).
    let mut counts: Vec<Vec<(usize, usize, usize)>> = vec![vec![]; RULES.len()];
    for folder in &seeds {
        let per_rule = seed(folder)?;
        for (r, c) in per_rule.into_iter().enumerate() {
            counts[r].push(c);
        }
    }
    println!(
        "\nover {} seeds: multi-task lowest EMG cost on (tasks) / learned strategies below no assistance on their training tasks",
        seeds.len()
    );
    for (rule, c) in RULES.iter().zip(&counts) {
        let mut tasks: Vec<usize> = c.iter().map(|c| c.0).collect();
        tasks.sort();
        let below: usize = c.iter().map(|c| c.1).sum();
        let of: usize = c.iter().map(|c| c.2).sum();
        println!(
            "  {rule:<20} tasks per seed {tasks:?} (median {:.1}), below no assistance {below} of {of}",
            median(&tasks)
        );
    }
    Ok(())
}

fn median(sorted: &[usize]) -> f64 {
    let n = sorted.len();
    if n % 2 == 1 { sorted[n / 2] as f64 } else { (sorted[n / 2 - 1] + sorted[n / 2]) as f64 / 2.0 }
}

/// One seed's folder: every session tested; per rule (tasks won by multi-task, strategies
/// below no assistance, learned strategies).
fn seed(folder: &Path) -> mtpilco_core::Result<Vec<(usize, usize, usize)>> {
    let config = common::config_of(folder)?;
    let tasks = config.all_tasks();
    let none: Vec<f64> = tasks
        .iter()
        .enumerate()
        .map(|(k, (spec, _))| {
            test_on_task(&config, spec, k, &mut Strategy::fixed("no-assistance", None).controller(1.0))
                .map(|t| mean(&t.costs))
        })
        .collect::<mtpilco_core::Result<_>>()?;
    println!("{} (no assistance: {})", folder.display(), fmt(&none));
    // Per method: per rule, the EMG cost per task.
    let mut chosen: Vec<(Method, Vec<Vec<f64>>)> = vec![];
    for method in config.methods().into_iter().filter(|m| *m != Method::NoAssistance) {
        let name = method.name(&config);
        let mut sessions = vec![];
        for s in 0..config.sessions {
            let dir = folder.join(file_safe(&name)).join(format!("session-{s}"));
            let text = std::fs::read_to_string(dir.join(POLICY_FILE)).expect("the session's policy");
            let policy: Box<dyn LearnablePolicy> = serde_json::from_str(&text).expect("a policy");
            let mut strategy = Strategy::fixed(&name, Some(policy));
            strategy.eta_input = method.eta_input();
            let log = read_log(&dir)?;
            let accumulated: f64 = log.iter().flat_map(|l| l.trial_costs.iter()).sum();
            let last: f64 = log.last().map_or(f64::INFINITY, |l| l.trial_costs.iter().sum());
            let costs: Vec<f64> = tasks
                .iter()
                .enumerate()
                .map(|(k, (spec, _))| {
                    test_on_task(&config, spec, k, &mut strategy.controller(method.eta(spec))).map(|t| mean(&t.costs))
                })
                .collect::<mtpilco_core::Result<_>>()?;
            println!(
                "  {name:<24} session {s}: accumulated {accumulated:6.2}, last trial {last:5.2}, tested {}",
                fmt(&costs)
            );
            sessions.push(Session { accumulated, last_trial: last, tested: costs });
        }
        let pick = |key: fn(&Session) -> f64| {
            sessions.iter().min_by(|a, b| key(a).total_cmp(&key(b))).expect("a session").tested.clone()
        };
        let mean_costs: Vec<f64> = (0..tasks.len())
            .map(|k| sessions.iter().map(|s| s.tested[k]).sum::<f64>() / sessions.len() as f64)
            .collect();
        chosen.push((method, vec![pick(|s| s.accumulated), pick(|s| s.last_trial), mean_costs]));
    }
    let mut out = vec![];
    for r in 0..RULES.len() {
        let multi = &chosen.iter().find(|(m, _)| *m == Method::MultiTask).expect("the multi-task method").1[r];
        let won = (0..tasks.len())
            .filter(|&k| chosen.iter().filter(|(m, _)| *m != Method::MultiTask).all(|(_, c)| multi[k] < c[r][k]))
            .count();
        let mut below = 0;
        let mut of = 0;
        for (method, c) in &chosen {
            let training = method.training_tasks(&config);
            for (k, (spec, is_train)) in tasks.iter().enumerate() {
                if *is_train && training.iter().any(|&j| config.train[j].name == spec.name) {
                    of += 1;
                    below += usize::from(c[r][k] < none[k]);
                }
            }
        }
        out.push((won, below, of));
    }
    Ok(out)
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn fmt(v: &[f64]) -> String {
    v.iter().map(|c| format!("{c:.3}")).collect::<Vec<_>>().join(" ")
}
