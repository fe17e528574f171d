//! The schedule yardstick: measured exactly as the strategies are, searches that respect the
//! cap and the triceps bound, and errors that name what a results file lacks.

use mtpilco_core::error::Checked;
use mtpilco_exo_elbow::ScenarioConfig;
use mtpilco_exo_elbow::scenarios::experiment::{Strategy, task_sim, test_seed, test_strategy};
use mtpilco_exo_elbow::scenarios::frontier::{Aim, Noise, SearchBudget, best_schedule, frontier, measure};
use mtpilco_exo_elbow::scenarios::results::{MethodResult, Results};

fn small() -> Checked<ScenarioConfig> {
    ScenarioConfig::bundled("weights").unwrap().change(|c| c.test_repetitions = 2).unwrap()
}

#[test]
fn no_pressure_measures_what_the_no_assistance_strategy_measures() {
    let c = small();
    let (spec, _) = c.all_tasks()[1].clone();
    let none = Strategy::fixed("no-assistance", None);
    let mut sim = task_sim(&c, &spec).unwrap();
    let t =
        test_strategy(&none, 1.0, &mut sim, c.horizon_steps, c.familiarization_trials, 2, test_seed(&c, 1)).unwrap();
    let m = measure(&c, &spec, 1, vec![0.0; c.horizon_steps], Noise::Table).unwrap();
    let held_out = measure(&c, &spec, 1, vec![0.0; c.horizon_steps], Noise::HeldOut).unwrap();
    assert_ne!(m.biceps_pct, held_out.biceps_pct, "the search's noise is not the table's");
    assert_eq!(m.biceps_pct, (t.biceps_pct[0] + t.biceps_pct[1]) / 2.0);
    assert_eq!(m.triceps_pct, (t.triceps_pct[0] + t.triceps_pct[1]) / 2.0);
}

#[test]
fn searches_keep_the_cap_and_the_triceps_bound() {
    let c = small();
    let (spec, _) = c.all_tasks()[0].clone();
    let budget = SearchBudget { levels: 5, sweeps: 2 };
    let cap = 0.3;
    let unassisted = measure(&c, &spec, 0, vec![0.0; c.horizon_steps], Noise::Table).unwrap();
    let biceps = best_schedule(&c, &spec, 0, cap, Aim::Biceps, budget).unwrap();
    assert!(biceps.schedule.iter().all(|&p| (0.0..=cap).contains(&p)), "{:?}", biceps.schedule);
    // Assistance carries part of the load: far less biceps effort, more triceps.
    assert!(biceps.biceps_pct < 0.6 * unassisted.biceps_pct, "{} vs {}", biceps.biceps_pct, unassisted.biceps_pct);
    assert!(biceps.triceps_pct > unassisted.triceps_pct + 1.0);
    // A bound between the two: the search gives up biceps relief to stay below it.
    let bound = 0.5 * (biceps.triceps_pct + unassisted.triceps_pct);
    let bounded = best_schedule(&c, &spec, 0, cap, Aim::BicepsWithTricepsBelow(bound), budget).unwrap();
    // The search holds the bound on its own noise (held out from the table's, whose figure
    // it reports and may exceed the bound by that noise).
    let searched = measure(&c, &spec, 0, bounded.schedule.clone(), Noise::HeldOut).unwrap();
    assert!(searched.triceps_pct < bound, "{} ≥ {bound}", searched.triceps_pct);
    assert!(bounded.biceps_pct > biceps.biceps_pct && bounded.biceps_pct < unassisted.biceps_pct);
    let e = best_schedule(&c, &spec, 0, 0.0, Aim::Cost, budget).unwrap_err().to_string();
    assert!(e.contains("2.5 kg") && e.contains("cap"), "{e}");
}

#[test]
fn a_results_file_without_the_methods_is_refused_by_name() {
    let c = small();
    let mut r = Results { scenario: "weights".into(), seed: 1, user: "default".into(), wall_s: 0.0, methods: vec![] };
    let e = frontier(&c, &r, SearchBudget::default()).unwrap_err().to_string();
    assert!(e.contains("results.json") && e.contains("multi-task"), "{e}");
    r.methods.push(MethodResult {
        name: "multi-task".into(),
        interaction_s: 40.0,
        accumulated_cost: 1.0,
        session_costs: vec![1.0],
        chosen_session: 0,
        tasks: vec![],
        sensitivity: vec![],
    });
    let e = frontier(&c, &r, SearchBudget::default()).unwrap_err().to_string();
    assert!(e.contains("besides multi-task"), "{e}");
}
