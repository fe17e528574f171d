//! How a task parameter η enters the policy.

use super::Policy;
use crate::error::Result;
use crate::math::moments::{InputJacobians, Moments, MomentsWithJacobians, ParamJacobians, VjpPoint};
use nalgebra::{DMatrix, DVector};

/// Maps a base policy and a task parameter η to the task's controls and control moments.
/// A config names one by `type` (`[parametrization]` of an experiment).
#[typetag::serde(tag = "type")]
pub trait TaskParametrization: Send + Sync + std::fmt::Debug {
    /// The input size of the base policy for `state_inputs` policy inputs of the state and a
    /// task parameter of `eta_dim` entries; an error says why η does not fit.
    fn base_input_dim(&self, state_inputs: usize, eta_dim: usize) -> Result<usize>;
    /// The base policy's input at the policy input `x` of a task with parameter `eta`.
    fn base_input(&self, eta: &DVector<f64>, x: &DVector<f64>) -> DVector<f64>;
    /// The control at a deterministic state for task parameter `eta`.
    fn act(&self, policy: &dyn Policy, eta: &DVector<f64>, x: &DVector<f64>) -> DVector<f64>;
    /// The control moments at N(m, s) for task parameter `eta`, with Jacobians w.r.t. m and s,
    /// and w.r.t. θ when `params` is set.
    fn moments(
        &self,
        policy: &dyn Policy,
        eta: &DVector<f64>,
        m: &DVector<f64>,
        s: &DMatrix<f64>,
        params: bool,
    ) -> Result<MomentsWithJacobians>;
    /// Maps a point of the task's control moments (input moments and output adjoints) to
    /// the corresponding point of the base policy, so that gradients w.r.t. θ go through
    /// [`Policy::param_vjp_sum`].
    fn base_point(&self, eta: &DVector<f64>, point: VjpPoint) -> VjpPoint;
}

fn not_fitting(reason: String) -> crate::error::Error {
    crate::error::Error::Invalid { what: "parametrization".into(), reason }
}

/// The paper's task parametrization: u = η · π̄(x, θ) with a scalar η.
#[derive(Clone, Copy, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct EtaScaling;

#[typetag::serde(name = "eta-scaling")]
impl TaskParametrization for EtaScaling {
    fn base_input_dim(&self, state_inputs: usize, eta_dim: usize) -> Result<usize> {
        match eta_dim {
            1 => Ok(state_inputs),
            n => Err(not_fitting(format!("η scales the control: it has one entry, not {n}"))),
        }
    }

    fn base_input(&self, _eta: &DVector<f64>, x: &DVector<f64>) -> DVector<f64> {
        x.clone()
    }

    fn act(&self, policy: &dyn Policy, eta: &DVector<f64>, x: &DVector<f64>) -> DVector<f64> {
        policy.act(x) * eta[0]
    }

    /// u = η·π̄: the adjoints of π̄'s moments are those of u scaled by η (mean, cross) and η².
    fn base_point(&self, eta: &DVector<f64>, mut point: VjpPoint) -> VjpPoint {
        let e = eta[0];
        point.bar.mean *= e;
        point.bar.cov *= e * e;
        point.bar.cross *= e;
        point
    }

    fn moments(
        &self,
        policy: &dyn Policy,
        eta: &DVector<f64>,
        m: &DVector<f64>,
        s: &DMatrix<f64>,
        params: bool,
    ) -> Result<MomentsWithJacobians> {
        let mut out = policy.moments(m, s, params)?;
        scale_moments(&mut out, eta[0]);
        Ok(out)
    }
}

/// The moments of e·u and their Jacobians from those of u: mean and cross scale by e, the
/// covariance by e².
fn scale_moments(out: &mut MomentsWithJacobians, e: f64) {
    let (e1, e2) = (e, e * e);
    out.moments.mean *= e1;
    out.moments.cov *= e2;
    out.moments.cross *= e1;
    let j = &mut out.input;
    j.mean_m *= e1;
    j.mean_s *= e1;
    j.cov_m *= e2;
    j.cov_s *= e2;
    j.cross_m *= e1;
    j.cross_s *= e1;
    if let Some(p) = out.params.as_mut() {
        p.mean_p *= e1;
        p.cov_p *= e2;
        p.cross_p *= e1;
    }
}

/// The task parameter as extra policy inputs: u = π̄([x; η], θ), η known exactly (zero
/// variance). This is multi-task policy search's parametrization (one policy, the task
/// variable among its inputs), for tasks that differ in what is wanted rather than in scale,
/// such as the cart-pole's target position.
#[derive(Clone, Copy, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct TaskInput;

/// [x; η] and blockdiag(s, 0): the base policy's input distribution.
fn with_task(eta: &DVector<f64>, m: &DVector<f64>, s: &DMatrix<f64>) -> (DVector<f64>, DMatrix<f64>) {
    let (d, e) = (m.len(), eta.len());
    let mut mm = DVector::zeros(d + e);
    mm.rows_mut(0, d).copy_from(m);
    mm.rows_mut(d, e).copy_from(eta);
    let mut ss = DMatrix::zeros(d + e, d + e);
    ss.view_mut((0, 0), (d, d)).copy_from(s);
    (mm, ss)
}

/// The rows of a Jacobian whose rows are vec(cross) of the extended input (d + e) × F, kept
/// for the state's d inputs.
fn state_cross_rows(j: &DMatrix<f64>, d: usize, e: usize, f: usize) -> DMatrix<f64> {
    let de = d + e;
    DMatrix::from_fn(d * f, j.ncols(), |row, col| j[((row % d) + de * (row / d), col)])
}

/// The columns of a Jacobian w.r.t. vec(s) of the extended input, kept for the state's d×d
/// block.
fn state_cov_cols(j: &DMatrix<f64>, d: usize, e: usize) -> DMatrix<f64> {
    let de = d + e;
    DMatrix::from_fn(j.nrows(), d * d, |row, col| j[(row, (col % d) + de * (col / d))])
}

#[typetag::serde(name = "task-input")]
impl TaskParametrization for TaskInput {
    fn base_input_dim(&self, state_inputs: usize, eta_dim: usize) -> Result<usize> {
        Ok(state_inputs + eta_dim)
    }

    fn base_input(&self, eta: &DVector<f64>, x: &DVector<f64>) -> DVector<f64> {
        let mut input = DVector::zeros(x.len() + eta.len());
        input.rows_mut(0, x.len()).copy_from(x);
        input.rows_mut(x.len(), eta.len()).copy_from(eta);
        input
    }

    fn act(&self, policy: &dyn Policy, eta: &DVector<f64>, x: &DVector<f64>) -> DVector<f64> {
        policy.act(&self.base_input(eta, x))
    }

    /// The base point is at [m; η], blockdiag(s, 0); η's rows of the cross adjoint are zero.
    fn base_point(&self, eta: &DVector<f64>, point: VjpPoint) -> VjpPoint {
        let (d, e, f) = (point.m.len(), eta.len(), point.bar.cross.ncols());
        let (m, s) = with_task(eta, &point.m, &point.s);
        let mut cross = DMatrix::zeros(d + e, f);
        cross.view_mut((0, 0), (d, f)).copy_from(&point.bar.cross);
        VjpPoint { m, s, bar: Moments { mean: point.bar.mean, cov: point.bar.cov, cross } }
    }

    fn moments(
        &self,
        policy: &dyn Policy,
        eta: &DVector<f64>,
        m: &DVector<f64>,
        s: &DMatrix<f64>,
        params: bool,
    ) -> Result<MomentsWithJacobians> {
        let (d, e) = (m.len(), eta.len());
        let (mm, ss) = with_task(eta, m, s);
        let out = policy.moments(&mm, &ss, params)?;
        let f = out.moments.mean.len();
        let j = &out.input;
        let input = InputJacobians {
            mean_m: j.mean_m.columns(0, d).into_owned(),
            mean_s: state_cov_cols(&j.mean_s, d, e),
            cov_m: j.cov_m.columns(0, d).into_owned(),
            cov_s: state_cov_cols(&j.cov_s, d, e),
            cross_m: state_cross_rows(&j.cross_m.columns(0, d).into_owned(), d, e, f),
            cross_s: state_cross_rows(&state_cov_cols(&j.cross_s, d, e), d, e, f),
        };
        let params = out.params.map(|p| ParamJacobians {
            cross_p: state_cross_rows(&p.cross_p, d, e, f),
            mean_p: p.mean_p,
            cov_p: p.cov_p,
        });
        let moments =
            Moments { mean: out.moments.mean, cov: out.moments.cov, cross: out.moments.cross.rows(0, d).into_owned() };
        Ok(MomentsWithJacobians { moments, input, params })
    }
}

/// Both at once: u = η · π̄([x; η], θ) with a scalar η — the paper's scaling, and the base
/// policy told which task it acts in, so that it can shape its assistance per task beyond
/// the scale (an extension beyond the paper).
#[derive(Clone, Copy, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct ScaledTaskInput;

#[typetag::serde(name = "eta-scaling-with-input")]
impl TaskParametrization for ScaledTaskInput {
    fn base_input_dim(&self, state_inputs: usize, eta_dim: usize) -> Result<usize> {
        EtaScaling.base_input_dim(state_inputs, eta_dim)?;
        TaskInput.base_input_dim(state_inputs, eta_dim)
    }

    fn base_input(&self, eta: &DVector<f64>, x: &DVector<f64>) -> DVector<f64> {
        TaskInput.base_input(eta, x)
    }

    fn act(&self, policy: &dyn Policy, eta: &DVector<f64>, x: &DVector<f64>) -> DVector<f64> {
        TaskInput.act(policy, eta, x) * eta[0]
    }

    fn base_point(&self, eta: &DVector<f64>, point: VjpPoint) -> VjpPoint {
        TaskInput.base_point(eta, EtaScaling.base_point(eta, point))
    }

    fn moments(
        &self,
        policy: &dyn Policy,
        eta: &DVector<f64>,
        m: &DVector<f64>,
        s: &DMatrix<f64>,
        params: bool,
    ) -> Result<MomentsWithJacobians> {
        let mut out = TaskInput.moments(policy, eta, m, s, params)?;
        scale_moments(&mut out, eta[0]);
        Ok(out)
    }
}

/// The task parameter as an offset of some policy inputs: u = π̄(x − Σ_j η_j e_{inputs\[j\]}),
/// i.e. goal-relative coordinates, for tasks that differ by where the goal is. When the
/// dynamics do not depend on that position (a cart on a rail), every task looks the same to
/// the policy, and data from all of them teach one behaviour.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TaskOffset {
    /// Policy-input index shifted by each entry of η.
    pub inputs: Vec<usize>,
}

impl TaskOffset {
    fn shifted(&self, eta: &DVector<f64>, x: &DVector<f64>) -> DVector<f64> {
        let mut x = x.clone();
        for (&i, e) in self.inputs.iter().zip(eta.iter()) {
            x[i] -= e;
        }
        x
    }
}

#[typetag::serde(name = "task-offset")]
impl TaskParametrization for TaskOffset {
    fn base_input_dim(&self, state_inputs: usize, eta_dim: usize) -> Result<usize> {
        if eta_dim != self.inputs.len() {
            return Err(not_fitting(format!("shifts {} inputs, η has {eta_dim} entries", self.inputs.len())));
        }
        match self.inputs.iter().find(|&&i| i >= state_inputs) {
            Some(i) => Err(not_fitting(format!("input {i} is not one of the policy's {state_inputs} inputs"))),
            None => Ok(state_inputs),
        }
    }

    fn base_input(&self, eta: &DVector<f64>, x: &DVector<f64>) -> DVector<f64> {
        self.shifted(eta, x)
    }

    fn act(&self, policy: &dyn Policy, eta: &DVector<f64>, x: &DVector<f64>) -> DVector<f64> {
        policy.act(&self.shifted(eta, x))
    }

    /// A constant shift of the mean: the adjoints stay, the point moves.
    fn base_point(&self, eta: &DVector<f64>, mut point: VjpPoint) -> VjpPoint {
        point.m = self.shifted(eta, &point.m);
        point
    }

    /// The base policy's moments at the shifted mean; a shift leaves every Jacobian as it is.
    fn moments(
        &self,
        policy: &dyn Policy,
        eta: &DVector<f64>,
        m: &DVector<f64>,
        s: &DMatrix<f64>,
        params: bool,
    ) -> Result<MomentsWithJacobians> {
        if eta.len() != self.inputs.len() || self.inputs.iter().any(|&i| i >= m.len()) {
            return Err(crate::error::Error::Invalid {
                what: "task offset".into(),
                reason: format!(
                    "shifts policy inputs {:?} of {} by η of length {}: needs one in-range input per entry of η",
                    self.inputs,
                    m.len(),
                    eta.len()
                ),
            });
        }
        policy.moments(&self.shifted(eta, m), s, params)
    }
}
