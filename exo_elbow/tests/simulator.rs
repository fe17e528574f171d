//! The simulated user behaves like a person (model notes, validation targets), the supervisor
//! holds every command within the limits, and bad parameters are refused by field.

use mtpilco_core::error::Validate;
use mtpilco_core::system::{Controller, System};
use mtpilco_exo_elbow::{ExoParams, ExoSim, ExoTask};
use nalgebra::DVector;
use rand::SeedableRng;
use rand::rngs::StdRng;

const AMPLITUDE: f64 = 2.0943951023931953;

/// Mean %MVC of biceps and triceps over trials 2..=4 (after the user adapted) with a
/// controller `u(x)`, and the worst tracking error.
fn effort(load: f64, mut u: impl FnMut(usize, &DVector<f64>) -> f64) -> (f64, f64, f64) {
    let mut sim =
        ExoSim::new(ExoParams::preset("default").unwrap(), ExoTask { load_kg: load, amplitude_rad: AMPLITUDE }, 1)
            .unwrap();
    let mut rng = StdRng::seed_from_u64(5);
    let (mut b, mut t, mut err) = (0.0, 0.0, 0.0f64);
    for trial in 0..4 {
        let mut c = |k: usize, x: &DVector<f64>| DVector::from_element(1, u(k, x));
        let tr = sim.run_trial(&mut c, 10, &mut rng).unwrap();
        assert_eq!(tr.states.len(), 11);
        if trial == 0 {
            continue;
        }
        b += tr.states[1..].iter().map(|x| x[2]).sum::<f64>() * 10.0 / 3.0;
        t += tr.states[1..].iter().map(|x| x[3]).sum::<f64>() * 10.0 / 3.0;
        err = err.max(sim.last_log.as_ref().unwrap().max_tracking_error_pct(sim.excursion()));
    }
    (b, t, err)
}

#[test]
fn unassisted_biceps_effort_rises_with_the_load_and_tracking_is_accurate() {
    let loads = [1.25, 2.5, 3.75, 5.0];
    let e: Vec<(f64, f64, f64)> = loads.iter().map(|&l| effort(l, |_, _| 0.0)).collect();
    for w in e.windows(2) {
        assert!(w[1].0 > w[0].0 + 2.0, "biceps %MVC must rise with the load: {e:?}");
    }
    for (&load, (b, t, err)) in loads.iter().zip(&e) {
        assert!((8.0..50.0).contains(b), "biceps {b}");
        assert!(*t < 10.0, "triceps without assistance {t}");
        // Accurate: within 10 % of the amplitude. The validation target's lower bound (4 %, as
        // the paper's users) holds for the median over users, which tests/validation.rs
        // checks; one user's draw sits on either side of it at 3.75 kg (3.9–4.5 %).
        if load == 2.5 || load == 3.75 {
            assert!(*err <= 10.0, "{load} kg: tracking error {err}%");
        }
    }
}

#[test]
fn helpful_assistance_lowers_biceps_and_over_assistance_raises_triceps() {
    use mtpilco_exo_elbow::validation::demand_share;
    let p = ExoParams::default();
    let task = |load| ExoTask { load_kg: load, amplitude_rad: AMPLITUDE };
    let with = |load: f64, strategy_load: f64, fraction: f64, cap: f64| {
        let mut strategy = demand_share(&p, task(strategy_load), fraction, cap);
        effort(load, move |k, x| strategy.control(k, x)[0]).0
    };
    let (b0, _, _) = effort(2.5, |_, _| 0.0);
    let b1 = with(2.5, 2.5, 0.6, 0.3);
    assert!(b1 < 0.8 * b0, "60 % of the demand should help with 2.5 kg: {b1} vs {b0}");
    // A strategy made for 3.75 kg on the light load: the triceps works against it.
    let (_, t0, _) = effort(1.25, |_, _| 0.0);
    let mut heavy = demand_share(&p, task(3.75), 1.0, 0.45);
    let (_, t_over, _) = effort(1.25, move |k, x| heavy.control(k, x)[0]);
    assert!(t_over > 2.0 * t0, "over-assistance: triceps {t_over} vs {t0}");
}

#[test]
fn no_policy_output_leaves_the_safety_limits() {
    let sim = || {
        ExoSim::new(ExoParams::preset("default").unwrap(), ExoTask { load_kg: 2.5, amplitude_rad: AMPLITUDE }, 1)
            .unwrap()
    };
    let max_pressure = |sim: &ExoSim| {
        let log = sim.last_log.as_ref().unwrap();
        assert!(log.pressure.iter().all(|p| *p >= 0.0));
        log.pressure.iter().cloned().fold(0.0, f64::max)
    };
    // Out of range but pressures (within 10× the limit): clamped to [0, the limit], the trial
    // goes on.
    let limit = ExoParams::preset("default").unwrap().safety.pressure_limit;
    let mut s = sim();
    let wild = [3.0, -5.0, limit - 0.01, 2.0, -0.1, limit, 9.9 * limit, 0.0, 1.0, 0.5];
    let mut c = |k: usize, _: &DVector<f64>| DVector::from_element(1, wild[k % wild.len()]);
    s.run_trial(&mut c, 10, &mut StdRng::seed_from_u64(1)).unwrap();
    let max = max_pressure(&s);
    assert!(max <= limit + 1e-12, "pressure reached {max}");
    assert!(max > limit - 0.1, "the supervisor still passes commands within the limits: {max}");
    // Not pressures at all: the supervisor stops the trial, naming the output, and the
    // pressure it had reached still never left the limits.
    for garbage in [f64::NAN, f64::INFINITY, -1e9, 1e9] {
        let mut s = sim();
        let mut c = |k: usize, _: &DVector<f64>| DVector::from_element(1, if k == 3 { garbage } else { 0.6 });
        let e = s.run_trial(&mut c, 10, &mut StdRng::seed_from_u64(1)).unwrap_err().to_string();
        assert!(e.contains("policy output") && e.contains("0.60 s"), "{garbage}: {e}");
        assert!(max_pressure(&s) <= limit + 1e-12);
    }
}

#[test]
fn the_same_seed_gives_the_same_trial() {
    let run = || {
        let mut sim =
            ExoSim::new(ExoParams::preset("default").unwrap(), ExoTask { load_kg: 3.0, amplitude_rad: AMPLITUDE }, 9)
                .unwrap();
        let mut rng = StdRng::seed_from_u64(4);
        let mut c = |_: usize, x: &DVector<f64>| DVector::from_element(1, 0.1 + 0.05 * x[0]);
        sim.run_trial(&mut c, 10, &mut rng).unwrap()
    };
    assert_eq!(run(), run());
}

#[test]
fn every_paper_amplitude_is_trackable_and_larger_ones_are_refused() {
    let p = ExoParams::default();
    for a in [7.0, 8.0, 9.0, 10.0, 11.0].map(|k| k * std::f64::consts::PI / 12.0) {
        ExoTask { load_kg: 2.5, amplitude_rad: a }.validate(&p, "task").unwrap();
        let (_, _, err) = {
            let mut sim =
                ExoSim::new(p.clone().checked().unwrap(), ExoTask { load_kg: 2.5, amplitude_rad: a }, 1).unwrap();
            let mut rng = StdRng::seed_from_u64(2);
            let mut c = |_: usize, _: &DVector<f64>| DVector::from_element(1, 0.0);
            sim.run_trial(&mut c, 10, &mut rng).unwrap();
            (0, 0, sim.last_log.as_ref().unwrap().max_tracking_error_pct(sim.excursion()))
        };
        assert!(err < 8.0, "amplitude {a}: tracking error {err}%");
    }
    let e = ExoTask { load_kg: 2.5, amplitude_rad: 3.2 }.validate(&p, "test[2]").unwrap_err().to_string();
    assert!(e.contains("test[2].amplitude_rad"), "{e}");
}

#[test]
fn bad_user_parameters_are_refused_by_field() {
    let e = ExoParams::from_toml("[muscles]\nstrength = -1.0\n", "u.toml").unwrap_err().to_string();
    assert!(e.contains("muscles.strength"), "{e}");
    let e = ExoParams::from_toml("[pam]\nradius = 0.01\n", "u.toml").unwrap_err().to_string();
    assert!(e.contains("u.toml") && e.contains("radius"), "{e}");
    let e = ExoParams::from_toml("[safety]\npressure_limit = 0.9\n", "u.toml").unwrap_err().to_string();
    assert!(e.contains("safety.pressure_limit"), "{e}");
    let weak = ExoParams::from_toml("[muscles]\nstrength = 0.6\n", "u.toml").unwrap();
    assert_eq!(weak, ExoParams::preset("weak").unwrap());
    assert!(ExoParams::preset("sprinter").unwrap_err().to_string().contains("sprinter"));
}

/// A drawn subject is the same for the same K, differs between K, round-trips through its
/// user file, and a bad K is refused by name.
#[test]
fn subjects_are_drawn_reproducibly_and_written_as_user_files() {
    let (a, b) = (ExoParams::preset("subject-3").unwrap(), ExoParams::subject(3).unwrap());
    assert_eq!(*a, *b);
    assert_ne!(*a, *ExoParams::subject(4).unwrap());
    let text = toml::to_string(&*a).unwrap();
    assert_eq!(*ExoParams::from_toml(&text, "subject-3.toml").unwrap(), *a);
    for bad in ["subject-0", "subject-x"] {
        let e = ExoParams::preset(bad).unwrap_err().to_string();
        assert!(e.contains(bad) && e.contains("subject-K"), "{e}");
    }
    // Strength varies about 1 across subjects (model notes: N(1, 0.2)).
    let s: Vec<f64> = (1..=40).map(|k| ExoParams::subject(k).unwrap().muscles.strength).collect();
    let mean = s.iter().sum::<f64>() / s.len() as f64;
    assert!((0.85..=1.15).contains(&mean) && s.iter().any(|x| *x < 0.85) && s.iter().any(|x| *x > 1.15), "{s:?}");
}

/// A user file or a scenario's `[user_params]` that sets a replaced field is refused with the
/// fields to write instead.
#[test]
fn a_replaced_user_field_is_refused_naming_its_successor() {
    let e = ExoParams::from_toml("[controller]\nerror_cocontraction = 0.1\n", "old.toml").unwrap_err().to_string();
    assert!(e.contains("old.toml") && e.contains("error_cocontraction") && e.contains("v_rule_stretch"), "{e}");
    let scenario = format!(
        "{}\n[user_params.controller]\nerror_cocontraction = 0.1\n",
        mtpilco_exo_elbow::scenarios::scenario::BUNDLED[0].1
    );
    let e = mtpilco_exo_elbow::ScenarioConfig::from_toml(&scenario, "w.toml").unwrap_err().to_string();
    assert!(e.contains("w.toml") && e.contains("user_params") && e.contains("v_rule_decay"), "{e}");
}
