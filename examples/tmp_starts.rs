//! Diagnostic: at iteration 0 of a cart-pole seed, the predicted J reached from several fresh
//! initial policies (does a better optimum exist under the same model?).
use mtpilco::core::optim::{Lbfgs, OptimizerChoice};
use mtpilco::core::session::Silent;
use mtpilco::core::system::HeldRandomControls;
use mtpilco_classic::{BASIS_FUNCTIONS, CartPoleScenario, swingup_policy};
use nalgebra::DVector;
fn main() -> anyhow::Result<()> {
    let seed: u64 = std::env::args().nth(1).unwrap().parse()?;
    let starts: u64 = std::env::args().nth(2).unwrap().parse()?;
    let mut sc = CartPoleScenario::new(seed, 0.0)?;
    sc.settings.optimizer = OptimizerChoice::Lbfgs(Lbfgs { max_iters: 300, ..Default::default() });
    let u_max = DVector::from_element(1, sc.system.params.u_max);
    let mut learner = sc.learner()?;
    learner.initial_trials_with(&mut |_, rng| Box::new(HeldRandomControls::new(u_max.clone(), 1, rng)), &mut Silent)?;
    let before: usize = std::env::args().nth(3).unwrap().parse()?;
    for it in 0..before {
        let r = learner.iterate(it, &mut Silent)?;
        println!("iteration {it}: predicted {:.2}", r.predicted_cost);
    }
    learner.fit_models(&mut Silent)?;
    let warm = learner.policy.clone();
    let (v, _) = learner.optimize_policy(before, &mut Silent)?;
    println!("warm start: predicted J {v:.2}");
    learner.policy = warm;
    for s in 0..starts {
        learner.policy = swingup_policy(1000 * seed + s, BASIS_FUNCTIONS, &[], 10.0)?;
        let (v, e) = learner.optimize_policy(0, &mut Silent)?;
        println!("seed {seed} start {s}: predicted J {v:.2} ({e} evaluations)");
    }
    Ok(())
}
