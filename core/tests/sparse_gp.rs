//! The sparse (FITC) dynamics model: identical to the full GP when the inducing inputs are the
//! training inputs, close to it with fewer, and its moment matching agrees with Monte Carlo.

use mtpilco_core::gp::{
    GpPosterior, SparseGpModel, SparseOptions, TrainOptions, Variant, farthest_points, fitc_nlml, place_inducing,
};
use mtpilco_core::system::standard_normal;
use nalgebra::{DMatrix, DVector};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

fn data(n: usize, seed: u64) -> (DMatrix<f64>, DMatrix<f64>) {
    let mut rng = StdRng::seed_from_u64(seed);
    let x = DMatrix::from_fn(n, 2, |_, _| 4.0 * rng.random::<f64>() - 2.0);
    let y = DMatrix::from_fn(n, 2, |i, a| {
        let f = if a == 0 { (1.2 * x[(i, 0)]).sin() + 0.3 * x[(i, 1)] } else { 0.4 * x[(i, 0)] * x[(i, 1)] };
        f + 0.02 * (2.0 * rng.random::<f64>() - 1.0)
    });
    (x, y)
}

fn hyp() -> DMatrix<f64> {
    DMatrix::from_column_slice(4, 2, &[0.0, 0.3, 0.1, -3.5, 0.2, 0.1, -0.3, -3.2])
}

#[test]
fn fitc_with_all_points_inducing_is_the_full_gp() {
    let (x, y) = data(40, 1);
    let full = GpPosterior::new(x.clone(), &y, hyp(), Variant::Full, "full").unwrap();
    let sparse = SparseGpModel::with_hyper(&x, &y, x.clone(), hyp(), "sparse").unwrap().posterior;
    let m = DVector::from_vec(vec![0.3, -0.4]);
    let s = DMatrix::from_row_slice(2, 2, &[0.05, 0.01, 0.01, 0.08]);
    let a = full.moments(&m, &s, false).unwrap();
    let b = sparse.moments(&m, &s, false).unwrap();
    let rel = |p: &[f64], q: &[f64]| {
        p.iter().zip(q).map(|(u, v)| (u - v).abs()).fold(0.0, f64::max)
            / q.iter().map(|v| v.abs()).fold(1e-12, f64::max)
    };
    assert!(rel(b.moments.mean.as_slice(), a.moments.mean.as_slice()) < 1e-6);
    assert!(rel(b.moments.cov.as_slice(), a.moments.cov.as_slice()) < 1e-6);
    assert!(rel(b.moments.cross.as_slice(), a.moments.cross.as_slice()) < 1e-6);
    assert!(rel(b.input.cov_s.as_slice(), a.input.cov_s.as_slice()) < 1e-5);
}

#[test]
fn fitc_with_fewer_inducing_points_stays_close_to_the_full_gp() {
    let (x, y) = data(400, 2);
    let opts =
        SparseOptions { inducing: 60, train: TrainOptions { max_iters: 80, ..Default::default() }, inducing_iters: 0 };
    let sparse = SparseGpModel::fit(x.clone(), &y, &opts, "sparse", None).unwrap().posterior;
    assert_eq!(sparse.inputs.nrows(), 60);
    let full = GpPosterior::new(x, &y, sparse.loghyp.clone(), Variant::Full, "full").unwrap();
    let worst = worst_mean_error(&full, &sparse);
    assert!(worst < 0.2, "sparse mean off by {worst} predictive standard deviations");
}

/// Largest distance of the sparse model's predicted means from the full GP's, in predictive
/// standard deviations, along a line through the data.
fn worst_mean_error(full: &GpPosterior, sparse: &GpPosterior) -> f64 {
    let mut worst = 0.0f64;
    for i in 0..20 {
        let m = DVector::from_vec(vec![-1.5 + 0.15 * i as f64, 0.5 - 0.05 * i as f64]);
        let s = DMatrix::from_row_slice(2, 2, &[0.04, 0.0, 0.0, 0.04]);
        let (a, b) = (full.moments(&m, &s, false).unwrap().moments, sparse.moments(&m, &s, false).unwrap().moments);
        for k in 0..2 {
            worst = worst.max((a.mean[k] - b.mean[k]).abs() / a.cov[(k, k)].sqrt());
        }
    }
    worst
}

#[test]
fn placing_the_inducing_inputs_lowers_the_fitc_likelihood_and_the_error_to_the_full_gp() {
    let (x, y) = data(300, 5);
    let xu0 = DMatrix::from_fn(12, 2, |i, k| x[(farthest_points(&x, 12)[i], k)]);
    let (before, _) = fitc_nlml(&x, &y, &xu0, &hyp(), "sparse").unwrap();
    let xu = place_inducing(&x, &y, xu0.clone(), &hyp(), 200, "sparse").unwrap();
    let (after, _) = fitc_nlml(&x, &y, &xu, &hyp(), "sparse").unwrap();
    let full = GpPosterior::new(x.clone(), &y, hyp(), Variant::Full, "full").unwrap();
    let fixed = SparseGpModel::with_hyper(&x, &y, xu0, hyp(), "sparse").unwrap().posterior;
    let placed = SparseGpModel::with_hyper(&x, &y, xu, hyp(), "sparse").unwrap().posterior;
    let (e0, e1) = (worst_mean_error(&full, &fixed), worst_mean_error(&full, &placed));
    println!("FITC NLML {before:.2} -> {after:.2}; worst mean error {e0:.3} -> {e1:.3} sd");
    assert!(after < before - 1.0, "NLML {before} -> {after}");
    assert!(e1 < e0, "mean error to the full GP {e0} -> {e1}");
}

#[test]
fn farthest_points_spread_over_the_inputs() {
    let x = DMatrix::from_fn(100, 1, |i, _| i as f64);
    let idx = farthest_points(&x, 3);
    let mut v: Vec<f64> = idx.iter().map(|&i| x[(i, 0)]).collect();
    v.sort_by(f64::total_cmp);
    assert_eq!((v[0], v[2]), (0.0, 99.0));
    assert!((v[1] - 49.5).abs() <= 1.0, "middle point {}", v[1]);
}

#[test]
fn sparse_moment_matching_agrees_with_monte_carlo() {
    let (x, y) = data(300, 3);
    let sparse = SparseGpModel::with_hyper(&x, &y, DMatrix::from_fn(40, 2, |i, k| x[(7 * i, k)]), hyp(), "sparse")
        .unwrap()
        .posterior;
    let m = DVector::from_vec(vec![0.2, 0.1]);
    let s = DMatrix::from_row_slice(2, 2, &[0.09, 0.02, 0.02, 0.04]);
    let exact = sparse.moments(&m, &s, false).unwrap().moments;
    let chol = s.clone().cholesky().unwrap().l();
    let mut rng = StdRng::seed_from_u64(4);
    let k = 100_000;
    let normal = standard_normal;
    // f(x) = μ(x) + ε, ε ~ N(0, σ²(x)): sample both.
    let (mut sum, mut sum2) = (DVector::zeros(2), DMatrix::zeros(2, 2));
    let mut samples = Vec::with_capacity(k);
    for _ in 0..k {
        let xs = &m + &chol * DVector::from_fn(2, |_, _| normal(&mut rng));
        let (mu, v) = sparse.predict(&xs);
        let f = DVector::from_fn(2, |a, _| mu[a] + v[a].sqrt() * normal(&mut rng));
        sum += &f;
        sum2 += &f * f.transpose();
        samples.push(f);
    }
    let kf = k as f64;
    let mean = &sum / kf;
    let cov = &sum2 / kf - &mean * mean.transpose();
    for a in 0..2 {
        let se = (cov[(a, a)] / kf).sqrt();
        assert!(
            (mean[a] - exact.mean[a]).abs() < 3.0 * se,
            "mean {a}: MC {} vs {} (se {se:e})",
            mean[a],
            exact.mean[a]
        );
        let m4: f64 = samples.iter().map(|f| (f[a] - mean[a]).powi(4)).sum::<f64>() / kf;
        let se_var = ((m4 - cov[(a, a)].powi(2)) / kf).sqrt();
        assert!(
            (cov[(a, a)] - exact.cov[(a, a)]).abs() < 3.0 * se_var,
            "var {a}: MC {} vs {} (se {se_var:e})",
            cov[(a, a)],
            exact.cov[(a, a)]
        );
    }
}
