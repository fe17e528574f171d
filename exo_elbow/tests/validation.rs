//! The simulated user against the validation targets fixed before any learning ran on it
//! (issue 19; model notes §9), on the default user and the bundled scenarios' training tasks.
//! `mtpilco exo validate` prints the same figures.

use mtpilco_core::error::Checked;
use mtpilco_exo_elbow::ScenarioConfig;
use mtpilco_exo_elbow::user::validation::*;

fn scenarios() -> Vec<Checked<ScenarioConfig>> {
    ["weights", "trajectories"].map(|n| ScenarioConfig::bundled(n).unwrap()).to_vec()
}

#[test]
fn the_carried_expectation_weighs_at_most_half_the_applied_pressures_in_exploration() {
    for c in scenarios() {
        for t in &c.train {
            // 100 sessions: with 20 the figure of 3.75 kg spans 0.06–0.62 over seeds 1–10,
            // a few sessions' adaptation deciding it; with 100, 0.22–0.34 over seeds 1–4.
            let w = expectation_weight(&c, t, EXPECTATION_SESSIONS, 1).unwrap();
            assert!(w.ratio() <= 0.5, "{} {}: {w:?}", c.name, t.name);
        }
    }
}

#[test]
fn a_consistent_strategy_is_adopted_within_the_familiarization_trials() {
    for c in scenarios() {
        for t in &c.train {
            let f = familiarization(&c, t, 10, 10).unwrap();
            assert!(f.adapted() > f.saving[0], "{} {}: adapted saves no more than first meeting {f:?}", c.name, t.name);
            // The first recorded trial saves at least 80 % of what the adapted user saves.
            let recorded = f.saving[f.familiarization];
            assert!(
                recorded >= 0.8 * f.adapted(),
                "{} {}: {recorded:.3} vs adapted {:.3} {f:?}",
                c.name,
                t.name,
                f.adapted()
            );
        }
    }
}

#[test]
fn tracking_stays_within_four_to_ten_percent_with_and_without_good_assistance() {
    for c in scenarios() {
        let p = c.user_params().unwrap();
        for t in &c.train {
            // The default user over ten noise draws: the median in the band (the draws of
            // 3.75 kg span 3.9–4.5 %).
            let mut e = unassisted_tracking_error(&p, t.exo_task(), 10, 3).unwrap();
            e.sort_by(f64::total_cmp);
            let median = 0.5 * (e[4] + e[5]);
            assert!((4.0..=10.0).contains(&median), "{} {}: unassisted {e:?}%", c.name, t.name);
            for e in assisted_tracking_error(&c, t, 10, 1.0, t.eta * c.u_max).unwrap() {
                assert!(e <= 10.0, "{} {}: assisted {e}%", c.name, t.name);
            }
        }
    }
}

#[test]
fn emg_noise_and_lag_are_a_persons() {
    let p = ScenarioConfig::bundled("weights").unwrap().user_params().unwrap();
    for (e, seed) in [(0.1, 1), (0.25, 2), (0.4, 3)] {
        let cv = envelope_cv(&p, e, 60.0, seed).unwrap();
        assert!((0.08..=0.15).contains(&cv), "excitation {e}: CV {cv}");
    }
    let d = envelope_delay(&p, 0.3);
    assert!((0.1..=0.3).contains(&d), "half-rise delay {d} s");
}

#[test]
fn an_unexpected_push_lowers_the_biceps() {
    for c in scenarios() {
        let p = c.user_params().unwrap();
        for t in &c.train {
            let drop = unexpected_push(&p, t.exo_task(), 0.1, 20).unwrap();
            // States x_3 and x_4: the EMG of the two periods after the step's first.
            assert!(drop[1].max(drop[2]) >= 2.0, "{} {}: biceps drops {drop:?} %MVC", c.name, t.name);
        }
    }
}

#[test]
fn pressure_well_above_the_demand_raises_the_triceps() {
    for c in scenarios() {
        let p = c.user_params().unwrap();
        for t in &c.train {
            let (_, t0) = effort_with(&p, t.exo_task(), &mut constant(0.0), 3).unwrap();
            let (_, t1) = effort_with(&p, t.exo_task(), &mut over_assistance(&p, t.exo_task()), 3).unwrap();
            assert!(t1 > t0 + 5.0, "{} {}: triceps {t1} with twice the demand vs {t0} without", c.name, t.name);
        }
    }
}

#[test]
fn the_eta_one_task_needs_no_more_than_u_max_delivers_and_trajectories_can_over_assist() {
    let w = ScenarioConfig::bundled("weights").unwrap();
    let p = w.user_params().unwrap();
    let one = w.train.iter().find(|t| t.eta == 1.0).unwrap();
    for r in calibration(&p, one.exo_task(), w.u_max) {
        assert!(r.deliverable >= r.demand, "weights at t = {}: {r:?}", r.t);
    }
    let tr = ScenarioConfig::bundled("trajectories").unwrap();
    let one = tr.train.iter().find(|t| t.eta == 1.0).unwrap();
    let rows = calibration(&tr.user_params().unwrap(), one.exo_task(), tr.u_max);
    let over = rows.iter().filter(|r| r.deliverable > 1.2 * r.demand).count();
    assert!(over >= 4, "0.2 MPa should over-assist the η = 1 trajectory in several periods: {rows:?}");
}
