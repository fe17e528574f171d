//! Learning diagnostics: predicted and real cost per task and iteration of one session.
//! `cargo run --release -p mtpilco-exo-elbow --example diagnose_session -- weights [0|1|m] [session] [--short]`
//! (`--short`: one learning iteration on a small policy, as CI runs it).
mod common;

use mtpilco_core::learn::observer::Silent;
use mtpilco_exo_elbow::ScenarioConfig;
use mtpilco_exo_elbow::scenarios::experiment::session_experiment;

fn main() -> mtpilco_core::Result<()> {
    let short = std::env::args().any(|a| a == "--short");
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--short").collect();
    let name = args.first().map(String::as_str).unwrap_or("weights");
    let mut c = ScenarioConfig::bundled_or_file(name)?;
    if short {
        c = c.change(ScenarioConfig::shorten)?;
    }
    let method = common::method_arg(args.get(1).map(String::as_str));
    let session: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(0);
    let exp = session_experiment(&c, &method, session)?;
    let (cost, par) = (exp.cost()?, exp.parametrization()?);
    let (mut learner, _) =
        mtpilco_core::learn::experiment::learner(&exp, cost.as_ref(), par.as_ref(), None, &mut Silent)?;
    for it in 0..c.learning_trials {
        let r = learner.iterate(it, &mut Silent)?;
        let pred = learner.predictions(learner.policy())?;
        let per: Vec<f64> = pred.iter().map(|p| p.costs.iter().sum()).collect();
        println!(
            "it{it}: predicted {:.3} per task {:.2?} real {:.2?} evals {}",
            r.predicted_cost, per, r.trial_costs, r.evaluations
        );
        for t in learner.tasks() {
            let u: Vec<String> = t
                .trials
                .last()
                .map(|tr| tr.controls.iter().map(|u| format!("{:.2}", u[0])).collect())
                .unwrap_or_default();
            println!("  {} applied pressures: {}", t.name, u.join(" "));
        }
    }
    Ok(())
}
