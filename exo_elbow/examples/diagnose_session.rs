//! Learning diagnostics: predicted and real cost per task and iteration of one session.
//! `cargo run --release -p mtpilco-exo-elbow --example diagnose_session -- weights [0|1|m] [session]`
use mtpilco_core::session::Silent;
use mtpilco_exo_elbow::experiment::session_experiment;
use mtpilco_exo_elbow::{Method, ScenarioConfig};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let name = args.first().map(String::as_str).unwrap_or("weights");
    let c = if name.ends_with(".toml") {
        ScenarioConfig::from_toml(&std::fs::read_to_string(name).unwrap(), name).unwrap()
    } else {
        ScenarioConfig::bundled(name).unwrap()
    };
    let method = match args.get(1).map(String::as_str) {
        Some("0") => Method::SingleTask(0),
        Some("1") => Method::SingleTask(1),
        _ => Method::MultiTask,
    };
    let session: usize = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(0);
    let cost = mtpilco_exo_elbow::emg_cost();
    let exp = session_experiment(&c, &method, session);
    let par = mtpilco_core::policy::EtaScaling;
    let (mut learner, _) = mtpilco_core::experiment::learner(&exp, &cost, &par, None, &mut Silent).unwrap();
    for it in 0..c.learning_trials {
        let r = learner.iterate(it, &mut Silent).unwrap();
        let pred = learner.predictions(&learner.policy.clone()).unwrap();
        let per: Vec<f64> = pred.iter().map(|p| p.costs.iter().sum()).collect();
        println!(
            "it{it}: predicted {:.3} per task {:.2?} real {:.2?} evals {}",
            r.predicted_cost, per, r.trial_costs, r.evaluations
        );
    }
}
