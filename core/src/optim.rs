//! Gradient-based minimization through argmin on `Vec<f64>` parameters, for objectives that
//! compute value and gradient together: L-BFGS (default) and nonlinear conjugate gradients,
//! both with More–Thuente line search, budgets on iterations and evaluations, and the best
//! point seen returned whatever stopped the solver.

use crate::error::{Checked, Error, Result, Validate};
use argmin::core::{CostFunction, Executor, Gradient, State, TerminationReason, TerminationStatus};
use argmin::solver::conjugategradient::NonlinearConjugateGradient;
use argmin::solver::conjugategradient::beta::PolakRibierePlus;
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::quasinewton::LBFGS;
use serde::{Deserialize, Serialize};
use std::cell::RefCell;

/// An objective: value and gradient at θ.
pub type Objective<'a> = dyn Fn(&[f64]) -> Result<(f64, Vec<f64>)> + 'a;

/// Minimizes a value-and-gradient objective: the policy optimizer of a session, named in a
/// config's `[optimizer]` by `type`. A plugin adds one by implementing this trait with
/// `#[typetag::serde(name = "…")]` (see `examples/custom_optimizer.rs`).
#[typetag::serde(tag = "type")]
pub trait Optimizer: Send + Sync + std::fmt::Debug {
    /// The best point found from `x0`; a point where `f` fails is a probe to back off from,
    /// not the end (see [`Minimum::failed_probes`]).
    fn minimize(&self, f: &Objective, x0: Vec<f64>) -> Result<Minimum>;
    /// Refuses bad settings; errors name the field as `optimizer.<field>`.
    fn validate(&self) -> Result<()> {
        Ok(())
    }
}

/// An optimizer as a session holds it: shared, and checked once.
pub type CheckedOptimizer = Checked<std::sync::Arc<dyn Optimizer>>;

impl Validate for std::sync::Arc<dyn Optimizer> {
    fn validate(&self) -> Result<()> {
        Optimizer::validate(self.as_ref())
    }
}

/// `optimizer`, checked: the only way a session takes one.
pub fn checked_optimizer(optimizer: impl Optimizer + 'static) -> Result<CheckedOptimizer> {
    let shared: std::sync::Arc<dyn Optimizer> = std::sync::Arc::new(optimizer);
    shared.checked()
}

/// The optimizer of a session that names none: L-BFGS with its default budgets.
pub fn default_optimizer() -> CheckedOptimizer {
    checked_optimizer(Lbfgs::default()).expect("the default optimizer is valid")
}

/// Refuses budgets of zero, naming the field.
fn budgets_positive(fields: &[(&str, u64)]) -> Result<()> {
    match fields.iter().find(|(_, v)| *v == 0) {
        Some((name, _)) => {
            Err(Error::Invalid { what: format!("optimizer.{name}"), reason: "must be at least 1".into() })
        }
        None => Ok(()),
    }
}

/// L-BFGS with More–Thuente line search.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Lbfgs {
    /// Iterations (line searches) at most.
    pub max_iters: u64,
    /// Objective evaluations at most.
    pub max_evaluations: usize,
    /// Number of correction pairs kept.
    pub memory: usize,
    /// Stops when an iteration lowers the objective by less than this fraction of the
    /// starting point's |value| + 1; 0 runs out the budget (up to 1e-12 of change).
    pub relative_decrease: f64,
}

impl Default for Lbfgs {
    fn default() -> Self {
        Self { max_iters: 150, max_evaluations: 1000, memory: 7, relative_decrease: 0.0 }
    }
}

impl Lbfgs {
    /// The budgets, each at least 1 (for `validate` and the book's configuration reference).
    pub fn budgets(&self) -> [(&'static str, u64); 3] {
        [
            ("max_iters", self.max_iters),
            ("max_evaluations", self.max_evaluations as u64),
            ("memory", self.memory as u64),
        ]
    }
}

#[typetag::serde(name = "lbfgs")]
impl Optimizer for Lbfgs {
    fn validate(&self) -> Result<()> {
        budgets_positive(&self.budgets())?;
        if !(0.0..1.0).contains(&self.relative_decrease) {
            return Err(Error::Invalid {
                what: "optimizer.relative_decrease".into(),
                reason: format!("must be in [0, 1), is {}", self.relative_decrease),
            });
        }
        Ok(())
    }

    fn minimize(&self, f: &Objective, x0: Vec<f64>) -> Result<Minimum> {
        let memory = self.memory.max(1);
        minimize_with(f, x0, self.max_iters, self.max_evaluations, &|problem, start, budget, first| {
            let solver = LBFGS::new(MoreThuenteLineSearch::new(), memory)
                .with_tolerance_grad(1e-10)?
                .with_tolerance_cost((self.relative_decrease * (first.abs() + 1.0)).max(1e-12))?;
            let r = Executor::new(problem, solver).configure(|s| s.param(start).max_iters(budget)).run()?;
            Ok(ended(r.state()))
        })
    }
}

/// Nonlinear conjugate gradients (Polak–Ribière+, restarted every `restart_iters`).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ConjugateGradient {
    pub max_iters: u64,
    pub max_evaluations: usize,
    pub restart_iters: u64,
}

impl Default for ConjugateGradient {
    fn default() -> Self {
        Self { max_iters: 150, max_evaluations: 1000, restart_iters: 50 }
    }
}

impl ConjugateGradient {
    /// The budgets, each at least 1 (for `validate` and the book's configuration reference).
    pub fn budgets(&self) -> [(&'static str, u64); 3] {
        [
            ("max_iters", self.max_iters),
            ("max_evaluations", self.max_evaluations as u64),
            ("restart_iters", self.restart_iters),
        ]
    }
}

#[typetag::serde(name = "conjugate-gradient")]
impl Optimizer for ConjugateGradient {
    fn validate(&self) -> Result<()> {
        budgets_positive(&self.budgets())
    }

    fn minimize(&self, f: &Objective, x0: Vec<f64>) -> Result<Minimum> {
        let restart = self.restart_iters.max(1);
        minimize_with(f, x0, self.max_iters, self.max_evaluations, &|problem, start, budget, _| {
            let solver = NonlinearConjugateGradient::new(MoreThuenteLineSearch::new(), PolakRibierePlus::new())
                .restart_iters(restart)
                .restart_orthogonality(0.1);
            let r = Executor::new(problem, solver).configure(|s| s.param(start).max_iters(budget)).run()?;
            Ok(ended(r.state()))
        })
    }
}

/// Outcome of a minimization: the best parameters seen (even if the line search failed).
#[derive(Clone, Debug)]
pub struct Minimum {
    pub x: Vec<f64>,
    pub value: f64,
    /// Objective evaluations made.
    pub evaluations: usize,
    /// Why the solver stopped.
    pub status: String,
    /// Probes where the objective could not be evaluated (the line search backed off from
    /// them), with the causes seen, most frequent first.
    pub failed_probes: usize,
    pub probe_failures: Vec<ProbeFailure>,
}

impl Minimum {
    /// Most of its evaluations were probes the objective could not be evaluated at: its
    /// result says little, and its status says so.
    pub fn mostly_failed(&self) -> bool {
        2 * self.failed_probes > self.evaluations
    }
}

/// One cause of failed probes and how often it was seen.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProbeFailure {
    pub cause: String,
    pub count: usize,
}

/// Distinct causes kept (the rest are counted in `failed_probes` only).
const PROBE_CAUSES_KEPT: usize = 8;

/// Adds `count` failures of `cause` to `list` (a new cause only while fewer than
/// `PROBE_CAUSES_KEPT` are kept), most frequent first.
pub fn count_failures(list: &mut Vec<ProbeFailure>, cause: &str, count: usize) {
    if let Some(f) = list.iter_mut().find(|f| f.cause == cause) {
        f.count += count;
    } else if list.len() < PROBE_CAUSES_KEPT {
        list.push(ProbeFailure { cause: cause.to_string(), count });
    }
    list.sort_by_key(|f| std::cmp::Reverse(f.count));
}

/// The last point evaluated with its value and gradient (argmin asks for them separately).
type Evaluation = (Vec<f64>, f64, Vec<f64>);

struct Problem<'a> {
    f: &'a Objective<'a>,
    cache: RefCell<Option<Evaluation>>,
    best: RefCell<Option<(Vec<f64>, f64)>>,
    best_gradient: RefCell<Option<Vec<f64>>>,
    evaluations: RefCell<usize>,
    max_evaluations: usize,
    failed: RefCell<usize>,
    failures: RefCell<Vec<ProbeFailure>>,
}

impl Problem<'_> {
    fn eval(&self, x: &[f64]) -> std::result::Result<(f64, Vec<f64>), argmin::core::Error> {
        if let Some((cx, v, g)) = self.cache.borrow().as_ref()
            && cx.as_slice() == x
        {
            return Ok((*v, g.clone()));
        }
        if *self.evaluations.borrow() >= self.max_evaluations {
            return Err(argmin::core::Error::msg("evaluation budget used up"));
        }
        let result = (self.f)(x);
        *self.evaluations.borrow_mut() += 1;
        let (v, g) = match result {
            Ok((v, g)) if v.is_finite() && g.iter().all(|x| x.is_finite()) => (v, g),
            failed => {
                // A probe where the objective cannot be evaluated (a policy far from anything
                // the model knows): report a value well above the best seen, with the best
                // point's gradient, so that the line search backs off instead of stopping.
                let cause = match failed {
                    Err(e) => e.to_string(),
                    Ok(_) => "the objective or its gradient is not finite".into(),
                };
                let Some((best_v, best_g)) = self.best_value_and_gradient() else {
                    return Err(argmin::core::Error::msg(cause));
                };
                *self.failed.borrow_mut() += 1;
                count_failures(&mut self.failures.borrow_mut(), &cause, 1);
                (best_v + 10.0 * (1.0 + best_v.abs()), best_g)
            }
        };
        let better = self.best.borrow().as_ref().is_none_or(|(_, b)| v < *b);
        if better {
            *self.best.borrow_mut() = Some((x.to_vec(), v));
        }
        if better {
            *self.best_gradient.borrow_mut() = Some(g.clone());
        }
        *self.cache.borrow_mut() = Some((x.to_vec(), v, g.clone()));
        Ok((v, g))
    }

    fn best_value_and_gradient(&self) -> Option<(f64, Vec<f64>)> {
        let v = self.best.borrow().as_ref().map(|(_, v)| *v)?;
        Some((v, self.best_gradient.borrow().clone()?))
    }
}

impl CostFunction for Problem<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, x: &Vec<f64>) -> std::result::Result<f64, argmin::core::Error> {
        Ok(self.eval(x)?.0)
    }
}

impl Gradient for Problem<'_> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, x: &Vec<f64>) -> std::result::Result<Vec<f64>, argmin::core::Error> {
        Ok(self.eval(x)?.1)
    }
}

/// argmin takes the problem by value; the reference keeps the cache and the best point here.
struct ProblemRef<'a, 'b>(&'a Problem<'b>);

impl CostFunction for ProblemRef<'_, '_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, x: &Vec<f64>) -> std::result::Result<f64, argmin::core::Error> {
        self.0.cost(x)
    }
}

impl Gradient for ProblemRef<'_, '_> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, x: &Vec<f64>) -> std::result::Result<Vec<f64>, argmin::core::Error> {
        self.0.gradient(x)
    }
}

/// Evaluations allowed per iteration by [`minimize_lbfgs`]: L-BFGS needs one or two an
/// iteration; a line search that never ends (probes that all fail, as on absurd data) must
/// still stop.
pub const EVALUATIONS_PER_ITERATION: usize = 20;

/// Minimizes `f` (value and gradient) from `x0` with L-BFGS for at most `max_iters`
/// iterations (and [`EVALUATIONS_PER_ITERATION`] times as many evaluations). Returns the best
/// point evaluated, whatever stopped the solver.
pub fn minimize_lbfgs(f: &Objective, x0: Vec<f64>, max_iters: u64) -> Result<Minimum> {
    Lbfgs { max_iters, max_evaluations: evaluation_budget(max_iters), ..Default::default() }.minimize(f, x0)
}

/// The evaluations allowed for `max_iters` iterations.
pub fn evaluation_budget(max_iters: u64) -> usize {
    (max_iters as usize).saturating_mul(EVALUATIONS_PER_ITERATION).max(100)
}

/// How an argmin run ended: its iterations, and why it stopped.
struct RunEnd {
    iterations: u64,
    reason: TerminationReason,
}

fn ended<S: State>(state: &S) -> RunEnd {
    let reason = match state.get_termination_status() {
        TerminationStatus::Terminated(r) => r.clone(),
        TerminationStatus::NotTerminated => TerminationReason::MaxItersReached,
    };
    RunEnd { iterations: state.get_iter(), reason }
}

/// One argmin run from `start` for at most `budget` iterations; the last argument is the
/// objective at the starting point of the whole minimization (its scale).
type Run<'a> = dyn Fn(ProblemRef<'_, '_>, Vec<f64>, u64, f64) -> std::result::Result<RunEnd, argmin::core::Error> + 'a;

/// The budgets, the best point and the restarts after a failed run, around any argmin solver.
fn minimize_with(f: &Objective, x0: Vec<f64>, max_iters: u64, max_evaluations: usize, run: &Run) -> Result<Minimum> {
    let problem = Problem {
        f,
        cache: RefCell::new(None),
        best: RefCell::new(None),
        best_gradient: RefCell::new(None),
        evaluations: RefCell::new(0),
        max_evaluations,
        failed: RefCell::new(0),
        failures: RefCell::new(vec![]),
    };
    let first = problem.eval(&x0).map_err(|e| Error::Optimizer(e.to_string()))?;
    if !first.0.is_finite() {
        return Err(Error::Optimizer("the objective is not finite at the starting point".into()));
    }
    // A run that stops because it cannot go on (a line search that fails, a direction that
    // is not a descent direction, the evaluation budget) is started again from the best point
    // with a fresh memory, within the same iteration budget, as long as that makes progress.
    let mut used = 0u64;
    let mut start = x0;
    let mut status;
    loop {
        let before = problem.best.borrow().as_ref().map(|(_, v)| *v).unwrap_or(f64::INFINITY);
        let budget = max_iters.saturating_sub(used).max(1);
        match run(ProblemRef(&problem), start.clone(), budget, first.0) {
            Ok(RunEnd { iterations, reason: TerminationReason::SolverExit(why) }) => {
                status = format!("stopped: {why}");
                used += iterations.max(1);
            }
            Ok(RunEnd { reason, .. }) => {
                status = reason.text().to_string();
                break;
            }
            Err(e) => {
                status = format!("stopped: {e}");
                used += 1 + (*problem.evaluations.borrow() as u64).min(budget) / 4;
            }
        }
        let (best_x, best_v) = problem.best.borrow().clone().expect("the starting point was evaluated");
        if used >= max_iters
            || *problem.evaluations.borrow() >= max_evaluations
            || best_v >= before - 1e-12 * before.abs()
        {
            break;
        }
        start = best_x;
    }
    let evaluations = *problem.evaluations.borrow();
    let failed_probes = problem.failed.into_inner();
    let probe_failures = problem.failures.into_inner();
    let (x, value) = problem.best.into_inner().expect("the starting point was evaluated");
    let mut m = Minimum { x, value, evaluations, status, failed_probes, probe_failures };
    if m.mostly_failed() {
        m.status = format!(
            "{}; most probes failed ({failed_probes} of {evaluations} evaluations), mostly: {}",
            m.status,
            m.probe_failures.first().map_or("unknown", |f| f.cause.as_str())
        );
    }
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rosenbrock in 6 dimensions, minimum 0 at (1, …, 1).
    fn rosenbrock(x: &[f64]) -> Result<(f64, Vec<f64>)> {
        let n = x.len();
        let mut f = 0.0;
        let mut g = vec![0.0; n];
        for i in 0..n - 1 {
            let (a, b) = (x[i], x[i + 1]);
            f += 100.0 * (b - a * a).powi(2) + (1.0 - a).powi(2);
            g[i] += -400.0 * a * (b - a * a) - 2.0 * (1.0 - a);
            g[i + 1] += 200.0 * (b - a * a);
        }
        Ok((f, g))
    }

    #[test]
    fn both_optimizers_find_the_rosenbrock_minimum() {
        let x0 = vec![-1.2, 1.0, -1.2, 1.0, -1.2, 1.0];
        let cg = ConjugateGradient { max_iters: 2000, max_evaluations: 20000, restart_iters: 20 };
        for opt in [default_optimizer(), checked_optimizer(cg).unwrap()] {
            let m = opt.minimize(&rosenbrock, x0.clone()).unwrap();
            assert!(m.value < 1e-8, "{opt:?}: value {} ({})", m.value, m.status);
        }
    }

    #[test]
    fn the_evaluation_budget_is_kept_and_the_best_point_returned() {
        let opt = Lbfgs { max_iters: 1000, max_evaluations: 15, ..Default::default() };
        let m = opt.minimize(&rosenbrock, vec![-1.2, 1.0]).unwrap();
        assert!(m.evaluations <= 15, "{} evaluations", m.evaluations);
        let (f0, _) = rosenbrock(&[-1.2, 1.0]).unwrap();
        assert!(m.value < f0);
        assert_eq!(rosenbrock(&m.x).unwrap().0, m.value);
    }

    #[test]
    fn a_run_the_solver_gives_up_on_is_started_again_from_the_best_point() {
        // A solver that takes one gradient step and then gives up (as L-BFGS does when its
        // direction is not a descent direction): only restarts make further progress.
        let f = |x: &[f64]| -> Result<(f64, Vec<f64>)> { Ok(((x[0] - 1.0).powi(2), vec![2.0 * (x[0] - 1.0)])) };
        let runs = RefCell::new(0);
        let one_step: &Run = &|problem, start, _budget, _| {
            *runs.borrow_mut() += 1;
            let (_, g) = problem.0.eval(&start)?;
            problem.0.eval(&[start[0] - 0.25 * g[0]])?;
            Ok(RunEnd { iterations: 1, reason: TerminationReason::SolverExit("gave up".into()) })
        };
        let m = minimize_with(&f, vec![3.0], 20, 1000, one_step).unwrap();
        assert!(*runs.borrow() > 5, "{} runs", runs.borrow());
        assert!(m.value < 1e-4, "value {} after {} runs ({})", m.value, runs.borrow(), m.status);
        assert!(m.status.contains("gave up"), "{}", m.status);
    }

    #[test]
    fn failed_probes_make_the_line_search_back_off() {
        // Undefined for |x| > 3; the first probe from 2.5 along −∇f = −300 lands far outside.
        let f = |x: &[f64]| -> Result<(f64, Vec<f64>)> {
            if x[0].abs() > 3.0 {
                return Err(Error::NotFinite { what: "test objective".into() });
            }
            Ok((100.0 * (x[0] - 1.0).powi(2), vec![200.0 * (x[0] - 1.0)]))
        };
        let m = Lbfgs::default().minimize(&f, vec![2.5]).unwrap();
        assert!((m.x[0] - 1.0).abs() < 1e-6, "x {}, status {}", m.x[0], m.status);
        // Every failed probe is counted, with its cause.
        assert!(m.failed_probes >= 1, "{m:?}");
        assert_eq!(m.probe_failures.iter().map(|p| p.count).sum::<usize>(), m.failed_probes);
        assert_eq!(m.probe_failures[0].cause, "test objective is not finite");
    }

    #[test]
    fn an_optimization_where_most_probes_fail_says_so() {
        // Defined only on a narrow band around the start: nearly every probe fails.
        let f = |x: &[f64]| -> Result<(f64, Vec<f64>)> {
            if (x[0] - 2.0).abs() > 1e-9 {
                return Err(Error::NotPsd { what: "test step".into(), min_eig: -1.0 });
            }
            Ok((x[0] * x[0], vec![2.0 * x[0]]))
        };
        let m = Lbfgs { max_iters: 20, max_evaluations: 40, ..Default::default() }.minimize(&f, vec![2.0]).unwrap();
        assert!(m.mostly_failed(), "{m:?}");
        assert!(m.status.contains("most probes failed"), "{}", m.status);
        assert!(m.status.contains("not positive semi-definite"), "{}", m.status);
    }
}
