//! Does the fitted dynamics model know what pressure does? For each step of a trial without
//! assistance, the model's predicted change of E_b and E_t (over the next one and two steps,
//! holding the pressure) when the pressure is 0.3 MPa instead of 0, against the simulator's.
use mtpilco_core::session::Silent;
use mtpilco_core::system::System;
use mtpilco_exo_elbow::experiment::{session_experiment, task_sim};
use mtpilco_exo_elbow::{Method, ScenarioConfig};
use nalgebra::DVector;
use rand::SeedableRng;
use rand::rngs::StdRng;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut c = ScenarioConfig::bundled("weights").unwrap();
    if let Some(r) = args.first() {
        c.exploration.correlation = r.parse().unwrap();
    }
    let cost = mtpilco_exo_elbow::emg_cost();
    let exp = session_experiment(&c, &Method::SingleTask(0), 0);
    let par = mtpilco_core::policy::EtaScaling;
    let (mut learner, _) = mtpilco_core::experiment::learner(&exp, &cost, &par, None, &mut Silent).unwrap();
    learner.fit_models(&mut Silent).unwrap();
    let model = learner.tasks[0].model.as_ref().and_then(|m| m.as_gp()).cloned().expect("a GP model was fitted");
    let real = |k_on: Option<usize>, p: f64| {
        let mut sim = task_sim(&c, &c.train[0]).unwrap();
        let mut rng = StdRng::seed_from_u64(3);
        let mut ctrl = |k: usize, _: &DVector<f64>| {
            DVector::from_element(
                1,
                if Some(k) == k_on || Some(k + 1) == k_on.map(|x| x + 1) && Some(k) == k_on { p } else { 0.0 },
            )
        };
        sim.run_trial(&mut ctrl, 10, &mut rng).unwrap()
    };
    let base = real(None, 0.0);
    println!("step: model ΔE_b(t+1) real ΔE_b(t+1) real ΔE_b(t+2) | model ΔE_t(t+1) real ΔE_t(t+1)");
    for k in 0..9 {
        let x = base.state(k);
        let input = |u: f64| DVector::from_vec(vec![x[0], x[1], x[2], x[3], u]);
        let (m0, _) = model.predict(&input(0.0));
        let (m1, _) = model.predict(&input(0.3));
        let on = real(Some(k), 0.3);
        println!(
            "{k}: {:+.3} {:+.3} {:+.3} | {:+.3} {:+.3}",
            m1[2] - m0[2],
            on.states[k + 1][2] - base.states[k + 1][2],
            on.states[k + 2][2] - base.states[k + 2][2],
            m1[3] - m0[3],
            on.states[k + 1][3] - base.states[k + 1][3]
        );
    }
}
