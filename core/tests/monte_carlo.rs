//! Exact moment matching against Monte Carlo: the GP predictive distribution at a Gaussian
//! input (mean and covariance of f(x) with model uncertainty) and the cost expectation.

use mtpilco_core::cost::{Cost, SaturatingCost};
use mtpilco_core::gp::{GpPosterior, Variant};
use nalgebra::{DMatrix, DVector};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use mtpilco_core::system::standard_normal as normal;

fn sample(rng: &mut StdRng, m: &DVector<f64>, chol: &DMatrix<f64>) -> DVector<f64> {
    let z = DVector::from_fn(m.len(), |_, _| normal(rng));
    m + chol * z
}

#[test]
fn gp_moment_matching_agrees_with_monte_carlo() {
    let mut rng = StdRng::seed_from_u64(21);
    let (n, d, e) = (30, 2, 2);
    let x = DMatrix::from_fn(n, d, |_, _| 3.0 * rng.random::<f64>() - 1.5);
    let y = DMatrix::from_fn(n, e, |i, a| if a == 0 { x[(i, 0)].sin() } else { x[(i, 0)] * x[(i, 1)] });
    let h = DMatrix::from_column_slice(d + 2, e, &[-0.2, 0.1, 0.0, -3.0, 0.2, -0.1, 0.3, -2.5]);
    let gp = GpPosterior::new(x, &y, h, Variant::Full, "mc").unwrap();
    let m = DVector::from_vec(vec![0.3, -0.2]);
    let s = DMatrix::from_row_slice(2, 2, &[0.09, 0.02, 0.02, 0.04]);
    let exact = gp.moments(&m, &s, false).unwrap().moments;
    let chol = s.clone().cholesky().unwrap().l();
    let k = 200_000;
    // f(x) = μ(x) + ε(x), ε ~ N(0, σ²(x)) independent per output: E[f] = E[μ], cov =
    // cov(μ) + diag E[σ²]; cov(x, f) = cov(x, μ).
    let mut sum = DVector::zeros(e);
    let mut sum2 = DMatrix::zeros(e, e);
    let mut var = DVector::zeros(e);
    let mut sxf = DMatrix::zeros(d, e);
    let mut samples = Vec::with_capacity(k);
    for _ in 0..k {
        let xs = sample(&mut rng, &m, &chol);
        let (mu, v) = gp.predict(&xs);
        sum += &mu;
        sum2 += &mu * mu.transpose();
        var += v;
        sxf += (&xs - &m) * mu.transpose();
        samples.push(mu);
    }
    let kf = k as f64;
    let mean = &sum / kf;
    let cov = &sum2 / kf - &mean * mean.transpose() + DMatrix::from_diagonal(&(&var / kf));
    let cross = s.clone().try_inverse().unwrap() * (&sxf / kf);
    for a in 0..e {
        let se_mean = (cov[(a, a)] / kf).sqrt();
        assert!(
            (mean[a] - exact.mean[a]).abs() < 3.0 * se_mean,
            "mean {a}: MC {} vs exact {} (se {se_mean:e})",
            mean[a],
            exact.mean[a]
        );
        // standard error of a variance: sqrt((m4 − σ⁴)/k)
        let m4: f64 = samples.iter().map(|s| (s[a] - mean[a]).powi(4)).sum::<f64>() / kf;
        let vmu = cov[(a, a)] - var[a] / kf;
        let se_var = ((m4 - vmu * vmu) / kf).sqrt();
        assert!(
            (cov[(a, a)] - exact.cov[(a, a)]).abs() < 3.0 * se_var,
            "var {a}: MC {} vs exact {} (se {se_var:e})",
            cov[(a, a)],
            exact.cov[(a, a)]
        );
    }
    let rel = (&cross - &exact.cross).norm() / exact.cross.norm();
    assert!(rel < 0.02, "input-output covariance: relative difference {rel}");
}

#[test]
fn saturating_cost_expectation_agrees_with_monte_carlo() {
    let mut rng = StdRng::seed_from_u64(22);
    let cost = SaturatingCost::new(
        DMatrix::from_diagonal(&DVector::from_vec(vec![0.0, 0.0, 2.0, 4.0])),
        0.5,
        DVector::zeros(4),
    )
    .unwrap();
    let m = DVector::from_vec(vec![0.5, -0.1, 0.2, 0.15]);
    let s = DMatrix::from_fn(4, 4, |i, j| if i == j { 0.01 + 0.005 * i as f64 } else { 0.002 });
    let chol = s.clone().cholesky().unwrap().l();
    let (cm, _) = cost.moments_jac(&m, &s).unwrap();
    let k = 200_000;
    let vals: Vec<f64> = (0..k).map(|_| cost.instant(&sample(&mut rng, &m, &chol))).collect();
    let mean = vals.iter().sum::<f64>() / k as f64;
    let var = vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (k as f64 - 1.0);
    let se = (var / k as f64).sqrt();
    assert!((mean - cm.mean).abs() < 3.0 * se, "E[c]: MC {mean} vs exact {} (se {se:e})", cm.mean);
    let m4 = vals.iter().map(|v| (v - mean).powi(4)).sum::<f64>() / k as f64;
    let se_var = ((m4 - var * var) / k as f64).sqrt();
    assert!((var - cm.var).abs() < 3.0 * se_var, "Var[c]: MC {var} vs exact {} (se {se_var:e})", cm.var);
}

#[test]
fn the_rbf_policys_moments_agree_with_monte_carlo() {
    use mtpilco_core::check::monte_carlo_policy;
    use mtpilco_core::policy::{RbfPolicy, RbfPolicyData, Squash};
    // Centers on a 3×3 grid 1.5 apart, length scales about half that: a smooth mean function
    // (random centers closer than a length scale give pseudo-inputs so ill-conditioned that
    // the unsquashed output swings by tens within a standard deviation of the input).
    let mut rng = StdRng::seed_from_u64(23);
    let (n, d) = (9, 2);
    let policy = RbfPolicy::new(RbfPolicyData {
        log_ell: DMatrix::from_column_slice(d, 1, &[-0.3, -0.4]),
        centers: DMatrix::from_fn(n, d, |i, k| 1.5 * ((if k == 0 { i % 3 } else { i / 3 }) as f64 - 1.0)),
        targets: DMatrix::from_fn(n, 1, |_, _| 2.0 * rng.random::<f64>() - 1.0),
        u_max: DVector::from_element(1, 2.0),
        squash: Squash::Sin,
    })
    .unwrap();
    let m = DVector::from_vec(vec![0.2, -0.1]);
    // Gaussian inputs of standard deviation about 0.2 and 0.5 (the latter a third of the
    // grid's extent): the squashed Gaussian's moments are within the samples' standard errors.
    for scale in [1.0, 6.0] {
        let s = DMatrix::from_row_slice(2, 2, &[0.05, 0.01, 0.01, 0.03]) * scale;
        monte_carlo_policy(&policy, &m, &s, 50_000, 0.0, 5).unwrap_or_else(|e| panic!("input scale {scale}: {e}"));
    }
}
