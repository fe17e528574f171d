//! Every input parser under random mutations of a valid input: a named error or a value,
//! never a panic. Inputs: experiment TOML, scenario TOML, user TOML, fault plans, exploration
//! tables, checkpoint (trial) JSON through a resume, golden JSON, and the JSON config of a
//! run-time system plugin. `MTPILCO_PARSER_CASES` sets the mutations per input (CI: 150);
//! `MTPILCO_PARSER_SLOW=1` prints every mutant that took over a second.

mod common;

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::panic::{AssertUnwindSafe, catch_unwind};

/// Tokens that break grammars and ranges: brackets, quotes, non-numbers, huge numbers.
const TOKENS: &[&str] = &[
    "\"",
    "'",
    "[",
    "]",
    "{",
    "}",
    "=",
    ",",
    ":",
    "\n",
    "#",
    "nan",
    "inf",
    "-inf",
    "1e309",
    "-1",
    "0",
    "-0",
    "1e-320",
    "\"x\"",
    "true",
    "null",
    "[[train]]",
    "[session]",
    "99999999999999999999",
    "é",
    "\\u0000",
    "[]",
    "{}",
    "0.5",
    "1e6",
    "-1e6",
    "2",
    "100000",
];

/// Applies one to four random edits: delete a span or a line, insert a token, replace a
/// number, duplicate a line, truncate.
fn mutate(text: &str, rng: &mut StdRng) -> String {
    let mut s: Vec<char> = text.chars().collect();
    for _ in 0..rng.random_range(1..=4) {
        if s.is_empty() {
            s.extend("x".chars());
        }
        let at = rng.random_range(0..s.len());
        match rng.random_range(0..6) {
            0 => {
                let end = (at + rng.random_range(1..20)).min(s.len());
                s.drain(at..end);
            }
            1 => {
                let t = TOKENS[rng.random_range(0..TOKENS.len())];
                s.splice(at..at, t.chars());
            }
            2 => {
                // The number (or word) around `at`, replaced by a token.
                let is_word = |c: char| c.is_ascii_alphanumeric() || ".-+_".contains(c);
                let (mut a, mut b) = (at, at);
                while a > 0 && is_word(s[a - 1]) {
                    a -= 1;
                }
                while b < s.len() && is_word(s[b]) {
                    b += 1;
                }
                let t = TOKENS[rng.random_range(0..TOKENS.len())];
                s.splice(a..b, t.chars());
            }
            3 | 4 => {
                let lines: Vec<String> = s.iter().collect::<String>().lines().map(String::from).collect();
                if lines.is_empty() {
                    continue;
                }
                let i = rng.random_range(0..lines.len());
                let mut out = lines.clone();
                if rng.random_bool(0.5) {
                    out.insert(i, lines[i].clone());
                } else {
                    out.remove(i);
                }
                s = out.join("\n").chars().collect();
            }
            _ => s.truncate(at),
        }
    }
    s.into_iter().collect()
}

/// A structural edit of a JSON document (so that most mutants still parse as JSON and reach
/// the checks behind the grammar): a random node replaced by a number out of range, a value
/// of another type, or shortened (an array element or an object key removed, or duplicated).
fn mutate_json(text: &str, rng: &mut StdRng) -> String {
    fn nodes(v: &serde_json::Value) -> usize {
        1 + match v {
            serde_json::Value::Array(a) => a.iter().map(nodes).sum(),
            serde_json::Value::Object(o) => o.values().map(nodes).sum(),
            _ => 0,
        }
    }
    fn edit(v: &mut serde_json::Value, target: &mut usize, rng: &mut StdRng) {
        use serde_json::{Value, json};
        if *target == 0 {
            let replacements = [
                json!(-1),
                json!(0),
                json!(1e300),
                json!(-1e300),
                json!(1e-300),
                json!(3.5),
                json!(null),
                json!("x"),
                json!([]),
                json!({}),
                json!(true),
                json!(u64::MAX),
            ];
            match v {
                Value::Array(a) if !a.is_empty() && rng.random_bool(0.5) => {
                    let i = rng.random_range(0..a.len());
                    if rng.random_bool(0.5) {
                        a.remove(i);
                    } else {
                        let dup = a[i].clone();
                        a.insert(i, dup);
                    }
                }
                Value::Object(o) if !o.is_empty() && rng.random_bool(0.5) => {
                    let key = o.keys().nth(rng.random_range(0..o.len())).unwrap().clone();
                    o.remove(&key);
                }
                _ => *v = replacements[rng.random_range(0..replacements.len())].clone(),
            }
            *target = usize::MAX;
            return;
        }
        *target -= 1;
        match v {
            Value::Array(a) => a.iter_mut().for_each(|c| {
                if *target != usize::MAX {
                    edit(c, target, rng)
                }
            }),
            Value::Object(o) => o.values_mut().for_each(|c| {
                if *target != usize::MAX {
                    edit(c, target, rng)
                }
            }),
            _ => {}
        }
    }
    let Ok(mut v) = serde_json::from_str::<serde_json::Value>(text) else { return mutate(text, rng) };
    for _ in 0..rng.random_range(1..=3) {
        let mut target = rng.random_range(0..nodes(&v));
        edit(&mut v, &mut target, rng);
    }
    v.to_string()
}

fn cases() -> usize {
    std::env::var("MTPILCO_PARSER_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(150)
}

/// Runs `parse` on mutations of `valid`: it must not panic, and an error must say something.
/// Returns (accepted, refused).
fn fuzz(label: &str, valid: &str, seed: u64, parse: &dyn Fn(&str) -> Result<(), String>) -> (usize, usize) {
    parse(valid).unwrap_or_else(|e| panic!("{label}: the valid input is refused: {e}"));
    let mut rng = StdRng::seed_from_u64(seed);
    let (mut ok, mut refused) = (0, 0);
    for case in 0..cases() {
        // JSON inputs: half the mutants edited as text, half as a document.
        let json = valid.trim_start().starts_with('{');
        let text = if json && case % 2 == 1 { mutate_json(valid, &mut rng) } else { mutate(valid, &mut rng) };
        let t0 = std::time::Instant::now();
        let outcome = catch_unwind(AssertUnwindSafe(|| parse(&text)));
        if std::env::var("MTPILCO_PARSER_SLOW").is_ok() && t0.elapsed().as_secs_f64() > 1.0 {
            eprintln!("{label}, case {case}: {:.1} s on:\n{text}", t0.elapsed().as_secs_f64());
        }
        match outcome {
            Ok(Ok(())) => ok += 1,
            Ok(Err(e)) => {
                assert!(e.trim().len() >= 8, "{label}, case {case}: an error that names nothing: `{e}`\n{text}");
                refused += 1;
            }
            Err(_) => panic!("{label}, case {case}: the parser panicked on:\n{text}"),
        }
    }
    eprintln!("{label}: {ok} accepted, {refused} refused with an error, 0 panics");
    (ok, refused)
}

fn err(e: impl std::fmt::Display) -> String {
    e.to_string()
}

#[test]
fn experiment_and_scenario_files_and_their_tables() {
    use mtpilco::core::learn::experiment::Experiment;
    let cartpole = mtpilco::registry().config("cartpole").unwrap().1;
    fuzz("experiment TOML (cartpole)", cartpole, 1, &|t| Experiment::from_toml(t, "exp.toml").map(drop).map_err(err));
    for (name, text) in mtpilco_exo_elbow::scenarios::scenario::BUNDLED {
        fuzz(&format!("scenario TOML ({name})"), text, 2, &|t| {
            mtpilco_exo_elbow::ScenarioConfig::from_toml(t, "s.toml").map(drop).map_err(err)
        });
    }
    let user = toml::to_string(&mtpilco_exo_elbow::ExoParams::default()).unwrap();
    fuzz("user TOML", &user, 3, &|t| mtpilco_exo_elbow::ExoParams::from_toml(t, "user.toml").map(drop).map_err(err));
    let plan = "[[fault]]\nat = 12.0\nfor = 2.0\nfault = \"drop\"\np = 0.3\n\n[[fault]]\nat = 1.0\nfault = \"encoder-jump\"\nvalue = 0.5\n";
    fuzz("fault plan TOML", plan, 4, &|t| {
        mtpilco_exo_elbow::device::faults::FaultPlan::from_toml(t).map(drop).map_err(err)
    });
    let exploration =
        "[exploration]\ntype = \"prescribed\"\ntrials = [[[0.5], [-0.5], [1.0]], [[0.0], [0.2], [0.1]]]\n";
    fuzz("exploration TOML", exploration, 5, &|t| {
        mtpilco::core::learn::exploration::from_toml(t, "x.toml", 1).map(drop).map_err(err)
    });
}

#[test]
fn checkpoints_with_their_trials_resume_or_are_refused() {
    use mtpilco::core::learn::experiment::{Experiment, learner, run_durable};
    let text = common::short_cartpole(10, 5);
    let exp = Experiment::from_toml(&text, "small").unwrap();
    let dir = std::env::temp_dir().join(format!("mtpilco-parsers-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    run_durable(&exp, &dir, &mut mtpilco::core::learn::observer::Silent).unwrap();
    let checkpoint = std::fs::read_to_string(dir.join("checkpoint.json")).unwrap();
    let cost = exp.cost().unwrap();
    let par = exp.parametrization().unwrap();
    // A mutated checkpoint is loaded, restored into a learner and its models fitted: the
    // trials, policy and model parameters inside it must be refused, never trusted.
    fuzz("checkpoint JSON (with its trials)", &checkpoint, 6, &|t| {
        let c: mtpilco::core::learn::checkpoint::Checkpoint = serde_json::from_str(t).map_err(err)?;
        let (mut l, _) =
            learner(&exp, cost.as_ref(), par.as_ref(), Some(&c), &mut mtpilco::core::learn::observer::Silent)
                .map_err(err)?;
        l.fit_models(&mut mtpilco::core::learn::observer::Silent).map_err(err)?;
        l.objective(l.policy()).map(drop).map_err(err)
    });
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn golden_files_and_plugin_configs() {
    let golden = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden");
    let dir = std::env::temp_dir().join(format!("mtpilco-parsers-golden-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for file in ["losssat.json", "gsin.json", "gtrig.json", "gp_nlml.json", "gp0.json", "concat_congp_gsin.json"] {
        let text = std::fs::read_to_string(golden.join(file)).unwrap();
        let path = dir.join(file);
        fuzz(&format!("golden JSON ({file})"), &text, 7, &|t| {
            std::fs::write(&path, t).unwrap();
            mtpilco_golden::run_file(&path).map(drop).map_err(err)
        });
    }
    std::fs::remove_dir_all(&dir).ok();
    let plugin = mtpilco::core::plugin::dynamic::SystemPlugin::load(&common::build_plugin()).unwrap();
    fuzz("system plugin config JSON", r#"{"mass": 2.0, "friction": 0.5, "start_std": 0.1}"#, 8, &|t| {
        let v: serde_json::Value = serde_json::from_str(t).map_err(err)?;
        plugin.system(&v).map(drop).map_err(err)
    });
}

#[test]
fn strategy_files_and_iteration_logs() {
    use mtpilco::core::policy::{RbfPolicy, RbfPolicyData};
    use mtpilco_exo_elbow::scenarios::experiment::{Strategy, check_strategy};
    use nalgebra::{DMatrix, DVector};
    // A strategy as `exo learn` writes it (a small policy on the exoskeleton's four inputs):
    // read, checked and asked for a pressure, as `exo evaluate` and `exo run` do.
    let policy = RbfPolicy::new(RbfPolicyData {
        log_ell: DMatrix::zeros(4, 1),
        centers: DMatrix::from_fn(3, 4, |i, k| 0.1 * (i + k) as f64),
        targets: DMatrix::from_fn(3, 1, |i, _| 0.2 * i as f64),
        u_max: DVector::from_element(1, 0.3),
        squash: Default::default(),
    })
    .unwrap();
    let text = serde_json::to_string(&Strategy::fixed("multi-task", Some(Box::new(policy)))).unwrap();
    fuzz("strategy JSON", &text, 9, &|t| {
        let s: Strategy = serde_json::from_str(t).map_err(err)?;
        check_strategy(&s).map_err(err)?;
        let u = s.act(1.2, &DVector::from_vec(vec![0.5, 0.1, 0.2, 0.05]));
        if u.is_finite() { Ok(()) } else { Err(format!("a pressure that is not a number: {u}")) }
    });
    // An iteration log as sessions append it.
    let dir = std::env::temp_dir().join(format!("mtpilco-parsers-log-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = r#"{"iteration":0,"predicted_cost":5.04,"trial_costs":[1.43,2.37],"evaluations":246,"health":{"failed_probes":2,"probe_failures":[{"cause":"x","count":2}],"model_jitter":0.0}}
{"iteration":1,"predicted_cost":4.41,"trial_costs":[1.35,2.43],"evaluations":240}
"#;
    fuzz("iterations.jsonl", log, 10, &|t| {
        std::fs::write(dir.join("iterations.jsonl"), t).unwrap();
        mtpilco::core::learn::experiment::read_log(&dir).map(drop).map_err(err)
    });
    std::fs::remove_dir_all(&dir).ok();
}
