//! A scenario's results rendered: JSON, CSV, the printed table and the grouped bar chart
//! (SVG and PNG), from the results they are given.

use crate::scenarios::results::{Comparison, Results, Stat, TaskResult, compare_multitask};
use mtpilco_core::{Error, Result};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::Path;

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
        (1100, 1200),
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
/// per method with its cells; the first column is as wide as the longest method name (a
/// longer title gets a line of its own), the others 16 or as wide as their longest cell.
pub fn grid(s: &mut String, title: &str, tasks: &[(String, bool)], rows: &[(String, Vec<String>)]) {
    let width = rows.iter().map(|(m, _)| m.chars().count() + 2).chain([28]).max().unwrap_or(28);
    let cell = rows.iter().flat_map(|(_, c)| c.iter().map(|c| c.chars().count() + 2)).chain([16]).max().unwrap_or(16);
    if title.chars().count() < width {
        let _ = write!(s, "\n{title:<width$}");
    } else {
        let _ = write!(s, "\n{title}\n{:width$}", "");
    }
    for (t, training) in tasks {
        let _ = write!(s, "{:>cell$}", format!("{t}{}", if *training { "" } else { "*" }));
    }
    s.push('\n');
    for (m, cells) in rows {
        let _ = write!(s, "{m:<width$}");
        for c in cells {
            let _ = write!(s, "{c:>cell$}");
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
    // The names' column, as wide as the longest name (28 at least, as the grids).
    let w = r.methods.iter().map(|m| m.name.chars().count() + 2).chain([28]).max().unwrap_or(28);
    s.push_str("\nmax tracking error (% of amplitude), interaction (s)\n");
    for m in &r.methods {
        let worst = m.tasks.iter().map(|t| t.max_tracking_error_pct).fold(0.0, f64::max);
        let _ = writeln!(s, "{:<w$}{:>8.1}{:>8.0}", m.name, worst, m.interaction_s);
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
            format!("{:<w$}{}", m.name, per.join("  "))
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenarios::results::MethodResult;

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
