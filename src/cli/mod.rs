//! The `mtpilco` command line, as a library function: the `mtpilco` binary runs it with the
//! bundled plugins, and a robot crate's own binary runs it with its plugins added
//! (`mtpilco::cli::run(registry)`), so every subcommand knows the robot's types.

use crate::core::learn::exploration::Exploration;
use crate::core::learn::observer::Silent;
use crate::core::learn::settings::{HorizonSchedule, LearningSettings};
use crate::core::optim::{Lbfgs, checked_optimizer};
use crate::core::policy::Squash;
use crate::core::system::HeldRandomControls;
use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use mtpilco_classic::{
    CartPoleScenario, CartPoleTargets, ComparisonBudget, TargetAs, TargetResult, centers_on_trials, compare_targets,
    drawn_swingup_policy,
};
use mtpilco_golden::load_objective_cases;
use nalgebra::DVector;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Parser)]
#[command(name = "mtpilco", version, about = "Multi-task model-based reinforcement learning (PILCO family)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

mod cli_reference;
mod config_reference;
mod exo_cli;
mod exo_device_cli;
mod exo_display_cli;
mod scaling;
mod session_cli;
mod session_plots;
mod sweep_cli;

#[derive(Subcommand)]
enum Command {
    /// Runs an experiment (a TOML file or a bundled name) in a session folder, durably: every
    /// trial, a checkpoint after each iteration, the final policy.
    Learn {
        /// An experiment TOML file, or the name of a bundled one (`mtpilco list`).
        config: String,
        /// The session folder (created; a folder of another experiment is refused).
        #[arg(long)]
        out: PathBuf,
        /// No progress lines.
        #[arg(long)]
        quiet: bool,
        /// One JSON line per iteration instead of the progress lines.
        #[arg(long)]
        json: bool,
    },
    /// Continues a session folder from its checkpoint.
    Resume {
        /// The session folder of `mtpilco learn`.
        session: PathBuf,
        /// No progress lines.
        #[arg(long)]
        quiet: bool,
        /// One JSON line per iteration instead of the progress lines.
        #[arg(long)]
        json: bool,
    },
    /// Runs the learned policy of a session on one of its tasks, with any task parameter.
    Evaluate {
        /// The session folder of `mtpilco learn`.
        session: PathBuf,
        /// Task index (0-based).
        #[arg(long, default_value_t = 0)]
        task: usize,
        /// Task parameter η (the task's own if absent).
        #[arg(long, num_args = 1..)]
        eta: Option<Vec<f64>>,
        /// Real trials of the policy.
        #[arg(long, default_value_t = 5)]
        repetitions: usize,
        /// Keep every trial in this folder the moment it ends (JSON, CSV and .npy), with the
        /// summary as evaluation.json.
        #[arg(long)]
        out: Option<PathBuf>,
        /// One JSON line instead of the lines per trial.
        #[arg(long)]
        json: bool,
    },
    /// Plots a session: cost per iteration, and the predicted state distribution against the
    /// last trial (SVG and PNG in <session>/plots).
    Plot {
        /// The session folder of `mtpilco learn`.
        session: PathBuf,
    },
    /// The registered plugins, their systems, problem types and bundled configs.
    List {
        /// System plugins to load at run time (shared libraries exporting mtpilco_system_v2 or _v1).
        #[arg(long = "load")]
        libraries: Vec<PathBuf>,
    },
    /// The elbow-exoskeleton experiments (simulated user).
    Exo {
        #[command(subcommand)]
        what: exo_cli::Exo,
    },
    /// Sweeps of the exoskeleton experiments: scenarios × variants × subjects as independent
    /// runs, on this machine or as a Slurm job array, merged back into summaries.
    Sweep {
        #[command(subcommand)]
        what: sweep_cli::Sweep,
    },
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        what: Bench,
    },
    /// Prints a reference page of the book, generated from the binary.
    Reference {
        #[command(subcommand)]
        what: Reference,
    },
}

#[derive(Subcommand)]
enum Reference {
    /// The command line, every subcommand and argument, as Markdown.
    Cli,
    /// Every configuration key (experiment, scenario, simulated user) with its type, value
    /// and range, as Markdown.
    Config,
}

#[derive(Subcommand)]
enum Bench {
    /// Cart-pole swing-up from scratch with the original PILCO's settings, over several seeds:
    /// per seed, whether a real trial swung up and how much interaction it took.
    Cartpole {
        /// Number of seeds.
        #[arg(long, default_value_t = 10)]
        seeds: u64,
        /// First seed (seeds S, S+1, …).
        #[arg(long, default_value_t = 1)]
        first_seed: u64,
        #[command(flatten)]
        budget: SearchBudget,
        /// A TOML file with an `[exploration]` table (as in an experiment) for the initial
        /// trial, instead of the uniform random forces of --explore-hold.
        #[arg(long)]
        explore_with: Option<PathBuf>,
        /// One JSON line instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Multi-task cart-pole: learns one policy for several target cart positions (the target
    /// reaches it as an offset of the cart position by default, or as an input: `--target-as`)
    /// and, with the same budget, one policy per test target alone; prints
    /// the real cost of each on the test targets (targets the multi-task policy never saw).
    CartpoleTargets(TargetsBench),
    /// Times J(θ) + dJ/dθ on every case of a golden `value.json` or `value_multitask.json`
    /// file and prints one JSON line per case, with the errors against the file's outputs.
    Objective {
        /// The golden file.
        file: PathBuf,
        /// Timed runs after one warm-up run.
        #[arg(long, default_value_t = 30)]
        runs: usize,
    },
    /// How the time of J(θ) + dJ/dθ and of GP training grows with the training points n,
    /// the tasks M, the basis functions N and the horizon H, each varied alone from the
    /// paper-size case of a golden value.json; prints medians and the fitted exponent of
    /// each (the slope of log time on log size).
    Scaling {
        /// The golden file with the paper-size case (tests/golden/value.json).
        file: PathBuf,
        /// Timed runs per size after one warm-up run (GP training: at most 3).
        #[arg(long, default_value_t = 7)]
        runs: usize,
        /// The three smallest sizes of each sweep only.
        #[arg(long)]
        quick: bool,
        /// The sweeps as JSON instead of the table.
        #[arg(long)]
        json: bool,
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
        let median = mtpilco_core::math::stats::median(&mut times);
        let line = serde_json::json!({
            "file": file.display().to_string(),
            "case": case.name,
            "tasks": case.tasks.len(),
            "params": case.params(),
            "median_ms": median,
            "min_ms": times[0],
            "simd": mtpilco_core::math::simd::level().name(),
            "runs": runs,
            "rel_err_J": ((j - case.expected_j) / case.expected_j).abs(),
            "rel_err_grad": rel_norm_err(g.as_slice(), case.expected_grad.as_slice()),
        });
        println!("{line}");
    }
    Ok(())
}

/// The policy-search budget of a cart-pole run.
#[derive(Clone, Copy, clap::Args)]
struct SearchBudget {
    /// Learning iterations per seed (the budget: 4 s of interaction each).
    #[arg(long, default_value_t = 15)]
    iterations: usize,
    /// L-BFGS iterations per policy optimization.
    #[arg(long, default_value_t = 300)]
    optimizer_iterations: u64,
    /// Policy optimizations per iteration (the first from the current θ, the others from
    /// θ perturbed by --restart-noise); the best predicted cost wins.
    #[arg(long, default_value_t = 1)]
    restarts: usize,
    /// Standard deviation of the perturbation of θ for each restart.
    #[arg(long, default_value_t = 0.1)]
    restart_noise: f64,
    /// How the policy bounds the force: `sat`, the original's cart-pole saturation
    /// u_max·(9 sin ũ + sin 3ũ)/8, or `sin`, u_max·sin ũ.
    #[arg(long, default_value = "sat", value_parser = parse_squash)]
    squash: Squash,
    /// Further policy optimizations per iteration, each from a freshly drawn initial policy
    /// (the original's initialization, a new seed each); the best predicted cost wins. 0 is
    /// the original.
    // 3, not the original's 0: over seeds 1–10, 0 swung up in 6, 2 in 10 (median 20 s, later
    // 24 s on other rounding), 3 in 10 with a median of 20 s (2026-12-21). On two cores the
    // four optimizations take two rounds, as three do.
    #[arg(long, default_value_t = 3)]
    fresh_restarts: usize,
    /// Move the policy's basis functions onto states of the random trial (instead of
    /// the original's: drawn from the start distribution).
    #[arg(long)]
    centers_on_trial: bool,
    /// Control steps each random control of the initial trial is held for (1: a new
    /// draw every step, the original's exploration).
    #[arg(long, default_value_t = 1)]
    explore_hold: usize,
    /// The original's `cost.expl` b: the policy is optimized on E[c] + b·sd[c] (b < 0
    /// favours uncertain predictions); 0 is the original's cart-pole setting. The success
    /// test does not change.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    exploration: f64,
    /// Horizon (steps of 0.1 s) the policy is first optimized on; it grows by
    /// --horizon-step, within the iteration, each time the prediction's last step costs less
    /// than 0.3, up to the 4 s horizon (40: the original's fixed horizon). The real trials
    /// stay 4 s long and the success test does not change.
    // 30, not the original's 40: over 10 seeds, 30 swung up in 8, 40 in 7.
    #[arg(long, default_value_t = 30)]
    horizon_start: usize,
    /// Steps the horizon grows by (see --horizon-start).
    #[arg(long, default_value_t = 10)]
    horizon_step: usize,
    /// Policy trials last as long as the horizon they were optimized on (3 s, then 4 s)
    /// instead of 4 s each; only a 4 s trial can count as a success.
    #[arg(long)]
    trials_follow_horizon: bool,
}

/// Learns the swing-up for one seed; stops at the first real trial that succeeds. Returns
/// (success, seconds of interaction used).
fn cartpole_seed(seed: u64, budget: SearchBudget, initial: Option<&dyn Exploration>) -> Result<(bool, f64)> {
    let SearchBudget {
        iterations,
        optimizer_iterations,
        restarts,
        restart_noise,
        squash,
        fresh_restarts,
        centers_on_trial,
        explore_hold,
        exploration,
        horizon_start,
        horizon_step,
        trials_follow_horizon,
    } = budget;
    let mut sc = CartPoleScenario::new(seed, 0.0)?;
    sc.cost.inner = sc.cost.inner.with_exploration(exploration);
    sc.settings.optimizer = checked_optimizer(Lbfgs { max_iters: optimizer_iterations, ..Default::default() })?;
    sc.settings.session = sc.settings.session.change(|s| {
        s.restarts = restarts;
        s.restart_noise = restart_noise;
        if horizon_start < s.horizon {
            s.horizon_schedule = Some(HorizonSchedule {
                start: horizon_start,
                step: horizon_step,
                grow_below: 0.3,
                trials_follow: trials_follow_horizon,
            });
        }
        s.fresh_restarts = fresh_restarts;
    })?;
    let u_max = DVector::from_element(1, sc.system.params.u_max);
    sc.policy = sc.policy.with_squash(squash);
    let mut learner = sc.learner()?;
    learner.set_fresh_policy(Box::new(move |tasks, seed| {
        drawn_swingup_policy(seed, squash, centers_on_trial.then_some(tasks[0].trials.as_slice()))
    }));
    learner.initial_trials_with(
        &mut |_, j, rng| match initial {
            Some(e) => Ok(e.controller(j, rng)),
            None => Ok(Box::new(HeldRandomControls::new(u_max.clone(), explore_hold, rng))),
        },
        &mut Silent,
    )?;
    if centers_on_trial {
        let centered = centers_on_trials(learner.policy(), learner.layout(), &learner.tasks()[0].trials, seed)?;
        learner.set_policy(centered)?;
    }
    for it in 0..iterations {
        learner.iterate(it, &mut Silent)?;
        let trial = learner.tasks()[0].trials.last().expect("a trial was just run");
        if sc.success(trial) {
            return Ok((true, learner.interaction_seconds()));
        }
    }
    Ok((false, learner.interaction_seconds()))
}

/// `--squash`: a squashing by its config name (`sin`, `sat`).
fn parse_squash(name: &str) -> std::result::Result<Squash, String> {
    serde_json::from_value(serde_json::Value::String(name.into())).map_err(|_| format!("`{name}`: expected sin or sat"))
}

/// The `[exploration]` table of a TOML file, checked against the cart-pole's one control.
fn read_exploration(path: &Path) -> Result<Box<dyn Exploration>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    crate::core::learn::exploration::from_toml(&text, &path.display().to_string(), 1)
        .with_context(|| format!("{}", path.display()))
}

fn bench_cartpole(
    first_seed: u64,
    seeds: u64,
    budget: SearchBudget,
    exploration: Option<&dyn Exploration>,
    json: bool,
) -> Result<()> {
    let t0 = Instant::now();
    let mut runs = Vec::new();
    for seed in first_seed..first_seed + seeds {
        let ts = Instant::now();
        let (success, interaction) = cartpole_seed(seed, budget, exploration)?;
        if !json {
            println!(
                "seed {seed:>3}: {} after {interaction:.1} s of interaction ({:.0} s wall)",
                if success { "swung up" } else { "failed  " },
                ts.elapsed().as_secs_f64()
            );
        }
        runs.push(serde_json::json!({"seed": seed, "success": success, "interaction_s": interaction}));
    }
    let mut inter: Vec<f64> = runs.iter().map(|r| r["interaction_s"].as_f64().unwrap_or(f64::NAN)).collect();
    let successes = runs.iter().filter(|r| r["success"].as_bool() == Some(true)).count();
    let summary = serde_json::json!({
        "seeds": seeds,
        "successes": successes,
        "median_interaction_s": mtpilco_core::math::stats::median(&mut inter),
        "wall_s": t0.elapsed().as_secs_f64(),
        "runs": runs,
    });
    if json {
        println!("{summary}");
    } else {
        println!(
            "{successes}/{seeds} seeds swung up; median interaction {:.1} s; wall {:.0} s",
            summary["median_interaction_s"].as_f64().unwrap_or(f64::NAN),
            summary["wall_s"].as_f64().unwrap_or(f64::NAN)
        );
    }
    Ok(())
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum TargetAsArg {
    Input,
    Offset,
}

/// The multi-task cart-pole bench's settings.
#[derive(clap::Args)]
struct TargetsBench {
    /// Training targets (m).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, default_value = "-0.5,0,0.5")]
    train: Vec<f64>,
    /// Test targets (m).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, default_value = "-0.25,0.25")]
    test: Vec<f64>,
    /// Seed of the whole comparison.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Learning iterations (4 s per task each).
    #[arg(long, default_value_t = 10)]
    iterations: usize,
    /// Test trials per target and policy.
    #[arg(long, default_value_t = 10)]
    repetitions: usize,
    /// RBF basis functions of the multi-task policy.
    #[arg(long, default_value_t = 20)]
    basis: usize,
    /// L-BFGS iterations per policy optimization.
    #[arg(long, default_value_t = 300)]
    optimizer_iterations: u64,
    /// How the target reaches the multi-task policy: as an input, or as an offset of the
    /// cart position (goal-relative coordinates).
    #[arg(long, value_enum, default_value = "offset")]
    target_as: TargetAsArg,
    /// Control steps each random control of the initial trials is held for (both the
    /// multi-target and the single-target sessions).
    #[arg(long, default_value_t = 1)]
    explore_hold: usize,
    /// One dynamics model for all training targets, fitted to all their trials (the
    /// dynamics do not depend on the target), instead of one per target.
    #[arg(long)]
    shared_model: bool,
    /// Cart-position variance (m²) of the start distribution the multi-target policy is
    /// optimized from (0.01: the original's; 0.09 spreads it over the offsets between the
    /// default targets).
    #[arg(long, default_value_t = 0.09)]
    start_x_var: f64,
    /// One JSON line instead of the table.
    #[arg(long)]
    json: bool,
}

fn bench_cartpole_targets(
    TargetsBench {
        train,
        test,
        seed,
        iterations,
        repetitions,
        basis,
        optimizer_iterations,
        target_as,
        explore_hold,
        shared_model,
        start_x_var,
        json,
    }: TargetsBench,
) -> Result<()> {
    let target_as = match target_as {
        TargetAsArg::Input => TargetAs::Input,
        TargetAsArg::Offset => TargetAs::Offset,
    };
    let problem = CartPoleTargets {
        train_targets: train,
        basis_functions: basis,
        policy_seed: seed,
        target_as,
        explore_hold,
        start_x_var,
    };
    let settings = CartPoleScenario::new(seed, 0.0)?.settings;
    let optimizer = checked_optimizer(Lbfgs { max_iters: optimizer_iterations, ..Default::default() })?;
    let session = settings.session.change(|s| s.shared_model = shared_model)?;
    let settings = LearningSettings { optimizer, session, ..settings };
    let budget = ComparisonBudget { iterations, repetitions, settings };
    let r = compare_targets(&problem, &test, &budget, seed)?;
    if json {
        println!("{}", serde_json::to_string(&r)?);
        return Ok(());
    }
    let row = |who: &str, t: &TargetResult| {
        println!(
            "{who:<14} {:>+7.2} {:>9} {:>7.2} ± {:<5.2} {:>3}/{}",
            t.target,
            if t.training { "train" } else { "unseen" },
            t.mean_cost,
            t.sd_cost,
            t.successes,
            t.repetitions
        )
    };
    println!("policy         target      task    real cost      swung up");
    r.multi_task.iter().for_each(|t| row("multi-task", t));
    r.single_target.iter().for_each(|t| row("single-target", t));
    for (m, s) in r.multi_task.iter().filter(|t| !t.training).zip(&r.single_target) {
        println!("target {:+.2}: multi-task / single-target cost = {:.2}", m.target, m.mean_cost / s.mean_cost);
    }
    println!(
        "interaction: multi-task {:.0} s, each single-target {:.0} s; wall {:.0} s",
        r.multi_interaction_s, r.single_interaction_s, r.wall_s
    );
    Ok(())
}

/// A binary's whole `main`: [`main`], with a failed command printed as its error and the chain
/// of causes, never a backtrace (an error of the user's, a config field say, is not a crash,
/// whatever `RUST_BACKTRACE` says), and exit status 1.
pub fn run(registry: crate::core::plugin::registry::Registry) -> std::process::ExitCode {
    match main(registry) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("Error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// Parses the process's arguments and runs the subcommand; `registry` is what `list` shows and
/// where bundled experiment names are looked up (the problem, cost, … types a config names
/// are the ones linked into the binary, whatever the registry holds).
pub fn main(registry: crate::core::plugin::registry::Registry) -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Exo { what } => exo_cli::run(what),
        Command::Sweep { what } => sweep_cli::run(what),
        Command::Learn { config, out, quiet, json } => session_cli::learn(&config, &registry, &out, quiet, json),
        Command::Resume { session, quiet, json } => session_cli::resume(&session, quiet, json),
        Command::Evaluate { session, task, eta, repetitions, out, json } => {
            session_cli::evaluate(&session, task, eta, repetitions, out.as_deref(), json)
        }
        Command::Plot { session } => {
            for p in session_cli::plot(&session)? {
                println!("{}", p.display());
            }
            Ok(())
        }
        Command::List { libraries } => {
            session_cli::list(&registry, &libraries)?;
            Ok(())
        }
        Command::Reference { what: Reference::Cli } => {
            print!("{}", cli_reference::markdown(&mut <Cli as clap::CommandFactory>::command()));
            Ok(())
        }
        Command::Reference { what: Reference::Config } => {
            print!("{}", config_reference::markdown()?);
            Ok(())
        }
        Command::Bench { what: Bench::Objective { file, runs } } => bench_objective(&file, runs),
        Command::Bench { what: Bench::Scaling { file, runs, quick, json } } => {
            let sweeps = scaling::sweeps(&file, runs, quick)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&sweeps)?);
            } else {
                print!("{}", scaling::table(&sweeps));
            }
            Ok(())
        }
        Command::Bench { what: Bench::CartpoleTargets(bench) } => bench_cartpole_targets(bench),
        Command::Bench { what: Bench::Cartpole { seeds, first_seed, budget, explore_with, json } } => {
            let exploration = explore_with.as_deref().map(read_exploration).transpose()?;
            bench_cartpole(first_seed, seeds, budget, exploration.as_deref(), json)
        }
    }
}
