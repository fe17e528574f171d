//! Generic forward code of the whole chain (policy, one propagation step, the long-term cost)
//! on raw data, for any [`Scalar`]. It is the specification the analytic f64 code is checked
//! against: evaluated with dual numbers it gives exact directional derivatives.

use crate::cost::saturating_moments;
use crate::error::{Error, Result};
use crate::gp::{Variant, uncertain_moments};
use crate::math::moments::Moments;
use crate::math::scalar::{Scalar, c};
use crate::math::trig::{angle_outputs, trig_moments};
use crate::policy::Squash;
use crate::rollout::propagate::StateLayout;
use nalgebra::{DMatrix, DVector};

/// A GP given by its training set and log-hyperparameters.
#[derive(Clone, Debug)]
pub struct RawGp<T> {
    pub inputs: DMatrix<T>,
    pub targets: DMatrix<T>,
    pub loghyp: DMatrix<T>,
}

/// The RBF policy, squashed and η-scaled: u = η·u_max·squash(GP mean), with
/// `task_input` appended to the state as exactly known inputs (the task-input
/// parametrization; empty for η-scaling alone).
#[derive(Clone, Debug)]
pub struct RawPolicy<T> {
    pub gp: RawGp<T>,
    pub u_max: Vec<f64>,
    pub eta: f64,
    pub task_input: Vec<f64>,
    pub squash: Squash,
}

/// Control moments of the squashed, η-scaled RBF policy; the cross-covariance is with the
/// state only.
pub fn policy_moments<T: Scalar>(p: &RawPolicy<T>, m: &DVector<T>, s: &DMatrix<T>) -> Result<Moments<T>> {
    let (d, e) = (m.len(), p.task_input.len());
    let mm = DVector::from_fn(d + e, |i, _| if i < d { m[i] } else { c::<T>(p.task_input[i - d]) });
    let ss = DMatrix::from_fn(d + e, d + e, |i, j| if i < d && j < d { s[(i, j)] } else { T::zero() });
    let inner = uncertain_moments(&p.gp.inputs, &p.gp.targets, &p.gp.loghyp, &mm, &ss, Variant::MeanOnly)?;
    let scales: Vec<f64> = p.u_max.iter().map(|u| u * p.eta).collect();
    let sq = p.squash.moments(&inner.mean, &inner.cov, &scales);
    Ok(Moments { mean: sq.mean, cov: sq.cov, cross: inner.cross.rows(0, d) * &sq.cross })
}

fn append<T: Scalar>(mj: &mut DVector<T>, sj: &mut DMatrix<T>, len: &mut usize, cross_idx: &[usize], out: &Moments<T>) {
    let k0 = *len;
    let e = out.mean.len();
    for a in 0..e {
        mj[k0 + a] = out.mean[a];
        for b in 0..e {
            sj[(k0 + a, k0 + b)] = out.cov[(a, b)];
        }
    }
    for j in 0..k0 {
        for a in 0..e {
            let mut v = T::zero();
            for (l, &il) in cross_idx.iter().enumerate() {
                v += sj[(j, il)] * out.cross[(l, a)];
            }
            sj[(j, k0 + a)] = v;
            sj[(k0 + a, j)] = v;
        }
    }
    *len += e;
}

fn sub<T: Scalar>(m: &DVector<T>, s: &DMatrix<T>, idx: &[usize]) -> (DVector<T>, DMatrix<T>) {
    (
        DVector::from_iterator(idx.len(), idx.iter().map(|&i| m[i])),
        DMatrix::from_fn(idx.len(), idx.len(), |a, b| s[(idx[a], idx[b])]),
    )
}

/// One step x_t ~ N(m, s) → x_{t+1}, as [`crate::rollout::propagate::propagate_step`] computes it,
/// with the model's context inputs `context` at this step.
pub fn step<T: Scalar>(
    layout: &StateLayout,
    dynamics: &RawGp<T>,
    policy: &RawPolicy<T>,
    m: &DVector<T>,
    s: &DMatrix<T>,
    context: &[f64],
) -> Result<(DVector<T>, DMatrix<T>)> {
    let d0 = m.len();
    let na = layout.angles.len();
    let d1 = d0 + 2 * na;
    let f = policy.u_max.len();
    let d2 = d1 + f;
    let dc = d2 + context.len();
    let predicted = layout.predicted(d0);
    let d3 = dc + predicted.len();
    let trig = angle_outputs(&layout.angles);
    let state_idx: Vec<usize> = (0..d0).collect();

    let mut mj = DVector::zeros(d3);
    let mut sj = DMatrix::zeros(d3, d3);
    mj.rows_mut(0, d0).copy_from(m);
    sj.view_mut((0, 0), (d0, d0)).copy_from(s);
    let mut len = d0;
    if na > 0 {
        let t = trig_moments(m, s, &trig);
        append(&mut mj, &mut sj, &mut len, &state_idx, &t);
    }
    let (pm, ps) = sub(&mj, &sj, &layout.policy_inputs);
    let u = policy_moments(policy, &pm, &ps)?;
    append(&mut mj, &mut sj, &mut len, &layout.policy_inputs, &u);
    for (k, v) in context.iter().enumerate() {
        mj[d2 + k] = c(*v);
    }
    len += context.len();
    let dyn_idx: Vec<usize> = layout.dynamics_inputs.iter().copied().chain(d1..dc).collect();
    let (dm, ds) = sub(&mj, &sj, &dyn_idx);
    let delta = uncertain_moments(&dynamics.inputs, &dynamics.targets, &dynamics.loghyp, &dm, &ds, Variant::Full)?;
    append(&mut mj, &mut sj, &mut len, &dyn_idx, &delta);

    let mut pmat = DMatrix::<T>::zeros(d0, d3);
    for i in 0..d0 {
        if let Some(j) = layout.control_copies.iter().position(|&c| c == i) {
            pmat[(i, d1 + j)] = T::one();
            continue;
        }
        let o = predicted.iter().position(|&p| p == i).expect("a predicted entry");
        pmat[(i, dc + o)] = T::one();
        if layout.differences.contains(&i) {
            pmat[(i, i)] = T::one();
        }
    }
    let next_s = &pmat * &sj * pmat.transpose();
    Ok((&pmat * &mj, (&next_s + next_s.transpose()) * c::<T>(0.5)))
}

/// Σ_{t=1..H} E[c(x_t)] with the saturating cost (W, z), from x_0 ~ N(m0, s0), on a task with
/// parameter `eta` (what the layout's context inputs read).
#[allow(clippy::too_many_arguments)]
pub fn value<T: Scalar>(
    layout: &StateLayout,
    dynamics: &RawGp<T>,
    policy: &RawPolicy<T>,
    w: &DMatrix<T>,
    z: &DVector<T>,
    m0: &DVector<T>,
    s0: &DMatrix<T>,
    horizon: usize,
    eta: &[f64],
) -> Result<T> {
    let (mut m, mut s) = (m0.clone(), s0.clone());
    let mut j = T::zero();
    for t in 0..horizon {
        let context = crate::rollout::propagate::context_values(layout, eta, t);
        (m, s) = step(layout, dynamics, policy, &m, &s, &context)?;
        let cm = saturating_moments(w, z, &m, &s).ok_or_else(|| Error::Singular { what: "saturating cost".into() })?;
        j += cm.mean;
    }
    Ok(j)
}

/// E[c] of the saturating cost (W, z) on the state augmented with sin/cos of `angles`.
pub fn augmented_cost<T: Scalar>(
    angles: &[usize],
    w: &DMatrix<T>,
    z: &DVector<T>,
    m: &DVector<T>,
    s: &DMatrix<T>,
) -> Result<T> {
    let d = m.len();
    let n = d + 2 * angles.len();
    let mut mj = DVector::zeros(n);
    let mut sj = DMatrix::zeros(n, n);
    mj.rows_mut(0, d).copy_from(m);
    sj.view_mut((0, 0), (d, d)).copy_from(s);
    let mut len = d;
    if !angles.is_empty() {
        let idx: Vec<usize> = (0..d).collect();
        append(&mut mj, &mut sj, &mut len, &idx, &trig_moments(m, s, &angle_outputs(angles)));
    }
    let cm = saturating_moments(w, z, &mj, &sj).ok_or_else(|| Error::Singular { what: "saturating cost".into() })?;
    Ok(cm.mean)
}
