//! Every analytic derivative against dual numbers: the same generic forward code evaluated
//! with `Dual64` gives the exact directional derivative J·v, which must agree with the
//! analytic Jacobian times v to 1e-8 relative, at random inputs and random directions.

use mtpilco_core::cost::{AugmentedSaturatingCost, Cost, QuadraticCost, SaturatingCost, saturating_moments};
use mtpilco_core::gp::{
    Curb, GpPosterior, Variant, fitc_nlml, fitc_nlml_generic, nlml, nlml_generic, nlml_with_curb, uncertain_moments,
};
use mtpilco_core::math::moments::{InputJacobians, Moments, ParamJacobians, VjpPoint};
use mtpilco_core::math::trig::{TrigOutput, trig_moments, trig_moments_jac};
use mtpilco_core::policy::{
    BoundedLinearPolicy, EtaScaling, LinearPolicy, Policy, RbfPolicy, RbfPolicyData, ScaledTaskInput, Squash,
    TaskInput, TaskOffset, TaskParametrization,
};
use mtpilco_core::rollout::objective::{Setting, TaskModel, multitask_value};
use mtpilco_core::rollout::propagate::{GaussianState, ModelContext, StateLayout, context_values, propagate_step};
use mtpilco_core::rollout::reference::{RawGp, RawPolicy, augmented_cost, policy_moments, step, value};
use nalgebra::{DMatrix, DVector};
use num_dual::Dual64;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

const TOL: f64 = 1e-8;

fn rmat(rng: &mut StdRng, r: usize, c: usize, scale: f64) -> DMatrix<f64> {
    DMatrix::from_fn(r, c, |_, _| scale * (2.0 * rng.random::<f64>() - 1.0))
}

fn rvec(rng: &mut StdRng, n: usize, scale: f64) -> DVector<f64> {
    DVector::from_fn(n, |_, _| scale * (2.0 * rng.random::<f64>() - 1.0))
}

/// A random SPD covariance with entries of order `scale`.
fn rcov(rng: &mut StdRng, d: usize, scale: f64) -> DMatrix<f64> {
    let a = rmat(rng, d, d, 1.0);
    (&a * a.transpose() / d as f64 + DMatrix::identity(d, d) * 0.2) * scale
}

fn rsym(rng: &mut StdRng, d: usize, scale: f64) -> DMatrix<f64> {
    let a = rmat(rng, d, d, scale);
    (&a + a.transpose()) * 0.5
}

fn dual_m(x: &DMatrix<f64>, dx: &DMatrix<f64>) -> DMatrix<Dual64> {
    x.zip_map(dx, Dual64::new)
}

fn dual_v(x: &DVector<f64>, dx: &DVector<f64>) -> DVector<Dual64> {
    x.zip_map(dx, Dual64::new)
}

fn eps_m(x: &DMatrix<Dual64>) -> Vec<f64> {
    x.iter().map(|d| d.eps).collect()
}

fn eps_v(x: &DVector<Dual64>) -> Vec<f64> {
    x.iter().map(|d| d.eps).collect()
}

/// Relative agreement of two directional derivatives (vectors).
fn assert_close(what: &str, analytic: &[f64], dual: &[f64]) {
    assert_eq!(analytic.len(), dual.len(), "{what}: lengths");
    let scale = dual.iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-12);
    let err = analytic.iter().zip(dual).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt() / scale;
    assert!(
        err <= TOL,
        "{what}: analytic vs dual relative error {err:.3e} (scale {scale:.3e})\n analytic {analytic:?}\n dual     {dual:?}"
    );
}

fn jv(j: &DMatrix<f64>, v: &[f64]) -> Vec<f64> {
    (j * DVector::from_column_slice(v)).as_slice().to_vec()
}

fn add(a: Vec<f64>, b: Vec<f64>) -> Vec<f64> {
    a.iter().zip(&b).map(|(x, y)| x + y).collect()
}

fn check_moments(what: &str, dual: &Moments<Dual64>, mean: Vec<f64>, cov: Vec<f64>, cross: Vec<f64>) {
    assert_close(&format!("{what}: mean"), &mean, &eps_v(&dual.mean));
    assert_close(&format!("{what}: cov"), &cov, &eps_m(&dual.cov));
    assert_close(&format!("{what}: cross"), &cross, &eps_m(&dual.cross));
}

/// The analytic derivatives of moments along (dm, ds) and, with `params`, along dθ too,
/// against the dual numbers' (`dual`, computed along the same directions).
fn check_along(
    what: &str,
    dual: &Moments<Dual64>,
    j: &InputJacobians,
    dm: &DVector<f64>,
    ds: &DMatrix<f64>,
    params: Option<(&ParamJacobians, &DVector<f64>)>,
) {
    let (vm, vs) = (dm.as_slice(), ds.as_slice());
    let along = |d_m: &DMatrix<f64>, d_s: &DMatrix<f64>, d_p: Option<&DMatrix<f64>>| {
        let v = add(jv(d_m, vm), jv(d_s, vs));
        match (d_p, params) {
            (Some(d_p), Some((_, dth))) => add(v, jv(d_p, dth.as_slice())),
            _ => v,
        }
    };
    let p = params.map(|(p, _)| p);
    check_moments(
        what,
        dual,
        along(&j.mean_m, &j.mean_s, p.map(|p| &p.mean_p)),
        along(&j.cov_m, &j.cov_s, p.map(|p| &p.cov_p)),
        along(&j.cross_m, &j.cross_s, p.map(|p| &p.cross_p)),
    );
}

struct GpCase {
    x: DMatrix<f64>,
    y: DMatrix<f64>,
    h: DMatrix<f64>,
    m: DVector<f64>,
    s: DMatrix<f64>,
}

fn gp_case(rng: &mut StdRng, n: usize, d: usize, e: usize) -> GpCase {
    let x = rmat(rng, n, d, 1.0);
    let y = DMatrix::from_fn(n, e, |i, a| {
        (x[(i, 0)] * (a as f64 + 1.0)).sin() + 0.3 * x[(i, d - 1)] + 0.05 * rng.random::<f64>()
    });
    let h = DMatrix::from_fn(d + 2, e, |r, _| {
        if r < d {
            0.5 * rng.random::<f64>() - 0.2
        } else if r == d {
            0.3 * rng.random::<f64>()
        } else {
            -2.5 - rng.random::<f64>()
        }
    });
    GpCase { x, y, h, m: rvec(rng, d, 0.5), s: rcov(rng, d, 0.1) }
}

#[test]
fn gp_moment_matching_input_derivatives() {
    let mut rng = StdRng::seed_from_u64(1);
    for (variant, trial) in [(Variant::Full, 0), (Variant::Full, 1), (Variant::MeanOnly, 2)] {
        let c = gp_case(&mut rng, 12 + trial, 3, 2);
        let gp = GpPosterior::new(c.x.clone(), &c.y, c.h.clone(), variant, "test").unwrap();
        let out = gp.moments(&c.m, &c.s, false).unwrap();
        for _ in 0..3 {
            let dm = rvec(&mut rng, 3, 1.0);
            let ds = rsym(&mut rng, 3, 1.0);
            let dual = uncertain_moments(
                &c.x.map(Dual64::from),
                &c.y.map(Dual64::from),
                &c.h.map(Dual64::from),
                &dual_v(&c.m, &dm),
                &dual_m(&c.s, &ds),
                variant,
            )
            .unwrap();
            check_along(&format!("GP {variant:?}"), &dual, &out.input, &dm, &ds, None);
        }
    }
}

#[test]
fn gp_mean_only_training_set_and_hyperparameter_derivatives() {
    let mut rng = StdRng::seed_from_u64(2);
    for e in [1, 2] {
        let c = gp_case(&mut rng, 9, 3, e);
        let gp = GpPosterior::new(c.x.clone(), &c.y, c.h.clone(), Variant::MeanOnly, "test").unwrap();
        let out = gp.moments(&c.m, &c.s, true).unwrap();
        let p = out.params.as_ref().unwrap();
        for _ in 0..3 {
            let dx = rmat(&mut rng, 9, 3, 1.0);
            let dy = rmat(&mut rng, 9, e, 1.0);
            let dh = rmat(&mut rng, 5, e, 1.0);
            let mut v = dx.as_slice().to_vec();
            v.extend_from_slice(dy.as_slice());
            v.extend_from_slice(dh.as_slice());
            let dual = uncertain_moments(
                &dual_m(&c.x, &dx),
                &dual_m(&c.y, &dy),
                &dual_m(&c.h, &dh),
                &c.m.map(Dual64::from),
                &c.s.map(Dual64::from),
                Variant::MeanOnly,
            )
            .unwrap();
            check_moments(
                &format!("GP mean-only params E={e}"),
                &dual,
                jv(&p.mean_p, &v),
                jv(&p.cov_p, &v),
                jv(&p.cross_p, &v),
            );
        }
    }
}

#[test]
fn trig_moments_derivatives() {
    let mut rng = StdRng::seed_from_u64(3);
    let outs = [
        TrigOutput::sin(0, 0.7),
        TrigOutput::cos(0, 0.7),
        TrigOutput::sin(2, 1.3),
        TrigOutput::cos(1, 2.0),
        TrigOutput::sin(2, 0.4),
        TrigOutput::sin_of_multiple(1, 0.6, 3.0),
        TrigOutput::sin_of_multiple(2, 0.9, 3.0),
    ];
    for _ in 0..4 {
        let m = rvec(&mut rng, 3, 2.0);
        let s = rcov(&mut rng, 3, 0.5);
        let out = trig_moments_jac(&m, &s, &outs);
        let dm = rvec(&mut rng, 3, 1.0);
        let ds = rsym(&mut rng, 3, 1.0);
        let dual = trig_moments(&dual_v(&m, &dm), &dual_m(&s, &ds), &outs);
        check_along("trig", &dual, &out.input, &dm, &ds, None);
    }
}

#[test]
fn saturating_and_quadratic_cost_derivatives() {
    let mut rng = StdRng::seed_from_u64(4);
    for _ in 0..4 {
        let q = rcov(&mut rng, 4, 1.0);
        let cost = SaturatingCost::new(q, 0.8, rvec(&mut rng, 4, 0.3)).unwrap();
        let m = rvec(&mut rng, 4, 0.5);
        let s = rcov(&mut rng, 4, 0.05);
        let dm = rvec(&mut rng, 4, 1.0);
        let ds = rsym(&mut rng, 4, 1.0);
        let (_, cj) = cost.moments_jac(&m, &s).unwrap();
        let e = cost.expected(&m, &s).unwrap();
        let dual = saturating_moments(
            &cost.w.map(Dual64::from),
            &cost.z.map(Dual64::from),
            &dual_v(&m, &dm),
            &dual_m(&s, &ds),
        )
        .unwrap();
        let dot = |a: &DVector<f64>, b: &DVector<f64>| a.dot(b);
        let fro = |a: &DMatrix<f64>, b: &DMatrix<f64>| a.component_mul(b).sum();
        assert_close("saturating mean", &[dot(&cj.mean_m, &dm) + fro(&cj.mean_s, &ds)], &[dual.mean.eps]);
        assert_close("saturating expected()", &[dot(&e.d_m, &dm) + fro(&e.d_s, &ds)], &[dual.mean.eps]);
        assert_close("saturating variance", &[dot(&cj.var_m, &dm) + fro(&cj.var_s, &ds)], &[dual.var.eps]);
        // The original's exploration term: E[c] + b·sd[c].
        let b = -0.3;
        let explored = cost.clone().with_exploration(b).expected(&m, &s).unwrap();
        let want = dual.mean + nalgebra::ComplexField::sqrt(dual.var) * b;
        assert!((explored.value - want.re).abs() < 1e-12, "exploring value {} vs {}", explored.value, want.re);
        assert_close("saturating E + b·sd", &[dot(&explored.d_m, &dm) + fro(&explored.d_s, &ds)], &[want.eps]);
        assert_close(
            "saturating cross",
            &add(jv(&cj.cross_m, dm.as_slice()), jv(&cj.cross_s, ds.as_slice())),
            &eps_v(&dual.cross),
        );

        let quad = QuadraticCost { w: rcov(&mut rng, 4, 1.0), z: rvec(&mut rng, 4, 0.3) };
        let qe = quad.expected(&m, &s).unwrap();
        let (md, sd) = (dual_v(&m, &dm), dual_m(&s, &ds));
        let (w, z) = (quad.w.map(Dual64::from), quad.z.map(Dual64::from));
        let u = &md - &z;
        let qd = (&w * &sd).trace() + u.dot(&(&w * &u));
        assert_close("quadratic expected", &[dot(&qe.d_m, &dm) + fro(&qe.d_s, &ds)], &[qd.eps]);
    }
}

fn rbf_case(rng: &mut StdRng, n: usize, d: usize, f: usize, squash: Squash) -> RbfPolicy {
    RbfPolicy::new(RbfPolicyData {
        log_ell: DMatrix::from_fn(d, f, |_, _| 0.3 * rng.random::<f64>() - 0.1),
        centers: rmat(rng, n, d, 1.0),
        targets: rmat(rng, n, f, 1.0),
        u_max: DVector::from_fn(f, |i, _| 0.5 + i as f64),
        squash,
    })
    .unwrap()
}

fn raw_policy(p: &RbfPolicy, theta: &DVector<f64>, dtheta: &DVector<f64>, eta: f64) -> RawPolicy<Dual64> {
    let data = p.data();
    let (n, d) = data.centers.shape();
    let f = data.u_max.len();
    let t = dual_v(theta, dtheta);
    let log_ell = DMatrix::from_fn(d, f, |k, a| t[k + d * a]);
    let mut loghyp = RbfPolicy::gp_loghyp(&data.log_ell).map(Dual64::from);
    loghyp.view_mut((0, 0), (d, f)).copy_from(&log_ell);
    RawPolicy {
        gp: RawGp {
            inputs: DMatrix::from_fn(n, d, |i, k| t[d * f + i + n * k]),
            targets: DMatrix::from_fn(n, f, |i, a| t[d * f + n * d + i + n * a]),
            loghyp,
        },
        u_max: data.u_max.as_slice().to_vec(),
        eta,
        task_input: vec![],
        squash: data.squash,
    }
}

/// The reference of the task-input parametrization: the policy sees [x; η] with η exact.
fn raw_task_policy(p: &RbfPolicy, theta: &DVector<f64>, dtheta: &DVector<f64>, eta: &[f64]) -> RawPolicy<Dual64> {
    RawPolicy { task_input: eta.to_vec(), ..raw_policy(p, theta, dtheta, 1.0) }
}

#[test]
fn rbf_policy_and_eta_scaling_derivatives() {
    let mut rng = StdRng::seed_from_u64(5);
    let cases = [
        (1, 1.0, Squash::Sin),
        (2, 1.5, Squash::Sin),
        (1, 0.5, Squash::Sin),
        (1, 1.0, Squash::Sat),
        (2, 0.7, Squash::Sat),
    ];
    for (f, eta, squash) in cases {
        let pol = rbf_case(&mut rng, 8, 3, f, squash);
        let theta = pol.params();
        let m = rvec(&mut rng, 3, 0.5);
        let s = rcov(&mut rng, 3, 0.1);
        let eta_v = DVector::from_element(1, eta);
        let out = EtaScaling.moments(&pol, &eta_v, &m, &s, true).unwrap();
        let p = out.params.as_ref().unwrap();
        for _ in 0..3 {
            let dm = rvec(&mut rng, 3, 1.0);
            let ds = rsym(&mut rng, 3, 1.0);
            let dth = rvec(&mut rng, theta.len(), 1.0);
            let dual =
                policy_moments(&raw_policy(&pol, &theta, &dth, eta), &dual_v(&m, &dm), &dual_m(&s, &ds)).unwrap();
            check_along(
                &format!("RBF policy F={f} eta={eta} {squash:?}"),
                &dual,
                &out.input,
                &dm,
                &ds,
                Some((p, &dth)),
            );
        }
        // act() is the squashed, scaled GP mean
        let x = rvec(&mut rng, 3, 0.5);
        let u = EtaScaling.act(&pol, &eta_v, &x);
        let zero = Dual64::from(0.0);
        let det = policy_moments(
            &raw_policy(&pol, &theta, &DVector::zeros(theta.len()), eta),
            &x.map(Dual64::from),
            &DMatrix::from_element(3, 3, zero),
        )
        .unwrap();
        for a in 0..f {
            assert!(
                (u[a] - det.mean[a].re).abs() < 1e-4 * (1.0 + u[a].abs()),
                "act vs zero-variance moments: {} vs {}",
                u[a],
                det.mean[a].re
            );
        }
    }
}

/// The base policy's adjoint product at the parametrization's base point equals
/// bar · (the task's parameter Jacobian `p`).
#[allow(clippy::too_many_arguments)]
fn check_base_point_adjoint(
    what: &str,
    par: &dyn TaskParametrization,
    pol: &RbfPolicy,
    eta: &DVector<f64>,
    m: &DVector<f64>,
    s: &DMatrix<f64>,
    bar: Moments,
    p: &ParamJacobians,
) {
    let direct = p.mean_p.tr_mul(&bar.mean)
        + p.cov_p.tr_mul(&DVector::from_column_slice(bar.cov.as_slice()))
        + p.cross_p.tr_mul(&DVector::from_column_slice(bar.cross.as_slice()));
    let point = par.base_point(eta, VjpPoint { m: m.clone(), s: s.clone(), bar });
    let vjp = pol.param_vjp(&point.m, &point.s, &point.bar).unwrap();
    assert_close(&format!("{what} base point adjoint"), vjp.as_slice(), direct.as_slice());
}

#[test]
fn rbf_policy_with_task_inputs_derivatives() {
    let mut rng = StdRng::seed_from_u64(15);
    // (controls, η, the parametrization, the scale of the control its reference applies)
    let cases: [(usize, Vec<f64>, &dyn TaskParametrization, f64); 4] = [
        (1, vec![0.4], &TaskInput, 1.0),
        (2, vec![-0.3, 0.8], &TaskInput, 1.0),
        (1, vec![1.5], &ScaledTaskInput, 1.5),
        (2, vec![0.7], &ScaledTaskInput, 0.7),
    ];
    for (f, eta, par, scale) in cases {
        let d = 3;
        let pol = rbf_case(&mut rng, 8, d + eta.len(), f, Squash::Sin);
        let theta = pol.params();
        let m = rvec(&mut rng, d, 0.5);
        let s = rcov(&mut rng, d, 0.1);
        let eta_v = DVector::from_vec(eta.clone());
        let out = par.moments(&pol, &eta_v, &m, &s, true).unwrap();
        assert_eq!(out.moments.cross.shape(), (d, f), "cross-covariance with the state only");
        let p = out.params.as_ref().unwrap();
        for _ in 0..3 {
            let dm = rvec(&mut rng, d, 1.0);
            let ds = rsym(&mut rng, d, 1.0);
            let dth = rvec(&mut rng, theta.len(), 1.0);
            let raw = RawPolicy { eta: scale, ..raw_task_policy(&pol, &theta, &dth, &eta) };
            let dual = policy_moments(&raw, &dual_v(&m, &dm), &dual_m(&s, &ds)).unwrap();
            check_along(&format!("{par:?} RBF policy F={f} eta={eta:?}"), &dual, &out.input, &dm, &ds, Some((p, &dth)));
        }
        // The adjoint product at the base point equals bar · (the task's parameter Jacobian).
        let bar =
            Moments { mean: rvec(&mut rng, f, 1.0), cov: rsym(&mut rng, f, 1.0), cross: rmat(&mut rng, d, f, 1.0) };
        check_base_point_adjoint("task-input", par, &pol, &eta_v, &m, &s, bar, p);
        // act() is the policy at [x; η]
        let x = rvec(&mut rng, d, 0.5);
        let u = par.act(&pol, &eta_v, &x);
        let det = policy_moments(
            &RawPolicy { eta: scale, ..raw_task_policy(&pol, &theta, &DVector::zeros(theta.len()), &eta) },
            &x.map(Dual64::from),
            &DMatrix::from_element(d, d, Dual64::from(0.0)),
        )
        .unwrap();
        for a in 0..f {
            assert!((u[a] - det.mean[a].re).abs() < 1e-4 * (1.0 + u[a].abs()), "act vs zero-variance moments");
        }
    }
}

/// Goal-relative inputs: the moments and all their derivatives are those of the base policy at
/// the shifted mean, and the gradient's base point is shifted the same way.
#[test]
fn rbf_policy_with_task_offsets_derivatives() {
    let mut rng = StdRng::seed_from_u64(17);
    let d = 3;
    let pol = rbf_case(&mut rng, 8, d, 1, Squash::Sin);
    let theta = pol.params();
    let offset = TaskOffset { inputs: vec![0, 2] };
    let eta = DVector::from_vec(vec![0.4, -0.7]);
    let m = rvec(&mut rng, d, 0.5);
    let s = rcov(&mut rng, d, 0.1);
    let out = offset.moments(&pol, &eta, &m, &s, true).unwrap();
    let p = out.params.as_ref().unwrap();
    let shifted = DVector::from_vec(vec![m[0] - 0.4, m[1], m[2] + 0.7]);
    for _ in 0..3 {
        let dm = rvec(&mut rng, d, 1.0);
        let ds = rsym(&mut rng, d, 1.0);
        let dth = rvec(&mut rng, theta.len(), 1.0);
        let dual =
            policy_moments(&raw_policy(&pol, &theta, &dth, 1.0), &dual_v(&shifted, &dm), &dual_m(&s, &ds)).unwrap();
        check_along("task-offset RBF policy", &dual, &out.input, &dm, &ds, Some((p, &dth)));
    }
    let bar = Moments { mean: rvec(&mut rng, 1, 1.0), cov: rsym(&mut rng, 1, 1.0), cross: rmat(&mut rng, d, 1, 1.0) };
    check_base_point_adjoint("task-offset", &offset, &pol, &eta, &m, &s, bar, p);
    let x = rvec(&mut rng, d, 0.5);
    let xs = DVector::from_vec(vec![x[0] - 0.4, x[1], x[2] + 0.7]);
    assert_eq!(offset.act(&pol, &eta, &x), pol.act(&xs));
    let err = offset.moments(&pol, &DVector::from_element(1, 0.1), &m, &s, false).unwrap_err().to_string();
    assert!(err.contains("task offset"), "{err}");
}

/// The 2×3 linear policy u = A x + b of parameters θ = [vec A; b] along dθ, at N(m, s) along
/// (dm, ds), in dual numbers: A, and the mean and covariance of A x + b.
fn dual_linear(
    theta: &DVector<f64>,
    dth: &DVector<f64>,
    m: &DVector<f64>,
    dm: &DVector<f64>,
    s: &DMatrix<f64>,
    ds: &DMatrix<f64>,
) -> (DMatrix<Dual64>, DVector<Dual64>, DMatrix<Dual64>) {
    let t = dual_v(theta, dth);
    let a = DMatrix::from_fn(2, 3, |i, k| t[i + 2 * k]);
    let b = DVector::from_fn(2, |i, _| t[6 + i]);
    let (md, sd) = (dual_v(m, dm), dual_m(s, ds));
    let (mean, cov) = (&a * &md + &b, &a * &sd * a.transpose());
    (a, mean, cov)
}

#[test]
fn linear_policy_derivatives() {
    let mut rng = StdRng::seed_from_u64(6);
    let mut pol = LinearPolicy { a: rmat(&mut rng, 2, 3, 1.0), b: rvec(&mut rng, 2, 1.0) };
    let theta = rvec(&mut rng, 8, 1.0);
    pol.set_params(&theta).unwrap();
    let m = rvec(&mut rng, 3, 0.5);
    let s = rcov(&mut rng, 3, 0.1);
    let out = pol.moments(&m, &s, true).unwrap();
    let p = out.params.as_ref().unwrap();
    let (dm, ds, dth) = (rvec(&mut rng, 3, 1.0), rsym(&mut rng, 3, 1.0), rvec(&mut rng, 8, 1.0));
    let (a, mean, cov) = dual_linear(&theta, &dth, &m, &dm, &s, &ds);
    let dual = Moments { mean, cov, cross: a.transpose() };
    check_along("linear policy", &dual, &out.input, &dm, &ds, Some((p, &dth)));
}

#[test]
fn bounded_linear_policy_derivatives() {
    let mut rng = StdRng::seed_from_u64(7);
    for squash in [Squash::Sin, Squash::Sat] {
        let linear = LinearPolicy { a: rmat(&mut rng, 2, 3, 1.0), b: rvec(&mut rng, 2, 1.0) };
        let u_max = DVector::from_vec(vec![0.5, 2.0]);
        let pol = BoundedLinearPolicy::new(linear, u_max.clone(), squash).unwrap();
        let theta = pol.params();
        let m = rvec(&mut rng, 3, 0.5);
        let s = rcov(&mut rng, 3, 0.1);
        let out = pol.moments(&m, &s, true).unwrap();
        let p = out.params.as_ref().unwrap();
        let (dm, ds, dth) = (rvec(&mut rng, 3, 1.0), rsym(&mut rng, 3, 1.0), rvec(&mut rng, 8, 1.0));
        let (a, mean, cov) = dual_linear(&theta, &dth, &m, &dm, &s, &ds);
        let sq = squash.moments(&mean, &cov, u_max.as_slice());
        let dual = Moments { mean: sq.mean, cov: sq.cov, cross: a.transpose() * &sq.cross };
        check_along(&format!("bounded linear policy {squash:?}"), &dual, &out.input, &dm, &ds, Some((p, &dth)));
        // act() is the squashed linear control within the bounds.
        let x = rvec(&mut rng, 3, 3.0);
        let u = pol.act(&x);
        let raw = pol.linear.act(&x);
        for i in 0..2 {
            assert!((u[i] - squash.apply(raw[i], u_max[i])).abs() < 1e-15 && u[i].abs() <= u_max[i]);
        }
    }
}

#[derive(Clone)]
struct StepCase {
    layout: StateLayout,
    dynamics: GpPosterior,
    raw_dyn: RawGp<f64>,
    policy: RbfPolicy,
    m: DVector<f64>,
    s: DMatrix<f64>,
}

/// The layouts the step checks cover.
#[derive(Clone, Copy, Debug)]
enum Layout {
    Plain,
    Angles,
    /// State entry 2 holds the previous control (not predicted by the GP).
    ControlCopy,
    /// The model also takes the task parameter and the step (one model the tasks share).
    Context,
}

fn step_case(rng: &mut StdRng, variant: Layout) -> StepCase {
    let d0 = 3;
    let layout = match variant {
        Layout::Angles => StateLayout {
            angles: vec![1],
            policy_inputs: vec![0, 2, 3, 4],
            dynamics_inputs: vec![0, 1, 2, 3, 4],
            differences: vec![0, 1],
            control_copies: vec![],
            context: vec![],
        },
        Layout::Plain => StateLayout {
            angles: vec![],
            policy_inputs: vec![0, 1, 2],
            dynamics_inputs: vec![0, 1, 2],
            differences: vec![0, 2],
            control_copies: vec![],
            context: vec![],
        },
        Layout::ControlCopy => StateLayout {
            angles: vec![],
            policy_inputs: vec![0, 1],
            dynamics_inputs: vec![0, 1, 2],
            differences: vec![0, 1],
            control_copies: vec![2],
            context: vec![],
        },
        Layout::Context => StateLayout {
            angles: vec![],
            policy_inputs: vec![0, 1, 2],
            dynamics_inputs: vec![0, 1, 2],
            differences: vec![0, 1, 2],
            control_copies: vec![],
            context: vec![ModelContext::Task, ModelContext::Step],
        },
    };
    let f = 1;
    let din = layout.dynamics_inputs.len() + f + context_values(&layout, &[1.0], 0).len();
    let c = gp_case(rng, 14, din, layout.predicted(d0).len());
    let raw_dyn = RawGp { inputs: c.x.clone(), targets: c.y.clone() * 0.3, loghyp: c.h.clone() };
    let dynamics = GpPosterior::new(c.x, &raw_dyn.targets, c.h, Variant::Full, "dynamics").unwrap();
    // The angle layout is the cart-pole's, with its saturation.
    let squash = if matches!(variant, Layout::Angles) { Squash::Sat } else { Squash::Sin };
    let policy = rbf_case(rng, 7, layout.policy_inputs.len(), f, squash);
    StepCase { layout, dynamics, raw_dyn, policy, m: rvec(rng, d0, 0.4), s: rcov(rng, d0, 0.05) }
}

#[test]
fn propagation_step_derivatives() {
    let mut rng = StdRng::seed_from_u64(7);
    for variant in [Layout::Plain, Layout::Angles, Layout::ControlCopy, Layout::Context] {
        let c = step_case(&mut rng, variant);
        let d = c.m.len();
        let theta = c.policy.params();
        let np = theta.len();
        let k = d + d * d + np;
        let mut x = GaussianState::fixed(c.m.clone(), c.s.clone(), k);
        for a in 0..d {
            x.tmean[(a, a)] = 1.0;
        }
        for a in 0..d * d {
            x.tcov[(d + a, a)] = 1.0;
        }
        let eta = DVector::from_element(1, 1.3);
        let control = |m: &DVector<f64>, s: &DMatrix<f64>| EtaScaling.moments(&c.policy, &eta, m, s, true);
        // At step 2 of a task with η = 1.3 (the context's values where the layout has one).
        let context = context_values(&c.layout, eta.as_slice(), 2);
        let next = propagate_step(&x, &c.layout, &c.dynamics, &control, &context).unwrap();
        for _ in 0..3 {
            let dm = rvec(&mut rng, d, 1.0);
            let ds = rsym(&mut rng, d, 1.0);
            let dth = rvec(&mut rng, np, 1.0);
            let raw_dyn = RawGp {
                inputs: c.raw_dyn.inputs.map(Dual64::from),
                targets: c.raw_dyn.targets.map(Dual64::from),
                loghyp: c.raw_dyn.loghyp.map(Dual64::from),
            };
            let (mn, sn) = step(
                &c.layout,
                &raw_dyn,
                &raw_policy(&c.policy, &theta, &dth, 1.3),
                &dual_v(&c.m, &dm),
                &dual_m(&c.s, &ds),
                &context,
            )
            .unwrap();
            let mut v = dm.as_slice().to_vec();
            v.extend_from_slice(ds.as_slice());
            v.extend_from_slice(dth.as_slice());
            let vk = DVector::from_vec(v);
            let am = (next.tmean.transpose() * &vk).as_slice().to_vec();
            let asv = (next.tcov.transpose() * &vk).as_slice().to_vec();
            assert_close(&format!("step mean ({variant:?})"), &am, &eps_v(&mn));
            assert_close(&format!("step cov ({variant:?})"), &asv, &eps_m(&sn));
            for (a, b) in next.mean.iter().zip(mn.iter()) {
                assert!((a - b.re).abs() < 1e-12 * (1.0 + a.abs()), "step value vs reference");
            }
        }
    }
}

#[test]
fn long_term_cost_and_multitask_gradient() {
    let mut rng = StdRng::seed_from_u64(8);
    for variant in [Layout::Plain, Layout::Angles, Layout::ControlCopy, Layout::Context] {
        let c = step_case(&mut rng, variant);
        // With the task among the model's inputs, both tasks run on one shared model.
        let c2 = if matches!(variant, Layout::Context) { c.clone() } else { step_case(&mut rng, variant) };
        let d = c.m.len();
        let cost = SaturatingCost::new(
            DMatrix::from_diagonal(&DVector::from_vec(vec![0.5, 1.0, 2.0])),
            0.7,
            rvec(&mut rng, d, 0.2),
        )
        .unwrap();
        let theta = c.policy.params();
        let setting = Setting {
            layout: &c.layout,
            cost: &cost,
            parametrization: &EtaScaling,
            m0: c.m.clone(),
            s0: c.s.clone(),
            horizon: 4,
        };
        let tasks = [
            TaskModel { name: "a".into(), dynamics: &c.dynamics, eta: DVector::from_element(1, 1.0), cost: None },
            TaskModel { name: "b".into(), dynamics: &c2.dynamics, eta: DVector::from_element(1, 1.6), cost: None },
        ];
        let (j, g, per) = multitask_value(&setting, &tasks, &c.policy, true).unwrap();
        for _ in 0..3 {
            let dth = rvec(&mut rng, theta.len(), 1.0);
            let w = cost.w.map(Dual64::from);
            let z = cost.z.map(Dual64::from);
            let m0 = c.m.map(Dual64::from);
            let s0 = c.s.map(Dual64::from);
            let mut total = Dual64::from(0.0);
            for (k, (sc, eta)) in [(&c, 1.0), (&c2, 1.6)].into_iter().enumerate() {
                let raw_dyn = RawGp {
                    inputs: sc.raw_dyn.inputs.map(Dual64::from),
                    targets: sc.raw_dyn.targets.map(Dual64::from),
                    loghyp: sc.raw_dyn.loghyp.map(Dual64::from),
                };
                let raw = raw_policy(&c.policy, &theta, &dth, eta);
                let jk = value(&c.layout, &raw_dyn, &raw, &w, &z, &m0, &s0, 4, &[eta]).unwrap();
                assert!((jk.re - per[k].value).abs() < 1e-11 * jk.re.abs(), "task value vs reference");
                assert_close(&format!("task {k} dJ/dθ ({variant:?})"), &[per[k].gradient.dot(&dth)], &[jk.eps]);
                total += jk * 0.5;
            }
            assert!((total.re - j).abs() < 1e-11 * j.abs());
            assert_close(&format!("multi-task dJ/dθ ({variant:?})"), &[g.dot(&dth)], &[total.eps]);
        }
    }
}

/// Multi-task policy search: the target enters the policy as an input and each task has
/// its own cost (its own target), through the whole horizon.
#[test]
fn multitask_gradient_with_task_inputs_and_task_costs() {
    let mut rng = StdRng::seed_from_u64(16);
    let c = step_case(&mut rng, Layout::Angles);
    let c2 = step_case(&mut rng, Layout::Angles);
    let d = c.m.len();
    let policy = rbf_case(&mut rng, 7, c.layout.policy_inputs.len() + 1, 1, Squash::Sin);
    let theta = policy.params();
    let w = DMatrix::from_diagonal(&DVector::from_vec(vec![0.5, 1.0, 2.0]));
    let targets = [-0.3, 0.4];
    let costs: Vec<SaturatingCost> = targets
        .iter()
        .map(|&t| SaturatingCost::new(w.clone(), 0.7, DVector::from_vec(vec![t, 0.1, -0.2])).unwrap())
        .collect();
    let shared = SaturatingCost::new(w.clone(), 0.7, DVector::zeros(d)).unwrap();
    let setting = Setting {
        layout: &c.layout,
        cost: &shared,
        parametrization: &TaskInput,
        m0: c.m.clone(),
        s0: c.s.clone(),
        horizon: 4,
    };
    let eta = |t: f64| DVector::from_element(1, t);
    let tasks = [
        TaskModel { name: "a".into(), dynamics: &c.dynamics, eta: eta(targets[0]), cost: Some(&costs[0]) },
        TaskModel { name: "b".into(), dynamics: &c2.dynamics, eta: eta(targets[1]), cost: Some(&costs[1]) },
    ];
    let (j, g, per) = multitask_value(&setting, &tasks, &policy, true).unwrap();
    for _ in 0..3 {
        let dth = rvec(&mut rng, theta.len(), 1.0);
        let m0 = c.m.map(Dual64::from);
        let s0 = c.s.map(Dual64::from);
        let mut total = Dual64::from(0.0);
        for (k, sc) in [&c, &c2].into_iter().enumerate() {
            let raw_dyn = RawGp {
                inputs: sc.raw_dyn.inputs.map(Dual64::from),
                targets: sc.raw_dyn.targets.map(Dual64::from),
                loghyp: sc.raw_dyn.loghyp.map(Dual64::from),
            };
            let raw = raw_task_policy(&policy, &theta, &dth, &[targets[k]]);
            let (wk, zk) = (costs[k].w.map(Dual64::from), costs[k].z.map(Dual64::from));
            let jk = value(&c.layout, &raw_dyn, &raw, &wk, &zk, &m0, &s0, 4, &[targets[k]]).unwrap();
            assert!((jk.re - per[k].value).abs() < 1e-11 * jk.re.abs(), "task {k} value vs reference");
            assert_close(&format!("task {k} dJ/dθ (task input, own cost)"), &[per[k].gradient.dot(&dth)], &[jk.eps]);
            total += jk * 0.5;
        }
        assert!((total.re - j).abs() < 1e-11 * j.abs());
        assert_close("multi-task dJ/dθ (task inputs)", &[g.dot(&dth)], &[total.eps]);
    }
    // The tasks' own costs are used: the shared one gives another value.
    let plain: Vec<TaskModel> = tasks
        .iter()
        .map(|t| TaskModel { cost: None, eta: t.eta.clone(), name: t.name.clone(), dynamics: t.dynamics })
        .collect();
    let (j_shared, ..) = multitask_value(&setting, &plain, &policy, false).unwrap();
    assert!((j_shared - j).abs() > 1e-6, "per-task costs ignored: {j_shared} vs {j}");
}

/// One output of a small GP case, its log-hyperparameters (with `active`, far enough out that
/// the curb on length scales and signal-to-noise ratio is active) and a curb.
fn curb_case(rng: &mut StdRng, active: bool) -> (GpCase, DVector<f64>, DVector<f64>, Curb) {
    let c = gp_case(rng, 15, 3, 1);
    let y = c.y.column(0).into_owned();
    let h = if active { DVector::from_vec(vec![3.0, -2.5, 0.1, 2.0, -6.0]) } else { c.h.column(0).into_owned() };
    let curb = Curb { snr: 500.0, ls: 100.0, std: DVector::from_vec(vec![0.6, 0.5, 0.7]) };
    (c, y, h, curb)
}

#[test]
fn nlml_gradient_with_and_without_curb() {
    let mut rng = StdRng::seed_from_u64(9);
    for active in [false, true] {
        let (c, y, h, curb) = curb_case(&mut rng, active);
        let (_, g) = nlml(&c.x, &y, &h).unwrap();
        let (_, gc) = nlml_with_curb(&c.x, &y, &h, &curb).unwrap();
        for _ in 0..3 {
            let dh = rvec(&mut rng, 5, 1.0);
            let xd = c.x.map(Dual64::from);
            let yd = y.map(Dual64::from);
            let f = nlml_generic(&xd, &yd, &dual_v(&h, &dh), None).unwrap();
            let fc = nlml_generic(&xd, &yd, &dual_v(&h, &dh), Some(&curb)).unwrap();
            assert_close("nlml gradient", &[g.dot(&dh)], &[f.eps]);
            assert_close(&format!("nlml + curb gradient (active {active})"), &[gc.dot(&dh)], &[fc.eps]);
        }
    }
}

#[test]
fn fitc_nlml_gradient_wrt_the_inducing_inputs() {
    let mut rng = StdRng::seed_from_u64(21);
    // The second size takes the large-matrix (faer) path.
    for (n, m, d, e, trials) in [(25, 6, 3, 2, 3), (200, 160, 2, 1, 1)] {
        let mut c = gp_case(&mut rng, n, d, e);
        if m > 100 {
            // Short length scales keep K_uu of many inducing inputs well conditioned.
            c.h.rows_mut(0, d).fill(0.2f64.ln());
        }
        let xu = rmat(&mut rng, m, d, 1.0);
        let (_, g) = fitc_nlml(&c.x, &c.y, &xu, &c.h, "fitc").unwrap();
        for _ in 0..trials {
            let dxu = rmat(&mut rng, m, d, 1.0);
            let xud = DMatrix::from_fn(m, d, |i, k| Dual64::new(xu[(i, k)], dxu[(i, k)]));
            let (xd, yd, hd) = (c.x.map(Dual64::from), c.y.map(Dual64::from), c.h.map(Dual64::from));
            let f = fitc_nlml_generic(&xd, &yd, &xud, &hd, "fitc").unwrap();
            assert_close(&format!("FITC NLML gradient (n {n}, m {m})"), &[g.dot(&dxu)], &[f.eps]);
        }
    }
}

#[test]
fn augmented_saturating_cost_derivatives() {
    let mut rng = StdRng::seed_from_u64(10);
    // cart-pole tip: z = [x, ẋ, θ̇, θ, sin θ, cos θ]; tip = (x + l sin θ, −l cos θ), target (0, l)
    let l = 0.5;
    let c = DMatrix::from_row_slice(2, 6, &[1.0, 0.0, 0.0, 0.0, l, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -l]);
    let target = DVector::from_vec(vec![0.0, 0.0, 0.0, 0.0, 0.0, -1.0]);
    let cost = AugmentedSaturatingCost {
        angles: vec![3],
        inner: SaturatingCost::new(c.transpose() * &c, 0.25, target).unwrap(),
    };
    assert_eq!(cost.state_dim(), 4);
    for _ in 0..4 {
        let m = rvec(&mut rng, 4, 1.5);
        let s = rcov(&mut rng, 4, 0.1);
        let e = cost.expected(&m, &s).unwrap();
        let dm = rvec(&mut rng, 4, 1.0);
        let ds = rsym(&mut rng, 4, 1.0);
        let dual = augmented_cost(
            &[3],
            &cost.inner.w.map(Dual64::from),
            &cost.inner.z.map(Dual64::from),
            &dual_v(&m, &dm),
            &dual_m(&s, &ds),
        )
        .unwrap();
        assert!((dual.re - e.value).abs() < 1e-12);
        assert_close("augmented cost", &[e.d_m.dot(&dm) + e.d_s.component_mul(&ds).sum()], &[dual.eps]);
    }
    // upright with no spread costs nothing; hanging down costs almost 1
    let up = DVector::from_vec(vec![0.0, 0.0, 0.0, std::f64::consts::PI]);
    assert!(cost.instant(&up) < 1e-12);
    assert!(cost.instant(&DVector::zeros(4)) > 0.99);
}

#[test]
fn nlml_hessian_with_and_without_an_active_curb() {
    use mtpilco_core::gp::nlml_with_curb_hessian;
    use num_dual::HyperDual64;
    let mut rng = StdRng::seed_from_u64(19);
    for active in [false, true] {
        let (c, y, h, curb) = curb_case(&mut rng, active);
        let (f, g, hess) = nlml_with_curb_hessian(&c.x, &y, &h, &curb).unwrap();
        let (f1, g1) = nlml_with_curb(&c.x, &y, &h, &curb).unwrap();
        assert_close("nlml with Hessian: value", &[f], &[f1]);
        assert_close("nlml with Hessian: gradient", g.as_slice(), g1.as_slice());
        assert!((&hess - hess.transpose()).abs().max() == 0.0, "the Hessian is symmetric");
        for _ in 0..3 {
            let (u, v) = (rvec(&mut rng, 5, 1.0), rvec(&mut rng, 5, 1.0));
            let hd = DVector::from_fn(5, |i, _| HyperDual64::new(h[i], u[i], v[i], 0.0));
            let fd = nlml_generic(&c.x.map(HyperDual64::from), &y.map(HyperDual64::from), &hd, Some(&curb)).unwrap();
            assert_close(&format!("nlml + curb Hessian (active {active})"), &[u.dot(&(&hess * &v))], &[fd.eps1eps2]);
        }
    }
}
