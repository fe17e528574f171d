//! Cart-pole swing-up with PILCO (the original's settings): one random trial, then learning
//! iterations; prints the predicted and real cost of each iteration and whether the real
//! trial swung the pole up.
//!
//! Run: `cargo run --release --example cartpole_swingup -- [seed] [iterations] [optimizer iterations] [restarts] [restart noise]`

use anyhow::Result;
use mtpilco::core::learn::observer::Silent;
use mtpilco::core::optim::Lbfgs;
use mtpilco_classic::CartPoleScenario;
use nalgebra::DVector;
use std::time::Instant;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let seed: u64 = args.get(1).map_or(Ok(1), |s| s.parse())?;
    let iterations: usize = args.get(2).map_or(Ok(8), |s| s.parse())?;
    let mut sc = CartPoleScenario::new(seed, 0.0)?;
    if let Some(v) = args.get(3) {
        sc.settings.optimizer =
            mtpilco::core::optim::checked_optimizer(Lbfgs { max_iters: v.parse()?, ..Default::default() })?;
    }
    if let Some(v) = args.get(4) {
        let restarts = v.parse()?;
        sc.settings.session = sc.settings.session.change(|s| s.restarts = restarts)?;
    }
    if let Some(v) = args.get(5) {
        let noise = v.parse()?;
        sc.settings.session = sc.settings.session.change(|s| s.restart_noise = noise)?;
    }
    let u_max = DVector::from_element(1, sc.system.params.u_max);
    let mut learner = sc.learner()?;
    let t0 = Instant::now();
    learner.initial_trials(&u_max, &mut Silent)?;
    for it in 0..iterations {
        let rep = learner.iterate(it, &mut Silent)?;
        let trial = learner.tasks()[0].trials.last().expect("a trial was just run");
        println!(
            "iteration {it:>2}: predicted J {:.3}, real cost {:.3}, success {}, {} evaluations, interaction {:.1} s, wall {:.1} s",
            rep.predicted_cost,
            rep.trial_costs[0],
            sc.success(trial),
            rep.evaluations,
            learner.interaction_seconds(),
            t0.elapsed().as_secs_f64()
        );
    }
    Ok(())
}
