//! The `mtpilco` command line.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use mtpilco::golden::load_objective_cases;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Parser)]
#[command(name = "mtpilco", version, about = "Multi-task model-based reinforcement learning (PILCO family)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        what: Bench,
    },
}

#[derive(Subcommand)]
enum Bench {
    /// Times J(θ) + dJ/dθ on every case of a golden `value.json` or `value_multitask.json`
    /// file and prints one JSON line per case, with the errors against the file's outputs.
    Objective {
        /// The golden file.
        file: PathBuf,
        /// Timed runs after one warm-up run.
        #[arg(long, default_value_t = 30)]
        runs: usize,
    },
}

fn rel_norm_err(got: &[f64], want: &[f64]) -> f64 {
    let num: f64 = got.iter().zip(want).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
    let den: f64 = want.iter().map(|b| b * b).sum::<f64>().sqrt();
    num / den.max(1e-300)
}

fn bench_objective(file: &Path, runs: usize) -> Result<()> {
    let runs = runs.max(1);
    let cases = load_objective_cases(file).with_context(|| format!("loading {}", file.display()))?;
    for case in &cases {
        let (j, g, _) = case.evaluate().with_context(|| format!("case {}", case.name))?;
        let mut times = Vec::with_capacity(runs);
        for _ in 0..runs {
            let t0 = Instant::now();
            let out = case.evaluate()?;
            times.push(t0.elapsed().as_secs_f64() * 1e3);
            std::hint::black_box(out);
        }
        times.sort_by(f64::total_cmp);
        let median = if runs % 2 == 1 { times[runs / 2] } else { 0.5 * (times[runs / 2 - 1] + times[runs / 2]) };
        let line = serde_json::json!({
            "file": file.display().to_string(),
            "case": case.name,
            "tasks": case.tasks.len(),
            "params": case.params(),
            "median_ms": median,
            "min_ms": times[0],
            "runs": runs,
            "rel_err_J": ((j - case.expected_j) / case.expected_j).abs(),
            "rel_err_grad": rel_norm_err(g.as_slice(), case.expected_grad.as_slice()),
        });
        println!("{line}");
    }
    Ok(())
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Bench { what: Bench::Objective { file, runs } } => bench_objective(&file, runs),
    }
}
