//! The best open-loop pressure profile (one pressure per control period) for a task, found
//! by the cross-entropy method on the simulator itself: a reference for what a learned
//! strategy could reach. `cargo run --release -p mtpilco-exo-elbow --example open_loop_optimum -- 2.5 0.3`
use mtpilco_core::cost::Cost;
use mtpilco_core::system::{System, standard_normal};
use mtpilco_exo_elbow::{ExoParams, ExoSim, ExoTask, emg_cost};
use nalgebra::DVector;
use rand::SeedableRng;
use rand::rngs::StdRng;

fn cost_of(profile: &[f64], load: f64, seed: u64) -> (f64, f64, f64) {
    let cost = emg_cost();
    let mut sim =
        ExoSim::new(ExoParams::default(), ExoTask { load_kg: load, amplitude_rad: 2.0943951023931953 }, 1).unwrap();
    let mut rng = StdRng::seed_from_u64(seed);
    let (mut j, mut b, mut t) = (0.0, 0.0, 0.0);
    for trial in 0..3 {
        let mut c = |k: usize, _: &DVector<f64>| DVector::from_element(1, profile[k]);
        let tr = sim.run_trial(&mut c, 10, &mut rng).unwrap();
        if trial > 0 {
            j += tr.states[1..].iter().map(|x| cost.instant(&DVector::from_column_slice(x))).sum::<f64>() / 2.0;
            b += tr.states[1..].iter().map(|x| x[2]).sum::<f64>() * 5.0;
            t += tr.states[1..].iter().map(|x| x[3]).sum::<f64>() * 5.0;
        }
    }
    (j, b, t)
}

fn main() {
    let args: Vec<f64> = std::env::args().skip(1).map(|a| a.parse().unwrap()).collect();
    let (load, umax) = (args.first().copied().unwrap_or(2.5), args.get(1).copied().unwrap_or(0.3));
    let mut rng = StdRng::seed_from_u64(1);
    let mut mean = [umax / 2.0; 10];
    let mut sd = [umax / 2.0; 10];
    for it in 0..25 {
        let mut pop: Vec<(f64, Vec<f64>)> = (0..40)
            .map(|_| {
                let p: Vec<f64> =
                    (0..10).map(|k| (mean[k] + sd[k] * standard_normal(&mut rng)).clamp(0.0, umax)).collect();
                (cost_of(&p, load, 7).0, p)
            })
            .collect();
        pop.sort_by(|a, b| a.0.total_cmp(&b.0));
        let elite = &pop[..8];
        for k in 0..10 {
            mean[k] = elite.iter().map(|e| e.1[k]).sum::<f64>() / 8.0;
            sd[k] = (elite.iter().map(|e| (e.1[k] - mean[k]).powi(2)).sum::<f64>() / 8.0).sqrt().max(0.005);
        }
        if it % 5 == 4 {
            println!("it {it}: best J {:.3}", pop[0].0);
        }
    }
    let (j, b, t) = cost_of(&mean, load, 11);
    let (j0, b0, t0) = cost_of(&[0.0; 10], load, 11);
    println!(
        "profile {:.3?}\nJ {j:.3} biceps {b:.1}% triceps {t:.1}%  (no assistance: J {j0:.3}, {b0:.1}%, {t0:.1}%)",
        mean
    );
}
