//! Scenario configs: the bundled ones are valid, errors name the field, a small scenario
//! reproduces from its seed and puts every trial on disk.

use mtpilco_core::error::Checked;
use mtpilco_exo_elbow::{ExoParams, ScenarioConfig, reproduce};

#[test]
fn bundled_scenarios_are_the_papers() {
    let w = ScenarioConfig::bundled("weights").unwrap();
    assert_eq!(w.train.iter().map(|t| t.eta).collect::<Vec<_>>(), [1.0, 1.5]);
    assert_eq!(w.test.iter().map(|t| t.eta).collect::<Vec<_>>(), [0.5, 1.2, 2.0]);
    assert_eq!((w.u_max, w.initial_trials, w.learning_trials, w.basis_functions), (0.3, 5, 5, 100));
    let t = ScenarioConfig::bundled("trajectories").unwrap();
    assert_eq!(t.train.iter().map(|t| t.eta).collect::<Vec<_>>(), [0.8, 1.0]);
    assert_eq!(t.u_max, 0.2);
    assert!(ScenarioConfig::bundled("stairs").unwrap_err().to_string().contains("stairs"));
}

fn weights_text() -> String {
    mtpilco_exo_elbow::scenarios::scenario::BUNDLED[0].1.to_string()
}

#[test]
fn config_errors_name_the_field() {
    let bad = weights_text().replace("eta = 1.5", "eta = 3.0");
    let e = ScenarioConfig::from_toml(&bad, "w.toml").unwrap_err().to_string();
    assert!(e.contains("train[1] (3.75 kg).eta") && e.contains("pressure limit"), "{e}");
    let bad = weights_text().replace("sessions = 3", "sessions = 3\nsesions = 2");
    let e = ScenarioConfig::from_toml(&bad, "w.toml").unwrap_err().to_string();
    assert!(e.contains("w.toml") && e.contains("sesions"), "{e}");
    let bad = weights_text().replace("u_max = 0.3", "u_max = \"high\"");
    let e = ScenarioConfig::from_toml(&bad, "w.toml").unwrap_err().to_string();
    assert!(e.contains("u_max"), "{e}");
    let bad = weights_text().replace("load_kg = 5.0", "load_kg = 50.0");
    let e = ScenarioConfig::from_toml(&bad, "w.toml").unwrap_err().to_string();
    assert!(e.contains("test[2] (5.0 kg).load_kg"), "{e}");
    let bad = weights_text().replace("restarts = 1", "restarts = 1\nfresh_restarts = 21");
    let e = ScenarioConfig::from_toml(&bad, "w.toml").unwrap_err().to_string();
    assert!(e.contains("fresh_restarts"), "{e}");
    let bad = weights_text().replace("max_evaluations = 300", "max_evaluations = 300\nstep = 1");
    let e = ScenarioConfig::from_toml(&bad, "w.toml").unwrap_err().to_string();
    assert!(e.contains("step"), "{e}");
    // Names that differ only by what a file name cannot hold would share files.
    let bad = weights_text().replace("name = \"3.0 kg\"", "name = \"2.5/kg\"");
    let e = ScenarioConfig::from_toml(&bad, "w.toml").unwrap_err().to_string();
    assert!(e.contains("same file name") && e.contains("2.5_kg"), "{e}");
    // An integration step the EMG chain was not designed for.
    let bad = weights_text() + "\n[user_params]\ndt_sim = 0.0003\n";
    let e = ScenarioConfig::from_toml(&bad, "w.toml").unwrap_err().to_string();
    assert!(e.contains("dt_sim") && e.contains("4 ms"), "{e}");
}

#[test]
fn an_evaluated_task_parameter_that_is_not_a_number_is_refused_by_name() {
    let config = ScenarioConfig::bundled("weights").unwrap();
    let strategy = mtpilco_exo_elbow::scenarios::experiment::Strategy::fixed("no-assistance", None);
    for (eta, word) in [(f64::NAN, "NaN"), (-1.0, "-1"), (20.0, "20")] {
        let task = mtpilco_exo_elbow::scenarios::scenario::TaskSpec {
            name: "probe".into(),
            load_kg: 2.5,
            amplitude_rad: 2.0,
            eta,
        };
        let e = mtpilco_exo_elbow::scenarios::reproduce::evaluate(
            &config,
            &strategy,
            &task,
            ExoParams::preset("default").unwrap(),
            "default",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("evaluated task.eta") && e.contains(word), "{e}");
    }
}

fn small() -> Checked<ScenarioConfig> {
    let shrink = |c: &mut ScenarioConfig| {
        c.shorten();
        c.test.truncate(1);
        // A name that is not a file name: trials and test files must still be stored.
        c.test[0].name = "1.25 kg/light".into();
    };
    ScenarioConfig::bundled("weights").unwrap().change(shrink).unwrap()
}

#[test]
fn with_emg_levels_the_model_learns_the_envelopes_themselves_and_the_change_of_the_rest() {
    use mtpilco_core::learn::observer::Silent;
    use mtpilco_exo_elbow::scenarios::experiment::session_experiment;
    let c = small().change(|c| c.model_emg_levels = true).unwrap();
    let exp = session_experiment(&c, &mtpilco_exo_elbow::Method::MultiTask, 0).unwrap();
    let layout = exp.problem.layout();
    assert_eq!((layout.differences.as_slice(), layout.control_copies.as_slice()), ([0, 1].as_slice(), [4].as_slice()));
    let (cost, par) = (exp.cost().unwrap(), exp.parametrization().unwrap());
    let (learner, _) =
        mtpilco_core::learn::experiment::learner(&exp, cost.as_ref(), par.as_ref(), None, &mut Silent).unwrap();
    let trials = &learner.tasks()[0].trials;
    let (_, y) = mtpilco_core::model::data::training_set(&layout, trials, &[]).unwrap();
    let next = &trials[0].states[1];
    let now = &trials[0].states[0];
    assert_eq!((y[(0, 0)], y[(0, 2)], y[(0, 3)]), (next[0] - now[0], next[2], next[3]));
}

#[test]
fn a_scenario_reproduces_from_its_seed_with_every_trial_on_disk() {
    let dir = std::env::temp_dir().join(format!("mtpilco-exo-test-{}", std::process::id()));
    let run = |sub: &str| {
        let out = dir.join(sub);
        let r = reproduce(&small(), &out, &mut |_| {}).unwrap();
        (r, out)
    };
    let (a, out_a) = run("a");
    let (b, _) = run("b");
    let strip = |r: &mtpilco_exo_elbow::Results| {
        let mut r = r.clone();
        r.wall_s = 0.0;
        serde_json::to_string(&r).unwrap()
    };
    assert_eq!(strip(&a), strip(&b), "the same seed must give the same table");
    // Multi-task: 2 tasks × (2 initial + 1 learned) trials; single-task: 3 trials each.
    let count = |sub: &str| {
        let files = std::fs::read_dir(out_a.join(sub).join("session-0").join("trials")).unwrap();
        files.filter(|f| f.as_ref().unwrap().path().extension().is_some_and(|e| e == "json")).count()
    };
    assert_eq!(count("multi-task"), 6);
    assert_eq!(count("single-task_2.5_kg"), 3);
    let checkpoint =
        mtpilco_core::learn::checkpoint::Checkpoint::load(&out_a.join("multi-task").join("session-0")).unwrap();
    assert_eq!(checkpoint.map(|c| c.iterations_done), Some(1));
    // Run again on the same folder: the sessions continue from their (final) checkpoints.
    let (again, _) = run("a");
    assert_eq!(strip(&again), strip(&a), "a finished folder reproduces its table");
    assert!(out_a.join("tests").join("multi-task--1.25_kg_light.json").exists());
    let plot = out_a.join("plots").join("single-task_2.5_kg--1.25_kg_light.png");
    let png = std::fs::read(&plot).unwrap();
    assert_eq!(&png[1..4], b"PNG", "{} is a PNG", plot.display());
    for f in ["results.json", "results.csv", "table.txt", "mvc_bars.svg", "mvc_bars.png", "config.toml"] {
        assert!(out_a.join(f).exists(), "{f} missing");
    }
    let names: Vec<&str> = a.methods.iter().map(|m| m.name.as_str()).collect();
    assert_eq!(names, ["multi-task", "single-task 2.5 kg", "single-task 3.75 kg", "no-assistance"]);
    assert_eq!(a.methods[0].interaction_s, 12.0);
    assert_eq!(a.methods[1].interaction_s, 6.0);
    // The config written back is the one that ran.
    let back = std::fs::read_to_string(out_a.join("config.toml")).unwrap();
    let back = ScenarioConfig::from_toml(&back, "written config").unwrap();
    assert_eq!(toml::to_string(&back).unwrap(), toml::to_string(&small()).unwrap());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_eta_informed_multitask_strategy_is_an_extra_row_beyond_the_papers() {
    let text = weights_text().replace("restarts = 1", "restarts = 1\nextra_methods = [\"eta-informed\"]");
    let c = ScenarioConfig::from_toml(&text, "w.toml").unwrap();
    let names: Vec<String> = c.methods().iter().map(|m| m.name(&c)).collect();
    assert_eq!(names[..4], ["multi-task", "single-task 2.5 kg", "single-task 3.75 kg", "no-assistance"]);
    assert_eq!(names[4], "multi-task eta-informed (beyond the paper)");
    let back = ScenarioConfig::from_toml(&toml::to_string(&c).unwrap(), "written").unwrap();
    assert_eq!(back.extra_methods, c.extra_methods);
    let bad = weights_text().replace("restarts = 1", "restarts = 1\nextra_methods = [\"telepathy\"]");
    assert!(ScenarioConfig::from_toml(&bad, "w.toml").unwrap_err().to_string().contains("telepathy"));
    let small = small();
    let c = c
        .change(|c| {
            c.initial_trials = small.initial_trials;
            c.learning_trials = small.learning_trials;
            c.basis_functions = small.basis_functions;
            c.sessions = 1;
            c.optimizer = small.optimizer.clone();
        })
        .unwrap();
    let method = mtpilco_exo_elbow::Method::MultiTaskEtaInformed;
    let s = mtpilco_exo_elbow::scenarios::experiment::learn_strategy(&c, &method, None).unwrap();
    let p = s.policy.as_ref().unwrap();
    assert!(s.eta_input);
    assert_eq!(mtpilco_core::policy::Policy::input_dim(p), 5, "[q, q̇, E_b, E_t, η]");
    mtpilco_exo_elbow::scenarios::experiment::check_strategy(&s).unwrap();
    // η scales the control and is an input: doubling it changes the command by more than a factor.
    let x = nalgebra::DVector::from_vec(vec![1.0, 0.5, 0.2, 0.03, 0.1]);
    let (a, b) = (s.act(1.0, &x), s.act(2.0, &x));
    assert!(a.is_finite() && b.is_finite());
    let base = mtpilco_core::policy::Policy::act(p, &nalgebra::DVector::from_vec(vec![1.0, 0.5, 0.2, 0.03, 2.0]))[0];
    assert!((b - 2.0 * base).abs() < 1e-12, "u = η·π̄([x; η]): {b} vs {}", 2.0 * base);
}

#[test]
fn seeds_are_run_apart_and_summarized_the_same_way_twice() {
    let dir = std::env::temp_dir().join(format!("mtpilco-exo-seeds-{}", std::process::id()));
    let run = || mtpilco_exo_elbow::scenarios::seeds::reproduce_seeds(&small(), 3, 2, &dir, &|_| {}).unwrap();
    let a = run();
    assert_eq!(a.seeds, [3, 4]);
    for f in [
        "seed-3/results.json",
        "seed-4/table.txt",
        "summary.json",
        "summary.txt",
        "summary_bars.svg",
        "summary_bars.png",
    ] {
        assert!(dir.join(f).exists(), "{f} missing");
    }
    // Each seed's results are those of a single run with that seed.
    let one: mtpilco_exo_elbow::Results =
        serde_json::from_str(&std::fs::read_to_string(dir.join("seed-4/results.json")).unwrap()).unwrap();
    assert_eq!(one.seed, 4);
    // Per cell: the seeds' counts of lowest learned strategy add up to the seeds.
    let task = &a.cells[0].task;
    let lowest: usize =
        a.cells.iter().filter(|c| &c.task == task && c.method != "no-assistance").map(|c| c.cost_lowest).sum();
    assert_eq!(lowest, 2);
    let strip = |s: &mtpilco_exo_elbow::scenarios::seeds::Summary| {
        let mut s = s.clone();
        s.wall_s = 0.0;
        s.per_seed.iter_mut().for_each(|p| p.wall_s = 0.0);
        serde_json::to_string(&s).unwrap()
    };
    assert_eq!(strip(&run()), strip(&a), "the same command twice gives the same summary");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_refused_reproduce_leaves_no_config_beside_results_it_did_not_make() {
    let out = std::env::temp_dir().join(format!("mtpilco-refused-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    // A session folder of another experiment, and no config.toml (removed by hand, say).
    let session = out.join("multi-task").join("session-0");
    std::fs::create_dir_all(&session).unwrap();
    std::fs::write(session.join("experiment.toml"), "[problem]\ntype = \"other\"\n").unwrap();
    let e = mtpilco_exo_elbow::scenarios::reproduce::reproduce(&small(), &out, &mut |_| {}).unwrap_err().to_string();
    assert!(e.contains("holds another experiment"), "{e}");
    assert!(!out.join("config.toml").exists(), "a config was written beside another experiment's sessions");
    std::fs::remove_dir_all(&out).ok();
}
