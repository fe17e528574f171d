//! Every configuration key as a Markdown reference, generated from the code: keys, types and
//! values come from serializing the configs themselves, the ranges from the tables their
//! `validate` checks, so the book's page cannot drift from what a file may say (a test
//! compares the two).

use anyhow::{Context, Result};
use mtpilco_core::learn::experiment::Experiment;
use mtpilco_core::model::GpLearner;
use mtpilco_core::optim::{ConjugateGradient, Lbfgs};
use mtpilco_exo_elbow::{ExoParams, ScenarioConfig};
use std::collections::BTreeMap;
use std::fmt::Write;

/// The experiment every generic example starts from.
const CARTPOLE: &str = include_str!("../../plugins/classic/experiments/cartpole.toml");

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
        "\nThe other tables (`[problem]`, `[policy]`, `[cost]`, `[parametrization]`, `[exploration]`)\n\
         name a component by `type`; `mtpilco list` prints those a build has, and the chapter on\n\
         experiments their keys.\n",
    );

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
    optional(&mut out, &[("extra_methods", "array of `\"eta-informed\"`", "`[]`", "—", "—")]);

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
