//! One step of the predicted state distribution, x_t → x_{t+1}, through the policy and the
//! dynamics model, with exact moment matching of every cross-covariance (the original's
//! `propagated`), and tangents carried forward.
//!
//! The step works on a joint Gaussian over [x; trig(x_angles); u; c; Δ] built stage by stage,
//! c the model's context inputs (the task parameter, the step): known exactly, so entries of
//! zero variance that the step carries unchanged into the model's input.
//! Tangents are derivatives of every joint entry w.r.t. K free variables (the caller decides
//! what they are: the policy parameters θ for a rollout, or [m, s, θ] to test one step); the
//! policy's own parameter derivatives go to the last P of those columns.

use crate::error::{Error, Result, check_dim};
use crate::math::linalg::matmul_nt;
use crate::math::moments::MomentsWithJacobians;
use crate::math::trig::{angle_outputs, trig_moments_jac};
use crate::model::DynamicsModel;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// Which state entries are angles, which the policy and the dynamics see, and which the
/// dynamics predicts as differences. Indices are 0-based; the augmented state is
/// [x; sin x_a1; cos x_a1; …] for the angles a1, a2, ….
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct StateLayout {
    /// Angle entries of x, augmented with their sine and cosine.
    pub angles: Vec<usize>,
    /// Entries of the augmented state the policy sees.
    pub policy_inputs: Vec<usize>,
    /// Entries of the augmented state the dynamics model sees (the controls are appended).
    pub dynamics_inputs: Vec<usize>,
    /// Entries of x for which the model predicts x_{t+1} − x_t (otherwise x_{t+1} itself).
    pub differences: Vec<usize>,
    /// Entries of x that hold the previous control: `control_copies[j] = i` makes
    /// x_{t+1}\[i\] = u_t\[j\] exactly (with all its covariances), so that a system whose
    /// controls act with a delay is Markov in the state. The dynamics model predicts the other
    /// entries, in order.
    #[serde(default)]
    pub control_copies: Vec<usize>,
    /// Inputs of the dynamics model beyond the state and the controls, appended after the
    /// controls in this order: known exactly at every step, so they carry no variance and no
    /// derivative. With the task parameter among them, one model shared by the tasks knows
    /// which task it predicts (Deisenroth, Englert, Peters & Fox 2014).
    #[serde(default)]
    pub context: Vec<ModelContext>,
}

/// A deterministic input of the dynamics model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelContext {
    /// Every entry of the task parameter η, in order.
    Task,
    /// The step index t of x_t (0 at the start of a trial): the phase of a trial whose
    /// reference is the same function of time in every trial.
    Step,
}

/// The context inputs of the model at step `t` of a task with parameter `eta`.
pub fn context_values(layout: &StateLayout, eta: &[f64], t: usize) -> Vec<f64> {
    let mut v = vec![];
    for c in &layout.context {
        match c {
            ModelContext::Task => v.extend_from_slice(eta),
            ModelContext::Step => v.push(t as f64),
        }
    }
    v
}

impl StateLayout {
    /// A state of `dim` entries without angles, every entry seen by the policy and the model
    /// and learned as a difference: the usual layout of a mechanical system.
    pub fn plain(dim: usize) -> Self {
        let all: Vec<usize> = (0..dim).collect();
        Self {
            angles: vec![],
            policy_inputs: all.clone(),
            dynamics_inputs: all.clone(),
            differences: all,
            control_copies: vec![],
            context: vec![],
        }
    }

    /// The state entries the dynamics model predicts (all but the control copies), in order.
    pub fn predicted(&self, state_dim: usize) -> Vec<usize> {
        (0..state_dim).filter(|i| !self.control_copies.contains(i)).collect()
    }
}

/// A Gaussian state with its tangents (K×D for the mean, K×D² for vec(cov)).
#[derive(Clone, Debug)]
pub struct GaussianState {
    pub mean: DVector<f64>,
    pub cov: DMatrix<f64>,
    pub tmean: DMatrix<f64>,
    pub tcov: DMatrix<f64>,
}

impl GaussianState {
    /// A state whose moments do not depend on any of the K variables.
    pub fn fixed(mean: DVector<f64>, cov: DMatrix<f64>, k: usize) -> Self {
        let d = mean.len();
        Self { mean, cov, tmean: DMatrix::zeros(k, d), tcov: DMatrix::zeros(k, d * d) }
    }
}

/// The joint Gaussian built during a step.
struct Joint {
    mean: DVector<f64>,
    cov: DMatrix<f64>,
    /// K × cap tangents of the mean.
    tm: DMatrix<f64>,
    /// K × cap² tangents of vec(cov).
    ts: DMatrix<f64>,
    len: usize,
    cap: usize,
}

impl Joint {
    fn new(x: &GaussianState, cap: usize) -> Self {
        let d = x.mean.len();
        let k = x.tmean.nrows();
        let mut j = Self {
            mean: DVector::zeros(cap),
            cov: DMatrix::zeros(cap, cap),
            tm: DMatrix::zeros(k, cap),
            ts: DMatrix::zeros(k, cap * cap),
            len: d,
            cap,
        };
        j.mean.rows_mut(0, d).copy_from(&x.mean);
        j.cov.view_mut((0, 0), (d, d)).copy_from(&x.cov);
        j.tm.columns_mut(0, d).copy_from(&x.tmean);
        for b in 0..d {
            for a in 0..d {
                j.ts.set_column(a + cap * b, &x.tcov.column(a + d * b));
            }
        }
        j
    }

    /// Moments and tangents of the entries `idx`.
    fn subset(&self, idx: &[usize]) -> GaussianState {
        let n = idx.len();
        let k = self.tm.nrows();
        let mut tcov = DMatrix::zeros(k, n * n);
        for (b, &jb) in idx.iter().enumerate() {
            for (a, &ja) in idx.iter().enumerate() {
                tcov.set_column(a + n * b, &self.ts.column(ja + self.cap * jb));
            }
        }
        GaussianState {
            mean: DVector::from_iterator(n, idx.iter().map(|&i| self.mean[i])),
            cov: DMatrix::from_fn(n, n, |a, b| self.cov[(idx[a], idx[b])]),
            tmean: DMatrix::from_fn(k, n, |r, a| self.tm[(r, idx[a])]),
            tcov,
        }
    }

    /// Appends the outputs of a moment-matching map whose input was `input` (moments and
    /// tangents) and whose cross-covariance is taken with the joint entries `cross_idx`.
    /// Parameter Jacobians, if any, go to the last columns of the tangents.
    fn append(&mut self, input: &GaussianState, cross_idx: &[usize], out: &MomentsWithJacobians) {
        let ni = input.mean.len();
        let e = out.moments.mean.len();
        let k = self.tm.nrows();
        let k0 = self.len;
        let cap = self.cap;
        let tin_m = &input.tmean;
        let tin_s = &input.tcov;
        let j = &out.input;
        let mut tm_out = matmul_nt(tin_m, &j.mean_m) + matmul_nt(tin_s, &j.mean_s);
        let mut ts_out = matmul_nt(tin_m, &j.cov_m) + matmul_nt(tin_s, &j.cov_s);
        let mut tc_out = matmul_nt(tin_m, &j.cross_m) + matmul_nt(tin_s, &j.cross_s);
        if let Some(p) = &out.params {
            let np = p.mean_p.ncols();
            let off = k - np;
            let mut r = tm_out.rows_mut(off, np);
            r += p.mean_p.transpose();
            let mut r = ts_out.rows_mut(off, np);
            r += p.cov_p.transpose();
            let mut r = tc_out.rows_mut(off, np);
            r += p.cross_p.transpose();
        }
        for a in 0..e {
            self.mean[k0 + a] = out.moments.mean[a];
            self.tm.set_column(k0 + a, &tm_out.column(a));
            for b in 0..e {
                self.cov[(k0 + a, k0 + b)] = out.moments.cov[(a, b)];
                self.ts.set_column(k0 + a + cap * (k0 + b), &ts_out.column(a + e * b));
            }
        }
        // Cross-covariances with everything before: S(j, out) = S(j, cross_idx) · C.
        let c = &out.moments.cross;
        let mut col = DVector::zeros(k);
        for jj in 0..k0 {
            for a in 0..e {
                let mut v = 0.0;
                col.fill(0.0);
                for (l, &il) in cross_idx.iter().enumerate() {
                    let sjl = self.cov[(jj, il)];
                    v += sjl * c[(l, a)];
                    col.axpy(c[(l, a)], &self.ts.column(jj + cap * il), 1.0);
                    col.axpy(sjl, &tc_out.column(l + ni * a), 1.0);
                }
                self.cov[(jj, k0 + a)] = v;
                self.cov[(k0 + a, jj)] = v;
                self.ts.set_column(jj + cap * (k0 + a), &col);
                self.ts.set_column(k0 + a + cap * jj, &col);
            }
        }
        self.len += e;
    }
}

/// The Gaussian of [x; sin x_a1; cos x_a1; …] for the given angles, with tangents carried
/// from those of x (exact trigonometric moment matching).
pub fn augment_gaussian(x: &GaussianState, angles: &[usize]) -> Result<GaussianState> {
    let d = x.mean.len();
    check_index("augmentation: angle", angles, d)?;
    let mut joint = Joint::new(x, d + 2 * angles.len());
    if !angles.is_empty() {
        let idx: Vec<usize> = (0..d).collect();
        joint.append(x, &idx, &trig_moments_jac(&x.mean, &x.cov, &angle_outputs(angles)));
    }
    let all: Vec<usize> = (0..joint.cap).collect();
    Ok(joint.subset(&all))
}

/// The control moments at the policy input N(m, s), with Jacobians w.r.t. m, s and θ.
pub type ControlMoments<'a> = dyn Fn(&DVector<f64>, &DMatrix<f64>) -> Result<MomentsWithJacobians> + 'a;

/// Predicts x_{t+1} from x_t. `control` returns the control moments (with Jacobians w.r.t. its
/// input and the policy parameters) at the policy input; `context` holds the model's context
/// inputs at this step ([`context_values`]; empty for a layout without).
pub fn propagate_step(
    x: &GaussianState,
    layout: &StateLayout,
    dynamics: &dyn DynamicsModel,
    control: &ControlMoments,
    context: &[f64],
) -> Result<GaussianState> {
    let d0 = x.mean.len();
    let na = layout.angles.len();
    let d1 = d0 + 2 * na;
    let predicted = layout.predicted(d0);
    check_dim(
        "propagation: dynamics outputs (state entries that are not control copies)",
        predicted.len(),
        dynamics.output_dim(),
    )?;
    let trig = angle_outputs(&layout.angles);
    let state_idx: Vec<usize> = (0..d0).collect();

    let nc = context.len();
    let f = dynamics.input_dim().checked_sub(layout.dynamics_inputs.len() + nc).ok_or_else(|| Error::Dimension {
        what: "propagation: dynamics model inputs (selected state entries + controls + context)".into(),
        expected: layout.dynamics_inputs.len() + nc + 1,
        got: dynamics.input_dim(),
    })?;
    let d2 = d1 + f;
    let d3 = d2 + nc;
    check_index("propagation: policy input", &layout.policy_inputs, d1)?;
    check_index("propagation: dynamics input", &layout.dynamics_inputs, d1)?;
    check_index("propagation: angle", &layout.angles, d0)?;
    check_index("propagation: control copy", &layout.control_copies, d0)?;
    if layout.control_copies.len() > f {
        return Err(Error::Invalid {
            what: "propagation: control copies".into(),
            reason: format!("{} copies of {f} controls", layout.control_copies.len()),
        });
    }
    let mut joint = Joint::new(x, d3 + d0);
    if na > 0 {
        joint.append(x, &state_idx, &trig_moments_jac(&x.mean, &x.cov, &trig));
    }
    // The policy sees the (augmented) state distribution itself, as the original does.
    let policy_in = joint.subset(&layout.policy_inputs);
    let u = control(&policy_in.mean, &policy_in.cov)?;
    check_dim("propagation: policy controls (dynamics inputs beyond the state entries)", f, u.moments.mean.len())?;
    joint.append(&policy_in, &layout.policy_inputs, &u);
    // The context: exact values, zero (co)variances and tangents (the joint starts at zero).
    joint.mean.rows_mut(d2, nc).copy_from_slice(context);
    joint.len += nc;
    let dyn_idx: Vec<usize> = layout.dynamics_inputs.iter().copied().chain(d1..d3).collect();
    let dyn_in = joint.subset(&dyn_idx);
    let delta = dynamics.moments(&dyn_in.mean, &dyn_in.cov)?;
    check_dim("propagation: dynamics outputs", predicted.len(), delta.moments.mean.len())?;
    joint.append(&dyn_in, &dyn_idx, &delta);

    // x_{t+1}[i] = u_t[j] for a control copy; otherwise Δ[o] (+ x_t[i] where differences are
    // predicted), o the position of i among the predicted entries.
    let sources: Vec<Vec<usize>> = (0..d0)
        .map(|i| {
            if let Some(j) = layout.control_copies.iter().position(|&c| c == i) {
                vec![d1 + j]
            } else {
                let o = d3 + predicted.iter().position(|&p| p == i).expect("a predicted entry");
                if layout.differences.contains(&i) { vec![i, o] } else { vec![o] }
            }
        })
        .collect();
    let k = x.tmean.nrows();
    let cap = joint.cap;
    let mut next = GaussianState::fixed(DVector::zeros(d0), DMatrix::zeros(d0, d0), k);
    for (i, si) in sources.iter().enumerate() {
        for &p in si {
            next.mean[i] += joint.mean[p];
            let mut col = next.tmean.column_mut(i);
            col += joint.tm.column(p);
        }
        for (j, sj) in sources.iter().enumerate() {
            let mut col = DVector::zeros(k);
            let mut v = 0.0;
            for &p in si {
                for &q in sj {
                    v += 0.5 * (joint.cov[(p, q)] + joint.cov[(q, p)]);
                    col.axpy(0.5, &joint.ts.column(p + cap * q), 1.0);
                    col.axpy(0.5, &joint.ts.column(q + cap * p), 1.0);
                }
            }
            next.cov[(i, j)] = v;
            next.tcov.set_column(i + d0 * j, &col);
        }
    }
    Ok(next)
}

fn check_index(what: &str, idx: &[usize], len: usize) -> Result<()> {
    match idx.iter().find(|&&i| i >= len) {
        Some(&i) => {
            Err(Error::Invalid { what: what.to_string(), reason: format!("index {i} is out of range (0..{len})") })
        }
        None => Ok(()),
    }
}
