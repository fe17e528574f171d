//! The derivative checker for components written outside core: a component's analytic
//! derivatives against the same forward code evaluated with dual numbers (`num_dual::Dual64`),
//! along random directions. It is how every derivative of the project is checked; a plugin's
//! test calls [`check_cost`] or [`check_policy`] with its forward code written once, generic
//! over [`crate::math::scalar::Scalar`], and evaluated here with `Dual64`.
//!
//! A dual check proves the derivatives of the forward code; it cannot see forward code that
//! computes the moments of the wrong function. [`monte_carlo_cost`] and
//! [`monte_carlo_policy`] check the moments themselves against samples of the component's
//! own pointwise function (`instant`, `act`) at a Gaussian input.

use crate::cost::Cost;
use crate::error::{Error, Result};
use crate::math::moments::Moments;
use crate::math::stats::mean_and_variance;
use crate::policy::Policy;
use nalgebra::{DMatrix, DVector};
use num_dual::Dual64;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// Largest relative difference between an analytic and a dual-number derivative that passes:
/// the two differ by rounding only (the project's own checks see 1e-12 to 1e-10).
pub const TOLERANCE: f64 = 1e-8;

/// Refuses `analytic` unless it equals `dual` within [`TOLERANCE`] relative to the larger of
/// 1 and the dual derivative's size; the error names `what` and the worst entry.
pub fn compare(what: &str, analytic: &[f64], dual: &[f64]) -> Result<()> {
    if analytic.len() != dual.len() {
        return Err(mismatch(what, format!("{} analytic entries, {} dual", analytic.len(), dual.len())));
    }
    let scale = dual.iter().fold(1.0f64, |a, v| a.max(v.abs()));
    let worst = analytic
        .iter()
        .zip(dual)
        .enumerate()
        .map(|(i, (a, d))| (i, (a - d).abs() / scale))
        .fold((0, 0.0f64), |best, (i, e)| if e > best.1 || e.is_nan() { (i, e) } else { best });
    if worst.1 <= TOLERANCE {
        Ok(())
    } else {
        let i = worst.0;
        Err(mismatch(
            what,
            format!("entry {i}: analytic {} against dual {} (relative {:.2e})", analytic[i], dual[i], worst.1),
        ))
    }
}

fn mismatch(what: &str, reason: String) -> Error {
    Error::Invalid { what: format!("derivative check of {what}"), reason }
}

fn random_vector(rng: &mut StdRng, n: usize) -> DVector<f64> {
    DVector::from_fn(n, |_, _| 2.0 * rng.random::<f64>() - 1.0)
}

/// A random symmetric direction for a covariance.
fn random_symmetric(rng: &mut StdRng, n: usize) -> DMatrix<f64> {
    let a = DMatrix::from_fn(n, n, |_, _| 2.0 * rng.random::<f64>() - 1.0);
    (&a + a.transpose()) * 0.5
}

fn dual_vector(x: &DVector<f64>, dx: &DVector<f64>) -> DVector<Dual64> {
    DVector::from_fn(x.len(), |i, _| Dual64::new(x[i], dx[i]))
}

fn dual_matrix(x: &DMatrix<f64>, dx: &DMatrix<f64>) -> DMatrix<Dual64> {
    DMatrix::from_fn(x.nrows(), x.ncols(), |i, j| Dual64::new(x[(i, j)], dx[(i, j)]))
}

/// Checks a cost's expected value and its derivatives (`d_m`, `d_s`) at N(m, s) along
/// `directions` random directions (seeded by `seed`) against `forward`: the same expected cost
/// computed with dual numbers.
pub fn check_cost(
    cost: &dyn Cost,
    forward: impl Fn(&DVector<Dual64>, &DMatrix<Dual64>) -> Result<Dual64>,
    m: &DVector<f64>,
    s: &DMatrix<f64>,
    directions: usize,
    seed: u64,
) -> Result<()> {
    let mut rng = StdRng::seed_from_u64(seed);
    let e = cost.expected(m, s)?;
    for k in 0..directions {
        let (dm, ds) = (random_vector(&mut rng, m.len()), random_symmetric(&mut rng, m.len()));
        let dual = forward(&dual_vector(m, &dm), &dual_matrix(s, &ds))?;
        compare(&format!("the cost's value (direction {k})"), &[e.value], &[dual.re])?;
        let analytic = e.d_m.dot(&dm) + e.d_s.component_mul(&ds).sum();
        compare(&format!("the cost's d_m, d_s (direction {k})"), &[analytic], &[dual.eps])?;
    }
    Ok(())
}

/// Checks a policy's output moments at N(m, s), their Jacobians with respect to m, s and the
/// parameters θ, and its adjoint product (`param_vjp`), along `directions` random directions,
/// against `forward(m, s, θ)`: the same moments computed with dual numbers.
pub fn check_policy(
    policy: &dyn Policy,
    forward: impl Fn(&DVector<Dual64>, &DMatrix<Dual64>, &DVector<Dual64>) -> Result<Moments<Dual64>>,
    m: &DVector<f64>,
    s: &DMatrix<f64>,
    directions: usize,
    seed: u64,
) -> Result<()> {
    let mut rng = StdRng::seed_from_u64(seed);
    let out = policy.moments(m, s, true)?;
    let p = out
        .params
        .as_ref()
        .ok_or_else(|| mismatch("the policy", "moments(.., true) gave no parameter Jacobians".into()))?;
    let theta = policy.params();
    let j = &out.input;
    let flat = |v: &DMatrix<f64>| DVector::from_column_slice(v.as_slice());
    for k in 0..directions {
        let (dm, ds, dth) = (
            random_vector(&mut rng, m.len()),
            random_symmetric(&mut rng, m.len()),
            random_vector(&mut rng, theta.len()),
        );
        let want = forward(&dual_vector(m, &dm), &dual_matrix(s, &ds), &dual_vector(&theta, &dth))?;
        let along = |jm: &DMatrix<f64>, js: &DMatrix<f64>, jp: &DMatrix<f64>| jm * &dm + js * flat(&ds) + jp * &dth;
        let re = |v: &[Dual64]| v.iter().map(|x| x.re).collect::<Vec<_>>();
        let eps = |v: &[Dual64]| v.iter().map(|x| x.eps).collect::<Vec<_>>();
        compare("the policy's mean", out.moments.mean.as_slice(), &re(want.mean.as_slice()))?;
        compare("the policy's covariance", out.moments.cov.as_slice(), &re(want.cov.as_slice()))?;
        compare("the policy's input-output covariance", out.moments.cross.as_slice(), &re(want.cross.as_slice()))?;
        let tag = |what: &str| format!("the policy's {what} (direction {k})");
        compare(&tag("mean Jacobians"), along(&j.mean_m, &j.mean_s, &p.mean_p).as_slice(), &eps(want.mean.as_slice()))?;
        compare(
            &tag("covariance Jacobians"),
            along(&j.cov_m, &j.cov_s, &p.cov_p).as_slice(),
            &eps(want.cov.as_slice()),
        )?;
        compare(
            &tag("input-output covariance Jacobians"),
            along(&j.cross_m, &j.cross_s, &p.cross_p).as_slice(),
            &eps(want.cross.as_slice()),
        )?;
        // The adjoint product is what the objective's gradient uses: barᵀ J_θ.
        let (f, d) = (out.moments.mean.len(), m.len());
        let bar = Moments {
            mean: random_vector(&mut rng, f),
            cov: random_symmetric(&mut rng, f),
            cross: DMatrix::from_fn(d, f, |_, _| 2.0 * rng.random::<f64>() - 1.0),
        };
        let vjp = policy.param_vjp(m, s, &bar)?;
        let dense = p.mean_p.tr_mul(&bar.mean) + p.cov_p.tr_mul(&flat(&bar.cov)) + p.cross_p.tr_mul(&flat(&bar.cross));
        compare(&tag("adjoint product param_vjp"), vjp.as_slice(), dense.as_slice())?;
    }
    Ok(())
}

/// Standard errors a sampled moment may differ from the analytic one before the Monte Carlo
/// checks refuse it: 4, a false alarm about once in 16 000 compared numbers.
pub const MC_STANDARD_ERRORS: f64 = 4.0;

/// `samples` draws of N(m, s), seeded by `seed` (s must be positive definite).
fn gaussian_draws(
    what: &str,
    m: &DVector<f64>,
    s: &DMatrix<f64>,
    samples: usize,
    seed: u64,
) -> Result<Vec<DVector<f64>>> {
    if samples < 2 {
        return Err(mismatch(what, format!("{samples} samples: a standard error needs at least 2")));
    }
    let chol =
        s.clone().cholesky().ok_or_else(|| mismatch(what, "the input covariance is not positive definite".into()))?;
    let l = chol.l();
    let mut rng = StdRng::seed_from_u64(seed);
    Ok((0..samples)
        .map(|_| m + &l * DVector::from_fn(m.len(), |_, _| crate::system::standard_normal(&mut rng)))
        .collect())
}

/// Refuses `analytic` unless it is within MC_STANDARD_ERRORS standard errors `se` (plus
/// `slack`) of the sampled value; names `what`.
fn within(what: &str, analytic: f64, sampled: f64, se: f64, slack: f64) -> Result<()> {
    let allowed = MC_STANDARD_ERRORS * se + slack;
    if (analytic - sampled).abs() <= allowed {
        Ok(())
    } else {
        Err(Error::Invalid {
            what: format!("Monte Carlo check of {what}"),
            reason: format!(
                "analytic {analytic} against sampled {sampled} (allowed ±{allowed:.3e}, standard error {se:.3e})"
            ),
        })
    }
}

/// Checks a cost's expected value at N(m, s) against the mean of its `instant` cost over
/// `samples` draws (seeded by `seed`), within [`MC_STANDARD_ERRORS`] standard errors.
pub fn monte_carlo_cost(cost: &dyn Cost, m: &DVector<f64>, s: &DMatrix<f64>, samples: usize, seed: u64) -> Result<()> {
    let values: Vec<f64> = gaussian_draws("the cost", m, s, samples, seed)?.iter().map(|x| cost.instant(x)).collect();
    let (mean, var) = mean_and_variance(&values);
    within("the cost's expected value", cost.expected(m, s)?.value, mean, (var / samples as f64).sqrt(), 0.0)
}

/// Checks a policy's output mean, variances and input–output covariances at N(m, s) against
/// `samples` draws of its `act` (seeded by `seed`), each within [`MC_STANDARD_ERRORS`] standard
/// errors plus `approximation` times the sampled scale of that moment (the output's standard
/// deviation, variance, or the product of input and output standard deviations): 0 for
/// moments that are exact. PILCO's RBF policy treats its unsquashed output as Gaussian before
/// squashing it, exact only for a linear mean function; on a smooth one it passes at 0
/// (`core/tests/monte_carlo.rs`), and a policy whose approximation is coarser says how coarse.
pub fn monte_carlo_policy(
    policy: &dyn Policy,
    m: &DVector<f64>,
    s: &DMatrix<f64>,
    samples: usize,
    approximation: f64,
    seed: u64,
) -> Result<()> {
    let xs = gaussian_draws("the policy", m, s, samples, seed)?;
    let us: Vec<DVector<f64>> = xs.iter().map(|x| policy.act(x)).collect();
    let n = samples as f64;
    let out = policy.moments(m, s, false)?.moments;
    // The analytic cov(x, u) from the stored s⁻¹ cov(x, u).
    let cross = s * &out.cross;
    for a in 0..out.mean.len() {
        let u: Vec<f64> = us.iter().map(|u| u[a]).collect();
        let (mean, var) = mean_and_variance(&u);
        let dev: Vec<f64> = u.iter().map(|v| v - mean).collect();
        let m4 = dev.iter().map(|d| d.powi(4)).sum::<f64>() / n;
        let sd = var.sqrt();
        within(&format!("the policy's mean of output {a}"), out.mean[a], mean, sd / n.sqrt(), approximation * sd)?;
        let se_var = ((m4 - var * var).max(0.0) / n).sqrt();
        within(&format!("the policy's variance of output {a}"), out.cov[(a, a)], var, se_var, approximation * var)?;
        for i in 0..m.len() {
            let products: Vec<f64> = xs.iter().zip(&dev).map(|(x, d)| (x[i] - m[i]) * d).collect();
            let (c, spread) = mean_and_variance(&products);
            let se = (spread / n).sqrt();
            let scale = (s[(i, i)] * var).sqrt();
            within(
                &format!("the policy's covariance of input {i} and output {a}"),
                cross[(i, a)],
                c,
                se,
                approximation * scale,
            )?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wrong_derivative_is_refused_by_name() {
        assert!(compare("x", &[1.0, 2.0], &[1.0, 2.0 + 1e-12]).is_ok());
        let e = compare("the widget", &[1.0, 2.0], &[1.0, 2.1]).unwrap_err().to_string();
        assert!(e.contains("the widget") && e.contains("entry 1"), "{e}");
        assert!(compare("y", &[f64::NAN], &[1.0]).is_err());
    }

    #[test]
    fn monte_carlo_checks_pass_exact_moments_and_refuse_wrong_ones() {
        use crate::cost::SaturatingCost;
        let (m, s) = (DVector::from_vec(vec![0.3, -0.2]), DMatrix::from_row_slice(2, 2, &[0.2, 0.05, 0.05, 0.1]));
        let cost = SaturatingCost::new(DMatrix::identity(2, 2), 0.5, DVector::zeros(2)).unwrap();
        monte_carlo_cost(&cost, &m, &s, 20_000, 1).unwrap();
        // The expectation of another cost (twice as wide) is refused, naming what.
        let wider = SaturatingCost::new(DMatrix::identity(2, 2), 1.0, DVector::zeros(2)).unwrap();
        struct Mislabelled<'a>(&'a SaturatingCost, &'a SaturatingCost);
        impl Cost for Mislabelled<'_> {
            fn state_dim(&self) -> usize {
                2
            }
            fn expected(&self, m: &DVector<f64>, s: &DMatrix<f64>) -> Result<crate::cost::ExpectedCost> {
                self.1.expected(m, s)
            }
            fn instant(&self, x: &DVector<f64>) -> f64 {
                self.0.instant(x)
            }
        }
        let e = monte_carlo_cost(&Mislabelled(&cost, &wider), &m, &s, 20_000, 1).unwrap_err().to_string();
        assert!(e.contains("expected value"), "{e}");
    }
}
