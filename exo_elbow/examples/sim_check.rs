use mtpilco_core::system::System;
use mtpilco_exo_elbow::{ExoParams, ExoSim, ExoTask};
use nalgebra::DVector;
use rand::SeedableRng;
use rand::rngs::StdRng;

fn main() {
    let args: Vec<f64> = std::env::args().skip(1).map(|a| a.parse().unwrap()).collect();
    let pressure = args.first().copied().unwrap_or(0.0);
    let cases: Vec<(f64, f64)> = if std::env::var("ONE").is_ok() {
        vec![(2.5, 2.094)]
    } else {
        vec![(1.25, 2.094), (2.5, 2.094), (3.75, 2.094), (5.0, 2.094), (2.5, 1.833), (2.5, 2.618), (2.5, 2.88)]
    };
    for (load, amp) in cases {
        let mut sim = ExoSim::new(params(), ExoTask { load_kg: load, amplitude_rad: amp }, 7).unwrap();
        let mut rng = StdRng::seed_from_u64(3);
        for trial in 0..3 {
            let mut c = |_: usize, _: &DVector<f64>| DVector::from_element(1, pressure);
            let tr = sim.run_trial(&mut c, 10, &mut rng).unwrap();
            if std::env::var("DUMP").is_ok() && trial == 0 {
                dump(&sim);
            }
            let log = sim.last_log.as_ref().unwrap();
            let eb: f64 = tr.states[1..].iter().map(|x| x[2]).sum::<f64>() / 10.0;
            let et: f64 = tr.states[1..].iter().map(|x| x[3]).sum::<f64>() / 10.0;
            let ebmax = tr.states.iter().map(|x| x[2]).fold(0.0, f64::max);
            let ve: f64 = (1..log.q.len())
                .map(|i| ((log.q[i] - log.q[i - 1]) - (log.q_ref[i] - log.q_ref[i - 1])).powi(2))
                .sum::<f64>()
                / log.q.len() as f64;
            let ve = ve.sqrt() / 0.004;
            print!("velerr {ve:.2} ");
            println!(
                "load {load} amp {amp:.3} trial {trial}: Eb mean {:.1}% max {:.1}%  Et mean {:.1}%  err {:.1}%  mvc {:?}",
                100.0 * eb,
                100.0 * ebmax,
                100.0 * et,
                log.max_tracking_error_pct(sim.excursion()),
                sim.mvc
            );
        }
    }
}

#[allow(dead_code)]
pub fn dump(sim: &ExoSim) {
    let log = sim.last_log.as_ref().unwrap();
    for i in (0..log.t.len()).step_by(12) {
        println!(
            "t {:.3} q {:.3} ref {:.3} P {:.3} tp {:.2} b {:.3} t {:.3}",
            log.t[i], log.q[i], log.q_ref[i], log.pressure[i], log.pam_torque[i], log.biceps[i], log.triceps[i]
        );
    }
}

fn params() -> ExoParams {
    let mut p = ExoParams::default();
    let v = |k: &str, d: f64| std::env::var(k).ok().map(|s| s.parse().unwrap()).unwrap_or(d);
    p.muscles.intrinsic_stiffness = v("KI", p.muscles.intrinsic_stiffness);
    p.controller.reflex_kp = v("RKP", p.controller.reflex_kp);
    p.controller.reflex_kd = v("RKD", p.controller.reflex_kd);
    p.controller.kp = v("KP", p.controller.kp);
    p.controller.kd = v("KD", p.controller.kd);
    p.controller.motor_noise = v("MN", p.controller.motor_noise);
    p
}
