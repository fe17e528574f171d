//! The simulated user against the validation targets fixed before any learning ran on it
//! (issue 19; model notes §9), on the default user and the bundled scenarios' training tasks.
//! `mtpilco exo validate` prints the same figures.

use mtpilco_core::error::Checked;
use mtpilco_exo_elbow::ScenarioConfig;
use mtpilco_exo_elbow::validation::*;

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

/// Over 20 subjects drawn about the default user, every over-assisting probe a person could
/// meet (1.5× the demand on each training task, the heaviest training task's schedule on the
/// lightest task), brought within the triceps' reach: once adapted (the scenario's
/// familiarization trials, then its test repetitions), the median subject tracks within 8 %
/// of the shown excursion, resists the excess with the triceps (at least 5 %MVC above its
/// level without assistance) without driving it above 0.9, and every subject lets the biceps
/// rest below its unassisted level.
#[test]
fn adapted_subjects_resist_over_assistance_with_the_triceps_and_keep_tracking() {
    let subjects = subjects(&mtpilco_exo_elbow::ExoParams::default(), SUBJECTS).unwrap();
    for c in scenarios() {
        for p in population_probes(&c, &subjects).unwrap() {
            let who = format!("{} {}", c.name, p.probe);
            for (k, need) in p.needed_excitation.iter().enumerate() {
                assert!(
                    *need <= mtpilco_exo_elbow::validation::probes::FEASIBLE_EXCITATION,
                    "{who} subject {}: {need}",
                    k + 1
                );
            }
            let pick = |f: &dyn Fn(&mtpilco_exo_elbow::validation::probes::Adapted) -> f64| {
                p.adapted.iter().map(f).collect::<Vec<_>>()
            };
            let error = pick(&|a| a.max_error_pct);
            assert!(median(&error) <= 8.0, "{who}: max tracking errors {error:?}");
            let triceps = pick(&|a| a.triceps_pct - a.unassisted_triceps_pct);
            assert!(median(&triceps) >= 5.0, "{who}: triceps over unassisted {triceps:?}");
            let activation = pick(&|a| a.max_triceps_activation);
            assert!(median(&activation) <= 0.9, "{who}: largest triceps activations {activation:?}");
            for (k, a) in p.adapted.iter().enumerate() {
                assert!(a.biceps_pct < a.unassisted_biceps_pct, "{who} subject {}: {a:?}", k + 1);
            }
        }
    }
}

/// A naive subject meeting a consistent over-assisting probe co-contracts first and lets the
/// internal model take over (median over 20 subjects): trial 1 within 30 % of the shown
/// excursion, trial 2 within 15 %, from trial 4 on within 8 %; co-contraction above its
/// adapted level in trials 1–3 and back within 2 %MVC of it by trial 6.
#[test]
fn a_naive_subject_stiffens_first_and_adapts_within_a_few_trials() {
    let subjects = subjects(&mtpilco_exo_elbow::ExoParams::default(), SUBJECTS).unwrap();
    for c in scenarios() {
        for p in population_probes(&c, &subjects).unwrap() {
            let per_trial =
                |i: usize, f: &dyn Fn(&mtpilco_exo_elbow::validation::probes::FirstMeetings, usize) -> f64| {
                    median(&p.first_meetings.iter().map(|m| f(m, i)).collect::<Vec<_>>())
                };
            let error: Vec<f64> = (0..MEETINGS).map(|i| per_trial(i, &|m, i| m.max_error_pct[i])).collect();
            let who = format!("{} {}: median errors {error:?}", c.name, p.probe);
            assert!(error[0] <= 30.0 && error[1] <= 15.0, "{who}");
            assert!(error[3..].iter().all(|e| *e <= 8.0), "{who}");
            let extra: Vec<f64> = (0..MEETINGS)
                .map(|i| per_trial(i, &|m, i| m.cocontraction_pct[i] - m.adapted_cocontraction()))
                .collect();
            assert!(
                extra[..3].iter().all(|e| *e > 0.0),
                "{} {}: co-contraction over adapted {extra:?}",
                c.name,
                p.probe
            );
            assert!(
                extra[5..].iter().all(|e| e.abs() <= 2.0),
                "{} {}: co-contraction over adapted {extra:?}",
                c.name,
                p.probe
            );
        }
    }
}

/// The paper's exploration (u ~ N(η·A·sin(0.5πt), 0.2²) every period) does not throw a
/// subject off the target: over 20 subjects' initial trials on each training task, the
/// trials' largest tracking errors have a median within 15 % and a 90th percentile within
/// 25 % of the shown excursion.
#[test]
fn the_papers_exploration_leaves_the_arm_near_the_target() {
    let subjects = subjects(&mtpilco_exo_elbow::ExoParams::default(), SUBJECTS).unwrap();
    for c in scenarios() {
        for t in &c.train {
            let e = population_task(&c, t, &subjects).unwrap().exploration_error_pct;
            assert!(median(&e) <= 15.0 && quantile(&e, 0.9) <= 25.0, "{} {}: {e:?}", c.name, t.name);
        }
    }
}

/// The population spreads as people do: at 2.5 kg the unassisted biceps %MVC varies by
/// 15–30 % across 20 drawn subjects, and on every training task the median subject tracks
/// within 4–10 % of the shown excursion without assistance.
#[test]
fn the_drawn_subjects_spread_like_people_and_track_unassisted() {
    let subjects = subjects(&mtpilco_exo_elbow::ExoParams::default(), SUBJECTS).unwrap();
    for c in scenarios() {
        for t in &c.train {
            let f = population_task(&c, t, &subjects).unwrap();
            let m = median(&f.unassisted_error_pct);
            assert!((4.0..=10.0).contains(&m), "{} {}: {:?}", c.name, t.name, f.unassisted_error_pct);
            if t.load_kg == 2.5 && c.name == "weights" {
                let cv = coefficient_of_variation(&f.unassisted_biceps_pct);
                assert!((0.15..=0.30).contains(&cv), "CV {cv}: {:?}", f.unassisted_biceps_pct);
            }
        }
    }
}

/// A 5 N·m step at the top of the motion, on the default user's unloaded arm: the
/// displacement over the first 60 ms (before any feedback reaches the force) implies the
/// stiffness κ(τ_b + τ_t) within 20 %, and co-contraction 0.2 stiffens the arm at least twice
/// as much as 0.04.
#[test]
fn co_contraction_stiffens_the_arm_without_delay() {
    let c = ScenarioConfig::bundled("weights").unwrap();
    let p = c.user_params().unwrap();
    let arm = mtpilco_exo_elbow::trial::task::ExoTask { load_kg: 0.0, ..c.train[0].exo_task() };
    let lo = mtpilco_exo_elbow::validation::probes::torque_step(&p, arm, 0.04, 5.0).unwrap();
    let hi = mtpilco_exo_elbow::validation::probes::torque_step(&p, arm, 0.2, 5.0).unwrap();
    for s in [&lo, &hi] {
        assert!((s.measured / s.predicted - 1.0).abs() <= 0.2, "{s:?}");
    }
    assert!(hi.measured >= 2.0 * lo.measured, "{lo:?} {hi:?}");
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
