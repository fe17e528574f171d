//! The learning session on a small linear system: trials are recorded (and written to disk as
//! they end), models fitted, the policy improved, and bad set-ups refused.

use mtpilco_core::cost::SaturatingCost;
use mtpilco_core::error::Validate;
use mtpilco_core::gp::TrainOptions;
use mtpilco_core::learn::observer::{Observer, Silent, TrialWriter};
use mtpilco_core::learn::session::Learner;
use mtpilco_core::learn::settings::SessionConfig;
use mtpilco_core::learn::settings::{HorizonSchedule, LearningSettings};
use mtpilco_core::learn::task::LearningTask;
use mtpilco_core::model::GpLearner;
use mtpilco_core::optim::Lbfgs;
use mtpilco_core::policy::{EtaScaling, RbfPolicy, RbfPolicyData, Squash};
use mtpilco_core::rollout::propagate::StateLayout;
use mtpilco_core::system::{Controller, System, Trajectory};
use mtpilco_core::{Error, Result};
use nalgebra::{DMatrix, DVector};
use rand::rngs::StdRng;

/// A cart on a line: [position, velocity], force input, dt 0.1 s; starts at 0.
struct Cart;

impl System for Cart {
    fn state_dim(&self) -> usize {
        2
    }
    fn control_dim(&self) -> usize {
        1
    }
    fn dt(&self) -> f64 {
        0.1
    }
    fn run_trial(&mut self, controller: &mut dyn Controller, steps: usize, _rng: &mut StdRng) -> Result<Trajectory> {
        let mut x = DVector::from_vec(vec![0.0, 0.0]);
        let mut states = vec![x.as_slice().to_vec()];
        let mut controls = Vec::new();
        for t in 0..steps {
            let u = controller.control(t, &x);
            let a = u[0] - 0.5 * x[1];
            x = DVector::from_vec(vec![x[0] + 0.1 * x[1] + 0.005 * a, x[1] + 0.1 * a]);
            controls.push(u.as_slice().to_vec());
            states.push(x.as_slice().to_vec());
        }
        Ok(Trajectory { states, controls, dt: 0.1 })
    }
}

fn learner<'a>(cost: &'a SaturatingCost, tasks: Vec<LearningTask>) -> Result<Learner<'a, RbfPolicy>> {
    learner_with(cost, tasks, |_| {})
}

fn scheduled_learner<'a>(
    cost: &'a SaturatingCost,
    tasks: Vec<LearningTask>,
    horizon_schedule: Option<HorizonSchedule>,
) -> Result<Learner<'a, RbfPolicy>> {
    learner_with(cost, tasks, |s| s.horizon_schedule = horizon_schedule)
}

/// The test session, its `[session]` settings changed by `edit`.
fn learner_with<'a>(
    cost: &'a SaturatingCost,
    tasks: Vec<LearningTask>,
    edit: impl FnOnce(&mut SessionConfig),
) -> Result<Learner<'a, RbfPolicy>> {
    let layout = StateLayout::plain(2);
    let policy = RbfPolicy::new(RbfPolicyData {
        log_ell: DMatrix::from_element(2, 1, 0.0),
        centers: DMatrix::from_fn(5, 2, |i, k| 0.1 * (i as f64 - 2.0) * (k as f64 + 1.0)),
        targets: DMatrix::from_fn(5, 1, |i, _| 0.01 * i as f64),
        u_max: DVector::from_element(1, 2.0),
        squash: Squash::Sin,
    })?;
    let mut session =
        SessionConfig { initial_trials: 2, iterations: 2, trial_steps: 20, horizon: 20, seed: 3, ..Default::default() };
    edit(&mut session);
    let settings = LearningSettings {
        session: session.checked()?,
        optimizer: mtpilco_core::optim::checked_optimizer(Lbfgs { max_iters: 30, ..Default::default() })?,
        model: mtpilco_core::error::Validate::checked(std::sync::Arc::new(GpLearner {
            train: TrainOptions { max_iters: 60, ..Default::default() },
            ..Default::default()
        })
            as std::sync::Arc<dyn mtpilco_core::model::ModelLearner>)?,
    };
    Learner::new(
        settings,
        layout,
        cost,
        &EtaScaling,
        policy,
        tasks,
        DVector::zeros(2),
        DMatrix::from_diagonal_element(2, 2, 1e-4),
    )
}

fn task(name: &str) -> LearningTask {
    LearningTask::new(name, DVector::from_element(1, 1.0), Box::new(Cart))
}

#[test]
fn a_session_records_trials_fits_models_and_improves_the_policy() {
    let cost = SaturatingCost::new(
        DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, 0.1])),
        0.5,
        DVector::from_vec(vec![1.0, 0.0]),
    )
    .unwrap();
    let mut l = learner(&cost, vec![task("cart")]).unwrap();
    let dir = std::env::temp_dir().join(format!("mtpilco-session-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut writer = TrialWriter { dir: dir.clone(), export: true };
    l.initial_trials(&DVector::from_element(1, 2.0), &mut writer).unwrap();
    assert_eq!(l.tasks()[0].trials.len(), 2);
    let mut predicted = Vec::new();
    let mut real = Vec::new();
    for it in 0..3 {
        let rep = l.iterate(it, &mut writer).unwrap();
        predicted.push(rep.predicted_cost);
        real.push(rep.trial_costs[0]);
    }
    assert_eq!(l.tasks()[0].trials.len(), 5);
    assert!((l.interaction_seconds() - 5.0 * 2.0).abs() < 1e-12);
    // Every trial is on disk, exactly as recorded.
    for (i, t) in l.tasks()[0].trials.iter().enumerate() {
        let text = std::fs::read_to_string(dir.join(format!("cart-{i:04}.json"))).unwrap();
        let back: Trajectory = serde_json::from_str(&text).unwrap();
        assert_eq!(&back, t);
        assert!(dir.join(format!("cart-{i:04}_states.npy")).exists() && dir.join(format!("cart-{i:04}.csv")).exists());
    }
    // Starting at rest 1 m from the target, a learned policy gets there: the real cost of the
    // last trial is well below that of standing still (20 steps at c ≈ 0.86).
    let standing_still = 20.0 * cost_at_rest(&cost);
    assert!(real[2] < 0.7 * standing_still, "real costs {real:?} vs standing still {standing_still}");
    assert!(predicted[2] < 0.7 * standing_still, "predicted costs {predicted:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

fn cost_at_rest(cost: &SaturatingCost) -> f64 {
    use mtpilco_core::cost::Cost;
    cost.instant(&DVector::zeros(2))
}

#[test]
fn a_session_without_tasks_or_models_is_refused() {
    let cost = SaturatingCost::new(DMatrix::identity(2, 2), 1.0, DVector::zeros(2)).unwrap();
    let err = learner(&cost, vec![]).err().expect("no tasks");
    assert!(err.to_string().contains("tasks"), "{err}");
    let mut l = learner(&cost, vec![task("light")]).unwrap();
    let err = l.optimize_policy(0, &mut Silent, &mut Default::default()).unwrap_err();
    assert!(matches!(err, Error::Invalid { .. }) && err.to_string().contains("task light"), "{err}");
    // A cost on another state than the system's is refused up front, naming the task.
    let cost3 = SaturatingCost::new(DMatrix::identity(3, 3), 1.0, DVector::zeros(3)).unwrap();
    let err = learner(&cost3, vec![task("heavy")]).err().expect("dimension mismatch");
    assert!(err.to_string().contains("task heavy") && err.to_string().contains("state dimension"), "{err}");
}

#[test]
fn the_same_seed_gives_the_same_session_bit_for_bit() {
    use mtpilco_core::policy::Policy;
    let cost = SaturatingCost::new(
        DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, 0.1])),
        0.5,
        DVector::from_vec(vec![1.0, 0.0]),
    )
    .unwrap();
    let run = || {
        let b = LearningTask::new("b", DVector::from_element(1, 1.5), Box::new(Cart));
        let mut l = learner(&cost, vec![task("a"), b]).unwrap();
        let reports = l.run(&DVector::from_element(1, 2.0), &mut Silent).unwrap();
        assert_eq!(reports.len(), l.settings().session.iterations);
        (l.policy().params(), l.tasks().iter().map(|t| t.trials.clone()).collect::<Vec<_>>())
    };
    let (p1, t1) = run();
    let (p2, t2) = run();
    assert_eq!(t1, t2);
    assert!(
        p1.iter().zip(p2.iter()).all(|(a, b)| a.to_bits() == b.to_bits()),
        "policy parameters differ between identical runs"
    );
}

#[test]
fn a_shared_model_is_fitted_once_to_the_data_of_every_task() {
    let cost = SaturatingCost::new(DMatrix::identity(2, 2), 0.5, DVector::from_vec(vec![1.0, 0.0])).unwrap();
    let mut l = learner_with(&cost, vec![task("near"), task("far")], |s| s.shared_model = true).unwrap();
    l.initial_trials(&DVector::from_element(1, 2.0), &mut Silent).unwrap();
    l.fit_models(&mut Silent).unwrap();
    let (near, far) = (l.tasks()[0].model.clone().unwrap(), l.tasks()[1].model.clone().unwrap());
    assert!(std::sync::Arc::ptr_eq(&near, &far));
    // 2 tasks × 2 initial trials × 20 steps.
    assert_eq!(near.as_gp().unwrap().inputs.nrows(), 80);
    let rep = l.iterate(0, &mut Silent).unwrap();
    assert_eq!(rep.trial_costs.len(), 2);
    // Without it, each task's model sees its own data only (the same trials, restored).
    let mut own = learner(&cost, vec![task("near"), task("far")]).unwrap();
    own.restore(&l.checkpoint(1)).unwrap();
    own.fit_models(&mut Silent).unwrap();
    let models: Vec<_> = own.tasks().iter().map(|t| t.model.clone().unwrap()).collect();
    assert_eq!(models[0].as_gp().unwrap().inputs.nrows(), 60);
    assert!(!std::sync::Arc::ptr_eq(&models[0], &models[1]));
}

/// Counts the policy optimizations of a session.
#[derive(Default)]
struct Optimizations(usize);

impl Observer for Optimizations {
    fn optimized(&mut self, _: usize, _: usize, _: &mtpilco_core::optim::Minimum) {
        self.0 += 1;
    }
}

#[test]
fn a_horizon_schedule_grows_within_the_iteration_and_is_checkpointed() {
    use mtpilco_core::policy::Policy;
    let cost = SaturatingCost::new(DMatrix::identity(2, 2), 0.5, DVector::from_vec(vec![1.0, 0.0])).unwrap();
    let schedule = |grow_below| Some(HorizonSchedule { start: 8, step: 7, grow_below, trials_follow: false });
    let u_max = DVector::from_element(1, 2.0);
    // A threshold no step's cost is below: the horizon stays at its start, and the
    // objective and the predictions run over it.
    let mut never = scheduled_learner(&cost, vec![task("cart")], schedule(1e-12)).unwrap();
    never.initial_trials(&u_max, &mut Silent).unwrap();
    let mut count = Optimizations::default();
    let rep = never.iterate(0, &mut count).unwrap();
    assert_eq!((never.current_horizon(), count.0), (8, 1));
    let policy = never.policy().clone();
    assert_eq!(never.predictions(&policy).unwrap()[0].means.len(), 8);
    assert_eq!(rep.predicted_cost.to_bits(), never.objective(&policy).unwrap().0.to_bits());
    // A threshold every step's cost is below (a saturating cost is at most 1): the horizon
    // grows 8 → 15 → 20 (not past the session's 20) within iteration 0, optimizing after
    // each growth from the policy found.
    let mut always = scheduled_learner(&cost, vec![task("cart")], schedule(2.0)).unwrap();
    always.initial_trials(&u_max, &mut Silent).unwrap();
    let mut count = Optimizations::default();
    let rep = always.iterate(0, &mut count).unwrap();
    assert_eq!((always.current_horizon(), count.0), (20, 3));
    let policy = always.policy().clone();
    assert_eq!(always.predictions(&policy).unwrap()[0].means.len(), 20);
    assert_eq!(rep.predicted_cost.to_bits(), always.objective(&policy).unwrap().0.to_bits());
    // The checkpoint holds the horizon reached; a session restored from it goes on there.
    let saved = never.checkpoint(1);
    assert_eq!(saved.horizon, Some(8));
    let mut restored = scheduled_learner(&cost, vec![task("cart")], schedule(2.0)).unwrap();
    restored.restore(&always.checkpoint(1)).unwrap();
    assert_eq!(restored.current_horizon(), 20);
    assert_eq!(restored.policy().params(), always.policy().params());
    let mut beyond = always.checkpoint(1);
    beyond.horizon = Some(21);
    let err = restored.restore(&beyond).unwrap_err().to_string();
    assert!(err.contains("checkpoint: horizon") && err.contains("21"), "{err}");
    // Without a schedule the checkpoint has no horizon (and old checkpoints read as before).
    assert_eq!(learner(&cost, vec![task("cart")]).unwrap().checkpoint(0).horizon, None);
    // With trials that follow the horizon, a policy trial lasts the horizon it was optimized
    // on (the initial trials keep the session's length); without, every trial is full length.
    assert!(never.tasks()[0].trials.iter().all(|t| t.steps() == 20));
    let follow = Some(HorizonSchedule { start: 8, step: 7, grow_below: 1e-12, trials_follow: true });
    let mut short = scheduled_learner(&cost, vec![task("cart")], follow).unwrap();
    short.initial_trials(&u_max, &mut Silent).unwrap();
    short.iterate(0, &mut Silent).unwrap();
    let steps: Vec<usize> = short.tasks()[0].trials.iter().map(|t| t.steps()).collect();
    assert_eq!(steps, vec![20, 20, 8]);
    assert!((short.interaction_seconds() - 4.8).abs() < 1e-12);
    // A schedule that cannot run is refused by field.
    for (bad, field) in [
        (HorizonSchedule { start: 0, step: 1, grow_below: 0.3, trials_follow: false }, "start"),
        (HorizonSchedule { start: 21, step: 1, grow_below: 0.3, trials_follow: false }, "start"),
        (HorizonSchedule { start: 8, step: 0, grow_below: 0.3, trials_follow: false }, "step"),
        (HorizonSchedule { start: 8, step: 1, grow_below: f64::NAN, trials_follow: false }, "grow_below"),
    ] {
        let err = scheduled_learner(&cost, vec![task("cart")], Some(bad)).err().expect("refused").to_string();
        assert!(err.contains(&format!("session.horizon_schedule.{field}")), "{err}");
    }
}

/// Records each optimization's restart index and final predicted cost.
#[derive(Default)]
struct Restarts(Vec<(usize, f64)>);

impl Observer for Restarts {
    fn optimized(&mut self, _: usize, restart: usize, m: &mtpilco_core::optim::Minimum) {
        self.0.push((restart, m.value));
    }
}

/// A policy of the learner's shape with centers and targets drawn from `seed`.
fn drawn_policy(seed: u64) -> Result<RbfPolicy> {
    use rand::{Rng, SeedableRng};
    let mut rng = StdRng::seed_from_u64(seed);
    RbfPolicy::new(RbfPolicyData {
        log_ell: DMatrix::from_element(2, 1, 0.0),
        centers: DMatrix::from_fn(5, 2, |_, _| rng.random_range(-1.0..1.0)),
        targets: DMatrix::from_fn(5, 1, |_, _| rng.random_range(-0.5..0.5)),
        u_max: DVector::from_element(1, 2.0),
        squash: Squash::Sin,
    })
}

#[test]
fn fresh_restarts_start_over_from_drawn_policies_and_the_best_prediction_wins() {
    use mtpilco_core::policy::Policy;
    use std::sync::{Arc, Mutex};
    let cost = SaturatingCost::new(DMatrix::identity(2, 2), 0.5, DVector::from_vec(vec![1.0, 0.0])).unwrap();
    let u_max = DVector::from_element(1, 2.0);
    let run = || {
        let mut l = learner_with(&cost, vec![task("cart")], |s| s.fresh_restarts = 2).unwrap();
        l.initial_trials(&u_max, &mut Silent).unwrap();
        // Asked for, but no way to draw a policy: refused by name.
        match l.iterate(0, &mut Silent) {
            Err(Error::Invalid { what, .. }) => assert!(what.contains("fresh_restarts"), "{what}"),
            other => panic!("expected a refusal, got {:?}", other.map(|r| r.predicted_cost)),
        }
        let seeds = Arc::new(Mutex::new(Vec::new()));
        let drawn = seeds.clone();
        l.set_fresh_policy(Box::new(move |tasks, seed| {
            assert_eq!(tasks[0].trials.len(), 2, "the generator sees the tasks' data");
            drawn.lock().unwrap().push(seed);
            drawn_policy(seed)
        }));
        let mut seen = Restarts::default();
        let rep = l.iterate(0, &mut seen).unwrap();
        let seeds = seeds.lock().unwrap().clone();
        (seen.0, rep.predicted_cost, l.objective(l.policy()).unwrap().0, l.policy().params(), seeds)
    };
    let (optimizations, predicted, objective, params, seeds) = run();
    // One optimization from the current θ and one from each drawn policy, two distinct seeds.
    assert_eq!(optimizations.iter().map(|o| o.0).collect::<Vec<_>>(), vec![0, 1, 2]);
    assert_eq!(seeds.len(), 2);
    assert_ne!(seeds[0], seeds[1]);
    // The policy kept is the one with the lowest predicted cost among the three.
    let best = optimizations.iter().map(|o| o.1).fold(f64::INFINITY, f64::min);
    assert_eq!(predicted, best);
    assert!((objective - best).abs() < 1e-9 * best.abs(), "{objective} vs {best}");
    // The draws follow from the session's seed: a second session makes the same ones.
    let (again, _, _, params_again, seeds_again) = run();
    assert_eq!((seeds_again, params_again.as_slice()), (seeds, params.as_slice()));
    assert_eq!(again, optimizations);
}

/// Records the restarts that could not run.
#[derive(Default)]
struct FailedRestarts(Vec<(usize, String)>);

impl Observer for FailedRestarts {
    fn restart_failed(&mut self, _: usize, restart: usize, error: &Error) {
        self.0.push((restart, error.to_string()));
    }
}

#[test]
fn a_restart_that_cannot_run_reaches_the_observer_and_the_iteration_report() {
    let cost = SaturatingCost::new(DMatrix::identity(2, 2), 0.5, DVector::from_vec(vec![1.0, 0.0])).unwrap();
    let mut l = learner_with(&cost, vec![task("cart")], |s| s.fresh_restarts = 1).unwrap();
    l.initial_trials(&DVector::from_element(1, 2.0), &mut Silent).unwrap();
    // A drawn policy whose targets are so large that its predicted control is not finite:
    // that restart cannot start.
    l.set_fresh_policy(Box::new(|_, _| {
        RbfPolicy::new(RbfPolicyData {
            log_ell: DMatrix::zeros(2, 1),
            centers: DMatrix::from_fn(5, 2, |i, k| 0.1 * (i + k) as f64),
            targets: DMatrix::from_element(5, 1, 1e200),
            u_max: DVector::from_element(1, 2.0),
            squash: Squash::Sin,
        })
    }));
    let mut seen = FailedRestarts::default();
    let report = l.iterate(0, &mut seen).unwrap();
    assert_eq!(seen.0.len(), 1, "{:?}", seen.0);
    assert_eq!(seen.0[0].0, 1);
    assert!(seen.0[0].1.contains("not finite"), "{}", seen.0[0].1);
    assert_eq!(report.health.restart_errors.len(), 1);
    assert!(report.health.restart_errors[0].starts_with("restart 1:"), "{:?}", report.health.restart_errors);
    assert!(report.predicted_cost.is_finite());
}
