//! `mtpilco sweep plan | run | exec | merge | status`: many runs of the paper's protocol, on
//! this machine or as a Slurm job array, merged back into the summaries of `exo reproduce
//! --seeds`.

use anyhow::{Context, Result, bail};
use clap::Subcommand;
use mtpilco_exo_elbow::scenarios::sweep::{self, Plan, RunState, SweepFile};
use std::path::{Path, PathBuf};

#[derive(Subcommand)]
pub enum Sweep {
    /// Plans a sweep: every run (scenario × variant × subject) in DIR/sweep.json with its folder
    /// and exact command, each variant's scenario under DIR/configs/; prints the count and an
    /// estimate of core-hours from a short calibration run.
    Plan {
        /// The sweep file (TOML: scenarios, subjects or subject_files, extra_rows, short,
        /// [variants]).
        sweep: PathBuf,
        /// The sweep folder.
        #[arg(long)]
        out: PathBuf,
        /// No calibration run (no estimate).
        #[arg(long)]
        no_calibration: bool,
    },
    /// Runs the plan's unfinished runs: on this machine (--local), or as one Slurm job array
    /// with a merge job after it (--slurm). Finished runs are skipped; a killed run resumes.
    Run {
        /// The sweep folder of `sweep plan`.
        dir: PathBuf,
        /// On this machine.
        #[arg(long, conflicts_with = "slurm")]
        local: bool,
        /// Runs at a time with --local (default: one per core, each on one thread).
        #[arg(short = 'j', long)]
        jobs: Option<usize>,
        /// As a Slurm job array (sbatch), and a merge job after it (afterok).
        #[arg(long)]
        slurm: bool,
        /// Slurm partition.
        #[arg(long)]
        partition: Option<String>,
        /// Slurm time limit per task (e.g. 01:00:00).
        #[arg(long)]
        time: Option<String>,
        /// CPUs per array task (RAYON_NUM_THREADS is set from SLURM_CPUS_PER_TASK).
        #[arg(long, default_value_t = 1)]
        cpus_per_task: usize,
        /// At most this many array tasks at once.
        #[arg(long)]
        max_parallel: Option<usize>,
        /// More sbatch options, one per flag (e.g. --sbatch-arg=--mem=2G).
        #[arg(long = "sbatch-arg", allow_hyphen_values = true)]
        sbatch_args: Vec<String>,
        /// Only the runs that failed or were cut short (resubmitted).
        #[arg(long)]
        failed: bool,
        /// Print the batch scripts; submit nothing.
        #[arg(long)]
        dry_run: bool,
        /// With --slurm: wait until the array and the merge job have left the queue.
        #[arg(long)]
        wait: bool,
    },
    /// Runs one run of the plan (what an array task does): marks it started, runs its exact
    /// command, marks it done or failed.
    Exec {
        /// The sweep folder.
        dir: PathBuf,
        /// The run's index in sweep.json.
        index: usize,
    },
    /// Reads every finished run back and writes the summaries per scenario and variant under
    /// DIR/merged/ (the tables, chart and paired comparisons of `exo reproduce --seeds`);
    /// refuses unfinished runs and runs of another plan or version, naming them.
    Merge {
        /// The sweep folder.
        dir: PathBuf,
    },
    /// Where every run stands (from the run folders, and the Slurm queue where there is one).
    Status {
        /// The sweep folder.
        dir: PathBuf,
    },
}

/// A full run of the bundled weights scenario over a short one (`short = true`), one thread,
/// paper's rows: 62 s against 0.46–0.51 s on a 2-core AMD EPYC (2026-12-24). The estimate of a
/// sweep that is not short scales its calibration run by it: a rough guide, said so (fewer
/// sessions or extra rows in a variant change the real ratio).
const FULL_OVER_SHORT: f64 = 120.0;

pub fn run(cmd: Sweep) -> Result<()> {
    match cmd {
        Sweep::Plan { sweep, out, no_calibration } => plan(&sweep, &out, no_calibration),
        Sweep::Run {
            dir,
            local,
            jobs,
            slurm,
            partition,
            time,
            cpus_per_task,
            max_parallel,
            sbatch_args,
            failed,
            dry_run,
            wait,
        } => {
            if local == slurm {
                bail!("sweep run: give --local or --slurm");
            }
            if local {
                run_local(&dir, jobs, failed)
            } else {
                let s =
                    SlurmOptions { partition, time, cpus_per_task, max_parallel, sbatch_args, failed, dry_run, wait };
                run_slurm(&dir, &s)
            }
        }
        Sweep::Exec { dir, index } => {
            let mark = sweep::exec(&dir, index)?;
            if mark.exit_code != Some(0) {
                bail!("sweep run {index} failed (exit code {:?}); see its folder", mark.exit_code);
            }
            Ok(())
        }
        Sweep::Merge { dir } => merge(&dir),
        Sweep::Status { dir } => status(&dir),
    }
}

fn plan(file: &Path, out: &Path, no_calibration: bool) -> Result<()> {
    let text = std::fs::read_to_string(file).with_context(|| format!("reading {}", file.display()))?;
    let sweep = SweepFile::from_toml(&text, &file.display().to_string())?;
    let program = std::env::current_exe().context("the path of this mtpilco")?;
    let plan = sweep::plan(&sweep, out, &program)?;
    let variants = sweep.variants().len();
    println!(
        "{} runs ({} scenarios × {} variants × {} subjects) in {}",
        plan.runs.len(),
        sweep.scenarios.len(),
        variants,
        plan.runs.len() / (sweep.scenarios.len() * variants).max(1),
        plan.dir.join(sweep::SWEEP_FILE).display()
    );
    if no_calibration {
        return Ok(());
    }
    // One subject of the first scenario and variant, short, on one thread, in a scratch folder.
    let scratch = std::env::temp_dir().join(format!("mtpilco-sweep-calibration-{}", std::process::id()));
    let first = &plan.runs[0];
    let config = sweep::run_config(first)?.change(|c| c.shorten())?;
    let config_file = scratch.join("config.toml");
    std::fs::create_dir_all(&scratch)?;
    std::fs::write(&config_file, toml::to_string(&*config)?)?;
    let t0 = std::time::Instant::now();
    let status = std::process::Command::new(&program)
        .args(["exo", "reproduce", "--seeds", "1", "--quiet", "--config"])
        .arg(&config_file)
        .arg("--out")
        .arg(scratch.join("run"))
        .env("RAYON_NUM_THREADS", "1")
        .stdout(std::process::Stdio::null())
        .status()?;
    let seconds = t0.elapsed().as_secs_f64();
    std::fs::remove_dir_all(&scratch).ok();
    if !status.success() {
        bail!("the calibration run failed");
    }
    let per_run = if sweep.short { seconds } else { seconds * FULL_OVER_SHORT };
    println!(
        "calibration: a short run took {seconds:.1} s on one core; estimate {:.2} core-hours{}",
        per_run * plan.runs.len() as f64 / 3600.0,
        if sweep.short { "" } else { " (a full run taken as 120 short ones: a rough guide)" }
    );
    Ok(())
}

/// The runs still to do: not done (or with `failed_only`, those failed or cut short).
fn todo(plan: &Plan, failed_only: bool) -> Vec<usize> {
    plan.runs
        .iter()
        .filter(|r| match sweep::state(plan, r) {
            RunState::Done => false,
            RunState::Pending => !failed_only,
            RunState::Failed | RunState::Started => true,
        })
        .map(|r| r.index)
        .collect()
}

/// Refuses to start while this sweep's Slurm array is still queued or running, or another
/// `sweep run --local` is at work on it: two workers on one run folder would corrupt it.
fn refuse_if_busy(plan: &Plan) -> Result<()> {
    let jobs = plan.dir.join("slurm").join("jobs.json");
    if let Ok(text) = std::fs::read_to_string(&jobs) {
        let j: serde_json::Value = serde_json::from_str(&text)?;
        let array = j["array"].as_str().unwrap_or_default().to_string();
        if !array.is_empty() && queue(&array).is_ok_and(|q| !q.is_empty()) {
            bail!("the sweep's job array {array} is still in Slurm's queue: wait for it (sweep status) or scancel it");
        }
    }
    let lock = plan.dir.join("local.pid");
    if let Ok(pid) = std::fs::read_to_string(&lock)
        && Path::new("/proc").join(pid.trim()).exists()
        && pid.trim() != std::process::id().to_string()
    {
        bail!("`sweep run --local` (process {}) is at work on {}", pid.trim(), plan.dir.display());
    }
    Ok(())
}

fn run_local(dir: &Path, jobs: Option<usize>, failed_only: bool) -> Result<()> {
    let plan = sweep::read_plan(dir)?;
    refuse_if_busy(&plan)?;
    std::fs::write(plan.dir.join("local.pid"), std::process::id().to_string())?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let jobs = jobs.unwrap_or(cores).max(1);
    let todo = todo(&plan, failed_only);
    println!("{} of {} runs to do, {jobs} at a time", todo.len(), plan.runs.len());
    let queue = std::sync::Mutex::new(todo.into_iter());
    let failures = std::sync::Mutex::new(vec![]);
    std::thread::scope(|s| {
        for _ in 0..jobs {
            s.spawn(|| {
                loop {
                    let Some(index) = queue.lock().expect("queue").next() else { return };
                    match sweep::exec_with_threads(dir, index, Some((cores / jobs).max(1))) {
                        Ok(m) if m.exit_code == Some(0) => {
                            println!("run {index}: done in {:.0} s", m.wall_s.unwrap_or(0.0))
                        }
                        Ok(m) => {
                            failures.lock().expect("failures").push(format!("run {index}: exit code {:?}", m.exit_code))
                        }
                        Err(e) => failures.lock().expect("failures").push(format!("run {index}: {e}")),
                    }
                }
            });
        }
    });
    let failures = failures.into_inner().expect("failures");
    std::fs::remove_file(plan.dir.join("local.pid")).ok();
    if !failures.is_empty() {
        bail!("{} runs failed: {}", failures.len(), failures.join("; "));
    }
    merge(dir)
}

fn merge(dir: &Path) -> Result<()> {
    for (scenario, variant, s) in sweep::merge(dir)? {
        println!(
            "{scenario} / {variant}: {} subjects, multi-task lowest in {} of {} %MVC cells and on {} of {} tasks on the means ({})",
            s.seeds.len(),
            s.on_means.multi_cells,
            s.on_means.cells,
            s.on_means.multi_cost_tasks,
            s.on_means.tasks,
            dir.join("merged").join(&scenario).display()
        );
    }
    Ok(())
}

struct SlurmOptions {
    partition: Option<String>,
    time: Option<String>,
    cpus_per_task: usize,
    max_parallel: Option<usize>,
    sbatch_args: Vec<String>,
    failed: bool,
    dry_run: bool,
    wait: bool,
}

/// `0-3,7,9-10`: the indices as Slurm's --array wants them.
fn array_spec(indices: &[usize]) -> String {
    let mut parts: Vec<String> = vec![];
    let mut k = 0;
    while k < indices.len() {
        let start = indices[k];
        while k + 1 < indices.len() && indices[k + 1] == indices[k] + 1 {
            k += 1;
        }
        parts.push(if indices[k] == start { start.to_string() } else { format!("{start}-{}", indices[k]) });
        k += 1;
    }
    parts.join(",")
}

/// A shell word: the text in single quotes.
fn quoted(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

fn run_slurm(dir: &Path, o: &SlurmOptions) -> Result<()> {
    let plan = sweep::read_plan(dir)?;
    if !o.dry_run {
        refuse_if_busy(&plan)?;
    }
    let indices = todo(&plan, o.failed);
    if indices.is_empty() {
        println!("every run is done; merging");
        return merge(dir);
    }
    let program = std::env::current_exe()?.display().to_string();
    let slurm = plan.dir.join("slurm");
    std::fs::create_dir_all(&slurm)?;
    let mut head = vec![format!("#SBATCH --job-name=mtpilco-sweep-{}", plan.plan)];
    if let Some(p) = &o.partition {
        head.push(format!("#SBATCH --partition={p}"));
    }
    if let Some(t) = &o.time {
        head.push(format!("#SBATCH --time={t}"));
    }
    head.extend(o.sbatch_args.iter().map(|a| format!("#SBATCH {a}")));
    let spec = array_spec(&indices) + &o.max_parallel.map(|k| format!("%{k}")).unwrap_or_default();
    let dir_q = quoted(&plan.dir.display().to_string());
    let array = format!(
        "#!/bin/bash\n{}\n#SBATCH --array={spec}\n#SBATCH --cpus-per-task={}\n#SBATCH --output={}/task-%A_%a.out\n\
         # One run of the plan per array task, on the CPUs Slurm gave it.\n\
         export RAYON_NUM_THREADS=\"${{SLURM_CPUS_PER_TASK:-1}}\"\n\
         exec {} sweep exec {dir_q} \"$SLURM_ARRAY_TASK_ID\"\n",
        head.join("\n"),
        o.cpus_per_task,
        slurm.display(),
        quoted(&program)
    );
    let merge_script = format!(
        "#!/bin/bash\n{}\n#SBATCH --cpus-per-task=1\n#SBATCH --output={}/merge-%j.out\n\
         # After every array task has succeeded (afterok): the summaries.\n\
         exec {} sweep merge {dir_q}\n",
        head.join("\n"),
        slurm.display(),
        quoted(&program)
    );
    let array_file = slurm.join("array.sh");
    let merge_file = slurm.join("merge.sh");
    std::fs::write(&array_file, &array)?;
    std::fs::write(&merge_file, &merge_script)?;
    if o.dry_run {
        println!(
            "# {}\n{array}\n# {} (submitted with --dependency=afterok:<the array's job id>)\n{merge_script}",
            array_file.display(),
            merge_file.display()
        );
        return Ok(());
    }
    let sbatch = |args: &[&str]| -> Result<String> {
        let out = std::process::Command::new("sbatch")
            .args(args)
            .output()
            .context("running sbatch (is Slurm installed and on PATH?)")?;
        if !out.status.success() {
            bail!("sbatch {}: {}", args.join(" "), String::from_utf8_lossy(&out.stderr).trim());
        }
        // --parsable prints "jobid" or "jobid;cluster".
        Ok(String::from_utf8_lossy(&out.stdout).trim().split(';').next().unwrap_or_default().to_string())
    };
    let array_job = sbatch(&["--parsable", &array_file.display().to_string()])?;
    let merge_job =
        sbatch(&["--parsable", &format!("--dependency=afterok:{array_job}"), &merge_file.display().to_string()])?;
    let jobs = serde_json::json!({ "array": array_job, "merge": merge_job, "runs": indices });
    std::fs::write(slurm.join("jobs.json"), serde_json::to_string_pretty(&jobs)?)?;
    println!(
        "submitted {} runs as job array {array_job} (array {spec}), merge job {merge_job} after it",
        indices.len()
    );
    if !o.wait {
        return Ok(());
    }
    wait_for(&array_job, &merge_job)?;
    let plan = sweep::read_plan(dir)?;
    let failed = todo(&plan, true);
    if !failed.is_empty() {
        bail!(
            "{} runs failed: {} (sweep status {}; resubmit with --failed)",
            failed.len(),
            array_spec(&failed),
            dir.display()
        );
    }
    merge(dir)
}

/// The state and reason of each of `jobs` still in Slurm's queue.
fn queue(jobs: &str) -> Result<Vec<(String, String, String)>> {
    let out = std::process::Command::new("squeue").args(["-h", "-j", jobs, "-o", "%i %T %r"]).output()?;
    Ok(String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| {
            let mut w = l.split_whitespace();
            Some((w.next()?.to_string(), w.next()?.to_string(), w.next().unwrap_or("").to_string()))
        })
        .collect())
}

/// Waits until the array has left the queue and the merge job has run or can never run (a
/// failed task: it is cancelled).
fn wait_for(array_job: &str, merge_job: &str) -> Result<()> {
    loop {
        let q = queue(&format!("{array_job},{merge_job}"))?;
        let array_left = !q.iter().any(|(id, _, _)| id.starts_with(&format!("{array_job}_")) || id == array_job);
        let merge = q.iter().find(|(id, _, _)| id == merge_job);
        match merge {
            None if array_left => return Ok(()),
            Some((_, state, reason))
                if array_left && state == "PENDING" && reason.contains("DependencyNeverSatisfied") =>
            {
                std::process::Command::new("scancel").arg(merge_job).status()?;
                return Ok(());
            }
            _ => std::thread::sleep(std::time::Duration::from_millis(500)),
        }
    }
}

fn status(dir: &Path) -> Result<()> {
    let (plan, states) = sweep::status(dir)?;
    let count = |s: RunState| states.iter().filter(|&&x| x == s).count();
    println!(
        "{} runs: {} done, {} failed, {} started (running or cut short), {} pending",
        plan.runs.len(),
        count(RunState::Done),
        count(RunState::Failed),
        count(RunState::Started),
        count(RunState::Pending)
    );
    for (run, state) in plan.runs.iter().zip(&states) {
        if matches!(state, RunState::Failed | RunState::Started) {
            println!("run {:>4} {:<8} {}", run.index, format!("{state:?}").to_lowercase(), run.folder.display());
        }
    }
    let jobs = plan.dir.join("slurm").join("jobs.json");
    if let Ok(text) = std::fs::read_to_string(&jobs) {
        let j: serde_json::Value = serde_json::from_str(&text)?;
        let ids = format!("{},{}", j["array"].as_str().unwrap_or_default(), j["merge"].as_str().unwrap_or_default());
        match queue(&ids) {
            Ok(q) if !q.is_empty() => q.iter().for_each(|(id, state, reason)| println!("slurm {id} {state} {reason}")),
            Ok(_) => println!("slurm: jobs {ids} have left the queue"),
            Err(_) => {}
        }
    }
    Ok(())
}
