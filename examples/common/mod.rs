//! What the extension examples share: their TOML file as an experiment, a run of it, and, for
//! their tests, one learning iteration.

use mtpilco::core::learn::experiment::{Experiment, run_durable};
use mtpilco::core::learn::observer::Silent;
use mtpilco::core::policy::LearnablePolicy;

/// `config` (named `origin` in errors) as an experiment, with the bundled plugins linked (their
/// problems register themselves when the crate is linked; naming it links it).
pub fn experiment(config: &str, origin: &str) -> mtpilco::core::Result<Experiment> {
    let _ = mtpilco::registry();
    Experiment::from_toml(config, origin)
}

/// Runs `config` durably in a fresh `<temp>/<folder>` and prints each iteration's costs.
pub fn run(config: &str, origin: &str, folder: &str) -> anyhow::Result<Box<dyn LearnablePolicy>> {
    let experiment = experiment(config, origin)?;
    let dir = std::env::temp_dir().join(folder);
    let _ = std::fs::remove_dir_all(&dir);
    let (policy, reports) = run_durable(&experiment, &dir, &mut Silent)?;
    for (i, r) in reports.iter().enumerate() {
        println!(
            "iteration {i}: predicted {:.3}, real {:.3}, {} evaluations",
            r.predicted_cost, r.trial_costs[0], r.evaluations
        );
    }
    println!("session folder: {}", dir.display());
    Ok(policy)
}

/// The initial trials of `exp`, its models fitted (`inspect` sees the learner then), and one
/// iteration: the predicted cost of the initial policy and the iteration's report.
#[cfg(test)]
pub fn first_iteration(
    exp: &Experiment,
    inspect: impl FnOnce(&mtpilco::core::learn::session::Learner<'_, Box<dyn LearnablePolicy>>),
) -> (f64, mtpilco::core::learn::session::IterationReport) {
    let cost = exp.cost().unwrap();
    let par = exp.parametrization().unwrap();
    let (mut l, _) =
        mtpilco::core::learn::experiment::learner(exp, cost.as_ref(), par.as_ref(), None, &mut Silent).unwrap();
    l.fit_models(&mut Silent).unwrap();
    inspect(&l);
    let (before, _) = l.objective(l.policy()).unwrap();
    (before, l.iterate(0, &mut Silent).unwrap())
}
