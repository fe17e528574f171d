//! GP training: the marginal likelihood is maximized, predictions follow the data, and bad
//! training data is refused with an error naming what is wrong.

use mtpilco_core::Error;
use mtpilco_core::gp::{Curb, GpModel, TrainOptions, nlml_with_curb, train_output};
use nalgebra::{DMatrix, DVector};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

fn data(n: usize, noise: f64, seed: u64) -> (DMatrix<f64>, DMatrix<f64>) {
    let mut rng = StdRng::seed_from_u64(seed);
    let x = DMatrix::from_fn(n, 2, |_, _| 4.0 * rng.random::<f64>() - 2.0);
    let y = DMatrix::from_fn(n, 2, |i, a| {
        let f = if a == 0 { (1.5 * x[(i, 0)]).sin() + 0.2 * x[(i, 1)] } else { 0.5 * x[(i, 0)] * x[(i, 1)] };
        f + noise * (2.0 * rng.random::<f64>() - 1.0)
    });
    (x, y)
}

#[test]
fn training_lowers_the_objective_and_predicts_held_out_points() {
    let (x, y) = data(60, 0.02, 11);
    let opts = TrainOptions::default();
    let model = GpModel::fit(x.clone(), &y, &opts, "test model").unwrap();
    let h = &model.posterior.loghyp;
    for a in 0..2 {
        let std = DVector::from_fn(2, |k, _| {
            let c = x.column(k);
            let m = c.mean();
            (c.iter().map(|v| (v - m).powi(2)).sum::<f64>() / 59.0).sqrt()
        });
        let curb = Curb { snr: opts.snr, ls: opts.ls, std: std.clone() };
        let yc = y.column(a).into_owned();
        let sy = (yc.iter().map(|v| (v - yc.mean()).powi(2)).sum::<f64>() / 59.0).sqrt();
        let init = DVector::from_vec(vec![std[0].ln(), std[1].ln(), sy.ln(), (sy / 10.0).ln()]);
        let (f0, _) = nlml_with_curb(&x, &yc, &init, &curb).unwrap();
        let (f1, g1) = nlml_with_curb(&x, &yc, &h.column(a).into_owned(), &curb).unwrap();
        assert!(f1 < f0 - 1.0, "output {a}: objective {f1} not below the initial {f0}");
        assert!(g1.norm() < 1e-2 * (1.0 + f1.abs()), "output {a}: gradient norm {} at the optimum", g1.norm());
    }
    let (xt, yt) = data(40, 0.0, 12);
    let mut worst = 0.0f64;
    for i in 0..40 {
        let (mean, var) = model.posterior.predict(&xt.row(i).transpose());
        for a in 0..2 {
            worst = worst.max((mean[a] - yt[(i, a)]).abs());
            assert!(var[a] >= 0.0);
        }
    }
    assert!(worst < 0.15, "held-out error {worst}");
}

#[test]
fn bad_training_data_is_refused_with_a_named_error() {
    let (mut x, y) = data(10, 0.01, 13);
    x[(3, 1)] = f64::NAN;
    let err = GpModel::fit(x, &y, &TrainOptions::default(), "task heavy").unwrap_err();
    assert!(matches!(err, Error::NotFinite { .. }), "{err}");
    assert!(err.to_string().contains("task heavy"), "{err}");

    let (x, y) = data(10, 0.01, 13);
    let err = GpModel::fit(x, &y.rows(0, 9).into_owned(), &TrainOptions::default(), "task light").unwrap_err();
    assert!(err.to_string().contains("task light") && err.to_string().contains("rows"), "{err}");
}

#[test]
fn jitter_rescues_duplicate_inputs_and_a_hopeless_matrix_names_the_model_and_output() {
    use mtpilco_core::gp::{GpPosterior, Variant};
    // Duplicate inputs with almost no noise: singular to rounding; the escalating jitter rescues it.
    let x = DMatrix::from_row_slice(3, 1, &[0.0, 0.0, 1.0]);
    let y = DMatrix::from_row_slice(3, 1, &[1.0, 1.0, 0.0]);
    let h = DMatrix::from_column_slice(3, 1, &[0.0, 0.0, -40.0]);
    let gp = GpPosterior::new(x, &y, h, Variant::Full, "duplicate inputs").unwrap();
    assert!(gp.beta.iter().all(|b| b.is_finite()));
    // A NaN hyperparameter cannot be factorized at any jitter.
    let x = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
    let y = DMatrix::from_row_slice(2, 1, &[1.0, 0.0]);
    let h = DMatrix::from_column_slice(3, 1, &[f64::NAN, 0.0, -2.0]);
    let err = GpPosterior::new(x, &y, h, Variant::Full, "broken model").unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("broken model") && msg.contains("output 0") && msg.contains("jitter"), "{msg}");
}

/// Training from a warm start (the previous model) also trains from the data's spreads and
/// keeps whichever reaches the lower penalized marginal likelihood, so that a warm start in a
/// poor optimum (on EMG data: an output explained as noise, its length scale collapsed on one
/// input) cannot trap the model. A short budget makes the two starts end apart.
#[test]
fn a_warm_start_is_kept_only_when_it_fits_better() {
    let (x, y) = data(60, 0.02, 21);
    let opts = TrainOptions { max_iters: 3, ..TrainOptions::default() };
    let std = DVector::from_fn(2, |k, _| {
        let c = x.column(k);
        (c.iter().map(|v| (v - c.mean()).powi(2)).sum::<f64>() / 59.0).sqrt()
    });
    let curb = Curb { snr: opts.snr, ls: opts.ls, std };
    let score = |h: &DVector<f64>, a: usize| nlml_with_curb(&x, &y.column(a).into_owned(), h, &curb).unwrap().0;
    let fresh = GpModel::fit(x.clone(), &y, &opts, "test model").unwrap().posterior.loghyp;
    let collapsed = DVector::from_vec(vec![(0.02f64).ln(), 0.0, 0.0, (1e-3f64).ln()]);
    let good = fresh.column(0).into_owned();
    for (warm, want_warm) in [(collapsed, false), (good, true)] {
        let init = DMatrix::from_fn(4, 2, |r, _| warm[r]);
        let chosen = GpModel::fit_from(x.clone(), &y, &opts, "test model", Some(&init)).unwrap().posterior.loghyp;
        for a in 0..2 {
            let from_warm = train_output(&x, &y.column(a).into_owned(), warm.clone(), &opts).unwrap();
            let (sw, sf, sc) = (
                score(&from_warm, a),
                score(&fresh.column(a).into_owned(), a),
                score(&chosen.column(a).into_owned(), a),
            );
            assert!((sc - sw.min(sf)).abs() < 1e-9, "output {a}: chosen {sc}, warm {sw}, fresh {sf}");
            if a == 0 {
                assert_eq!(sw < sf, want_warm, "output {a}: warm {sw} vs fresh {sf}");
            }
        }
    }
}

#[test]
fn newtons_method_reaches_the_optimum_lbfgs_reaches() {
    use mtpilco_core::gp::TrainMethod;
    for seed in [21, 22, 23] {
        let (x, y) = data(80, 0.05, seed);
        let lbfgs = GpModel::fit(
            x.clone(),
            &y,
            &TrainOptions { method: TrainMethod::Lbfgs, ..TrainOptions::default() },
            "lbfgs",
        )
        .unwrap();
        let opts = TrainOptions { method: TrainMethod::LbfgsNewton, ..TrainOptions::default() };
        let newton = GpModel::fit(x.clone(), &y, &opts, "newton").unwrap();
        let std = DVector::from_fn(2, |k, _| {
            let c = x.column(k);
            let m = c.mean();
            (c.iter().map(|v| (v - m).powi(2)).sum::<f64>() / 79.0).sqrt()
        });
        let curb = Curb { snr: opts.snr, ls: opts.ls, std };
        for a in 0..2 {
            let yc = y.column(a).into_owned();
            let at = |m: &GpModel| nlml_with_curb(&x, &yc, &m.posterior.loghyp.column(a).into_owned(), &curb).unwrap();
            let ((fl, _), (fnew, gnew)) = (at(&lbfgs), at(&newton));
            assert!(fnew <= fl + 1e-9 * (1.0 + fl.abs()), "seed {seed} output {a}: Newton {fnew} above L-BFGS {fl}");
            assert!(
                gnew.norm() < 1e-6 * (1.0 + fnew.abs()),
                "seed {seed} output {a}: gradient {} at Newton's end",
                gnew.norm()
            );
            let dh = (lbfgs.posterior.loghyp.column(a) - newton.posterior.loghyp.column(a)).abs().max();
            assert!(dh < 1e-4, "seed {seed} output {a}: hyperparameters {dh} apart");
        }
    }
}

/// The GP learner reads its warm start back from what its fitted model handed on (through a
/// checkpoint's JSON), and refuses one that is not a GP's, naming the model.
#[test]
fn the_gp_learners_warm_start_round_trips_as_json_and_a_foreign_one_is_refused() {
    use mtpilco_core::model::{GpLearner, ModelLearner};
    let (x, y) = data(40, 0.02, 5);
    let learner = GpLearner::default();
    let first = learner.fit(x.clone(), &y, None, "task a dynamics").unwrap();
    let warm = first.warm_start().expect("a GP hands on its hyperparameters");
    let text = serde_json::to_string(&warm).unwrap();
    let back: serde_json::Value = serde_json::from_str(&text).unwrap();
    let again = learner.fit(x.clone(), &y, Some(&back), "task a dynamics").unwrap();
    let (h1, h2) = (&first.as_gp().unwrap().loghyp, &again.as_gp().unwrap().loghyp);
    assert!((h1 - h2).amax() < 1e-6, "a fit from its own optimum moved: {h1} vs {h2}");
    let foreign = serde_json::json!({"weights": [1.0]});
    match learner.fit(x, &y, Some(&foreign), "task a dynamics") {
        Err(e) => assert!(e.to_string().contains("task a dynamics: warm start"), "{e}"),
        Ok(_) => panic!("a warm start that is not a GP's was taken"),
    }
}
