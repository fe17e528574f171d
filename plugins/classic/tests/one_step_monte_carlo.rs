//! One propagation step (policy + GP dynamics, with sin/cos augmentation) against Monte Carlo
//! for the pendulum and the cart-pole: sample x_t, apply the policy, sample the GP's
//! prediction, and compare the mean and covariance of x_{t+1} with the moment-matched ones.
//!
//! Every stage of the step is exact for a Gaussian input, but the step as a whole treats
//! [x, u] as jointly Gaussian (as the original does) while u = u_max·sin(π̃(x)) is not: the
//! means agree within 3 standard errors, the covariances to within a few percent of their
//! scale (measured: up to 5.9% for the cart-pole's velocities, 1.3% for the pendulum), which
//! is the method's approximation, not sampling error. With a linear policy [x, u] is Gaussian
//! and every moment must agree to sampling error (3 standard errors), which is checked too.

use mtpilco_classic::{CartPoleScenario, Pendulum};
use mtpilco_core::gp::{GpModel, TrainOptions};
use mtpilco_core::model::data::{augment, policy_input, training_set};
use mtpilco_core::policy::{EtaScaling, LinearPolicy, Policy, RbfPolicy, RbfPolicyData, Squash, TaskParametrization};
use mtpilco_core::rollout::propagate::{GaussianState, StateLayout, propagate_step};
use mtpilco_core::system::{System, UniformRandomControls, standard_normal};
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand::rngs::StdRng;

fn check(
    layout: &StateLayout,
    model: &GpModel,
    policy: &dyn Policy,
    m: &DVector<f64>,
    s: &DMatrix<f64>,
    what: &str,
    cov_tol: f64,
) {
    let eta = DVector::from_element(1, 1.0);
    let control = |mm: &DVector<f64>, ss: &DMatrix<f64>| EtaScaling.moments(policy, &eta, mm, ss, false);
    let next = propagate_step(&GaussianState::fixed(m.clone(), s.clone(), 0), layout, &model.posterior, &control, &[])
        .unwrap();
    let d = m.len();
    let chol = s.clone().cholesky().unwrap().l();
    let mut rng = StdRng::seed_from_u64(77);
    let k = 200_000;
    let mut samples = Vec::with_capacity(k);
    for _ in 0..k {
        let x = m + &chol * DVector::from_fn(d, |_, _| standard_normal(&mut rng));
        let u = EtaScaling.act(policy, &eta, &policy_input(layout, &x));
        let z = augment(layout, &x);
        let mut input: Vec<f64> = layout.dynamics_inputs.iter().map(|&i| z[i]).collect();
        input.extend(u.iter());
        let (mu, var) = model.posterior.predict(&DVector::from_vec(input));
        let x1 = DVector::from_fn(d, |i, _| {
            let delta = mu[i] + var[i].sqrt() * standard_normal(&mut rng);
            if layout.differences.contains(&i) { x[i] + delta } else { delta }
        });
        samples.push(x1);
    }
    let kf = k as f64;
    let mean = samples.iter().fold(DVector::zeros(d), |a, x| a + x) / kf;
    let cov = samples.iter().fold(DMatrix::zeros(d, d), |a, x| a + (x - &mean) * (x - &mean).transpose()) / (kf - 1.0);
    for i in 0..d {
        let se = (cov[(i, i)] / kf).sqrt();
        assert!(
            (mean[i] - next.mean[i]).abs() < 3.0 * se,
            "{what}: mean {i}: MC {} vs moment matching {} (se {se:e})",
            mean[i],
            next.mean[i]
        );
        for j in 0..=i {
            // standard error of a covariance entry: sqrt((E[(a b)²] − cov²)/k)
            let m4: f64 = samples.iter().map(|x| ((x[i] - mean[i]) * (x[j] - mean[j])).powi(2)).sum::<f64>() / kf;
            let se = ((m4 - cov[(i, j)].powi(2)) / kf).sqrt();
            let scale = (cov[(i, i)] * cov[(j, j)]).sqrt();
            let rel = (cov[(i, j)] - next.cov[(i, j)]).abs() / scale;
            eprintln!(
                "{what}: cov ({i},{j}) off by {rel:.4} of its scale ({:.1} se)",
                (cov[(i, j)] - next.cov[(i, j)]).abs() / se
            );
            assert!(
                (cov[(i, j)] - next.cov[(i, j)]).abs() < 3.0 * se + cov_tol * scale,
                "{what}: cov ({i},{j}): MC {} vs moment matching {} (se {se:e})",
                cov[(i, j)],
                next.cov[(i, j)]
            );
        }
    }
}

fn random_trials(
    system: &mut dyn System,
    u_max: f64,
    n: usize,
    steps: usize,
    seed: u64,
) -> Vec<mtpilco_core::system::Trajectory> {
    let mut rng = StdRng::seed_from_u64(seed);
    (0..n)
        .map(|i| {
            let mut c = UniformRandomControls {
                u_max: DVector::from_element(1, u_max),
                rng: StdRng::seed_from_u64(seed + i as u64),
            };
            system.run_trial(&mut c, steps, &mut rng).unwrap()
        })
        .collect()
}

#[test]
fn cart_pole_step_agrees_with_monte_carlo() {
    let sc = CartPoleScenario::new(4, 0.0).unwrap();
    let mut system = sc.system.clone();
    let trials = random_trials(&mut system, 10.0, 2, 40, 5);
    let (x, y) = training_set(&sc.layout, &trials, &[]).unwrap();
    let model = GpModel::fit(x, &y, &TrainOptions::default(), "cart-pole").unwrap();
    check(&sc.layout, &model, &sc.policy, &sc.m0, &sc.s0, "cart-pole", 0.1);
    // With a linear policy [x, u] is exactly Gaussian: then every moment must agree to
    // sampling error.
    let lin = LinearPolicy {
        a: DMatrix::from_row_slice(1, 5, &[2.0, 1.0, -0.5, 3.0, 1.5]),
        b: DVector::from_element(1, 0.5),
    };
    check(&sc.layout, &model, &lin, &sc.m0, &sc.s0, "cart-pole, linear policy", 0.0);
}

#[test]
fn pendulum_step_agrees_with_monte_carlo() {
    let mut p = Pendulum::default();
    let layout = mtpilco_classic::pendulum_layout();
    let trials = random_trials(&mut p, 2.5, 3, 30, 9);
    let (x, y) = training_set(&layout, &trials, &[]).unwrap();
    let model = GpModel::fit(x, &y, &TrainOptions::default(), "pendulum").unwrap();
    let mut rng = StdRng::seed_from_u64(3);
    let policy = RbfPolicy::new(RbfPolicyData {
        log_ell: DMatrix::from_element(3, 1, 0.0),
        centers: DMatrix::from_fn(10, 3, |_, _| 0.5 * standard_normal(&mut rng)),
        targets: DMatrix::from_fn(10, 1, |_, _| 0.5 * standard_normal(&mut rng)),
        u_max: DVector::from_element(1, 2.5),
        squash: Squash::Sin,
    })
    .unwrap();
    let m = DVector::from_vec(vec![0.3, -0.2]);
    let s = DMatrix::from_row_slice(2, 2, &[0.01, 0.002, 0.002, 0.02]);
    check(&layout, &model, &policy, &m, &s, "pendulum", 0.1);
    let lin = LinearPolicy { a: DMatrix::from_row_slice(1, 3, &[0.8, 1.0, -0.7]), b: DVector::from_element(1, 0.2) };
    check(&layout, &model, &lin, &m, &s, "pendulum, linear policy", 0.0);
}
