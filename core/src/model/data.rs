//! Training sets for the dynamics model, built from trials with the same state layout that
//! propagation uses.

use crate::error::{Error, Result, check_dim};
use crate::rollout::propagate::{StateLayout, context_values};
use crate::system::Trajectory;
use nalgebra::{DMatrix, DVector};

/// x augmented with [sin x_a, cos x_a] for every angle a (the deterministic counterpart of
/// the trigonometric augmentation in propagation).
pub fn augment(layout: &StateLayout, x: &DVector<f64>) -> DVector<f64> {
    let d = x.len();
    let mut v = Vec::with_capacity(d + 2 * layout.angles.len());
    v.extend_from_slice(x.as_slice());
    for &a in &layout.angles {
        v.push(x[a].sin());
        v.push(x[a].cos());
    }
    DVector::from_vec(v)
}

/// The entries of the augmented state that the policy sees.
pub fn policy_input(layout: &StateLayout, x: &DVector<f64>) -> DVector<f64> {
    let z = augment(layout, x);
    DVector::from_iterator(layout.policy_inputs.len(), layout.policy_inputs.iter().map(|&i| z[i]))
}

/// GP inputs [augmented state (dynamics entries); u; context] and targets (x_{t+1} − x_t on the
/// difference entries, x_{t+1} elsewhere; none for control copies) of every transition of
/// `trials` of a task with parameter `eta` (what the layout's context inputs read). A trial
/// with a non-finite value or the wrong dimensions is refused, naming the trial.
pub fn training_set(layout: &StateLayout, trials: &[Trajectory], eta: &[f64]) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
    let Some(first) = trials.first() else {
        return Err(Error::Invalid { what: "training set".into(), reason: "no trials".into() });
    };
    let d = first.states.first().map_or(0, |s| s.len());
    let f = first.controls.first().map_or(0, |u| u.len());
    let nc = context_values(layout, eta, 0).len();
    let din = layout.dynamics_inputs.len() + f + nc;
    let rows: usize = trials.iter().map(|t| t.steps()).sum();
    let mut inputs = DMatrix::zeros(rows, din);
    let predicted = layout.predicted(d);
    let mut targets = DMatrix::zeros(rows, predicted.len());
    let mut r = 0;
    for (k, trial) in trials.iter().enumerate() {
        check_dim(&format!("trial {k}: number of states (steps + 1)"), trial.steps() + 1, trial.states.len())?;
        for t in 0..trial.steps() {
            check_dim(&format!("trial {k}, step {t}: state dimension"), d, trial.states[t].len())?;
            check_dim(&format!("trial {k}, step {}: state dimension", t + 1), d, trial.states[t + 1].len())?;
            check_dim(&format!("trial {k}, step {t}: control dimension"), f, trial.controls[t].len())?;
            let (x, u, next) = (trial.state(t), trial.control(t), trial.state(t + 1));
            if x.iter().chain(u.iter()).chain(next.iter()).any(|v| !v.is_finite()) {
                return Err(Error::NotFinite { what: format!("trial {k}, step {t}: state or control") });
            }
            let z = augment(layout, &x);
            for (c, &i) in layout.dynamics_inputs.iter().enumerate() {
                inputs[(r, c)] = z[i];
            }
            for c in 0..f {
                inputs[(r, layout.dynamics_inputs.len() + c)] = u[c];
            }
            for (c, v) in context_values(layout, eta, t).into_iter().enumerate() {
                inputs[(r, layout.dynamics_inputs.len() + f + c)] = v;
            }
            for (o, &i) in predicted.iter().enumerate() {
                targets[(r, o)] = if layout.differences.contains(&i) { next[i] - x[i] } else { next[i] };
            }
            r += 1;
        }
    }
    Ok((inputs, targets))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rollout::propagate::ModelContext;

    #[test]
    fn control_copies_are_inputs_but_not_targets() {
        // x = [p, u_prev]; the model predicts only p (as a difference) and sees u_prev.
        let layout = StateLayout {
            angles: vec![],
            policy_inputs: vec![0],
            dynamics_inputs: vec![0, 1],
            differences: vec![0],
            control_copies: vec![1],
            context: vec![],
        };
        let trial = Trajectory {
            states: vec![vec![0.0, 0.0], vec![0.5, 2.0], vec![1.5, -1.0]],
            controls: vec![vec![2.0], vec![-1.0]],
            dt: 0.1,
        };
        let (x, y) = training_set(&layout, std::slice::from_ref(&trial), &[]).unwrap();
        assert_eq!(x.shape(), (2, 3));
        assert_eq!(y.shape(), (2, 1));
        assert_eq!(x.row(1).iter().copied().collect::<Vec<_>>(), vec![0.5, 2.0, -1.0]);
        assert_eq!(y.column(0).iter().copied().collect::<Vec<_>>(), vec![0.5, 1.0]);
        // The task parameter and the step follow the controls; the targets do not change.
        let with = StateLayout { context: vec![ModelContext::Task, ModelContext::Step], ..layout };
        let (xc, yc) = training_set(&with, &[trial], &[1.5]).unwrap();
        assert_eq!(xc.row(1).iter().copied().collect::<Vec<_>>(), vec![0.5, 2.0, -1.0, 1.5, 1.0]);
        assert_eq!(xc.row(0).iter().copied().collect::<Vec<_>>(), vec![0.0, 0.0, 2.0, 1.5, 0.0]);
        assert_eq!(yc, y);
    }
}
