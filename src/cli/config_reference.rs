//! Every configuration key as a Markdown reference, generated from the code: keys, types and
//! values come from serializing the configs themselves, the ranges from the tables their
//! `validate` checks, so the book's page cannot drift from what a file may say (a test
//! compares the two).

use anyhow::{Context, Result};
use mtpilco_core::learn::components::{CostConfig, PolicyConfig};
use mtpilco_core::learn::experiment::Experiment;
use mtpilco_core::learn::exploration::Exploration;
use mtpilco_core::model::GpLearner;
use mtpilco_core::optim::{ConjugateGradient, Lbfgs};
use mtpilco_core::plugin::registry::registered;
use mtpilco_core::policy::TaskParametrization;
use mtpilco_exo_elbow::{ExoParams, ScenarioConfig};
use std::collections::BTreeMap;
use std::fmt::Write;

/// The experiment every generic example starts from.
const CARTPOLE: &str = include_str!("../../plugins/classic/experiments/cartpole.toml");

/// Examples of the components, by table and type, with the file they come from: the book's
/// listings and a test config (which the tests also parse), and those no file shows.
const EXAMPLES: [(&str, &str); 5] = [
    (
        "book/listings/cost-policy-parametrization.toml",
        include_str!("../../book/listings/cost-policy-parametrization.toml"),
    ),
    ("book/listings/exploration-uniform.toml", include_str!("../../book/listings/exploration-uniform.toml")),
    ("book/listings/exploration-prescribed.toml", include_str!("../../book/listings/exploration-prescribed.toml")),
    ("tests/configs/cartpole-linear-cg.toml", include_str!("../../tests/configs/cartpole-linear-cg.toml")),
    ("the generator", MORE_EXAMPLES),
];

/// The built-in components, and their keys, no listing shows: tables named `<table>.<label>`.
const MORE_EXAMPLES: &str = r#"
[cost.quadratic]
type = "quadratic"
diagonal = [1.0, 0.0, 0.0, 0.0]
target = [0.0, 0.0, 0.0, 0.0]

[cost.quadratic-weights]
type = "quadratic"
weights = [[1.0, 0.0], [0.0, 0.5]]
target = [0.0, 0.0]

[cost.saturating-diagonal]
type = "saturating"
diagonal = [1.0, 0.0]
width = 0.5
target = [0.0, 0.0]

[policy.rbf]
type = "rbf"
basis_functions = 10
target_sd = 0.1
squash = "sin"

[policy.linear]
type = "linear"
weight_sd = 0.01
squash = "sat"

[parametrization.task-input]
type = "task-input"

[parametrization.eta-scaling-with-input]
type = "eta-scaling-with-input"

[parametrization.task-offset]
type = "task-offset"
inputs = [0]
"#;

/// Every example of `[table] type = name`, with its file.
fn examples(table: &str, name: &str) -> Result<Vec<(&'static str, toml::Table)>> {
    let mut found = vec![];
    for (file, text) in EXAMPLES {
        let parsed: toml::Table = text.parse().with_context(|| file.to_string())?;
        let Some(t) = parsed.get(table).and_then(toml::Value::as_table) else { continue };
        let candidates = std::iter::once(t).chain(t.values().filter_map(toml::Value::as_table));
        found.extend(
            candidates.filter(|c| c.get("type").and_then(toml::Value::as_str) == Some(name)).map(|c| (file, c.clone())),
        );
    }
    Ok(found)
}

/// What a component table's heading says beyond its types: for `[cost]`, the state it is built for.
fn table_note(table: &str) -> &'static str {
    match table {
        "cost" => {
            "\nA `[cost]` table is built once, for the raw state of the first task (D entries, never \
             the sin/cos-augmented state; every task's state has the same size), and scores every \
             task in place of the problem's cost. Its vectors have D entries, plus two for each \
             entry its own `angles` lists (the sine and cosine the saturating cost appends).\n"
        }
        _ => "",
    }
}

/// A table per registered type of the component trait `T`, `[table]` in a file.
fn components<T: ?Sized>(out: &mut String, table: &str) -> Result<()>
where
    Box<T>: serde::Serialize + serde::de::DeserializeOwned,
{
    let names = registered::<T>();
    let _ = write!(out, "\n### `[{table}]`\n\nTypes this build registers: {}.\n", names.join(", "));
    out.push_str(table_note(table));
    let parse = |t: &toml::Table| -> std::result::Result<toml::Table, String> {
        let component: Box<T> = toml::Value::Table(t.clone()).try_into().map_err(|e: toml::de::Error| e.to_string())?;
        match toml::Value::try_from(&component) {
            Ok(toml::Value::Table(back)) => Ok(back),
            other => Err(format!("written back as {other:?}")),
        }
    };
    for name in names {
        let found = examples(table, &name)?;
        if found.is_empty() {
            let _ = write!(
                out,
                "\n`type = \"{name}\"`: registered by a plugin; its keys are in the plugin's documentation.\n"
            );
            continue;
        }
        let mut rows = BTreeMap::new();
        let mut files = vec![];
        for (file, ex) in &found {
            parse(ex).map_err(|e| anyhow::anyhow!("{file}: [{table}] type = \"{name}\": {e}"))?;
            for (key, value) in ex.iter().filter(|(k, _)| *k != "type") {
                if rows.contains_key(key) {
                    continue;
                }
                let mut without = ex.clone();
                without.remove(key);
                let absent = match parse(&without) {
                    Err(_) => "required".to_string(),
                    Ok(back) => back.get(key.as_str()).map_or("absent".to_string(), shown),
                };
                rows.insert(
                    key.clone(),
                    format!("| `{table}.{key}` | {} | {absent} | {} |", kind(value), shown(value)),
                );
                let file = if file.ends_with(".toml") { format!("`{file}`") } else { file.to_string() };
                if !files.contains(&file) {
                    files.push(file);
                }
            }
        }
        if rows.is_empty() {
            let _ = write!(out, "\n`type = \"{name}\"` takes no other key.\n");
            continue;
        }
        let _ = write!(
            out,
            "\n`type = \"{name}\"` (examples from {}):\n\n| key | type | when absent | example |\n|---|---|---|---|\n",
            files.join(" and ")
        );
        for row in rows.values() {
            let _ = writeln!(out, "{row}");
        }
    }
    Ok(())
}

/// Ranges by dotted key: lowest, highest (either may be open).
type Ranges = BTreeMap<String, (String, String)>;

fn closed(entries: impl IntoIterator<Item = (String, f64, f64)>) -> Ranges {
    entries.into_iter().map(|(k, lo, hi)| (k, (lo.to_string(), hi.to_string()))).collect()
}

/// The reference page.
pub fn markdown() -> Result<String> {
    let mut out = String::from(
        "# Reference: configuration keys\n\n\
         Generated from the code: `cargo run --release -- reference config > book/src/reference-config.md`\n\
         (`tests/cli_reference.rs` fails when this page and the binary disagree). Types and values\n\
         are what the configs serialize to; ranges are the ones their validation checks (a value\n\
         outside is refused with an error naming the key). Where the column is the defaults, a\n\
         key absent from a file keeps that value; elsewhere it shows a bundled file's values.\n",
    );

    let cartpole = Experiment::from_toml(CARTPOLE, "cartpole.toml")?;
    let written: toml::Table = cartpole.to_toml()?.parse().context("the cart-pole experiment written back")?;
    out.push_str(
        "\n## Experiment files (`mtpilco learn FILE`)\n\n\
         `[session]`, with the values of the bundled cart-pole experiment \
         (`plugins/classic/experiments/cartpole.toml`):\n\n",
    );
    let mut ranges: Ranges =
        closed(cartpole.session.count_ranges().iter().map(|(k, _, lo, hi)| (k.to_string(), *lo as f64, *hi as f64)));
    ranges.insert("session.restart_noise".into(), ("0".into(), "—".into()));
    table(&mut out, "session", written.get("session"), &ranges, "cart-pole's value");
    optional(
        &mut out,
        &[
            ("session.fresh_restarts", "integer", "`0`", "0", "100"),
            ("session.horizon_schedule", "table `{ start, step, grow_below }`", "absent", "—", "—"),
            ("session.model_context", "array of `\"task\"`, `\"step\"`", "`[]`", "—", "—"),
        ],
    );

    out.push_str("\n`[model]`, `type = \"gp\"` (the default model), with its defaults:\n\n");
    let gp = GpLearner::default();
    let mut ranges: Ranges =
        closed(gp.count_ranges().iter().map(|(k, _, lo, hi)| (k.to_string(), *lo as f64, *hi as f64)));
    for (k, _) in gp.positive() {
        ranges.insert(k.to_string(), ("> 0".into(), "—".into()));
    }
    table(&mut out, "model", Some(&toml::Value::try_from(&gp)?), &ranges, "default");
    let lbfgs = Lbfgs::default();
    let cg = ConjugateGradient::default();
    for (title, value, budgets) in [
        ("`[optimizer]`, `type = \"lbfgs\"` (the default optimizer)", toml::Value::try_from(&lbfgs)?, lbfgs.budgets()),
        ("`[optimizer]`, `type = \"conjugate-gradient\"`", toml::Value::try_from(&cg)?, cg.budgets()),
    ] {
        let _ = write!(out, "\n{title}, with its defaults:\n\n");
        let mut ranges: Ranges =
            budgets.iter().map(|(k, _)| (format!("optimizer.{k}"), ("1".into(), "—".into()))).collect();
        ranges.insert("optimizer.relative_decrease".into(), ("0".into(), "< 1".into()));
        table(&mut out, "optimizer", Some(&value), &ranges, "default");
    }
    out.push_str(
        "\nThe tables below name a component by `type`, in place of the problem's own; `mtpilco list`\n\
         prints those a build has (`[problem]` types are the plugins': see their chapters). Per\n\
         type, its keys from an example the generator parses: a key is required when the example\n\
         without it is refused; otherwise the column shows what the type writes back in its place\n\
         (\"absent\" when nothing). Values are checked when the component is built for the problem,\n\
         with errors naming the key.\n",
    );
    components::<dyn CostConfig>(&mut out, "cost")?;
    components::<dyn PolicyConfig>(&mut out, "policy")?;
    components::<dyn TaskParametrization>(&mut out, "parametrization")?;
    components::<dyn Exploration>(&mut out, "exploration")?;

    let weights = ScenarioConfig::bundled("weights")?;
    out.push_str(
        "\n## Scenario files (`mtpilco exo reproduce --scenario FILE`)\n\n\
         With the values of the bundled `weights` scenario (`exo_elbow/scenarios/weights.toml`); \
         `[[train]]` and `[[test]]` list tasks (each `name`, `load_kg`, `amplitude_rad`, `eta` \
         in [0, 10] with η·u_max within the pressure limit):\n\n",
    );
    let mut scenario = toml::Value::try_from(&weights)?;
    if let Some(t) = scenario.as_table_mut() {
        for key in ["train", "test", "user_params"] {
            t.remove(key);
        }
    }
    let ranges = closed(weights.ranges().into_iter().map(|(k, _, lo, hi)| (k.to_string(), lo, hi)));
    table(&mut out, "", Some(&scenario), &ranges, "weights");
    optional(
        &mut out,
        &[(
            "extra_methods",
            "array of `\"eta-informed\"`, `\"shared-eta-model\"`, `\"phase-input\"`",
            "`[]`",
            "—",
            "—",
        )],
    );

    out.push_str(
        "\n## Sweep files (`mtpilco sweep plan FILE`)\n\n\
         A sweep is scenarios × variants × subjects, one run each (`mtpilco sweep`):\n\n\
         | key | type | default | meaning |\n\
         |---|---|---|---|\n\
         | `scenarios` | array of strings | required | bundled scenario names (`weights`, `trajectories`) or scenario files (`.toml`) |\n\
         | `subjects` | integer | 0 | how many drawn subjects: seeds `first_subject` … `first_subject + subjects − 1`, seed k on subject k as in `exo reproduce --seeds` |\n\
         | `first_subject` | integer | each scenario's `seed` | the first subject's seed |\n\
         | `subject_files` | array of paths | `[]` | user files (as `--user FILE` takes them) instead of drawn subjects, one run each; give these or `subjects` |\n\
         | `extra_rows` | bool | `false` | the methods beyond the paper too (`--extra-rows`) |\n\
         | `short` | bool | `false` | every scenario cut to the CI budgets (one session, two initial trials, one learning trial, ten basis functions, two test repetitions) |\n\
         | `[variants]` | table of arrays | none | a scenario key (dotted for nested tables) → the values it takes; the runs cover the cross product, each variant checked as a scenario |\n",
    );

    let user = ExoParams::default();
    out.push_str(
        "\n## The simulated user (`[user_params]` of a scenario, or `--user FILE`)\n\n\
         With the defaults (the `default` preset); where a value departs from the model notes, \
         `exo_elbow/src/user/params.rs` says why where it is set:\n\n",
    );
    let ranges = closed(user.ranges().into_iter().map(|(k, _, lo, hi)| (k.to_string(), lo, hi)));
    table(&mut out, "", Some(&toml::Value::try_from(&user)?), &ranges, "default");
    Ok(out)
}

/// One table: a row per leaf key under `prefix`.
fn table(out: &mut String, prefix: &str, value: Option<&toml::Value>, ranges: &Ranges, column: &str) {
    let _ = writeln!(out, "| key | type | {column} | lowest | highest |\n|---|---|---|---|---|");
    let mut rows = vec![];
    if let Some(v) = value {
        leaves(prefix, v, &mut rows);
    }
    for (key, v) in rows {
        let (lo, hi) = ranges.get(&key).cloned().unwrap_or_else(|| ("—".into(), "—".into()));
        let _ = writeln!(out, "| `{key}` | {} | {} | {lo} | {hi} |", kind(&v), shown(&v));
    }
}

/// Rows for keys a config leaves out when they hold their default: (key, type, default,
/// lowest, highest).
fn optional(out: &mut String, rows: &[(&str, &str, &str, &str, &str)]) {
    for (key, kind, default, lo, hi) in rows {
        let _ = writeln!(out, "| `{key}` | {kind} | {default} (when absent) | {lo} | {hi} |");
    }
}

fn leaves(prefix: &str, v: &toml::Value, rows: &mut Vec<(String, toml::Value)>) {
    match v.as_table() {
        Some(t) => {
            for (k, child) in t {
                let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                leaves(&key, child, rows);
            }
        }
        None => rows.push((prefix.to_string(), v.clone())),
    }
}

fn kind(v: &toml::Value) -> &'static str {
    match v {
        toml::Value::String(_) => "string",
        toml::Value::Integer(_) => "integer",
        toml::Value::Float(_) => "float",
        toml::Value::Boolean(_) => "bool",
        toml::Value::Datetime(_) => "date",
        toml::Value::Array(_) => "array",
        toml::Value::Table(_) => "table",
    }
}

fn shown(v: &toml::Value) -> String {
    match v {
        toml::Value::Array(a) if a.len() > 4 => format!("{} entries", a.len()),
        other => format!("`{other}`"),
    }
}
