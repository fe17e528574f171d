//! The multi-task cart-pole: its bundled config, its per-target tasks and costs, a short
//! durable session, and evaluation on a target it never trained on.

use mtpilco::core::learn::experiment::{Experiment, evaluate, run_durable};
use mtpilco::core::learn::observer::Silent;
use mtpilco_classic::trial_cost;
use nalgebra::DVector;

fn bundled() -> &'static str {
    mtpilco::registry().config("cartpole-targets").expect("the classic plugin ships cartpole-targets").1
}

#[test]
fn every_target_is_a_task_with_its_own_cost() {
    let e = Experiment::from_toml(bundled(), "cartpole-targets").unwrap();
    let tasks = e.problem.tasks().unwrap();
    let etas: Vec<f64> = tasks.iter().map(|t| t.eta[0]).collect();
    assert_eq!(etas, vec![-0.5, 0.0, 0.5]);
    // Upright above x = 0.5: free for that task, costly for the one at −0.5.
    let upright = DVector::from_vec(vec![0.5, 0.0, 0.0, std::f64::consts::PI]);
    let cost = |k: usize| tasks[k].cost.as_ref().expect("each task has its own cost").instant(&upright);
    assert!(cost(2) < 1e-9, "{}", cost(2));
    assert!(cost(0) > 0.9, "{}", cost(0));
    // The bundled policy is optimized from a start spread over the cart positions; without
    // `start_x_var`, from the original's start distribution.
    let s0 = e.problem.start(&[]).1;
    assert_eq!((s0[(0, 0)], s0[(1, 1)], s0[(0, 1)]), (0.09, 0.01, 0.0));
    let original = bundled().replace("start_x_var = 0.09\n", "");
    let s0 = Experiment::from_toml(&original, "original").unwrap().problem.start(&[]).1;
    assert_eq!(s0, nalgebra::DMatrix::from_diagonal_element(4, 4, 0.01));
    // Bad targets are refused by field.
    for (text, want) in [
        (bundled().replace("train_targets = [-0.5, 0.0, 0.5]", "train_targets = []"), "problem.train_targets"),
        (
            bundled().replace("train_targets = [-0.5, 0.0, 0.5]", "train_targets = [0.0, 3.0]"),
            "problem.train_targets[1]",
        ),
        (bundled().replace("basis_functions = 20", "basis_functions = 0"), "problem.basis_functions"),
        (bundled().replace("target_as = \"offset\"", "target_as = \"state\""), "target_as"),
        (bundled().replace("start_x_var = 0.09", "start_x_var = 0.0"), "problem.start_x_var"),
    ] {
        let err = Experiment::from_toml(&text, "exp.toml").unwrap_err().to_string();
        assert!(err.contains(want), "expected `{want}` in: {err}");
    }
}

#[test]
fn a_short_session_learns_and_is_scored_on_an_unseen_target() {
    for target_as in ["input", "offset"] {
        short_session(target_as);
    }
}

fn short_session(target_as: &str) {
    let root = std::env::temp_dir().join(format!("mtpilco-targets-{target_as}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let small = bundled()
        .replace("target_as = \"offset\"", &format!("target_as = \"{target_as}\""))
        .replace("train_targets = [-0.5, 0.0, 0.5]", "train_targets = [-0.5, 0.5]")
        .replace("iterations = 8", "iterations = 1")
        .replace("trial_steps = 40", "trial_steps = 20")
        .replace("horizon = 40", "horizon = 20")
        .replace("max_iters = 300", "max_iters = 20");
    let exp = Experiment::from_toml(&small, "small").unwrap();
    let (policy, reports) = run_durable(&exp, &root, &mut Silent).unwrap();
    assert_eq!(reports.len(), 1);
    assert_eq!(reports[0].trial_costs.len(), 2, "one trial per target");
    for name in ["target_-0.50_m", "target_0.50_m"] {
        let n = std::fs::read_dir(root.join("trials"))
            .unwrap()
            .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().starts_with(name))
            .count();
        assert!(n >= 2, "trials of {name} on disk: {n}");
    }
    // The unseen target's own cost scores the evaluation, not a training task's.
    let eta = DVector::from_element(1, 0.25);
    let runs = evaluate(&exp, &policy, 0, Some(&eta), 2, 3, &mut Silent).unwrap().runs;
    for (trial, cost) in &runs {
        assert!((cost - trial_cost(trial, 0.25).unwrap()).abs() < 1e-12);
        assert!((cost - trial_cost(trial, -0.5).unwrap()).abs() > 1e-6);
    }
    // The target changes what the policy does.
    let other = evaluate(&exp, &policy, 0, Some(&DVector::from_element(1, -0.25)), 1, 3, &mut Silent).unwrap().runs;
    assert_ne!(other[0].0.controls, runs[0].0.controls);
    let err = evaluate(&exp, &policy, 0, Some(&DVector::from_vec(vec![0.1, 0.2])), 1, 3, &mut Silent)
        .unwrap_err()
        .to_string();
    assert!(err.contains("--eta"), "{err}");
    let err = evaluate(&exp, &policy, 0, Some(&DVector::from_element(1, f64::NAN)), 1, 3, &mut Silent)
        .unwrap_err()
        .to_string();
    assert!(err.contains("--eta") && err.contains("NaN"), "{err}");
    let err = evaluate(&exp, &policy, 5, Some(&eta), 1, 3, &mut Silent).unwrap_err().to_string();
    assert!(err.contains("--task") && err.contains("5: the experiment has 2 tasks, --task 0 to 1"), "{err}");
    std::fs::remove_dir_all(&root).ok();
}
