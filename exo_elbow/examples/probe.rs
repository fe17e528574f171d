use mtpilco_exo_elbow::validation::*;
use mtpilco_exo_elbow::ScenarioConfig;
fn main() {
    for name in ["weights", "trajectories"] {
        let c = ScenarioConfig::bundled(name).unwrap();
        let p = c.user_params().unwrap();
        println!("== {name}");
        for t in &c.train {
            let w = expectation_weight(&c, t, 20, 1).unwrap();
            println!("{}: expectation weight {:.2}/{:.2} = {:.2} cc {:.2} ({} pts)", t.name, w.expectation_pct, w.pressures_pct, w.ratio(), w.carried_cocontraction_pct, w.points);
            let mut c = c.clone(); c.familiarization_trials = 4; let f = familiarization(&c, t, 10, 10).unwrap();
            println!("  saving {:?} share {:.2}", f.saving.iter().map(|x| (x*1000.0).round()/1000.0).collect::<Vec<_>>(), f.share_after_familiarization());
            let e = unassisted_tracking_error(&p, t.exo_task(), 10, 3).unwrap();
            println!("  tracking {:?}", e.iter().map(|x| (x*10.0).round()/10.0).collect::<Vec<_>>());
            let d = unexpected_push(&p, t.exo_task(), 0.1, 20).unwrap();
            println!("  push drop {:?}", d);
            let (b0, t0) = effort_with_pressure(&p, t.exo_task(), 0.0, 3).unwrap();
            let (b1, t1) = effort_with_pressure(&p, t.exo_task(), t.eta * c.u_max, 3).unwrap();
            println!("  effort none {b0:.1}/{t0:.1} at cap {b1:.1}/{t1:.1}");
            for r in calibration(&p, t.exo_task(), t.eta * c.u_max) { print!(" [{:.1} {:.2}: {:.1} vs {:.1}]", r.t, r.q_ref, r.demand, r.deliverable); }
            println!();
        }
        println!("cv {:.3} {:.3}  delay {:.3}", envelope_cv(&p, 0.2, 60.0, 1).unwrap(), envelope_cv(&p, 0.4, 60.0, 2).unwrap(), envelope_delay(&p, 0.3));
    }
}
