//! The FITC negative log marginal likelihood of all outputs as a function of the shared
//! inducing inputs, and its analytic gradient: what the original optimizes to place the
//! inducing inputs once the hyperparameters are trained (its `fitc.m`).
//!
//! With Q = K_fu K_uu⁻¹ K_uf and Λ = diag(k_ff − Q_ff) + sn², each output contributes
//! ½ yᵀ(Q + Λ)⁻¹y + ½ log|Q + Λ| + ½ n log 2π, computed through V = L_uu⁻¹ K_uf and
//! A = I + V Λ⁻¹ Vᵀ (the better-conditioned form).

use super::kernel::{SeHyper, se_kernel};
use crate::error::{Error, Result};
use crate::math::linalg::{cholesky_jitter, lower_inverse, mul, mul_tr, tr_mul};
use crate::math::scalar::{Scalar, c};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

/// Jitter on K_uu relative to the signal variance, shared by training and prediction so that
/// the model predicts with the inducing inputs its training scored.
pub const INDUCING_JITTER: f64 = 1e-8;

fn ln_2pi() -> f64 {
    (2.0 * std::f64::consts::PI).ln()
}

/// K_uu with its jitter for one output.
pub(super) fn kuu_jittered<T: Scalar>(xu: &DMatrix<T>, h: &SeHyper<T>) -> DMatrix<T> {
    let mut kuu = se_kernel(xu, xu, &h.inv_ell2, h.sf2);
    for i in 0..xu.nrows() {
        kuu[(i, i)] += h.sf2 * c::<T>(INDUCING_JITTER);
    }
    kuu
}

fn singular(name: &str, a: usize, what: &str) -> Error {
    Error::Singular { what: format!("{name}: output {a}: {what}") }
}

/// Generic forward code: the FITC NLML summed over the outputs (columns of `y`), with inducing
/// inputs `xu` (m×D) and log-hyperparameters ((D+2)×E).
pub fn fitc_nlml_generic<T: Scalar>(
    x: &DMatrix<T>,
    y: &DMatrix<T>,
    xu: &DMatrix<T>,
    loghyp: &DMatrix<T>,
    name: &str,
) -> Result<T> {
    let (n, m) = (x.nrows(), xu.nrows());
    let mut total = T::zero();
    for a in 0..y.ncols() {
        let h = SeHyper::from_log(loghyp, a);
        let luu = cholesky_jitter(&kuu_jittered(xu, &h), name, a)?;
        let ku = se_kernel(xu, x, &h.inv_ell2, h.sf2);
        let v = luu.l().solve_lower_triangular(&ku).ok_or_else(|| singular(name, a, "K_uu"))?;
        let g = DVector::from_fn(n, |i, _| h.sf2 + h.sn2 - v.column(i).norm_squared());
        let vg = DMatrix::from_fn(m, n, |r, i| v[(r, i)] / g[i]);
        let lu = cholesky_jitter(&(DMatrix::identity(m, m) + &vg * v.transpose()), name, a)?;
        let ya = y.column(a);
        let be = lu.l().solve_lower_triangular(&(&vg * ya)).ok_or_else(|| singular(name, a, "A"))?;
        let mut f = c::<T>(0.5 * n as f64 * ln_2pi()) - be.norm_squared() * c::<T>(0.5);
        for i in 0..m {
            f += lu.l_dirty()[(i, i)].ln();
        }
        for i in 0..n {
            f += (g[i].ln() + ya[i] * ya[i] / g[i]) * c::<T>(0.5);
        }
        total += f;
    }
    Ok(total)
}

/// One output's NLML and its gradient w.r.t. the inducing inputs (m×D).
fn output_nlml(
    x: &DMatrix<f64>,
    y: &DVector<f64>,
    xu: &DMatrix<f64>,
    h: &SeHyper<f64>,
    name: &str,
    a: usize,
) -> Result<(f64, DMatrix<f64>)> {
    let (n, m, d) = (x.nrows(), xu.nrows(), x.ncols());
    let kuu = kuu_jittered(xu, h);
    let luu_inv = lower_inverse(&cholesky_jitter(&kuu, name, a)?.unpack());
    let ku = se_kernel(xu, x, &h.inv_ell2, h.sf2);
    let v = mul(&luu_inv, &ku);
    let g = DVector::from_fn(n, |i, _| h.sf2 + h.sn2 - v.column(i).norm_squared());
    let vg = DMatrix::from_fn(m, n, |r, i| v[(r, i)] / g[i]);
    let lu = cholesky_jitter(&(DMatrix::identity(m, m) + mul_tr(&vg, &v)), name, a)?.unpack();
    let lu_inv = lower_inverse(&lu);
    let be = &lu_inv * (&vg * y);
    let f = 0.5 * n as f64 * ln_2pi() - 0.5 * be.norm_squared()
        + lu.diagonal().iter().map(|v| v.ln()).sum::<f64>()
        + 0.5 * (0..n).map(|i| g[i].ln() + y[i] * y[i] / g[i]).sum::<f64>();

    // Adjoints of K_uf and K_uu (the form of GPML's infFITC, whose hyperparameter derivative
    // is linear in dK_uf and dK_uu): al = (Q + Λ)⁻¹y, B = K_uu⁻¹K_uf, W = A^(−½) V Λ⁻¹.
    let t = lu_inv.tr_mul(&be);
    let vt = v.tr_mul(&t);
    let al = DVector::from_fn(n, |i, _| (y[i] - vt[i]) / g[i]);
    let b = tr_mul(&luu_inv, &v);
    let w = &b * &al;
    let big_w = mul(&lu_inv, &vg);
    let cvec = DVector::from_fn(n, |i, _| al[i] * al[i] + big_w.column(i).norm_squared());
    let mm = mul(&mul_tr(&b, &big_w), &big_w);
    let bc = DMatrix::from_fn(m, n, |r, i| b[(r, i)] * cvec[i]);
    let bc_mm = bc - mm;
    let g_u = &bc_mm - &w * al.transpose();
    let g_uu = (&w * w.transpose() - mul_tr(&bc_mm, &b)) * 0.5;

    // d k(u_j, z)/d u_jk = −k(u_j, z)(u_jk − z_k)/ℓ_k², for z a data point or another u.
    let h_u = g_u.component_mul(&ku);
    let mut s_uu = (&g_uu + g_uu.transpose()).component_mul(&kuu);
    s_uu.fill_diagonal(0.0);
    let (hx, sx) = (&h_u * x, &s_uu * xu);
    let (rh, rs) = (h_u.column_sum(), s_uu.column_sum());
    let grad = DMatrix::from_fn(m, d, |j, k| -h.inv_ell2[k] * (xu[(j, k)] * (rh[j] + rs[j]) - hx[(j, k)] - sx[(j, k)]));
    Ok((f, grad))
}

/// The FITC NLML summed over the outputs and its gradient w.r.t. the shared inducing inputs.
pub fn fitc_nlml(
    x: &DMatrix<f64>,
    y: &DMatrix<f64>,
    xu: &DMatrix<f64>,
    loghyp: &DMatrix<f64>,
    name: &str,
) -> Result<(f64, DMatrix<f64>)> {
    let parts: Vec<(f64, DMatrix<f64>)> = (0..y.ncols())
        .into_par_iter()
        .map(|a| output_nlml(x, &y.column(a).into_owned(), xu, &SeHyper::from_log(loghyp, a), name, a))
        .collect::<Result<_>>()?;
    let mut grad = DMatrix::zeros(xu.nrows(), xu.ncols());
    let mut f = 0.0;
    for (fa, ga) in parts {
        f += fa;
        grad += ga;
    }
    Ok((f, grad))
}
