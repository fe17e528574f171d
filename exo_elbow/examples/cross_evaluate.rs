//! Is a poor strategy the optimizer's fault or the model's? Restores a finished session from its
//! folder, fits its final models and prints the predicted long-term cost, per training task, of
//! every strategy saved beside it (`*.strategy.json`): if the session's models rate another
//! strategy below the session's own policy, its policy optimization stopped in a worse optimum.
//! `cargo run --release -p mtpilco-exo-elbow --example cross_evaluate -- RESULTS_DIR [0|1|m] [session]`
//! (RESULTS_DIR: a folder of `exo reproduce`; `--short SCENARIO` instead of it first reproduces
//! the scenario on the CI budget in a temporary folder, as CI runs it).
mod common;

use mtpilco_core::learn::checkpoint::Checkpoint;
use mtpilco_core::learn::observer::Silent;
use mtpilco_exo_elbow::scenarios::experiment::{Strategy, session_experiment};
use std::path::PathBuf;

fn main() -> mtpilco_core::Result<()> {
    let (folder, args) = common::results_folder("cross-evaluate")?;
    let (c, dir) = (common::config_of(&folder.path)?, folder.path.clone());
    let method = common::method_arg(args.first().map(String::as_str));
    let session: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(0);
    let session_dir =
        dir.join(mtpilco_core::learn::task::file_safe(&method.name(&c))).join(format!("session-{session}"));
    let checkpoint = Checkpoint::load(&session_dir)?.expect("the session folder has a checkpoint");
    let exp = session_experiment(&c, &method, session)?;
    let (cost, par) = (exp.cost()?, exp.parametrization()?);
    let (mut learner, _) =
        mtpilco_core::learn::experiment::learner(&exp, cost.as_ref(), par.as_ref(), Some(&checkpoint), &mut Silent)?;
    learner.fit_models(&mut Silent)?;
    let names: Vec<String> = learner.tasks().iter().map(|t| t.name.clone()).collect();
    println!("{} session {session}: predicted cost per task {names:?}", method.name(&c));
    let own = learner.predictions(learner.policy())?;
    println!("  {:<32} {:?}  E_b {}", "own policy", per_task(&own), biceps(&own));
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("the results folder")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.to_string_lossy().ends_with(".strategy.json"))
        .collect();
    files.sort();
    for f in files {
        let s: Strategy = serde_json::from_str(&std::fs::read_to_string(&f).expect("readable")).expect("a strategy");
        let Some(p) = s.policy.as_ref() else { continue };
        if p.num_params() != learner.policy().num_params() || s.eta_input {
            continue;
        }
        let pred = learner.predictions(p)?;
        println!("  {:<32} {:?}  E_b {}", s.method, per_task(&pred), biceps(&pred));
    }
    Ok(())
}

fn per_task(pred: &[mtpilco_core::rollout::objective::Prediction]) -> Vec<String> {
    pred.iter().map(|p| format!("{:.3}", p.costs.iter().sum::<f64>())).collect()
}

/// Predicted mean ± sd of E_b (%MVC) at each step of each task.
fn biceps(pred: &[mtpilco_core::rollout::objective::Prediction]) -> String {
    pred.iter()
        .map(|p| {
            p.means
                .iter()
                .zip(&p.covs)
                .map(|(m, s)| format!("{:.0}±{:.0}", 100.0 * m[2], 100.0 * s[(2, 2)].max(0.0).sqrt()))
                .collect::<Vec<_>>()
                .join(" ")
        })
        .collect::<Vec<_>>()
        .join(" | ")
}
