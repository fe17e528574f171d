//! The claim the plugin exists for, on a budget the test suite affords: a strategy learned
//! from the user's EMG alone lowers the EMG cost against no assistance on its training task.

use mtpilco_core::error::Checked;
use mtpilco_core::optim::checked_optimizer;
use mtpilco_exo_elbow::scenarios::experiment::{learn_strategy, test_on_task};
use mtpilco_exo_elbow::{Method, ScenarioConfig};

fn small(seed: u64) -> Checked<ScenarioConfig> {
    let optimizer =
        checked_optimizer(mtpilco_core::optim::Lbfgs { max_iters: 60, max_evaluations: 90, ..Default::default() });
    ScenarioConfig::bundled("weights")
        .unwrap()
        .change(|c| {
            c.seed = seed;
            c.sessions = 2;
            c.learning_trials = 3;
            c.basis_functions = 20;
            c.test_repetitions = 3;
            c.optimizer = optimizer.unwrap();
        })
        .unwrap()
}

/// Seeds are the unit of evidence: on this small budget (two sessions of three learning
/// trials, 20 basis functions) one seed in five learns a strategy no better than none
/// (seed 2: 2.096 against 2.040), as sessions do on a real user; the claim is the
/// distribution's: lower in at least four of five seeds and on average.
#[test]
fn a_learned_strategy_lowers_the_emg_cost_on_its_training_task() {
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let mut lower = 0;
    let mut saved = vec![];
    for seed in 1..=5 {
        let c = small(seed);
        let (spec, _) = c.all_tasks()[0].clone();
        let learned = learn_strategy(&c, &Method::SingleTask(0), None).unwrap();
        let none = learn_strategy(&c, &Method::NoAssistance, None).unwrap();
        let with = test_on_task(&c, &spec, 0, &mut learned.controller(1.0)).unwrap();
        let without = test_on_task(&c, &spec, 0, &mut none.controller(1.0)).unwrap();
        let (a, b) = (mean(&with.costs), mean(&without.costs));
        eprintln!("seed {seed}, {}: EMG cost {a:.3} with the learned strategy, {b:.3} without", spec.name);
        lower += usize::from(a < b);
        saved.push(b - a);
    }
    assert!(lower >= 4, "lower in {lower} of 5 seeds: savings {saved:?}");
    assert!(mean(&saved) > 0.0, "mean saving {:?}", mean(&saved));
}
