//! Medians of the pieces of one objective evaluation at the paper's size (D = 4, n = 100,
//! N = 100): one dynamics moment-matching step, the policy's moments, the policy's adjoint
//! product, one propagation step, and GP training on 100 points.
//!
//! Run: `cargo run --release --example bench_pieces`

use anyhow::Result;
use mtpilco::core::gp::{GpModel, TrainMethod, TrainOptions, fitc_nlml, se_kernel};
use mtpilco::core::math::linalg::tr_mul;
use mtpilco::core::math::moments::Moments;
use mtpilco::core::model::DynamicsModel;
use mtpilco::core::policy::Policy;
use mtpilco_golden::load_objective_cases;
use nalgebra::{DMatrix, DVector};
use std::path::Path;
use std::time::Instant;

fn median_ms(runs: usize, mut f: impl FnMut()) -> f64 {
    f();
    let mut t: Vec<f64> = (0..runs)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[runs / 2]
}

fn main() -> Result<()> {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/value.json");
    let cases = load_objective_cases(&file)?;
    let case = cases.iter().find(|c| c.name.starts_with("paper")).expect("paper case");
    let gp = &case.tasks[0].0;
    let m = DVector::from_vec(vec![0.1, 0.2, 0.3, 0.1, 0.05]);
    let s = DMatrix::from_fn(5, 5, |i, j| if i == j { 0.02 } else { 0.001 });
    let (m4, s4) = (m.rows(0, 4).into_owned(), s.view((0, 0), (4, 4)).into_owned());
    let bar = Moments {
        mean: DVector::from_element(1, 1.0),
        cov: DMatrix::from_element(1, 1, 0.5),
        cross: DMatrix::from_element(4, 1, 0.2),
    };
    let runs = 200;
    let rows = [
        (
            "dynamics moments + Jacobians (E=4, n=100, D=5)",
            median_ms(runs, || drop(DynamicsModel::moments(gp, &m, &s).unwrap())),
        ),
        (
            "policy moments + input Jacobians (N=100, d=4)",
            median_ms(runs, || drop(case.policy.moments(&m4, &s4, false).unwrap())),
        ),
        (
            "policy adjoint product over θ (P=504)",
            median_ms(runs, || drop(case.policy.param_vjp(&m4, &s4, &bar).unwrap())),
        ),
        (
            "policy moments + full θ Jacobian (P=504)",
            median_ms(runs / 4, || drop(case.policy.moments(&m4, &s4, true).unwrap())),
        ),
        ("J + dJ/dθ, one task, H=10", median_ms(runs / 4, || drop(case.evaluate().unwrap()))),
    ];
    let x = gp.inputs.clone();
    let y = DMatrix::from_fn(100, 4, |i, a| (x[(i, a)] * 1.3).sin() + 0.1 * x[(i, 4)]);
    let opts = TrainOptions::default();
    let train = median_ms(5, || drop(GpModel::fit(x.clone(), &y, &opts, "bench").unwrap()));
    let newton = TrainOptions { method: TrainMethod::LbfgsNewton, ..TrainOptions::default() };
    let train_newton = median_ms(5, || drop(GpModel::fit(x.clone(), &y, &newton, "bench").unwrap()));
    // The sparse model's inducing-input objective at the cart-pole's size past the switch:
    // 440 points (11 trials), 300 inducing inputs, D = 6, E = 4.
    let (n, mu, d) = (440, 300, 6);
    let xs = DMatrix::from_fn(n, d, |i, k| ((i * (k + 3)) as f64 * 0.37).sin());
    let ys = DMatrix::from_fn(n, 4, |i, a| (xs[(i, a)] * 1.3).sin() + 0.1 * xs[(i, 5)]);
    let xu = xs.rows(0, mu).into_owned();
    let hyp = DMatrix::from_fn(d + 2, 4, |r, _| {
        if r < d {
            -0.3
        } else if r == d {
            0.0
        } else {
            -3.0
        }
    });
    let fitc = median_ms(5, || drop(fitc_nlml(&xs, &ys, &xu, &hyp, "bench").unwrap()));
    // Scalar code right after faer's kernels (they leave the vector registers' upper halves
    // dirty, which `linalg` clears): as fast as the same kernel matrix before any faer call.
    let inv_ell2 = DVector::from_element(d, 1.8);
    let kernel_after_faer = median_ms(21, || {
        drop(tr_mul(&xu, &xu));
        drop(se_kernel(&xu, &xu, &inv_ell2, 1.0));
    });
    for (name, ms) in rows {
        println!("{name:<52} median {ms:>9.3} ms");
    }
    println!("{:<52} median {train:>9.3} ms", "GP training, 4 outputs, n=100, D=5 (lbfgs, 150 it.)");
    println!("{:<52} median {train_newton:>9.3} ms", "GP training, 4 outputs, n=100, D=5 (lbfgs-newton)");
    println!("{:<52} median {fitc:>9.3} ms", "FITC NLML + dXu, E=4, n=440, m=300, D=6");
    println!("{:<52} median {kernel_after_faer:>9.3} ms", "faer product 300x300 + SE kernel 300x300");
    Ok(())
}
