//! Exact moment matching through a GP at a Gaussian input N(m, s): the generic forward code.
//!
//! This is the specification that the analytic derivatives in [`super::uncertain_jac`] are
//! tested against (with dual numbers). Two variants, as in the original PILCO:
//! [`Variant::Full`] is the predictive distribution of the latent function including the model
//! uncertainty (`gp0`, used for the dynamics), [`Variant::MeanOnly`] the distribution of the
//! posterior mean only (`gp2`, used by the RBF policy, with 1e-6 added to each variance).

use super::kernel::{SeHyper, se_kernel};
use crate::error::Result;
use crate::math::linalg::{cholesky_jitter, inverse};
use crate::math::moments::Moments;
use crate::math::scalar::{Scalar, c};
use nalgebra::{DMatrix, DVector};

/// Which predictive distribution the moment matching returns.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variant {
    /// Latent-function moments with model uncertainty (dynamics).
    Full,
    /// Moments of the posterior mean only (RBF policy); variances get [`MEAN_ONLY_JITTER`].
    MeanOnly,
}

/// Added to each output variance by the mean-only variant, as the original does.
pub const MEAN_ONLY_JITTER: f64 = 1e-6;

/// Moments of a GP's output at x ~ N(m, s). `inputs` n×D, `targets` n×E, `loghyp` (D+2)×E.
/// The training solve is done here, so derivatives with respect to the training set and the
/// hyperparameters come out of the same code.
pub fn uncertain_moments<T: Scalar>(
    inputs: &DMatrix<T>,
    targets: &DMatrix<T>,
    loghyp: &DMatrix<T>,
    m: &DVector<T>,
    s: &DMatrix<T>,
    variant: Variant,
) -> Result<Moments<T>> {
    let (n, d) = inputs.shape();
    let e = targets.ncols();
    let hyp: Vec<SeHyper<T>> = (0..e).map(|a| SeHyper::from_log(loghyp, a)).collect();
    let mut beta = DMatrix::<T>::zeros(n, e);
    let mut kinv = Vec::with_capacity(e);
    for (a, h) in hyp.iter().enumerate() {
        let mut k = se_kernel(inputs, inputs, &h.inv_ell2, h.sf2);
        for i in 0..n {
            k[(i, i)] += h.sn2;
        }
        let ch = cholesky_jitter(&k, "uncertain_moments", a)?;
        beta.set_column(a, &ch.solve(&targets.column(a).into_owned()));
        if variant == Variant::Full {
            kinv.push(ch.inverse());
        }
    }
    let nu = DMatrix::from_fn(n, d, |i, k| inputs[(i, k)] - m[k]);
    let eye = DMatrix::<T>::identity(d, d);

    let mut mean = DVector::<T>::zeros(e);
    let mut cross = DMatrix::<T>::zeros(d, e);
    for (a, h) in hyp.iter().enumerate() {
        let lam = DMatrix::from_diagonal(&h.inv_ell2);
        let b = s * &lam + &eye;
        let a_mat = &lam * inverse(&b, "uncertain_moments: I + s Λ⁻¹")?;
        let cst = h.sf2 / b.determinant().sqrt();
        let mut g = DVector::<T>::zeros(d);
        for i in 0..n {
            let nui = nu.row(i).transpose();
            let q = cst * ((nui.transpose() * &a_mat * &nui)[(0, 0)] * c::<T>(-0.5)).exp();
            mean[a] += beta[(i, a)] * q;
            g += &nui * (beta[(i, a)] * q);
        }
        cross.set_column(a, &(&a_mat * g));
    }

    let mut cov = DMatrix::<T>::zeros(e, e);
    for a in 0..e {
        for b in 0..=a {
            let (ha, hb) = (&hyp[a], &hyp[b]);
            let lab = DMatrix::from_diagonal(&(&ha.inv_ell2 + &hb.inv_ell2));
            let r = s * &lab + &eye;
            let psi = inverse(&r, "uncertain_moments: I + s(Λa⁻¹+Λb⁻¹)")? * s;
            let det_r = r.determinant();
            let mut t = T::zero();
            for i in 0..n {
                let nui = nu.row(i).transpose();
                let za = nui.component_mul(&ha.inv_ell2);
                let ka = ha.sf2.ln() - (nui.dot(&za)) * c::<T>(0.5);
                for j in 0..n {
                    let nuj = nu.row(j).transpose();
                    let zb = nuj.component_mul(&hb.inv_ell2);
                    let kb = hb.sf2.ln() - (nuj.dot(&zb)) * c::<T>(0.5);
                    let z = &za + &zb;
                    let qij = (ka + kb + (z.transpose() * &psi * &z)[(0, 0)] * c::<T>(0.5)).exp() / det_r.sqrt();
                    let mut w = beta[(i, a)] * beta[(j, b)];
                    if variant == Variant::Full && a == b {
                        w -= kinv[a][(i, j)];
                    }
                    t += w * qij;
                }
            }
            let mut v = t - mean[a] * mean[b];
            if a == b {
                v += match variant {
                    Variant::Full => ha.sf2,
                    Variant::MeanOnly => c(MEAN_ONLY_JITTER),
                };
            }
            cov[(a, b)] = v;
            cov[(b, a)] = v;
        }
    }
    Ok(Moments { mean, cov, cross })
}
