//! Numerical failures that once passed silently: each is provoked here and must surface as an
//! error that names where it happened.

use mtpilco_core::cost::{Cost, SaturatingCost};
use mtpilco_core::math::moments::{InputJacobians, Moments, MomentsWithJacobians};
use mtpilco_core::model::DynamicsModel;
use mtpilco_core::policy::{EtaScaling, RbfPolicy, RbfPolicyData, Squash};
use mtpilco_core::rollout::objective::{Setting, TaskModel, check_psd, task_value};
use mtpilco_core::rollout::propagate::StateLayout;
use mtpilco_core::{Error, Result};
use nalgebra::{DMatrix, DVector};

/// A "model" of a 2-state system whose predicted change has the covariance `delta_cov`
/// (indefinite when asked), whatever the input.
struct FixedChange {
    delta_cov: DMatrix<f64>,
}

impl DynamicsModel for FixedChange {
    fn input_dim(&self) -> usize {
        3
    }
    fn output_dim(&self) -> usize {
        2
    }
    fn noise_variances(&self) -> DVector<f64> {
        DVector::from_element(2, 1e-4)
    }
    fn moments(&self, m: &DVector<f64>, _s: &DMatrix<f64>) -> Result<MomentsWithJacobians> {
        Ok(MomentsWithJacobians {
            moments: Moments {
                mean: DVector::zeros(2),
                cov: self.delta_cov.clone(),
                cross: DMatrix::zeros(m.len(), 2),
            },
            input: InputJacobians::zeros(m.len(), 2),
            params: None,
        })
    }
}

fn policy() -> RbfPolicy {
    RbfPolicy::new(RbfPolicyData {
        log_ell: DMatrix::zeros(2, 1),
        centers: DMatrix::from_fn(3, 2, |i, k| 0.1 * (i + k) as f64),
        targets: DMatrix::from_fn(3, 1, |i, _| 0.1 * i as f64),
        u_max: DVector::from_element(1, 1.0),
        squash: Squash::Sin,
    })
    .unwrap()
}

fn predict(delta_cov: DMatrix<f64>) -> Result<f64> {
    let cost = SaturatingCost::new(DMatrix::identity(2, 2), 1.0, DVector::zeros(2)).unwrap();
    let layout = StateLayout::plain(2);
    let setting = Setting {
        layout: &layout,
        cost: &cost,
        parametrization: &EtaScaling,
        m0: DVector::zeros(2),
        s0: DMatrix::identity(2, 2) * 0.01,
        horizon: 3,
    };
    let model = FixedChange { delta_cov };
    let task = TaskModel { name: "light".into(), dynamics: &model, eta: DVector::from_element(1, 1.0), cost: None };
    Ok(task_value(&setting, &task, &policy(), true)?.value)
}

#[test]
fn a_predicted_covariance_that_is_not_psd_is_an_error_naming_task_and_step() {
    // A proper change covariance predicts fine.
    assert!(predict(DMatrix::identity(2, 2) * 0.01).unwrap().is_finite());
    // An indefinite one (eigenvalues 3 and −1) is refused at the first step.
    let err = predict(DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0])).unwrap_err();
    match &err {
        Error::NotPsd { what, min_eig } => {
            assert!(what.contains("task light") && what.contains("step 1"), "{what}");
            assert!(*min_eig < -0.9, "{min_eig}");
        }
        other => panic!("expected NotPsd, got {other}"),
    }
    // Rounding-sized negative eigenvalues are not an error.
    let nearly = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 1.0 - 1e-14]);
    check_psd("rounding", &nearly).unwrap();
    assert!(matches!(check_psd("clear", &DMatrix::from_row_slice(2, 2, &[1.0, 0.9, 0.9, 1.0])), Ok(())));
    assert!(matches!(
        check_psd("clear", &DMatrix::from_row_slice(2, 2, &[1.0, 1.1, 1.1, 1.0])),
        Err(Error::NotPsd { .. })
    ));
}

#[test]
fn a_saturating_cost_that_cannot_invert_is_an_error_not_the_identity() {
    // W = 1/0.5² = 4; I + sW vanishes at s = −0.25 (and is negative below): no distribution.
    let cost = SaturatingCost::new(DMatrix::identity(1, 1), 0.5, DVector::zeros(1)).unwrap();
    let m = DVector::from_element(1, 0.3);
    assert!(cost.expected(&m, &DMatrix::from_element(1, 1, 0.1)).is_ok());
    for s in [-0.25, -1.0] {
        let err = cost.expected(&m, &DMatrix::from_element(1, 1, s)).unwrap_err();
        assert!(matches!(err, Error::Singular { .. }), "{err}");
        assert!(err.to_string().contains("saturating cost"), "{err}");
        assert!(cost.moments_jac(&m, &DMatrix::from_element(1, 1, s)).is_err());
    }
    // With exploration (E[c] + b·sd[c]) too.
    let explored = cost.clone().with_exploration(-0.2);
    assert!(explored.expected(&m, &DMatrix::from_element(1, 1, -0.25)).is_err());
}
