//! Sweeps: the paper's protocol over many simulated subjects, scenarios and variants, planned
//! as independent runs (one subject of one scenario and variant each, in a folder of its own),
//! run on this machine or as a Slurm job array, and merged back into the summaries `exo
//! reproduce --seeds` writes. A run never writes outside its folder, so runs on a cluster's
//! shared filesystem never collide.
//!
//! The sweep file (TOML):
//!
//! ```toml
//! scenarios = ["weights", "trajectories"]   # bundled names or scenario files
//! subjects = 10                             # subjects first_subject, first_subject + 1, …
//! first_subject = 1                         # default: each scenario's seed
//! # subject_files = ["alice.toml"]          # or: user files, one run each, as they are
//! extra_rows = false                        # the methods beyond the paper too
//! short = false                             # the CI budgets (one session, two trials, …)
//! [variants]                                # any scenario field, a list of values each:
//! sessions = [1, 3]                         # the runs are the cross product
//! ```

use crate::scenarios::results::Results;
use crate::scenarios::scenario::{ExtraMethod, ScenarioConfig};
use crate::scenarios::seeds::{Summary, summarize, write_summary};
use mtpilco_core::error::Checked;
use mtpilco_core::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// What a sweep file says.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepFile {
    pub scenarios: Vec<String>,
    #[serde(default)]
    pub subjects: usize,
    #[serde(default)]
    pub first_subject: Option<u64>,
    #[serde(default)]
    pub subject_files: Vec<PathBuf>,
    #[serde(default)]
    pub extra_rows: bool,
    #[serde(default)]
    pub short: bool,
    /// Dotted scenario field → the values it takes (a `BTreeMap`: one order, one plan).
    #[serde(default)]
    pub variants: std::collections::BTreeMap<String, Vec<toml::Value>>,
}

/// Who a run's subject is.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Subject {
    /// Seed k: the k-th subject drawn about the scenario's user.
    Drawn(u64),
    /// A user file, as it is.
    File(PathBuf),
}

/// One run of the plan.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Run {
    pub index: usize,
    pub scenario: String,
    pub variant: String,
    pub subject: Subject,
    /// The run's folder, relative to the sweep folder.
    pub folder: PathBuf,
    /// The exact command the run is (the program first).
    pub command: Vec<String>,
}

/// `sweep.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// The software that planned it, and the plan's identity (a CRC of everything below).
    pub version: String,
    pub plan: String,
    /// The sweep folder (absolute).
    pub dir: PathBuf,
    pub sweep: SweepFile,
    pub runs: Vec<Run>,
}

/// What a run's folder says of it (written by `sweep exec`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunMark {
    pub plan: String,
    pub version: String,
    pub index: usize,
    pub host: String,
    /// The cores this process could run on (its affinity), as the run saw it.
    pub cores: usize,
    /// Wall time (s) and exit code, once finished.
    #[serde(default)]
    pub wall_s: Option<f64>,
    #[serde(default)]
    pub exit_code: Option<i32>,
}

/// Where a run stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RunState {
    Pending,
    /// Started, not finished (running now, or killed).
    Started,
    Done,
    Failed,
}

pub const SWEEP_FILE: &str = "sweep.json";
const STARTED: &str = "run-started.json";
const DONE: &str = "run-done.json";
const FAILED: &str = "run-failed.json";

fn bad(what: impl Into<String>, reason: impl Into<String>) -> Error {
    Error::Invalid { what: what.into(), reason: reason.into() }
}

impl SweepFile {
    /// Parses a sweep file, naming what is wrong.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let s: Self = toml::from_str(text).map_err(|e| bad(origin, e.to_string()))?;
        if s.scenarios.is_empty() {
            return Err(bad(format!("{origin}: scenarios"), "names no scenario"));
        }
        if (s.subjects == 0) == s.subject_files.is_empty() {
            return Err(bad(format!("{origin}: subjects"), "give either subjects (a count ≥ 1) or subject_files"));
        }
        for (field, values) in &s.variants {
            if values.is_empty() {
                return Err(bad(format!("{origin}: variants.{field}"), "lists no value"));
            }
        }
        Ok(s)
    }

    /// Every variant: its name and its field → value overrides (the cross product).
    pub fn variants(&self) -> Vec<(String, Vec<(String, toml::Value)>)> {
        let mut out: Vec<Vec<(String, toml::Value)>> = vec![vec![]];
        for (field, values) in &self.variants {
            out = out
                .into_iter()
                .flat_map(|v| {
                    values.iter().map(move |x| {
                        let mut w = v.clone();
                        w.push((field.clone(), x.clone()));
                        w
                    })
                })
                .collect();
        }
        out.into_iter()
            .map(|v| {
                let name = if v.is_empty() {
                    "default".to_string()
                } else {
                    v.iter().map(|(f, x)| format!("{f}={}", value_text(x))).collect::<Vec<_>>().join(",")
                };
                (name, v)
            })
            .collect()
    }
}

fn value_text(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// A name as a folder name: letters, digits, `.`, `-`, `_` and `=` kept, the rest `_`.
fn folder_name(s: &str) -> String {
    s.chars().map(|c| if c.is_ascii_alphanumeric() || "=.-_,".contains(c) { c } else { '_' }).collect()
}

/// `table` with the dotted `field` set to `value` (tables on the way created).
fn set_field(table: &mut toml::Table, field: &str, value: toml::Value) -> std::result::Result<(), String> {
    let mut parts: Vec<&str> = field.split('.').collect();
    let last = parts.pop().ok_or("an empty field")?;
    let mut at = table;
    for p in parts {
        at = match at.entry(p.to_string()).or_insert_with(|| toml::Value::Table(Default::default())) {
            toml::Value::Table(t) => t,
            _ => return Err(format!("{p} is not a table")),
        };
    }
    at.insert(last.to_string(), value);
    Ok(())
}

/// The scenario `name` with a variant's overrides and the sweep's options: checked, as text.
fn variant_config(sweep: &SweepFile, name: &str, overrides: &[(String, toml::Value)]) -> Result<String> {
    let base = ScenarioConfig::bundled_or_file(name)?;
    let mut table: toml::Table =
        toml::Table::try_from(&*base).map_err(|e| bad(format!("scenario {name}"), e.to_string()))?;
    for (field, value) in overrides {
        set_field(&mut table, field, value.clone()).map_err(|e| bad(format!("sweep: variants.{field}"), e))?;
    }
    let text = toml::to_string(&table).map_err(|e| bad(format!("scenario {name}"), e.to_string()))?;
    let variant = overrides.iter().map(|(f, v)| format!("{f} = {v}")).collect::<Vec<_>>().join(", ");
    let checked = ScenarioConfig::from_toml(&text, &format!("sweep: scenario {name} with variants {variant}"))?;
    let finished = checked.change(|c| {
        if sweep.short {
            c.shorten();
        }
        if sweep.extra_rows {
            for e in ExtraMethod::ALL {
                if !c.extra_methods.contains(&e) {
                    c.extra_methods.push(e);
                }
            }
        }
    })?;
    toml::to_string(&*finished).map_err(|e| bad(format!("scenario {name}"), e.to_string()))
}

/// The scenario of seed `k`: its seed k and the k-th subject drawn about its user.
fn drawn_subject(config: &str, k: u64) -> Result<String> {
    let c = ScenarioConfig::from_toml(config, "sweep scenario")?;
    let subject = c.user_params()?.drawn(k)?;
    let c = c.change(|c| {
        c.seed = k;
        c.user_params = Some(subject);
    })?;
    toml::to_string(&*c).map_err(|e| bad("config", e.to_string()))
}

/// A user file's scenario: the config with the file's user as its `[user_params]`.
fn with_user_file(config: &str, file: &Path) -> Result<String> {
    let user = std::fs::read_to_string(file).map_err(|e| bad(file.display().to_string(), e.to_string()))?;
    let user: toml::Table = toml::from_str(&user).map_err(|e| bad(file.display().to_string(), e.to_string()))?;
    let mut table: toml::Table = toml::from_str(config).map_err(|e| bad("config", e.to_string()))?;
    table.insert("user_params".into(), toml::Value::Table(user));
    let text = toml::to_string(&table).map_err(|e| bad("config", e.to_string()))?;
    ScenarioConfig::from_toml(&text, &format!("subject file {}", file.display()))?;
    Ok(text)
}

fn write(path: &Path, text: &str) -> Result<()> {
    if let Some(p) = path.parent() {
        std::fs::create_dir_all(p).map_err(|e| bad(p.display().to_string(), e.to_string()))?;
    }
    crate::reports::report::write_text(path, text)
}

/// Plans `sweep` into `dir`: every variant's scenario file under `configs/`, and `sweep.json`
/// with every run, its folder and its exact command (`program` is the mtpilco to run).
pub fn plan(sweep: &SweepFile, dir: &Path, program: &Path) -> Result<Plan> {
    std::fs::create_dir_all(dir).map_err(|e| bad(dir.display().to_string(), e.to_string()))?;
    let dir = dir.canonicalize().map_err(|e| bad(dir.display().to_string(), e.to_string()))?;
    let mut runs = vec![];
    for scenario in &sweep.scenarios {
        let stem = folder_name(Path::new(scenario).file_stem().and_then(|s| s.to_str()).unwrap_or(scenario));
        for (variant, overrides) in sweep.variants() {
            let config = variant_config(sweep, scenario, &overrides)?;
            let vdir = folder_name(&variant);
            let subjects: Vec<Subject> = if sweep.subject_files.is_empty() {
                let first = match sweep.first_subject {
                    Some(f) => f,
                    None => ScenarioConfig::from_toml(&config, scenario)?.seed,
                };
                (first..first + sweep.subjects as u64).map(Subject::Drawn).collect()
            } else {
                sweep.subject_files.iter().map(|f| Subject::File(f.clone())).collect()
            };
            for subject in subjects {
                let index = runs.len();
                let (name, text) = match &subject {
                    // Seed k on subject k, as `exo reproduce --seeds` runs it.
                    Subject::Drawn(k) => (format!("subject-{k}"), drawn_subject(&config, *k)?),
                    Subject::File(f) => (
                        folder_name(f.file_stem().and_then(|s| s.to_str()).unwrap_or("subject")),
                        with_user_file(&config, f)?,
                    ),
                };
                let file = dir.join("configs").join(&stem).join(&vdir).join(format!("{name}.toml"));
                write(&file, &text)?;
                let folder = PathBuf::from("runs").join(&stem).join(&vdir).join(&name);
                let command = vec![
                    program.display().to_string(),
                    "exo".into(),
                    "reproduce".into(),
                    "--config".into(),
                    file.display().to_string(),
                    "--quiet".into(),
                    "--out".into(),
                    dir.join(&folder).display().to_string(),
                ];
                runs.push(Run { index, scenario: stem.clone(), variant: variant.clone(), subject, folder, command });
            }
        }
    }
    let mut plan = Plan {
        version: env!("CARGO_PKG_VERSION").into(),
        plan: String::new(),
        dir: dir.clone(),
        sweep: sweep.clone(),
        runs,
    };
    let body =
        serde_json::to_string(&(&plan.version, &plan.sweep, &plan.runs)).map_err(|e| bad("plan", e.to_string()))?;
    plan.plan = format!("{:08x}", crate::wire::crc32c::crc32c(body.as_bytes()));
    write(&dir.join(SWEEP_FILE), &plan_json(&plan)?)?;
    Ok(plan)
}

/// `sweep.json`: the plan's head, then one run per line.
fn plan_json(plan: &Plan) -> Result<String> {
    let head = serde_json::json!({ "version": plan.version, "plan": plan.plan, "dir": plan.dir, "sweep": plan.sweep });
    let head = serde_json::to_string(&head).map_err(|e| bad("plan", e.to_string()))?;
    let mut out = format!("{},\"runs\":[\n", &head[..head.len() - 1]);
    for (k, r) in plan.runs.iter().enumerate() {
        out.push_str(&serde_json::to_string(r).map_err(|e| bad("plan", e.to_string()))?);
        out.push_str(if k + 1 < plan.runs.len() { ",\n" } else { "\n" });
    }
    out.push_str("]}\n");
    Ok(out)
}

/// Reads a sweep folder's plan.
pub fn read_plan(dir: &Path) -> Result<Plan> {
    let path = dir.join(SWEEP_FILE);
    let text = std::fs::read_to_string(&path)
        .map_err(|e| bad(path.display().to_string(), format!("{e} (not a folder of `sweep plan`?)")))?;
    serde_json::from_str(&text).map_err(|e| bad(path.display().to_string(), e.to_string()))
}

fn read_mark(path: &Path) -> Option<RunMark> {
    serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()
}

/// Where run `run` of `plan` stands, from its folder.
pub fn state(plan: &Plan, run: &Run) -> RunState {
    let folder = plan.dir.join(&run.folder);
    let ours = |m: &RunMark| m.plan == plan.plan && m.index == run.index;
    if read_mark(&folder.join(DONE)).is_some_and(|m| ours(&m)) {
        RunState::Done
    } else if read_mark(&folder.join(FAILED)).is_some_and(|m| ours(&m)) {
        RunState::Failed
    } else if read_mark(&folder.join(STARTED)).is_some_and(|m| ours(&m)) {
        RunState::Started
    } else {
        RunState::Pending
    }
}

/// Runs run `index` of the plan in `dir` (what one Slurm array task, or one local worker,
/// does): marks it started, runs its exact command, marks it done or failed with its exit code.
pub fn exec(dir: &Path, index: usize) -> Result<RunMark> {
    exec_with_threads(dir, index, None)
}

/// [`exec`] with the run's threads set (`RAYON_NUM_THREADS`; `None`: as this process has it).
pub fn exec_with_threads(dir: &Path, index: usize, threads: Option<usize>) -> Result<RunMark> {
    let plan = read_plan(dir)?;
    let run = plan
        .runs
        .get(index)
        .ok_or_else(|| bad(format!("sweep run {index}"), format!("the plan has {} runs", plan.runs.len())))?;
    let folder = plan.dir.join(&run.folder);
    std::fs::create_dir_all(&folder).map_err(|e| bad(folder.display().to_string(), e.to_string()))?;
    for stale in [DONE, FAILED] {
        let _ = std::fs::remove_file(folder.join(stale));
    }
    let mut mark = RunMark {
        plan: plan.plan.clone(),
        version: plan.version.clone(),
        index,
        host: std::fs::read_to_string("/proc/sys/kernel/hostname").map(|h| h.trim().to_string()).unwrap_or_default(),
        cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
        wall_s: None,
        exit_code: None,
    };
    let json = |m: &RunMark| serde_json::to_string_pretty(m).map_err(|e| bad("run mark", e.to_string()));
    crate::reports::report::write_text(&folder.join(STARTED), &json(&mark)?)?;
    let t0 = std::time::Instant::now();
    let mut command = std::process::Command::new(&run.command[0]);
    command.args(&run.command[1..]).stdout(std::process::Stdio::null());
    if let Some(n) = threads {
        command.env("RAYON_NUM_THREADS", n.to_string());
    }
    let status = command.status().map_err(|e| bad(format!("sweep run {index}: {}", run.command[0]), e.to_string()))?;
    mark.wall_s = Some(t0.elapsed().as_secs_f64());
    mark.exit_code = status.code();
    let file = if status.success() { DONE } else { FAILED };
    crate::reports::report::write_text(&folder.join(file), &json(&mark)?)?;
    Ok(mark)
}

/// The results a finished run wrote.
fn run_results(plan: &Plan, run: &Run) -> Result<Results> {
    let folder = plan.dir.join(&run.folder);
    let path = folder.join("results.json");
    let text = std::fs::read_to_string(&path).map_err(|e| bad(path.display().to_string(), e.to_string()))?;
    serde_json::from_str(&text).map_err(|e| bad(path.display().to_string(), e.to_string()))
}

/// The merged summaries of a finished sweep: per scenario and variant, the summary `exo
/// reproduce --seeds` writes (`merged/<scenario>/<variant>/summary.{txt,json}` and the chart).
/// Refuses runs not finished, and runs made by another plan or another version, naming them.
pub fn merge(dir: &Path) -> Result<Vec<(String, String, Summary)>> {
    let plan = read_plan(dir)?;
    let mut problems = vec![];
    for run in &plan.runs {
        let folder = plan.dir.join(&run.folder);
        match read_mark(&folder.join(DONE)) {
            None => problems.push(format!("run {} ({}) is {:?}", run.index, run.folder.display(), state(&plan, run))),
            Some(m) if m.plan != plan.plan => problems.push(format!(
                "run {} ({}) was made by plan {}, not {}",
                run.index,
                run.folder.display(),
                m.plan,
                plan.plan
            )),
            Some(m) if m.version != plan.version || m.version != env!("CARGO_PKG_VERSION") => problems.push(format!(
                "run {} ({}) was made by mtpilco {}; the plan is {}'s and this is {}",
                run.index,
                run.folder.display(),
                m.version,
                plan.version,
                env!("CARGO_PKG_VERSION")
            )),
            Some(_) => {}
        }
    }
    if !problems.is_empty() {
        return Err(bad(format!("sweep merge {}", dir.display()), problems.join("; ")));
    }
    let mut out = vec![];
    let mut groups: Vec<(String, String)> = vec![];
    for r in &plan.runs {
        if !groups.iter().any(|g| g.0 == r.scenario && g.1 == r.variant) {
            groups.push((r.scenario.clone(), r.variant.clone()));
        }
    }
    for (scenario, variant) in groups {
        let runs: Vec<&Run> = plan.runs.iter().filter(|r| r.scenario == scenario && r.variant == variant).collect();
        let results: Vec<Results> = runs.iter().map(|r| run_results(&plan, r)).collect::<Result<_>>()?;
        let wall: f64 =
            runs.iter().filter_map(|r| read_mark(&plan.dir.join(&r.folder).join(DONE)).and_then(|m| m.wall_s)).sum();
        let name = results.first().map(|r| r.scenario.clone()).unwrap_or_default();
        let summary = summarize(&name, &results, wall)?;
        write_summary(&plan.dir.join("merged").join(&scenario).join(folder_name(&variant)), &summary)?;
        out.push((scenario, variant, summary));
    }
    Ok(out)
}

/// The plan's runs with their states.
pub fn status(dir: &Path) -> Result<(Plan, Vec<RunState>)> {
    let plan = read_plan(dir)?;
    let states = plan.runs.iter().map(|r| state(&plan, r)).collect();
    Ok((plan, states))
}

/// The checked scenario of a run (for its estimate).
pub fn run_config(run: &Run) -> Result<Checked<ScenarioConfig>> {
    let at = run.command.iter().position(|a| a == "--config").map(|i| i + 1);
    let file = at
        .and_then(|i| run.command.get(i))
        .ok_or_else(|| bad(format!("sweep run {}", run.index), "has no --config"))?;
    ScenarioConfig::bundled_or_file(file)
}
