//! Which form of the dynamics model predicts the user best: the EMG envelopes as a change over
//! a period (PILCO's usual target) or as a level (`model_emg_levels`)? Measured on held-out
//! initial trials only — before any learning — so the choice is not fitted to the learners'
//! results: for each session and training task, each initial trial in turn is held out, both
//! forms are fitted to the others, and the held-out trial is predicted from its first state
//! under its own pressures by sampling the model step by step (400 particles). Printed per
//! form: the negative log predictive density of E_b and E_t over the steps (Gaussian of the
//! particles; lower is better), and per step the error of the particles' mean against their
//! spread, for the angle and for E_b — a model whose spread grows far beyond its error makes
//! PILCO's expected cost punish any strategy away from the data.
//! `cargo run --release -p mtpilco-exo-elbow --example model_calibration -- [weights|trajectories|file.toml] [sessions]`
use mtpilco_core::learn::observer::Silent;
use mtpilco_core::model::data::training_set;
use mtpilco_core::rollout::propagate::StateLayout;
use mtpilco_core::system::{Trajectory, standard_normal};
use mtpilco_exo_elbow::scenarios::experiment::session_experiment;
use mtpilco_exo_elbow::{Method, ScenarioConfig};
use nalgebra::DVector;
use rand::SeedableRng;
use rand::rngs::StdRng;

const PARTICLES: usize = 400;
/// The state entries scored: q, E_b, E_t.
const SCORED: [usize; 3] = [0, 2, 3];

/// Sums over the held-out trials, per step and scored entry.
#[derive(Default)]
struct Score {
    nlpd: Vec<[f64; 3]>,
    sq_error: Vec<[f64; 3]>,
    var: Vec<[f64; 3]>,
    trials: usize,
}

fn main() -> mtpilco_core::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let c = ScenarioConfig::bundled_or_file(args.first().map(String::as_str).unwrap_or("trajectories"))?;
    let sessions: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(3);
    let mut scores = [Score::default(), Score::default()];
    // The two forms' state layouts, as a session with each would use them.
    let layout = |levels: bool| -> mtpilco_core::Result<StateLayout> {
        let form = c.clone().change(|c| c.model_emg_levels = levels)?;
        Ok(session_experiment(&form, &Method::MultiTask, 0)?.problem.layout())
    };
    let layouts = [layout(false)?, layout(true)?];
    for s in 0..sessions {
        let exp = session_experiment(&c, &Method::MultiTask, s)?;
        let (cost, par) = (exp.cost()?, exp.parametrization()?);
        let (learner, _) =
            mtpilco_core::learn::experiment::learner(&exp, cost.as_ref(), par.as_ref(), None, &mut Silent)?;
        for task in learner.tasks() {
            let trials = &task.trials;
            for held in 0..trials.len() {
                let rest: Vec<Trajectory> =
                    trials.iter().enumerate().filter(|(k, _)| *k != held).map(|(_, t)| t.clone()).collect();
                for (layout, score) in layouts.iter().zip(scores.iter_mut()) {
                    let (x, y) = training_set(layout, &rest, task.eta.as_slice())?;
                    let model = learner.settings().model.fit(x, &y, None, &task.name)?;
                    let gp = model.as_gp().expect("a GP model");
                    let mut rng = StdRng::seed_from_u64(0x6361_6c69 ^ (s * 100 + held) as u64);
                    score_trial(layout, gp, &trials[held], score, &mut rng);
                }
            }
        }
    }
    println!("scenario {}, {sessions} sessions' initial trials, each held out in turn", c.name);
    for (name, s) in ["change", "level"].iter().zip(&scores) {
        let n = s.trials as f64;
        let emg_nlpd = s.nlpd.iter().map(|v| v[1] + v[2]).sum::<f64>() / (2.0 * n * s.nlpd.len() as f64);
        println!("EMG as a {name}: NLPD of E_b, E_t per step {emg_nlpd:.3}");
        for (k, (label, unit)) in [("q (deg)", 180.0 / std::f64::consts::PI), ("E_b (%MVC)", 100.0)].iter().enumerate()
        {
            let e = if k == 0 { 0 } else { 1 };
            let per: Vec<String> = s
                .sq_error
                .iter()
                .zip(&s.var)
                .map(|(q, v)| format!("{:.1}/{:.1}", unit * (q[e] / n).sqrt(), unit * (v[e] / n).sqrt()))
                .collect();
            println!("  {label:<11} error / spread per step: {}", per.join(" "));
        }
    }
    Ok(())
}

/// Samples the model along `trial`'s own controls from its first state and scores the scored
/// entries of every later state.
fn score_trial(
    layout: &StateLayout,
    gp: &mtpilco_core::gp::GpPosterior,
    trial: &Trajectory,
    score: &mut Score,
    rng: &mut StdRng,
) {
    let mut particles: Vec<DVector<f64>> = vec![trial.state(0); PARTICLES];
    let steps = trial.steps();
    score.nlpd.resize(steps, [0.0; 3]);
    score.sq_error.resize(steps, [0.0; 3]);
    score.var.resize(steps, [0.0; 3]);
    score.trials += 1;
    for t in 0..steps {
        let u = trial.control(t);
        for p in particles.iter_mut() {
            let input: Vec<f64> = layout.dynamics_inputs.iter().map(|&i| p[i]).chain(u.iter().copied()).collect();
            let (m, v) = gp.predict(&DVector::from_vec(input));
            let mut next = p.clone();
            for d in 0..4 {
                let draw = m[d] + v[d].max(0.0).sqrt() * standard_normal(rng);
                next[d] = if layout.differences.contains(&d) { p[d] + draw } else { draw };
            }
            for &c in &layout.control_copies {
                next[c] = u[0];
            }
            *p = next;
        }
        let real = trial.state(t + 1);
        for (k, &d) in SCORED.iter().enumerate() {
            let mean = particles.iter().map(|p| p[d]).sum::<f64>() / PARTICLES as f64;
            let var =
                (particles.iter().map(|p| (p[d] - mean).powi(2)).sum::<f64>() / (PARTICLES - 1) as f64).max(1e-10);
            let e = real[d] - mean;
            score.nlpd[t][k] += 0.5 * ((2.0 * std::f64::consts::PI * var).ln() + e * e / var);
            score.sq_error[t][k] += e * e;
            score.var[t][k] += var;
        }
    }
}
