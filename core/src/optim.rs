//! Quasi-Newton minimization through argmin (L-BFGS with More–Thuente line search) on
//! `Vec<f64>` parameters, for objectives that compute value and gradient together.

use crate::error::{Error, Result};
use argmin::core::{CostFunction, Executor, Gradient, State};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::quasinewton::LBFGS;
use std::cell::RefCell;

/// Outcome of a minimization: the best parameters seen (even if the line search failed).
#[derive(Clone, Debug)]
pub struct Minimum {
    pub x: Vec<f64>,
    pub value: f64,
    /// Objective evaluations made.
    pub evaluations: usize,
    /// Why the solver stopped.
    pub status: String,
}

/// The last point evaluated with its value and gradient (argmin asks for them separately).
type Evaluation = (Vec<f64>, f64, Vec<f64>);

struct Problem<'a, F> {
    f: &'a F,
    cache: RefCell<Option<Evaluation>>,
    best: RefCell<Option<(Vec<f64>, f64)>>,
    best_gradient: RefCell<Option<Vec<f64>>>,
    evaluations: RefCell<usize>,
}

impl<F: Fn(&[f64]) -> Result<(f64, Vec<f64>)>> Problem<'_, F> {
    fn eval(&self, x: &[f64]) -> std::result::Result<(f64, Vec<f64>), argmin::core::Error> {
        if let Some((cx, v, g)) = self.cache.borrow().as_ref()
            && cx.as_slice() == x
        {
            return Ok((*v, g.clone()));
        }
        let result = (self.f)(x);
        *self.evaluations.borrow_mut() += 1;
        let (v, g) = match result {
            Ok((v, g)) if v.is_finite() && g.iter().all(|x| x.is_finite()) => (v, g),
            failed => {
                // A probe where the objective cannot be evaluated (a policy far from anything
                // the model knows): report a value well above the best seen, with the best
                // point's gradient, so that the line search backs off instead of stopping.
                let Some((best_v, best_g)) = self.best_value_and_gradient() else {
                    return Err(argmin::core::Error::msg(match failed {
                        Err(e) => e.to_string(),
                        Ok(_) => "the objective is not finite at the starting point".into(),
                    }));
                };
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

impl<F: Fn(&[f64]) -> Result<(f64, Vec<f64>)>> CostFunction for Problem<'_, F> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, x: &Vec<f64>) -> std::result::Result<f64, argmin::core::Error> {
        Ok(self.eval(x)?.0)
    }
}

impl<F: Fn(&[f64]) -> Result<(f64, Vec<f64>)>> Gradient for Problem<'_, F> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, x: &Vec<f64>) -> std::result::Result<Vec<f64>, argmin::core::Error> {
        Ok(self.eval(x)?.1)
    }
}

/// argmin takes the problem by value; the reference keeps the cache and the best point here.
struct ProblemRef<'a, 'b, F>(&'a Problem<'b, F>);

impl<F: Fn(&[f64]) -> Result<(f64, Vec<f64>)>> CostFunction for ProblemRef<'_, '_, F> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, x: &Vec<f64>) -> std::result::Result<f64, argmin::core::Error> {
        self.0.cost(x)
    }
}

impl<F: Fn(&[f64]) -> Result<(f64, Vec<f64>)>> Gradient for ProblemRef<'_, '_, F> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, x: &Vec<f64>) -> std::result::Result<Vec<f64>, argmin::core::Error> {
        self.0.gradient(x)
    }
}

/// Minimizes `f` (value and gradient) from `x0` with L-BFGS for at most `max_iters`
/// iterations. Returns the best point evaluated, whatever stopped the solver.
pub fn minimize_lbfgs<F>(f: &F, x0: Vec<f64>, max_iters: u64) -> Result<Minimum>
where
    F: Fn(&[f64]) -> Result<(f64, Vec<f64>)>,
{
    let problem = Problem {
        f,
        cache: RefCell::new(None),
        best: RefCell::new(None),
        best_gradient: RefCell::new(None),
        evaluations: RefCell::new(0),
    };
    let first = problem.eval(&x0).map_err(|e| Error::Optimizer(e.to_string()))?;
    if !first.0.is_finite() {
        return Err(Error::Optimizer("the objective is not finite at the starting point".into()));
    }
    // A failed evaluation (e.g. a line-search probe far from the data where the prediction
    // breaks down) stops argmin's run; start again from the best point with a fresh memory,
    // within the same iteration budget, as long as that makes progress.
    let mut used = 0u64;
    let mut start = x0;
    let mut status;
    loop {
        let before = problem.best.borrow().as_ref().map(|(_, v)| *v).unwrap_or(f64::INFINITY);
        let solver = LBFGS::new(MoreThuenteLineSearch::new(), 7)
            .with_tolerance_grad(1e-10)
            .and_then(|s| s.with_tolerance_cost(1e-12))
            .map_err(|e| Error::Optimizer(e.to_string()))?;
        let budget = max_iters - used;
        let run =
            Executor::new(ProblemRef(&problem), solver).configure(|s| s.param(start.clone()).max_iters(budget)).run();
        match run {
            Ok(r) => {
                status = format!("{}", r.state().get_termination_status());
                break;
            }
            Err(e) => {
                status = format!("stopped: {e}");
                used += 1 + (*problem.evaluations.borrow() as u64).min(budget) / 4;
                let (best_x, best_v) = problem.best.borrow().clone().expect("the starting point was evaluated");
                if used >= max_iters || best_v >= before - 1e-12 * before.abs() {
                    break;
                }
                start = best_x;
            }
        }
    }
    let evaluations = *problem.evaluations.borrow();
    let (x, value) = problem.best.into_inner().expect("the starting point was evaluated");
    Ok(Minimum { x, value, evaluations, status })
}
