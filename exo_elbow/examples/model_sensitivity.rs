//! Does the fitted dynamics model know what pressure does? After a session's initial trials
//! (what the first policy optimization sees), for each step of a trial without assistance:
//! the model's predicted change of E_b over the next two steps when the pressure of that step
//! is +0.1 MPa, against the simulator's (same noise, the pressure applied in that step only).
//! `cargo run --release -p mtpilco-exo-elbow --example model_sensitivity -- [weights|trajectories|file.toml] [sessions] [--short]`
use mtpilco_core::learn::observer::Silent;
use mtpilco_exo_elbow::scenarios::experiment::session_experiment;
use mtpilco_exo_elbow::scenarios::sensitivity::control_sensitivity;
use mtpilco_exo_elbow::{Method, ScenarioConfig};

fn main() -> mtpilco_core::Result<()> {
    let short = std::env::args().any(|a| a == "--short");
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--short").collect();
    let mut c = ScenarioConfig::bundled_or_file(args.first().map(String::as_str).unwrap_or("weights"))?;
    let sessions: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(3);
    if short {
        c = c.change(|c| c.initial_trials = 2)?;
    }
    println!("session, task: model / simulator change of E_b over two steps for +0.1 MPa (%MVC), ratio");
    for method in c.methods().into_iter().filter(|m| *m != Method::NoAssistance) {
        for s in 0..sessions {
            let exp = session_experiment(&c, &method, s)?;
            let (cost, par) = (exp.cost()?, exp.parametrization()?);
            let (mut learner, _) =
                mtpilco_core::learn::experiment::learner(&exp, cost.as_ref(), par.as_ref(), None, &mut Silent)?;
            learner.fit_models(&mut Silent)?;
            for task in learner.tasks() {
                let spec = c.train.iter().find(|t| t.name == task.name).expect("a training task");
                let model = task.model.as_ref().and_then(|m| m.as_gp()).expect("a GP model was fitted");
                let r = control_sensitivity(&c, spec, model, learner.layout(), task.eta.as_slice(), 0.1)?;
                println!(
                    "{} {s}, {}: {:+.2} / {:+.2}, {:.2}",
                    method.name(&c),
                    task.name,
                    r.model_pct,
                    r.simulator_pct,
                    r.ratio()
                );
            }
        }
    }
    Ok(())
}
