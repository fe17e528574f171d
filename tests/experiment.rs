//! Generic experiments: the bundled config round-trips, config errors name the field, a
//! session interrupted and run again on its folder ends with the same policy as one run
//! straight through, and `mtpilco list` shows the plugins.

use mtpilco::core::learn::experiment::{Experiment, read_log, run_durable};
use mtpilco::core::learn::observer::{Observer, Silent};
use mtpilco::core::system::Trajectory;

fn bundled() -> &'static str {
    mtpilco::registry().config("cartpole").expect("the classic plugin ships cartpole").1
}

fn small() -> String {
    bundled()
        .replace("iterations = 15", "iterations = 3")
        .replace("trial_steps = 40", "trial_steps = 25")
        .replace("horizon = 40", "horizon = 25")
        .replace("max_iters = 300", "max_iters = 25")
}

#[test]
fn the_bundled_experiment_round_trips_and_errors_name_the_field() {
    let e = Experiment::from_toml(bundled(), "cartpole").unwrap();
    let text = e.to_toml().unwrap();
    assert_eq!(Experiment::from_toml(&text, "again").unwrap().to_toml().unwrap(), text);
    let cases = [
        (bundled().replace("cartpole-swingup", "cartpole-juggle"), "cartpole-juggle"),
        (bundled().replace("seed = 1\n", "seed = 1\nsead = 2\n"), "sead"),
        (bundled().replace("horizon = 40", "horizon = 0"), "session.horizon"),
        (bundled().replace("target_x = 0.0", "target_x = 100.0"), "problem.target_x"),
        (bundled().replace("target_x = 0.0", "target_x = \"left\""), "target_x"),
        (bundled().replace("max_iters = 300", "max_iters = -3"), "max_iters"),
        (bundled().replace("policy_seed = 1", "policy_seed = 1\nexplore_hold = 0"), "problem.explore_hold"),
        (scheduled("start = 50, step = 10, grow_below = 0.3"), "session.horizon_schedule.start"),
        (scheduled("start = 30, step = 0, grow_below = 0.3"), "session.horizon_schedule.step"),
        (scheduled("start = 30, step = 10, grow_below = -1.0"), "session.horizon_schedule.grow_below"),
        (scheduled("start = 30, step = 10, grow = 0.3"), "grow"),
        (bundled().replace("horizon = 40\n", "horizon = 40\nfresh_restarts = 101\n"), "session.fresh_restarts"),
    ];
    for (text, want) in cases {
        let err = Experiment::from_toml(&text, "exp.toml").unwrap_err().to_string();
        assert!(err.contains(want), "expected `{want}` in: {err}");
    }
    // A horizon schedule is written back as it ran.
    let e = Experiment::from_toml(&scheduled("start = 30, step = 10, grow_below = 0.3"), "scheduled").unwrap();
    let text = e.to_toml().unwrap();
    let back = Experiment::from_toml(&text, "again").unwrap();
    let h = back.session.horizon_schedule.clone().expect("the schedule is written back");
    assert_eq!((h.start, h.step, h.grow_below), (30, 10, 0.3));
    // So are fresh restarts.
    let e = Experiment::from_toml(&bundled().replace("horizon = 40\n", "horizon = 40\nfresh_restarts = 2\n"), "fresh")
        .unwrap();
    let back = Experiment::from_toml(&e.to_toml().unwrap(), "again").unwrap();
    assert_eq!(back.session.fresh_restarts, 2);
}

/// The bundled experiment with a `horizon_schedule` of these entries.
fn scheduled(entries: &str) -> String {
    bundled().replace("horizon = 40\n", &format!("horizon = 40\nhorizon_schedule = {{ {entries} }}\n"))
}

/// Stops the session when the trial of iteration `stop_at` ends (as a crash would).
struct Crash {
    trials: usize,
    stop_after: usize,
}

impl Observer for Crash {
    fn trial_done(&mut self, _: &str, _: usize, _: &Trajectory) -> mtpilco::core::Result<()> {
        self.trials += 1;
        if self.trials > self.stop_after {
            return Err(mtpilco::core::Error::Invalid { what: "test".into(), reason: "simulated crash".into() });
        }
        Ok(())
    }
}

#[test]
fn an_interrupted_session_continues_to_the_same_policy() {
    // Also under a horizon schedule that grows at once (every step costs less than 2): a
    // resumed session must go on at the horizon reached, not optimize from the start again.
    // And with a fresh restart per iteration: a resumed session draws the same policies.
    let scheduled = small()
        .replace("horizon = 25\n", "horizon = 25\nhorizon_schedule = { start = 10, step = 8, grow_below = 2.0 }\n");
    let fresh = small().replace("horizon = 25\n", "horizon = 25\nfresh_restarts = 1\n");
    for (name, config) in [("plain", small()), ("scheduled", scheduled), ("fresh", fresh)] {
        let root = std::env::temp_dir().join(format!("mtpilco-experiment-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let exp = Experiment::from_toml(&config, name).unwrap();
        let (straight, crashed) = (root.join("straight"), root.join("crashed"));
        run_durable(&exp, &straight, &mut Silent).unwrap();
        // Every iteration's line carries what the optimizations survived and the jitter used.
        let log = std::fs::read_to_string(straight.join("iterations.jsonl")).unwrap();
        for line in log.lines() {
            let v: serde_json::Value = serde_json::from_str(line).unwrap();
            assert!(v["health"]["failed_probes"].is_u64() && v["health"]["model_jitter"].is_f64(), "{line}");
        }
        // 1 initial trial + the trials of iterations 0 and 1; the crash hits iteration 1's trial.
        let err = run_durable(&exp, &crashed, &mut Crash { trials: 0, stop_after: 2 }).unwrap_err();
        assert!(err.to_string().contains("simulated crash"));
        assert_eq!(read_log(&crashed).unwrap().len(), 1);
        run_durable(&exp, &crashed, &mut Silent).unwrap();
        let policy = |d: &std::path::Path| std::fs::read_to_string(d.join("policy.json")).unwrap();
        assert_eq!(policy(&crashed), policy(&straight), "{name}");
        assert_eq!(read_log(&crashed).unwrap().len(), 3);
        // Another experiment in the same folder is refused.
        let other = Experiment::from_toml(&config.replace("seed = 1\n", "seed = 2\n"), "other").unwrap();
        let err = run_durable(&other, &crashed, &mut Silent).unwrap_err().to_string();
        assert!(err.contains("holds another experiment"), "{err}");
        std::fs::remove_dir_all(&root).ok();
    }
}

#[test]
fn list_shows_the_plugins_and_their_configs() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_mtpilco")).arg("list").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    for want in [
        "classic",
        "exo-elbow",
        "cartpole-swingup",
        "bundled scenario weights",
        "optimizers ([optimizer] type = …): conjugate-gradient, lbfgs",
    ] {
        assert!(text.contains(want), "`{want}` missing from:\n{text}");
    }
    // What a plugin says it registers is what typetag registered, and every bundled
    // experiment it lists is one `mtpilco learn` parses.
    let problems = mtpilco::core::plugin::registry::registered::<dyn mtpilco::core::learn::experiment::Problem>();
    for plugin in mtpilco::registry().plugins() {
        for name in plugin.problems() {
            assert!(problems.iter().any(|p| p == name), "{}: {name} is not registered ({problems:?})", plugin.name());
        }
        for (name, text) in plugin.configs() {
            Experiment::from_toml(text, name).unwrap_or_else(|e| panic!("bundled config {name}: {e}"));
        }
    }
}

/// A cost registered by a test (outside every plugin) is listed with the others.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
struct ListedCost {}

#[typetag::serde(name = "listed-by-a-test")]
impl mtpilco::core::learn::components::CostConfig for ListedCost {
    fn build(&self, _: usize) -> mtpilco::core::Result<Box<dyn mtpilco::core::cost::Cost>> {
        unreachable!("only listed")
    }
}

#[test]
fn a_component_registered_outside_core_is_listed() {
    let costs = mtpilco::core::plugin::registry::registered::<dyn mtpilco::core::learn::components::CostConfig>();
    assert!(costs.iter().any(|c| c == "listed-by-a-test") && costs.iter().any(|c| c == "saturating"), "{costs:?}");
}

/// The cart-pole's own tip cost (pole length 0.5) written as a `[cost]` table.
const TIP_COST: &str = r#"
[cost]
type = "saturating"
width = 0.25
angles = [3]
target = [0.0, 0.0, 0.0, 0.0, 0.0, -1.0]
weights = [
  [1.0, 0.0, 0.0, 0.0, 0.5, 0.0],
  [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
  [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
  [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
  [0.5, 0.0, 0.0, 0.0, 0.25, 0.0],
  [0.0, 0.0, 0.0, 0.0, 0.0, 0.25],
]
"#;

#[test]
fn an_experiment_names_its_cost_and_parametrization_by_type() {
    let root = std::env::temp_dir().join(format!("mtpilco-components-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let one = small().replace("iterations = 3", "iterations = 1");
    let run = |text: &str, name: &str| {
        let exp = Experiment::from_toml(text, name).unwrap();
        run_durable(&exp, &root.join(name), &mut Silent).unwrap();
        std::fs::read_to_string(root.join(name).join("policy.json")).unwrap()
    };
    // The problem's cost spelled out in the config learns the same policy, bit for bit; a
    // wider one learns another.
    let own = run(&one, "own");
    let written = format!("{one}{TIP_COST}");
    assert_eq!(run(&written, "written"), own);
    assert_ne!(run(&written.replace("width = 0.25", "width = 0.5"), "wider"), own);
    // The original's exploration term (E[c] + b·sd[c]) learns another policy too.
    assert_ne!(run(&written.replace("width = 0.25", "width = 0.25\nexploration = -0.2"), "exploring"), own);
    // The session writes back the cost it ran.
    let back = std::fs::read_to_string(root.join("written").join("experiment.toml")).unwrap();
    assert!(back.contains("[cost]") && back.contains("type = \"saturating\""), "{back}");
    // The default parametrization named explicitly changes nothing either.
    let named = format!("{one}\n[parametrization]\ntype = \"eta-scaling\"\n");
    assert_eq!(run(&named, "named"), own);

    let refused = [
        (format!("{one}\n[cost]\ntype = \"hinge\"\n"), "hinge"),
        (
            format!("{one}\n[cost]\ntype = \"saturating\"\nwidth = 0.25\ntarget = [0, 0]\ndiagonal = [1, 1]\n"),
            "cost.diagonal: needs 4 entries",
        ),
        (written.replace("width = 0.25", "width = -1.0"), "cost.width"),
        (written.replace("angles = [3]", "angles = [4]"), "cost.angles[0]"),
        (written.replace("width = 0.25", "width = 0.25\nexploration = -3"), "cost.exploration"),
        (format!("{one}\n[parametrization]\ntype = \"task-offset\"\ninputs = [7]\n"), "parametrization"),
        (format!("{one}\n[parametrization]\ntype = \"task-offset\"\ninputs = [0, 1]\n"), "η has 1 entries"),
        (format!("{one}\n[parametrization]\ntype = \"eta-scale\"\n"), "eta-scale"),
    ];
    for (text, want) in refused {
        let err = Experiment::from_toml(&text, "exp.toml").unwrap_err().to_string();
        assert!(err.contains(want), "expected `{want}` in: {err}");
    }
    // A policy of another size, named in the file; a session killed after an iteration and
    // resumed ends with the same policy.
    let sized = format!("{}\n[policy]\ntype = \"rbf\"\nbasis_functions = 20\n", small());
    let exp = Experiment::from_toml(&sized, "sized").unwrap();
    run_durable(&exp, &root.join("sized"), &mut Silent).unwrap();
    let err = run_durable(&exp, &root.join("sized-crash"), &mut Crash { trials: 0, stop_after: 2 }).unwrap_err();
    assert!(err.to_string().contains("simulated crash"));
    run_durable(&exp, &root.join("sized-crash"), &mut Silent).unwrap();
    let policy = |d: &str| std::fs::read_to_string(root.join(d).join("policy.json")).unwrap();
    assert_eq!(policy("sized-crash"), policy("sized"));
    let json: serde_json::Value = serde_json::from_str(&policy("sized")).unwrap();
    // nalgebra writes a matrix as [column-major data, rows, columns].
    assert_eq!(json["centers"][1].as_u64(), Some(20), "{}", json["centers"]);
    // It keeps the problem's squashing (the cart-pole's saturation) unless the file names one.
    assert_eq!(json["squash"], "sat");
    let sine =
        Experiment::from_toml(&sized.replace("basis_functions = 20", "basis_functions = 20\nsquash = \"sin\""), "sine")
            .unwrap();
    let one_iteration = Experiment { session: sine.session.clone().change(|s| s.iterations = 0).unwrap(), ..sine };
    run_durable(&one_iteration, &root.join("sine"), &mut Silent).unwrap();
    let json: serde_json::Value = serde_json::from_str(&policy("sine")).unwrap();
    assert_eq!(json["squash"], "sin");
    for (text, want) in [
        (sized.replace("basis_functions = 20", "basis_functions = 0"), "policy.basis_functions"),
        (sized.replace("basis_functions = 20", "basis_functions = 20\ntarget_sd = -1"), "policy.target_sd"),
        (sized.replace("basis_functions = 20", "basis_funcs = 20"), "basis_funcs"),
        (sized.replace("basis_functions = 20", "basis_functions = 20\nsquash = \"tanh\""), "tanh"),
    ] {
        let err = Experiment::from_toml(&text, "exp.toml").unwrap_err().to_string();
        assert!(err.contains(want), "expected `{want}` in: {err}");
    }
    // The policy the problem builds does not take η as an input: refused once it exists.
    let exp =
        Experiment::from_toml(&format!("{one}\n[parametrization]\ntype = \"task-input\"\n"), "task-input").unwrap();
    let err = run_durable(&exp, &root.join("task-input"), &mut Silent).unwrap_err().to_string();
    assert!(err.contains("parametrization: hands the policy 6 inputs"), "{err}");
    std::fs::remove_dir_all(&root).ok();
}

/// The policy and the optimizer are named in the file like every other component: a squashed
/// linear policy optimized by nonlinear CG runs a whole session, resumes to the same policy,
/// saves it with its type, and is evaluated from the folder.
#[test]
fn a_linear_policy_and_another_optimizer_run_a_whole_experiment_from_toml() {
    let root = std::env::temp_dir().join(format!("mtpilco-linear-{}", std::process::id()));
    std::fs::remove_dir_all(&root).ok();
    let text = include_str!("configs/cartpole-linear-cg.toml");
    let exp = Experiment::from_toml(text, "linear").unwrap();
    let written = exp.to_toml().unwrap();
    assert!(written.contains("type = \"conjugate-gradient\"") && written.contains("type = \"linear\""), "{written}");
    let (policy, reports) = run_durable(&exp, &root.join("straight"), &mut Silent).unwrap();
    assert_eq!(policy.num_params(), 5 + 1, "A (1×5 policy inputs) and b");
    assert!(reports.iter().all(|r| r.evaluations > 1 && r.predicted_cost.is_finite()));
    let err = run_durable(&exp, &root.join("crash"), &mut Crash { trials: 0, stop_after: 2 }).unwrap_err();
    assert!(err.to_string().contains("simulated crash"));
    run_durable(&exp, &root.join("crash"), &mut Silent).unwrap();
    let saved = |d: &str| std::fs::read_to_string(root.join(d).join("policy.json")).unwrap();
    assert_eq!(saved("crash"), saved("straight"));
    let json: serde_json::Value = serde_json::from_str(&saved("straight")).unwrap();
    assert_eq!((json["type"].as_str(), json["squash"].as_str()), (Some("linear"), Some("sat")), "{json}");
    let back = mtpilco::core::policy::policy_from_json(json).unwrap();
    assert_eq!(back.params(), policy.params());
    // Evaluated from the folder as `mtpilco evaluate` does; its controls keep the bounds.
    let runs = mtpilco::core::learn::experiment::evaluate(&exp, &back, 0, None, 2, 3, &mut Silent).unwrap().runs;
    for (trial, cost) in &runs {
        assert!(cost.is_finite() && trial.controls.iter().flatten().all(|u| u.abs() <= 10.0));
    }
    for (bad, want) in [
        (text.replace("weight_sd = 0.01", "weight_sd = -1"), "policy.weight_sd"),
        (text.replace("type = \"linear\"", "type = \"linear\"\nsquash = \"tanh\""), "tanh"),
        (text.replace("restart_iters = 20", "restart_iters = 0"), "optimizer.restart_iters"),
        (text.replace("type = \"conjugate-gradient\"", "type = \"newton\""), "newton"),
    ] {
        let err = Experiment::from_toml(&bad, "exp.toml").unwrap_err().to_string();
        assert!(err.contains(want), "expected `{want}` in: {err}");
    }
    std::fs::remove_dir_all(&root).ok();
}

/// A dynamics-model learner defined outside the core: the GP, counting its fits.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
struct CountingGp {
    counter: String,
}

static FITS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

#[typetag::serde(name = "test-counting-gp")]
impl mtpilco::core::model::ModelLearner for CountingGp {
    fn validate(&self) -> mtpilco::core::Result<()> {
        Ok(())
    }
    fn fit(
        &self,
        x: nalgebra::DMatrix<f64>,
        y: &nalgebra::DMatrix<f64>,
        warm: Option<&mtpilco::core::model::WarmStart>,
        name: &str,
    ) -> mtpilco::core::Result<Box<dyn mtpilco::core::model::FittedModel>> {
        FITS.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        mtpilco::core::model::GpLearner::default().fit(x, y, warm, name)
    }
}

/// Records the number of support points of every fitted GP.
#[derive(Default)]
struct SupportPoints(Vec<usize>);

impl Observer for SupportPoints {
    fn model_fitted(&mut self, _task: &str, model: &dyn mtpilco::core::model::FittedModel) {
        self.0.push(model.as_gp().map_or(0, |gp| gp.inputs.nrows()));
    }
}

#[test]
fn an_experiment_names_its_dynamics_model_by_type() {
    let root = std::env::temp_dir().join(format!("mtpilco-models-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let two = small().replace("iterations = 3", "iterations = 2");
    let run = |text: &str, name: &str, observer: &mut dyn Observer| {
        let exp = Experiment::from_toml(text, name).unwrap();
        run_durable(&exp, &root.join(name), observer).unwrap();
        std::fs::read_to_string(root.join(name).join("policy.json")).unwrap()
    };
    // The default, written back as run.
    let own = run(&two, "own", &mut Silent);
    let back = std::fs::read_to_string(root.join("own").join("experiment.toml")).unwrap();
    assert!(
        back.contains("[model]") && back.contains("type = \"gp\"") && back.contains("sparse_above = 300"),
        "{back}"
    );
    // A learner from outside the core: used for every fit, the same models, the same policy.
    let counting = format!("{two}\n[model]\ntype = \"test-counting-gp\"\ncounter = \"fits\"\n");
    assert_eq!(run(&counting, "counting", &mut Silent), own);
    assert_eq!(FITS.load(std::sync::atomic::Ordering::SeqCst), 2);
    // Past `sparse_above` points (one 25-step trial, then two), a FITC model on `inducing` inputs.
    let mut support = SupportPoints::default();
    let sparse = format!("{two}\n[model]\ntype = \"gp\"\nsparse_above = 40\ninducing = 12\n");
    assert_ne!(run(&sparse, "sparse", &mut support), own);
    assert_eq!(support.0, vec![25, 12]);
    // The training method is named in the file; Newton's method learns the same policy
    // within the optimizer's noise, not bit for bit.
    let newton = format!("{two}\n[model]\ntype = \"gp\"\n[model.train]\nmethod = \"lbfgs-newton\"\n");
    assert!(Experiment::from_toml(&newton, "newton").unwrap().to_toml().unwrap().contains("lbfgs-newton"));
    for (text, want) in [
        (sparse.replace("inducing = 12", "inducing = 0"), "model.inducing"),
        (format!("{sparse}\n[model.train]\nsnr = -1.0\n"), "model.train.snr"),
        (sparse.replace("inducing = 12", "inducing = 12\nsparsity = 2"), "sparsity"),
        (sparse.replace("type = \"gp\"", "type = \"forest\""), "forest"),
        (format!("{sparse}\n[model.train]\nmethod = \"bfgs\"\n"), "bfgs"),
    ] {
        let err = Experiment::from_toml(&text, "exp.toml").unwrap_err().to_string();
        assert!(err.contains(want), "expected `{want}` in: {err}");
    }
    std::fs::remove_dir_all(&root).ok();
}

#[test]
fn prescribed_exploration_drives_the_initial_trials_and_is_written_back() {
    let text = small().replace("initial_trials = 1", "initial_trials = 2")
        + "\n[exploration]\ntype = \"prescribed\"\ntrials = [[[1.0], [-2.0]], [[3.0]]]\n";
    let exp = Experiment::from_toml(&text, "prescribed").unwrap();
    let cost = exp.cost().unwrap();
    let par = exp.parametrization().unwrap();
    let (l, done) =
        mtpilco::core::learn::experiment::learner(&exp, cost.as_ref(), par.as_ref(), None, &mut Silent).unwrap();
    assert_eq!(done, 0);
    let controls = |j: usize| l.tasks()[0].trials[j].controls.iter().map(|u| u[0]).collect::<Vec<f64>>();
    let first = controls(0);
    assert_eq!(first[..3], [1.0, -2.0, -2.0]);
    assert!(first[2..].iter().all(|&u| u == -2.0));
    assert!(controls(1).iter().all(|&u| u == 3.0));
    let again = Experiment::from_toml(&exp.to_toml().unwrap(), "again").unwrap();
    assert_eq!(format!("{:?}", again.exploration), format!("{:?}", exp.exploration));
    // Uniform exploration within the given bound, held for the given steps.
    let held = small() + "\n[exploration]\ntype = \"uniform\"\nu_max = [2.0]\nhold = 5\n";
    let exp = Experiment::from_toml(&held, "held").unwrap();
    let (l, _) =
        mtpilco::core::learn::experiment::learner(&exp, cost.as_ref(), par.as_ref(), None, &mut Silent).unwrap();
    let u: Vec<f64> = l.tasks()[0].trials[0].controls.iter().map(|u| u[0]).collect();
    assert!(u.iter().all(|u| u.abs() <= 2.0) && u[0] == u[4] && u[5] != u[4], "{u:?}");

    let cases = [
        ("type = \"prescribed\"\ntrials = [[[1.0, 2.0]]]", "exploration.trials[0][0]"),
        ("type = \"uniform\"\nu_max = [2.0, 1.0]", "exploration.u_max"),
        ("type = \"sine\"\nu_max = [2.0]", "sine"),
        ("type = \"uniform\"\nu_max = [2.0]\nhld = 3", "hld"),
    ];
    for (table, want) in cases {
        let text = small() + "\n[exploration]\n" + table + "\n";
        let err = Experiment::from_toml(&text, "exp.toml").unwrap_err().to_string();
        assert!(err.contains(want), "expected `{want}` in: {err}");
    }
}

/// The GP, except that in the first fit of a session its predicted covariances are made
/// indefinite: the current policy's prediction fails numerically in iteration 0.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
struct IndefiniteOnce {
    marker: String,
}

static INDEFINITE_FITS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

struct Indefinite(mtpilco::core::gp::GpPosterior);

impl mtpilco::core::model::DynamicsModel for Indefinite {
    fn input_dim(&self) -> usize {
        self.0.input_dim()
    }
    fn output_dim(&self) -> usize {
        self.0.output_dim()
    }
    fn noise_variances(&self) -> nalgebra::DVector<f64> {
        self.0.noise_variances()
    }
    fn moments(
        &self,
        m: &nalgebra::DVector<f64>,
        s: &nalgebra::DMatrix<f64>,
    ) -> mtpilco::core::Result<mtpilco::core::math::moments::MomentsWithJacobians> {
        let mut out = mtpilco::core::model::DynamicsModel::moments(&self.0, m, s)?;
        out.moments.cov[(0, 0)] = -1.0;
        Ok(out)
    }
}

impl mtpilco::core::model::FittedModel for Indefinite {}

#[typetag::serde(name = "test-indefinite-once")]
impl mtpilco::core::model::ModelLearner for IndefiniteOnce {
    fn validate(&self) -> mtpilco::core::Result<()> {
        Ok(())
    }
    fn fit(
        &self,
        x: nalgebra::DMatrix<f64>,
        y: &nalgebra::DMatrix<f64>,
        warm: Option<&mtpilco::core::model::WarmStart>,
        name: &str,
    ) -> mtpilco::core::Result<Box<dyn mtpilco::core::model::FittedModel>> {
        let gp = mtpilco::core::model::GpLearner::default().fit(x, y, warm, name)?;
        if INDEFINITE_FITS.fetch_add(1, std::sync::atomic::Ordering::SeqCst) > 0 {
            return Ok(gp);
        }
        Ok(Box::new(Indefinite(gp.as_gp().expect("the GP learner fits a GP").clone())))
    }
}

#[test]
fn an_iteration_whose_prediction_fails_numerically_keeps_the_policy_and_the_session_goes_on() {
    let dir = std::env::temp_dir().join(format!("mtpilco-indefinite-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let text = small().replace("iterations = 3", "iterations = 2")
        + "\n[model]\ntype = \"test-indefinite-once\"\nmarker = \"x\"\n";
    let exp = Experiment::from_toml(&text, "indefinite").unwrap();
    run_durable(&exp, &dir, &mut Silent).unwrap();
    let log = read_log(&dir).unwrap();
    assert_eq!(log.len(), 2);
    // Iteration 0: no optimization could start; its trial ran with the policy it had.
    assert!(log[0].predicted_cost.is_nan(), "{:?}", log[0]);
    assert_eq!(log[0].evaluations, 0, "{:?}", log[0]);
    assert!(log[0].health.warnings.iter().any(|w| w.contains("the policy is unchanged")), "{:?}", log[0].health);
    assert!(log[0].trial_costs.iter().all(|c| c.is_finite()));
    // Iteration 1, on ordinary models, optimized as usual.
    assert!(log[1].predicted_cost.is_finite() && log[1].evaluations > 0, "{:?}", log[1]);
    assert!(dir.join("policy.json").exists());
    std::fs::remove_dir_all(&dir).ok();
}
