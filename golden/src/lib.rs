//! Runs the golden vectors of the original PILCO (pilco-matlab) through this project's API.
//!
//! The files and their layouts are described in `tests/golden/README.md`. Each case is
//! converted from the original's layouts (1-based indices, the policy's θ with fixed sf/sn
//! rows) to this crate's, evaluated, converted back, and compared at the README's
//! tolerances. Used by `tests/golden.rs` and by `mtpilco bench objective` and `bench scaling`.

use anyhow::{Context, Result, anyhow, bail};
use mtpilco_core::cost::{Cost, SaturatingCost};
use mtpilco_core::gp::{Curb, GpPosterior, Variant, nlml, nlml_with_curb};
use mtpilco_core::math::linalg::symmetrize_columns;
use mtpilco_core::math::trig::{TrigOutput, trig_moments_jac};
use mtpilco_core::policy::RbfPolicyData;
use mtpilco_core::policy::{EtaScaling, Policy, RbfPolicy, Squash, TaskParametrization, squash_moments};
use mtpilco_core::rollout::objective::{Setting, TaskModel, multitask_value};
use mtpilco_core::rollout::propagate::{GaussianState, StateLayout, propagate_step};
use nalgebra::{DMatrix, DVector};
use serde_json::Value;
use std::path::Path;

/// Relative and absolute tolerance of one comparison.
#[derive(Clone, Copy, Debug)]
pub struct Tol {
    pub rtol: f64,
    pub atol: f64,
}

/// Components and small cases.
pub const COMPONENT: Tol = Tol { rtol: 1e-6, atol: 1e-9 };
/// Values of the paper-size propagation and long-term cost.
pub const PAPER_VALUE: Tol = Tol { rtol: 1e-4, atol: 1e-7 };
/// Relative error of the norm of paper-size derivatives.
pub const PAPER_GRAD_NORM: f64 = 1e-3;

/// The outcome of one golden file.
#[derive(Debug, Default)]
pub struct FileReport {
    pub function: String,
    pub cases: usize,
    /// Largest error seen, each relative to its own tolerance's scale.
    pub max_rel_err: f64,
    /// One line per failed comparison.
    pub failures: Vec<String>,
}

impl FileReport {
    /// Elementwise: rel err = |a−b| / max(|b|, atol/rtol), must be ≤ rtol.
    fn cmp(&mut self, case: &str, what: &str, got: &[f64], want: &[f64], tol: Tol) {
        if got.len() != want.len() {
            self.failures.push(format!("{case}: {what}: length {} vs expected {}", got.len(), want.len()));
            return;
        }
        let floor = tol.atol / tol.rtol;
        let mut worst = 0.0f64;
        let mut at = 0;
        for (i, (a, b)) in got.iter().zip(want).enumerate() {
            let e = (a - b).abs() / b.abs().max(floor);
            if !e.is_finite() || e > worst {
                worst = if e.is_finite() { e } else { f64::INFINITY };
                at = i;
            }
        }
        self.max_rel_err = self.max_rel_err.max(worst);
        if worst > tol.rtol {
            self.failures.push(format!(
                "{case}: {what}: rel err {worst:.3e} > {:.0e} at entry {at} (got {:.17e}, expected {:.17e})",
                tol.rtol, got[at], want[at]
            ));
        }
    }

    /// Norm-wise: ‖a−b‖/‖b‖ ≤ rtol.
    fn cmp_norm(&mut self, case: &str, what: &str, got: &[f64], want: &[f64], rtol: f64) {
        if got.len() != want.len() {
            self.failures.push(format!("{case}: {what}: length {} vs expected {}", got.len(), want.len()));
            return;
        }
        let num: f64 = got.iter().zip(want).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
        let den: f64 = want.iter().map(|b| b * b).sum::<f64>().sqrt().max(1e-300);
        let e = num / den;
        self.max_rel_err = self.max_rel_err.max(if e.is_finite() { e } else { f64::INFINITY });
        if e.is_nan() || e > rtol {
            self.failures.push(format!("{case}: {what}: norm rel err {e:.3e} > {rtol:.0e}"));
        }
    }

    /// Derivatives: elementwise for small cases, norm-wise for paper-size ones.
    fn cmp_deriv(&mut self, case: &str, what: &str, got: &[f64], want: &[f64], paper: bool) {
        if paper {
            self.cmp_norm(case, what, got, want, PAPER_GRAD_NORM);
        } else {
            self.cmp(case, what, got, want, COMPONENT);
        }
    }
}

// ---------- JSON helpers ----------

fn field<'a>(v: &'a Value, key: &str) -> Result<&'a Value> {
    v.get(key).ok_or_else(|| anyhow!("missing field `{key}`"))
}

fn num(v: &Value, key: &str) -> Result<f64> {
    field(v, key)?.as_f64().ok_or_else(|| anyhow!("field `{key}` is not a number"))
}

/// A vector: a flat list, or a bare number for length one.
fn vecf(v: &Value, key: &str) -> Result<DVector<f64>> {
    let x = field(v, key)?;
    if let Some(f) = x.as_f64() {
        return Ok(DVector::from_element(1, f));
    }
    let a = x.as_array().ok_or_else(|| anyhow!("field `{key}` is not a list"))?;
    let mut out = Vec::with_capacity(a.len());
    for (i, e) in a.iter().enumerate() {
        match (e.as_f64(), e.as_array()) {
            (Some(f), _) => out.push(f),
            (None, Some(r)) if r.len() == 1 => {
                out.push(r[0].as_f64().ok_or_else(|| anyhow!("`{key}`[{i}] is not a number"))?)
            }
            _ => bail!("`{key}`[{i}] is not a number"),
        }
    }
    Ok(DVector::from_vec(out))
}

/// A matrix: a list of rows (a bare number is 1×1).
fn mat(v: &Value, key: &str) -> Result<DMatrix<f64>> {
    let x = field(v, key)?;
    if let Some(f) = x.as_f64() {
        return Ok(DMatrix::from_element(1, 1, f));
    }
    let rows = x.as_array().ok_or_else(|| anyhow!("field `{key}` is not a list of rows"))?;
    if rows.is_empty() {
        return Ok(DMatrix::zeros(0, 0));
    }
    let parsed: Vec<Vec<f64>> = rows
        .iter()
        .enumerate()
        .map(|(r, row)| match (row.as_array(), row.as_f64()) {
            (Some(cols), _) => {
                cols.iter().map(|c| c.as_f64().ok_or_else(|| anyhow!("`{key}`[{r}] has a non-number"))).collect()
            }
            (None, Some(f)) => Ok(vec![f]),
            _ => Err(anyhow!("`{key}`[{r}] is not a row")),
        })
        .collect::<Result<_>>()?;
    let nc = parsed[0].len();
    if parsed.iter().any(|r| r.len() != nc) {
        bail!("field `{key}` has rows of different lengths");
    }
    Ok(DMatrix::from_fn(parsed.len(), nc, |r, c| parsed[r][c]))
}

/// A Gaussian's mean (`mkey`) and covariance (`skey`), checked to agree in size.
fn gaussian(v: &Value, mkey: &str, skey: &str) -> Result<(DVector<f64>, DMatrix<f64>)> {
    let (m, s) = (vecf(v, mkey)?, mat(v, skey)?);
    if s.shape() != (m.len(), m.len()) {
        bail!("`{skey}` is {}×{}, `{mkey}` has {} entries", s.nrows(), s.ncols(), m.len());
    }
    Ok((m, s))
}

/// 1-based indices (`key`) into a vector of `len` entries, made 0-based.
fn indices_within(v: &Value, key: &str, len: usize) -> Result<Vec<usize>> {
    let idx = indices(v, key)?;
    if let Some(i) = idx.iter().find(|&&i| i >= len) {
        bail!("`{key}`: index {} is beyond the {len} entries", i + 1);
    }
    Ok(idx)
}

fn indices(v: &Value, key: &str) -> Result<Vec<usize>> {
    let x = vecf(v, key)?;
    x.iter()
        .map(|&i| {
            if i >= 1.0 && i.fract() == 0.0 {
                Ok(i as usize - 1)
            } else {
                Err(anyhow!("`{key}`: {i} is not a 1-based index"))
            }
        })
        .collect()
}

fn flat(m: &DMatrix<f64>) -> Vec<f64> {
    m.as_slice().to_vec()
}

/// Symmetrizes the vec(s) columns of an expected Jacobian; one of another shape is left as it
/// is for the comparison to report.
fn sym_cols(mut j: DMatrix<f64>, d: usize, offset: usize) -> DMatrix<f64> {
    if j.ncols() >= offset + d * d {
        symmetrize_columns(&mut j, d, offset);
    }
    j
}

/// Symmetrizes a D×D matrix of derivatives dX/ds_ij.
fn sym(m: &DMatrix<f64>) -> DMatrix<f64> {
    if !m.is_square() {
        return m.clone(); // the comparison reports the shape
    }
    (m + m.transpose()) * 0.5
}

// ---------- converting the original's objects ----------

fn gp_posterior(v: &Value, variant: Variant, name: &str) -> Result<GpPosterior> {
    let inputs = mat(v, "inputs")?;
    let targets = mat(v, "targets")?;
    let hyp = mat(v, "hyp")?;
    Ok(GpPosterior::new(inputs, &targets, hyp, variant, name)?)
}

fn rbf_policy(v: &Value, u_max: DVector<f64>) -> Result<RbfPolicy> {
    let hyp = mat(v, "hyp")?;
    let Some(d) = hyp.nrows().checked_sub(2) else { bail!("`hyp` has {} rows, needs D + 2", hyp.nrows()) };
    Ok(RbfPolicy::new(RbfPolicyData {
        log_ell: hyp.rows(0, d).into_owned(),
        centers: mat(v, "inputs")?,
        targets: mat(v, "targets")?,
        u_max,
        squash: Squash::Sin,
    })?)
}

/// Maps columns in this crate's RBF θ layout to the original's layout (which also holds the
/// fixed sf and sn rows of each control, with zero derivative).
fn to_pilco_theta(j: &DMatrix<f64>, d: usize, f: usize) -> DMatrix<f64> {
    let rest = j.ncols() - d * f;
    let mut o = DMatrix::zeros(j.nrows(), (d + 2) * f + rest);
    for a in 0..f {
        for k in 0..d {
            o.set_column(k + (d + 2) * a, &j.column(k + d * a));
        }
    }
    for c in 0..rest {
        o.set_column((d + 2) * f + c, &j.column(d * f + c));
    }
    o
}

fn layout(plant: &Value) -> Result<StateLayout> {
    Ok(StateLayout {
        angles: indices(plant, "angi")?,
        policy_inputs: indices(plant, "poli")?,
        dynamics_inputs: indices(plant, "dyni")?,
        differences: indices(plant, "difi")?,
        control_copies: vec![],
        context: vec![],
    })
}

// ---------- one runner per golden function ----------

fn run_nlml(r: &mut FileReport, name: &str, i: &Value, o: &Value) -> Result<()> {
    let x = mat(i, "x")?;
    let y = vecf(i, "y")?;
    let h = vecf(i, "loghyp")?;
    let cb = field(i, "curb")?;
    let curb = Curb { snr: num(cb, "snr")?, ls: num(cb, "ls")?, std: vecf(cb, "std")? };
    let (f, g) = nlml(&x, &y, &h)?;
    let (fc, gc) = nlml_with_curb(&x, &y, &h, &curb)?;
    r.cmp(name, "nlml", &[f], &[num(o, "nlml")?], COMPONENT);
    r.cmp(name, "dnlml", g.as_slice(), vecf(o, "dnlml")?.as_slice(), COMPONENT);
    r.cmp(name, "nlml_curb", &[fc], &[num(o, "nlml_curb")?], COMPONENT);
    r.cmp(name, "dnlml_curb", gc.as_slice(), vecf(o, "dnlml_curb")?.as_slice(), COMPONENT);
    Ok(())
}

fn run_gp(r: &mut FileReport, name: &str, i: &Value, o: &Value, variant: Variant) -> Result<()> {
    let gp = gp_posterior(field(i, "gpmodel")?, variant, name)?;
    let m = vecf(i, "m")?;
    let s = mat(i, "s")?;
    let d = m.len();
    let out = gp.moments(&m, &s, variant == Variant::MeanOnly)?;
    let mo = &out.moments;
    r.cmp(name, "M", mo.mean.as_slice(), vecf(o, "M")?.as_slice(), COMPONENT);
    r.cmp(name, "S", &flat(&mo.cov), &flat(&mat(o, "S")?), COMPONENT);
    r.cmp(name, "V", &flat(&mo.cross), &flat(&mat(o, "V")?), COMPONENT);
    let j = &out.input;
    for (key, got, is_s) in [
        ("dMdm", &j.mean_m, false),
        ("dSdm", &j.cov_m, false),
        ("dVdm", &j.cross_m, false),
        ("dMds", &j.mean_s, true),
        ("dSds", &j.cov_s, true),
        ("dVds", &j.cross_s, true),
    ] {
        let want = mat(o, key)?;
        let want = if is_s { sym_cols(want, d, 0) } else { want };
        r.cmp(name, key, &flat(got), &flat(&want), COMPONENT);
    }
    if let Some(p) = &out.params {
        let (n, e) = (gp.inputs.nrows(), gp.output_dim());
        let blocks = [("i", 0, n * d), ("t", n * d, n * e), ("X", n * d + n * e, (d + 2) * e)];
        for (x, got) in [("M", &p.mean_p), ("S", &p.cov_p), ("V", &p.cross_p)] {
            for (b, start, len) in blocks {
                let key = format!("d{x}d{b}");
                r.cmp(name, &key, &flat(&got.columns(start, len).into_owned()), &flat(&mat(o, &key)?), COMPONENT);
            }
        }
    }
    Ok(())
}

fn run_trig(r: &mut FileReport, name: &str, i: &Value, o: &Value, cosines: bool) -> Result<()> {
    let (m, v) = gaussian(i, "m", "v")?;
    let idx = indices_within(i, "i", m.len())?;
    let e = vecf(i, "e")?;
    if e.len() != idx.len() {
        bail!("`e` has {} entries, `i` {}", e.len(), idx.len());
    }
    let outs: Vec<TrigOutput> = idx
        .iter()
        .zip(e.iter())
        .flat_map(|(&k, &sc)| {
            let mut o = vec![TrigOutput::sin(k, sc)];
            if cosines {
                o.push(TrigOutput::cos(k, sc));
            }
            o
        })
        .collect();
    let out = trig_moments_jac(&m, &v, &outs);
    let d = m.len();
    r.cmp(name, "M", out.moments.mean.as_slice(), vecf(o, "M")?.as_slice(), COMPONENT);
    r.cmp(name, "V", &flat(&out.moments.cov), &flat(&mat(o, "V")?), COMPONENT);
    r.cmp(name, "C", &flat(&out.moments.cross), &flat(&mat(o, "C")?), COMPONENT);
    let j = &out.input;
    for (key, got, is_s) in [
        ("dMdm", &j.mean_m, false),
        ("dVdm", &j.cov_m, false),
        ("dCdm", &j.cross_m, false),
        ("dMdv", &j.mean_s, true),
        ("dVdv", &j.cov_s, true),
        ("dCdv", &j.cross_s, true),
    ] {
        let want = mat(o, key)?;
        let want = if is_s { sym_cols(want, d, 0) } else { want };
        r.cmp(name, key, &flat(got), &flat(&want), COMPONENT);
    }
    Ok(())
}

fn run_concat(r: &mut FileReport, name: &str, i: &Value, o: &Value) -> Result<()> {
    let pv = field(i, "policy")?;
    let policy = rbf_policy(pv, vecf(pv, "maxU")?)?;
    let m = vecf(i, "m")?;
    let s = mat(i, "s")?;
    let d = m.len();
    let f = policy.control_dim();
    let out = squash_moments(&policy.unsquashed_moments(&m, &s, true)?, &policy.data().u_max, Squash::Sin);
    r.cmp(name, "M", out.moments.mean.as_slice(), vecf(o, "M")?.as_slice(), COMPONENT);
    r.cmp(name, "S", &flat(&out.moments.cov), &flat(&mat(o, "S")?), COMPONENT);
    r.cmp(name, "C", &flat(&out.moments.cross), &flat(&mat(o, "C")?), COMPONENT);
    let j = &out.input;
    let p = out.params.as_ref().ok_or_else(|| anyhow!("no parameter Jacobians"))?;
    let pm = to_pilco_theta(&p.mean_p, d, f);
    let ps = to_pilco_theta(&p.cov_p, d, f);
    let pc = to_pilco_theta(&p.cross_p, d, f);
    for (key, got, is_s) in [
        ("dMdm", &j.mean_m, false),
        ("dSdm", &j.cov_m, false),
        ("dCdm", &j.cross_m, false),
        ("dMds", &j.mean_s, true),
        ("dSds", &j.cov_s, true),
        ("dCds", &j.cross_s, true),
        ("dMdp", &pm, false),
        ("dSdp", &ps, false),
        ("dCdp", &pc, false),
    ] {
        let want = mat(o, key)?;
        let want = if is_s { sym_cols(want, d, 0) } else { want };
        r.cmp(name, key, &flat(got), &flat(&want), COMPONENT);
    }
    Ok(())
}

fn run_losssat(r: &mut FileReport, name: &str, i: &Value, o: &Value) -> Result<()> {
    let (m, s) = gaussian(i, "m", "s")?;
    let d = m.len();
    let w = mat(i, "W")?;
    if w.shape() != (d, d) {
        bail!("`W` is {}×{}, the state has {d} entries", w.nrows(), w.ncols());
    }
    let cost = SaturatingCost::new(w, 1.0, vecf(i, "z")?)?;
    let from_q = SaturatingCost::new(mat(i, "Q")?, num(i, "width")?, vecf(i, "z")?)?;
    r.cmp(name, "W = Q/width²", &flat(&from_q.w), &flat(&cost.w), COMPONENT);
    let (cm, cj) = cost.moments_jac(&m, &s)?;
    let e = cost.expected(&m, &s)?;
    r.cmp(name, "L", &[cm.mean], &[num(o, "L")?], COMPONENT);
    r.cmp(name, "L (expected)", &[e.value], &[num(o, "L")?], COMPONENT);
    r.cmp(name, "dLdm", cj.mean_m.as_slice(), vecf(o, "dLdm")?.as_slice(), COMPONENT);
    r.cmp(name, "dLdm (expected)", e.d_m.as_slice(), vecf(o, "dLdm")?.as_slice(), COMPONENT);
    r.cmp(name, "dLds", &flat(&cj.mean_s), &flat(&sym(&mat(o, "dLds")?)), COMPONENT);
    r.cmp(name, "dLds (expected)", &flat(&e.d_s), &flat(&sym(&mat(o, "dLds")?)), COMPONENT);
    r.cmp(name, "S", &[cm.var], &[num(o, "S")?], COMPONENT);
    r.cmp(name, "dSdm", cj.var_m.as_slice(), vecf(o, "dSdm")?.as_slice(), COMPONENT);
    r.cmp(name, "dSds", &flat(&sym(&cj.var_s)), &flat(&sym(&mat(o, "dSds")?)), COMPONENT);
    r.cmp(name, "C", cm.cross.as_slice(), vecf(o, "C")?.as_slice(), COMPONENT);
    r.cmp(name, "dCdm", &flat(&cj.cross_m), &flat(&mat(o, "dCdm")?), COMPONENT);
    r.cmp(name, "dCds", &flat(&cj.cross_s), &flat(&sym_cols(mat(o, "dCds")?, d, 0)), COMPONENT);
    Ok(())
}

fn run_propagated(r: &mut FileReport, name: &str, i: &Value, o: &Value) -> Result<()> {
    let paper = name.contains("paper");
    let lay = layout(field(i, "plant")?)?;
    let dynamics = gp_posterior(field(i, "dynmodel")?, Variant::Full, "dynamics")?;
    let pv = field(i, "policy")?;
    let policy = rbf_policy(pv, vecf(pv, "maxU")?)?;
    let m = vecf(i, "m")?;
    let s = mat(i, "s")?;
    let (d, np) = (m.len(), policy.num_params());
    let k = d + d * d + np;
    let mut x = GaussianState::fixed(m, s, k);
    for a in 0..d {
        x.tmean[(a, a)] = 1.0;
    }
    for a in 0..d * d {
        x.tcov[(d + a, a)] = 1.0;
    }
    let eta = DVector::from_element(1, 1.0);
    let control = |m: &DVector<f64>, s: &DMatrix<f64>| EtaScaling.moments(&policy, &eta, m, s, true);
    let next = propagate_step(&x, &lay, &dynamics, &control, &[])?;
    let vtol = if paper { PAPER_VALUE } else { COMPONENT };
    r.cmp(name, "Mnext", next.mean.as_slice(), vecf(o, "Mnext")?.as_slice(), vtol);
    r.cmp(name, "Snext", &flat(&next.cov), &flat(&mat(o, "Snext")?), vtol);
    let tm = next.tmean.transpose(); // D × K
    let ts = next.tcov.transpose(); // D² × K
    let f = policy.control_dim();
    let pd = lay.policy_inputs.len();
    let blocks: [(&str, DMatrix<f64>, DMatrix<f64>, bool); 3] = [
        ("m", tm.columns(0, d).into_owned(), ts.columns(0, d).into_owned(), false),
        (
            "s",
            sym_cols(tm.columns(d, d * d).into_owned(), d, 0),
            sym_cols(ts.columns(d, d * d).into_owned(), d, 0),
            true,
        ),
        (
            "p",
            to_pilco_theta(&tm.columns(d + d * d, np).into_owned(), pd, f),
            to_pilco_theta(&ts.columns(d + d * d, np).into_owned(), pd, f),
            false,
        ),
    ];
    for (b, gm, gs, is_s) in blocks {
        for (x, got) in [("M", gm), ("S", gs)] {
            let key = format!("d{x}d{b}");
            let want = mat(o, &key)?;
            let want = if is_s { sym_cols(want, d, 0) } else { want };
            r.cmp_deriv(name, &key, &flat(&got), &flat(&want), paper);
        }
    }
    Ok(())
}

/// A long-term-cost case in this crate's objects: what `bench objective` times.
pub struct ObjectiveCase {
    pub name: String,
    pub layout: StateLayout,
    pub cost: SaturatingCost,
    pub policy: RbfPolicy,
    pub m0: DVector<f64>,
    pub s0: DMatrix<f64>,
    pub horizon: usize,
    /// Per task: dynamics, η, expected J, expected dJ/dθ (original layout), expected trajectory.
    pub tasks: Vec<(GpPosterior, f64, f64, DVector<f64>, Value)>,
    /// Expected mean J and gradient (original layout).
    pub expected_j: f64,
    pub expected_grad: DVector<f64>,
}

impl ObjectiveCase {
    /// The case's layout, cost, start distribution and the paper's η-scaling, over `horizon`
    /// steps.
    pub fn setting(&self, horizon: usize) -> Setting<'_> {
        Setting {
            layout: &self.layout,
            cost: &self.cost,
            parametrization: &EtaScaling,
            m0: self.m0.clone(),
            s0: self.s0.clone(),
            horizon,
        }
    }

    /// The objective's value and gradient; the gradient in the original's θ layout.
    pub fn evaluate(&self) -> Result<(f64, DVector<f64>, Vec<mtpilco_core::rollout::objective::TaskValue>)> {
        let setting = self.setting(self.horizon);
        let tasks: Vec<TaskModel> = self
            .tasks
            .iter()
            .enumerate()
            .map(|(k, (gp, eta, ..))| TaskModel {
                name: format!("{k}"),
                dynamics: gp,
                eta: DVector::from_element(1, *eta),
                cost: None,
            })
            .collect();
        let (j, g, per) = multitask_value(&setting, &tasks, &self.policy, true)?;
        let d = self.layout.policy_inputs.len();
        let f = self.policy.control_dim();
        let g = to_pilco_theta(&DMatrix::from_column_slice(1, g.len(), g.as_slice()), d, f);
        Ok((j, DVector::from_row_slice(g.as_slice()), per))
    }

    /// Number of parameters in this crate's layout.
    pub fn params(&self) -> usize {
        self.policy.num_params()
    }
}

fn objective_case(name: &str, c: &Value, multitask: bool) -> Result<ObjectiveCase> {
    let i = field(c, "inputs")?;
    let o = field(c, "outputs")?;
    let cv = field(i, "cost")?;
    let gamma = num(cv, "gamma")?;
    if gamma != 1.0 {
        bail!("discount gamma = {gamma} is not supported (the project's objective is undiscounted)");
    }
    let cost = SaturatingCost { w: mat(cv, "W")?, z: vecf(cv, "z")?, exploration: 0.0 };
    let pv = field(i, "policy")?;
    let horizon = num(i, "H")? as usize;
    let (u_max, tasks, expected_j, expected_grad) = if multitask {
        let base = vecf(i, "base_maxU")?;
        let tv = field(c, "tasks")?.as_array().ok_or_else(|| anyhow!("`tasks` is not a list"))?;
        let mut tasks = Vec::new();
        for (k, t) in tv.iter().enumerate() {
            let gp = gp_posterior(field(t, "dynmodel")?, Variant::Full, &format!("task {k} dynamics"))?;
            tasks.push((gp, num(t, "eta")?, num(t, "J")?, vecf(t, "dJdtheta")?, field(t, "trajectory")?.clone()));
        }
        (base, tasks, num(o, "J_mean")?, vecf(o, "dJdtheta_mean")?)
    } else {
        let gp = gp_posterior(field(i, "dynmodel")?, Variant::Full, "dynamics")?;
        let (j, g) = (num(o, "J")?, vecf(o, "dJdtheta")?);
        (vecf(pv, "maxU")?, vec![(gp, 1.0, j, g.clone(), field(o, "trajectory")?.clone())], j, g)
    };
    Ok(ObjectiveCase {
        name: name.to_string(),
        layout: layout(field(i, "plant")?)?,
        cost,
        policy: rbf_policy(pv, u_max)?,
        m0: vecf(i, "m0")?,
        s0: mat(i, "S0")?,
        horizon,
        tasks,
        expected_j,
        expected_grad,
    })
}

fn run_value(r: &mut FileReport, name: &str, c: &Value, multitask: bool) -> Result<()> {
    let paper = name.contains("paper");
    let case = objective_case(name, c, multitask)?;
    if !multitask {
        // The split gradient must be the same vector as dJdtheta.
        let o = field(c, "outputs")?;
        let split = field(o, "dJdp")?;
        let mut v = flat(&mat(split, "hyp")?);
        v.extend(flat(&mat(split, "inputs")?));
        v.extend(flat(&mat(split, "targets")?));
        r.cmp(name, "dJdp (split) vs dJdtheta", &v, case.expected_grad.as_slice(), COMPONENT);
    }
    let (j, g, per) = case.evaluate()?;
    let vtol = if paper { PAPER_VALUE } else { COMPONENT };
    r.cmp(name, "J", &[j], &[case.expected_j], vtol);
    r.cmp_deriv(name, "dJdtheta", g.as_slice(), case.expected_grad.as_slice(), paper);
    let d = case.layout.policy_inputs.len();
    let f = case.policy.control_dim();
    for (k, ((_, _, jk, gk, traj), tv)) in case.tasks.iter().zip(&per).enumerate() {
        let tname = format!("{name} task {k}");
        if multitask {
            r.cmp(&tname, "J", &[tv.value], &[*jk], vtol);
            let gt = to_pilco_theta(&DMatrix::from_column_slice(1, tv.gradient.len(), tv.gradient.as_slice()), d, f);
            r.cmp_deriv(&tname, "dJdtheta", gt.as_slice(), gk.as_slice(), paper);
        }
        let means = mat(traj, "m")?;
        let costs = vecf(traj, "L")?;
        let covs = field(traj, "S")?.as_array().ok_or_else(|| anyhow!("trajectory `S` is not a list"))?;
        if covs.len() != case.horizon || means.nrows() != case.horizon {
            bail!("{tname}: the trajectory does not have H = {} steps", case.horizon);
        }
        for (t, cov) in covs.iter().enumerate() {
            r.cmp(
                &tname,
                &format!("trajectory m[{t}]"),
                tv.prediction.means[t].as_slice(),
                &means.row(t).iter().copied().collect::<Vec<_>>(),
                vtol,
            );
            let want = mat(&serde_json::json!({ "S": cov }), "S")?;
            r.cmp(&tname, &format!("trajectory S[{t}]"), &flat(&tv.prediction.covs[t]), &flat(&want), vtol);
        }
        r.cmp(&tname, "trajectory L", &tv.prediction.costs, costs.as_slice(), vtol);
    }
    Ok(())
}

/// The golden functions this runner knows, by file name.
pub const KNOWN_FILES: [&str; 10] = [
    "gp_nlml.json",
    "gp0.json",
    "gp2.json",
    "gsin.json",
    "gtrig.json",
    "concat_congp_gsin.json",
    "losssat.json",
    "propagated.json",
    "value.json",
    "value_multitask.json",
];

/// Runs every case of one golden file. An unknown file or a case that cannot run is an error.
pub fn run_file(path: &Path) -> Result<FileReport> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let doc: Value = serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    let file = path.file_name().and_then(|f| f.to_str()).unwrap_or_default().to_string();
    let function = field(&doc, "function")?.as_str().unwrap_or_default().to_string();
    if !KNOWN_FILES.contains(&file.as_str()) {
        bail!("unknown golden file `{file}` (known: {})", KNOWN_FILES.join(", "));
    }
    let cases = field(&doc, "cases")?.as_array().ok_or_else(|| anyhow!("{file}: `cases` is not a list"))?;
    if cases.is_empty() {
        bail!("{file}: no cases");
    }
    let mut r = FileReport { function, ..Default::default() };
    for c in cases {
        let name = field(c, "name")?.as_str().unwrap_or("?").to_string();
        let mut run = || -> Result<()> {
            let i = field(c, "inputs")?;
            let o = field(c, "outputs")?;
            match file.as_str() {
                "gp_nlml.json" => run_nlml(&mut r, &name, i, o),
                "gp0.json" => run_gp(&mut r, &name, i, o, Variant::Full),
                "gp2.json" => run_gp(&mut r, &name, i, o, Variant::MeanOnly),
                "gsin.json" => run_trig(&mut r, &name, i, o, false),
                "gtrig.json" => run_trig(&mut r, &name, i, o, true),
                "concat_congp_gsin.json" => run_concat(&mut r, &name, i, o),
                "losssat.json" => run_losssat(&mut r, &name, i, o),
                "propagated.json" => run_propagated(&mut r, &name, i, o),
                "value.json" => run_value(&mut r, &name, c, false),
                "value_multitask.json" => run_value(&mut r, &name, c, true),
                other => bail!("unknown golden file `{other}` (known: {})", KNOWN_FILES.join(", ")),
            }
        };
        run().with_context(|| format!("{file}: case `{name}` could not run"))?;
        r.cases += 1;
    }
    Ok(r)
}

/// Loads the long-term-cost cases of a `value.json` or `value_multitask.json` file.
pub fn load_objective_cases(path: &Path) -> Result<Vec<ObjectiveCase>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let doc: Value = serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    let multitask = match path.file_name().and_then(|f| f.to_str()) {
        Some("value.json") => false,
        Some("value_multitask.json") => true,
        _ => {
            let f = field(&doc, "function")?.as_str().unwrap_or_default();
            if f.starts_with("mean over tasks") {
                true
            } else if f.starts_with("value") {
                false
            } else {
                bail!("{}: not a long-term-cost golden file (function `{f}`)", path.display())
            }
        }
    };
    let cases = field(&doc, "cases")?.as_array().ok_or_else(|| anyhow!("`cases` is not a list"))?;
    cases
        .iter()
        .map(|c| {
            let name = field(c, "name")?.as_str().unwrap_or("?").to_string();
            objective_case(&name, c, multitask).with_context(|| format!("case `{name}`"))
        })
        .collect()
}
