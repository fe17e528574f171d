//! The paper-size multi-task objective: two tasks (η = 1.0 and 1.5), each with its own GP
//! dynamics model of an elbow exoskeleton (state [q, q̇, E_b, E_t], 100 training points), one
//! shared RBF policy with 100 basis functions (504 parameters), horizon 10 (2 s at 0.2 s),
//! the EMG saturating cost. Evaluates J(θ) and dJ/dθ, times them, then improves θ with a few
//! L-BFGS iterations.
//!
//! Run: `cargo run --release --example paper_objective`

use anyhow::Result;
use mtpilco::core::optim::minimize_lbfgs;
use mtpilco::core::policy::{EtaScaling, Policy};
use mtpilco::core::rollout::objective::{Setting, TaskModel, multitask_value};
use mtpilco_golden::load_objective_cases;
use nalgebra::DVector;
use std::path::Path;
use std::time::Instant;

fn main() -> Result<()> {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/value_multitask.json");
    let cases = load_objective_cases(&file)?;
    let case = cases.iter().find(|c| c.name.starts_with("paper")).expect("the paper-size case");

    // ANCHOR: objective
    let setting = Setting {
        layout: &case.layout,
        cost: &case.cost,
        parametrization: &EtaScaling,
        m0: case.m0.clone(),
        s0: case.s0.clone(),
        horizon: case.horizon,
    };
    let tasks: Vec<TaskModel> = case
        .tasks
        .iter()
        .map(|(gp, eta, ..)| TaskModel {
            name: format!("eta={eta}"),
            dynamics: gp,
            eta: DVector::from_element(1, *eta),
            cost: None,
        })
        .collect();
    let mut policy = case.policy.clone();
    let t0 = Instant::now();
    let (j, grad, per_task) = multitask_value(&setting, &tasks, &policy, true)?;
    let elapsed = t0.elapsed();
    // ANCHOR_END: objective

    println!("tasks: {}, policy parameters: {}, horizon: {}", tasks.len(), policy.num_params(), case.horizon);
    for (t, v) in tasks.iter().zip(&per_task) {
        println!("  task {:>8}: J = {:.6}", t.name, v.value);
    }
    println!("J(θ) = {j:.9}   (original PILCO: {:.9})", case.expected_j);
    println!("|dJ/dθ| = {:.6e}", grad.norm());
    println!("value + gradient: {:.2} ms", elapsed.as_secs_f64() * 1e3);

    // ANCHOR: optimize
    let objective = |theta: &[f64]| {
        let mut p = policy.clone();
        p.set_params(&DVector::from_column_slice(theta))?;
        let (v, g, _) = multitask_value(&setting, &tasks, &p, true)?;
        Ok((v, g.as_slice().to_vec()))
    };
    let t0 = Instant::now();
    let best = minimize_lbfgs(&objective, policy.params().as_slice().to_vec(), 20)?;
    // ANCHOR_END: optimize
    println!(
        "20 L-BFGS iterations: J {j:.6} -> {:.6} in {} evaluations, {:.2} s ({})",
        best.value,
        best.evaluations,
        t0.elapsed().as_secs_f64(),
        best.status
    );
    policy.set_params(&DVector::from_vec(best.x))?;
    Ok(())
}
