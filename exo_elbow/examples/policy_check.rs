use mtpilco_core::cost::Cost;
use mtpilco_core::system::System;
use mtpilco_exo_elbow::{ExoParams, ExoSim, ExoTask, emg_cost};
use nalgebra::DVector;
use rand::SeedableRng;
use rand::rngs::StdRng;

fn main() {
    let cost = emg_cost();
    for (name, f) in [
        ("zero", Box::new(|_x: &DVector<f64>| 0.0) as Box<dyn Fn(&DVector<f64>) -> f64>),
        ("const .15", Box::new(|_x: &DVector<f64>| 0.15)),
        ("const .3", Box::new(|_x: &DVector<f64>| 0.3)),
        ("q*0.18", Box::new(|x: &DVector<f64>| 0.18 * x[0])),
        ("q*0.3 up", Box::new(|x: &DVector<f64>| if x[1] > -0.5 { 0.3 * x[0].min(1.0) } else { 0.1 })),
        ("q .3 sat", Box::new(|x: &DVector<f64>| 0.3 * (x[0] / 1.2).min(1.0))),
    ] {
        for load in [1.25, 2.5, 5.0] {
            let eta = load / 2.5;
            let mut sim = ExoSim::new(params(), ExoTask { load_kg: load, amplitude_rad: 2.094 }, 1).unwrap();
            let mut rng = StdRng::seed_from_u64(3);
            let mut tot = (0.0, 0.0, 0.0);
            for trial in 0..4 {
                let mut c = |_: usize, x: &DVector<f64>| DVector::from_element(1, eta * f(x));
                let tr = sim.run_trial(&mut c, 10, &mut rng).unwrap();
                let j0: f64 = tr.states[1..].iter().map(|x| cost.instant(&DVector::from_column_slice(x))).sum();
                if trial == 0 {
                    print!("[first {j0:.3}] ");
                    continue;
                }
                let j: f64 = tr.states[1..].iter().map(|x| cost.instant(&DVector::from_column_slice(x))).sum();
                let eb: f64 = tr.states[1..].iter().map(|x| x[2]).sum::<f64>() * 10.0;
                let et: f64 = tr.states[1..].iter().map(|x| x[3]).sum::<f64>() * 10.0;
                tot = (tot.0 + j / 3.0, tot.1 + eb / 3.0, tot.2 + et / 3.0);
            }
            println!("{name:10} load {load}: J {:.3}  Eb {:.1}%  Et {:.1}%", tot.0, tot.1, tot.2);
        }
    }
}

fn params() -> ExoParams {
    let mut p = ExoParams::default();
    let v = |k: &str, d: f64| std::env::var(k).ok().map(|s| s.parse().unwrap()).unwrap_or(d);
    p.muscles.intrinsic_stiffness = v("KI", p.muscles.intrinsic_stiffness);
    p.controller.reflex_kp = v("RKP", p.controller.reflex_kp);
    p.controller.reflex_kd = v("RKD", p.controller.reflex_kd);
    p.controller.surprise_cocontraction = v("SUR", p.controller.surprise_cocontraction);
    p.controller.assist_forgetting = v("FF", p.controller.assist_forgetting);
    p
}
