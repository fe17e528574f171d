//! The best open-loop assistance the simulator admits on each task: pressure schedules (one
//! pressure per control period) searched with the simulator itself, measured exactly as the
//! strategies are (same user, familiarization, repetitions and noise). A yardstick the %MVC
//! table alone cannot give: could *any* assistance under the multi-task strategy's pressure
//! cap η·u_max have had lower biceps and lower triceps than every other learned strategy?
//! More assistance lowers the biceps and raises the triceps (arm de-weighting), so a strategy
//! that wins both cells of a task has to dominate the others, not merely assist more or less.

use crate::scenarios::experiment::{TaskTest, task_sim, test_controller, test_seed};
use crate::scenarios::results::Results;
use crate::scenarios::scenario::{ScenarioConfig, TaskSpec};
use crate::user::sim::ExoSim;
use mtpilco_core::{Error, Result};
use nalgebra::DVector;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

/// One pressure schedule measured on one task.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Measured {
    /// Commanded pressure of each control period (MPa).
    pub schedule: Vec<f64>,
    /// Mean %MVC over the test repetitions.
    pub biceps_pct: f64,
    pub triceps_pct: f64,
    /// Mean real EMG cost of a repetition (the learning objective).
    pub cost: f64,
}

impl Measured {
    fn of(schedule: Vec<f64>, t: &TaskTest) -> Self {
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        Self { schedule, biceps_pct: mean(&t.biceps_pct), triceps_pct: mean(&t.triceps_pct), cost: mean(&t.costs) }
    }
}

/// What a schedule search minimizes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Aim {
    Biceps,
    Triceps,
    /// The paper's EMG cost: the best the learning objective can reach with open-loop pressures.
    Cost,
    /// Biceps %MVC among schedules whose triceps %MVC stays below the bound.
    BicepsWithTricepsBelow(f64),
}

impl Aim {
    fn score(&self, m: &Measured) -> f64 {
        match *self {
            Aim::Biceps => m.biceps_pct,
            Aim::Triceps => m.triceps_pct,
            Aim::Cost => m.cost,
            // A steep penalty keeps the search inside the bound; 0.01 %MVC makes it strict.
            Aim::BicepsWithTricepsBelow(t) => m.biceps_pct + 100.0 * (m.triceps_pct - (t - 0.01)).max(0.0),
        }
    }
}

/// The search's resolution: `levels` pressures from 0 to the cap, at most `sweeps` passes of
/// coordinate descent from each of three starts (no pressure, half and full cap).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SearchBudget {
    pub levels: usize,
    pub sweeps: usize,
}

impl Default for SearchBudget {
    fn default() -> Self {
        Self { levels: 17, sweeps: 6 }
    }
}

/// Which noise a schedule is measured on: the table's (to compare with the strategies), or
/// noise held out from it (to search on, so that the yardstick is not fitted to the noise it
/// is compared on).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Noise {
    Table,
    HeldOut,
}

/// The noise seed of task `index` for `noise`.
pub fn noise_seed(config: &ScenarioConfig, index: usize, noise: Noise) -> u64 {
    match noise {
        Noise::Table => test_seed(config, index),
        Noise::HeldOut => test_seed(config, index) ^ 0x0068_656c_646f_7574,
    }
}

/// Measures `schedule` on task `index` of `config.all_tasks()` as the %MVC table does, on
/// the table's noise or on held-out noise.
pub fn measure(
    config: &ScenarioConfig,
    spec: &TaskSpec,
    index: usize,
    schedule: Vec<f64>,
    noise: Noise,
) -> Result<Measured> {
    measure_on(config, &task_sim(config, spec)?, index, schedule, noise)
}

/// [`measure`] on a clone of `fresh`, a simulator of the task that has run no trial.
fn measure_on(
    config: &ScenarioConfig,
    fresh: &ExoSim,
    index: usize,
    schedule: Vec<f64>,
    noise: Noise,
) -> Result<Measured> {
    let last = schedule.len().saturating_sub(1);
    let mut ctrl = |step: usize, _x: &DVector<f64>| DVector::from_element(1, schedule[step.min(last)]);
    let (steps, familiarization, repetitions) =
        (config.horizon_steps, config.familiarization_trials, config.test_repetitions);
    let seed = noise_seed(config, index, noise);
    let t = test_controller(&mut ctrl, &mut fresh.clone(), steps, familiarization, repetitions, seed)?;
    Ok(Measured::of(schedule, &t))
}

/// The best schedule for `aim` with every pressure in [0, cap] that coordinate descent on the
/// grid finds, searched on held-out noise and then measured on the table's. A local search:
/// what it finds is achievable, what it misses is not proven impossible.
pub fn best_schedule(
    config: &ScenarioConfig,
    spec: &TaskSpec,
    index: usize,
    cap: f64,
    aim: Aim,
    budget: SearchBudget,
) -> Result<Measured> {
    if budget.levels < 2 || budget.sweeps == 0 || !cap.is_finite() || cap <= 0.0 {
        return Err(Error::Invalid {
            what: format!("schedule search on {}", spec.name),
            reason: format!("needs ≥ 2 levels, ≥ 1 sweep and a positive cap (got {budget:?}, cap {cap})"),
        });
    }
    let grid: Vec<f64> = (0..budget.levels).map(|j| cap * j as f64 / (budget.levels - 1) as f64).collect();
    let fresh = task_sim(config, spec)?;
    let mut best: Option<Measured> = None;
    for start in [0, budget.levels / 2, budget.levels - 1] {
        let mut here = measure_on(config, &fresh, index, vec![grid[start]; config.horizon_steps], Noise::HeldOut)?;
        for _ in 0..budget.sweeps {
            let mut improved = false;
            for step in 0..config.horizon_steps {
                for &p in &grid {
                    if p == here.schedule[step] {
                        continue;
                    }
                    let mut schedule = here.schedule.clone();
                    schedule[step] = p;
                    let candidate = measure_on(config, &fresh, index, schedule, Noise::HeldOut)?;
                    if aim.score(&candidate) < aim.score(&here) {
                        here = candidate;
                        improved = true;
                    }
                }
            }
            if !improved {
                break;
            }
        }
        if best.as_ref().is_none_or(|b| aim.score(&here) < aim.score(b)) {
            best = Some(here);
        }
    }
    let found = best.expect("three starts");
    measure_on(config, &fresh, index, found.schedule, Noise::Table)
}

/// One task of a finished scenario against the best schedules under the multi-task cap.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TaskFrontier {
    pub task: String,
    pub eta: f64,
    /// η·u_max (and the safety limit): the most pressure the multi-task strategy can command.
    pub cap_mpa: f64,
    /// The multi-task strategy's %MVC and cost (from results.json).
    pub multi_biceps_pct: f64,
    pub multi_triceps_pct: f64,
    pub multi_cost: f64,
    /// The lowest %MVC of the other learned strategies on this task.
    pub others_biceps_pct: f64,
    pub others_triceps_pct: f64,
    pub lowest_biceps: Measured,
    pub lowest_triceps: Measured,
    /// Lowest biceps with the triceps below `others_triceps_pct`.
    pub dominating: Measured,
    pub lowest_cost: Measured,
    /// Cells (of 2) a strategy under the cap can be lowest in, by the schedules found.
    pub winnable_cells: usize,
    /// Cells the multi-task strategy is lowest in.
    pub multi_cells: usize,
}

/// Searches the schedules of every task of a finished scenario (`results` of `config`), in
/// parallel, and compares them with the learned strategies.
pub fn frontier(config: &ScenarioConfig, results: &Results, budget: SearchBudget) -> Result<Vec<TaskFrontier>> {
    use rayon::prelude::*;
    let comparisons = crate::scenarios::results::compare_multitask(results)?;
    let tasks = config.all_tasks();
    let limit = config.user_params()?.safety.pressure_limit;
    let mut jobs = vec![];
    let mut rows = vec![];
    for (index, (spec, _)) in tasks.iter().enumerate() {
        let c = comparisons.iter().find(|c| c.multi.name == spec.name).ok_or_else(|| Error::Invalid {
            what: "results.json".into(),
            reason: format!("method multi-task has no task {}", spec.name),
        })?;
        let ot = c.others_triceps_pct;
        let cap = (c.multi.eta * config.u_max).min(limit);
        for aim in [Aim::Biceps, Aim::Triceps, Aim::BicepsWithTricepsBelow(ot), Aim::Cost] {
            jobs.push((index, aim, cap));
        }
        rows.push((spec.clone(), c.clone(), cap));
    }
    let found: Vec<Measured> = jobs
        .par_iter()
        .map(|&(index, aim, cap)| best_schedule(config, &tasks[index].0, index, cap, aim, budget))
        .collect::<Result<_>>()?;
    let mut found = found.into_iter();
    let mut out = vec![];
    for (spec, c, cap) in rows {
        let (mine, ob, ot) = (&c.multi, c.others_biceps_pct, c.others_triceps_pct);
        let mut next = || found.next().expect("four searches per task");
        let (lowest_biceps, lowest_triceps, dominating, lowest_cost) = (next(), next(), next(), next());
        let both = dominating.triceps_pct < ot && dominating.biceps_pct < ob;
        let one = lowest_biceps.biceps_pct < ob || lowest_triceps.triceps_pct < ot;
        out.push(TaskFrontier {
            task: spec.name.clone(),
            eta: mine.eta,
            cap_mpa: cap,
            multi_biceps_pct: mine.biceps_mvc.mean,
            multi_triceps_pct: mine.triceps_mvc.mean,
            multi_cost: mine.mean_cost,
            others_biceps_pct: ob,
            others_triceps_pct: ot,
            winnable_cells: if both { 2 } else { usize::from(one) },
            multi_cells: c.cells_won(),
            lowest_biceps,
            lowest_triceps,
            dominating,
            lowest_cost,
        });
    }
    Ok(out)
}

/// The printed comparison, one row per task.
pub fn table(rows: &[TaskFrontier]) -> String {
    let mut s = String::from(
        "%MVC biceps/triceps; \"others\" = the lowest of the other learned strategies; schedules ≤ the cap η·u_max\n\n",
    );
    let _ = writeln!(
        s,
        "{:<12}{:>7}{:>14}{:>14}{:>14}{:>14}{:>18}{:>8}{:>8}{:>14}",
        "task",
        "cap",
        "multi-task",
        "others",
        "min biceps",
        "min triceps",
        "dominating",
        "cells",
        "multi",
        "cost m/best"
    );
    let pair = |b: f64, t: f64| format!("{b:.1}/{t:.1}");
    for r in rows {
        let _ = writeln!(
            s,
            "{:<12}{:>7.3}{:>14}{:>14}{:>14}{:>14}{:>18}{:>8}{:>8}{:>14}",
            r.task,
            r.cap_mpa,
            pair(r.multi_biceps_pct, r.multi_triceps_pct),
            pair(r.others_biceps_pct, r.others_triceps_pct),
            format!("{:.1}", r.lowest_biceps.biceps_pct),
            format!("{:.1}", r.lowest_triceps.triceps_pct),
            pair(r.dominating.biceps_pct, r.dominating.triceps_pct),
            r.winnable_cells,
            r.multi_cells,
            format!("{:.3}/{:.3}", r.multi_cost, r.lowest_cost.cost),
        );
    }
    let (w, m): (usize, usize) = rows.iter().fold((0, 0), |(w, m), r| (w + r.winnable_cells, m + r.multi_cells));
    let _ = writeln!(
        s,
        "\ncells a strategy under the cap can win (by the schedules found): {w} of {}; the multi-task strategy wins {m}",
        2 * rows.len()
    );
    s
}

/// The frontier over seeds: per task, in how many seeds any assistance under the cap could
/// win each number of cells, and how many the multi-task strategy won.
pub fn over_seeds(seeds: &[Vec<TaskFrontier>]) -> String {
    let mut s = format!("over {} seeds: cells (of 2) winnable under the cap / won by multi-task\n", seeds.len());
    let Some(first) = seeds.first() else { return s };
    for (k, row) in first.iter().enumerate() {
        let winnable: Vec<String> =
            seeds.iter().filter_map(|r| r.get(k)).map(|r| r.winnable_cells.to_string()).collect();
        let won: Vec<String> = seeds.iter().filter_map(|r| r.get(k)).map(|r| r.multi_cells.to_string()).collect();
        let _ = writeln!(s, "{:<12} winnable {}   won {}", row.task, winnable.join(" "), won.join(" "));
    }
    let total = |f: fn(&TaskFrontier) -> usize| -> Vec<usize> { seeds.iter().map(|r| r.iter().map(f).sum()).collect() };
    let (w, m) = (total(|r| r.winnable_cells), total(|r| r.multi_cells));
    let _ = writeln!(s, "per seed, winnable cells: {w:?}; won by multi-task: {m:?} (of {})", 2 * first.len());
    s
}
