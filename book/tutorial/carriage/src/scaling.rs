//! A task parametrization of the carriage's own: the load scaling that is exact for it. The
//! paper's u = η·π̄(x) scales the whole force with the load, but the rail's viscous friction
//! does not grow with the load. With m = η·m_ref, the force that gives a load the acceleration
//! π̄ gives the reference load is η·(π̄ − f·ẋ) + f·ẋ: u = η·π̄(x) + (1 − η)·f·ẋ (exact for a
//! force that follows the velocity; held over a control period, nearly).

// ANCHOR: scaling
use mtpilco::core::math::moments::{InputJacobians, Moments, MomentsWithJacobians, ParamJacobians, VjpPoint};
use mtpilco::core::policy::{EtaScaling, Policy, TaskParametrization};
use mtpilco::core::{Error, Result};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// `[parametrization] type = "load-scaling"`: u = η·π̄(x) + (1 − η)·friction·x[velocity].
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoadScaling {
    /// The viscous friction (N·s/m): the part of the force that does not grow with the load.
    pub friction: f64,
    /// Where the velocity is among the policy's inputs.
    pub velocity: usize,
}

impl LoadScaling {
    /// K of u = η·π̄(x) + Kᵀx: (1 − η)·friction at the velocity, d×1.
    fn k(&self, eta: &DVector<f64>, d: usize) -> DMatrix<f64> {
        DMatrix::from_fn(d, 1, |i, _| if i == self.velocity { (1.0 - eta[0]) * self.friction } else { 0.0 })
    }
}

/// How u's moments move along one direction, from how π̄'s moved (`base`, the mean, covariance
/// and input–output covariance s⁻¹cov(x, π̄)) and how the input's moved (`dm`, `ds`):
/// mean η·μ̄ + Kᵀm, cross η·C̄ + K, and covariance
/// η²·Σ̄ + KᵀsK + η·(Kᵀ s C̄ + (s C̄)ᵀ K), differentiated.
struct Along<'a> {
    eta: f64,
    k: &'a DMatrix<f64>,
    s: &'a DMatrix<f64>,
    cross: &'a DMatrix<f64>,
}

impl Along<'_> {
    fn moments(&self, base: &Moments, dm: &DVector<f64>, ds: &DMatrix<f64>) -> Moments {
        let (e, k) = (self.eta, self.k);
        let d_sc = ds * self.cross + self.s * &base.cross;
        Moments {
            mean: &base.mean * e + k.tr_mul(dm),
            cov: &base.cov * (e * e) + k.tr_mul(&(ds * k)) + (k.tr_mul(&d_sc) + d_sc.tr_mul(k)) * e,
            cross: &base.cross * e,
        }
    }
}

/// Column `col` of a Jacobian block as the moments it moves (mean F, covariance F×F, cross d×F).
fn column(mean: &DMatrix<f64>, cov: &DMatrix<f64>, cross: &DMatrix<f64>, col: usize, d: usize) -> Moments {
    let f = mean.nrows();
    Moments {
        mean: mean.column(col).into_owned(),
        cov: DMatrix::from_column_slice(f, f, cov.column(col).as_slice()),
        cross: DMatrix::from_column_slice(d, f, cross.column(col).as_slice()),
    }
}

/// Writes `m` into column `col` of the three Jacobian blocks.
fn put(blocks: (&mut DMatrix<f64>, &mut DMatrix<f64>, &mut DMatrix<f64>), col: usize, m: &Moments) {
    blocks.0.column_mut(col).copy_from(&m.mean);
    blocks.1.column_mut(col).copy_from_slice(m.cov.as_slice());
    blocks.2.column_mut(col).copy_from_slice(m.cross.as_slice());
}

#[typetag::serde(name = "load-scaling")]
impl TaskParametrization for LoadScaling {
    /// Also where the settings are checked: every experiment asks it before a session.
    fn base_input_dim(&self, state_inputs: usize, eta_dim: usize) -> Result<usize> {
        let invalid = |what: &str, reason: String| Error::Invalid { what: format!("parametrization.{what}"), reason };
        if !(self.friction.is_finite() && self.friction >= 0.0) {
            return Err(invalid("friction", format!("must be a number ≥ 0, got {}", self.friction)));
        }
        if self.velocity >= state_inputs {
            return Err(invalid("velocity", format!("{}: the policy has {state_inputs} inputs", self.velocity)));
        }
        EtaScaling.base_input_dim(state_inputs, eta_dim)
    }

    fn base_input(&self, _eta: &DVector<f64>, x: &DVector<f64>) -> DVector<f64> {
        x.clone()
    }

    fn act(&self, policy: &dyn Policy, eta: &DVector<f64>, x: &DVector<f64>) -> DVector<f64> {
        policy.act(x) * eta[0] + self.k(eta, x.len()).tr_mul(x)
    }

    /// Each column of u's Jacobians from the same column of π̄'s: the m-columns with dm a unit
    /// vector, the s-columns (i, j) with ds = (E_ij + E_ji)/2 (the symmetrized convention), the
    /// θ-columns with neither.
    fn moments(
        &self,
        policy: &dyn Policy,
        eta: &DVector<f64>,
        m: &DVector<f64>,
        s: &DMatrix<f64>,
        params: bool,
    ) -> Result<MomentsWithJacobians> {
        let base = policy.moments(m, s, params)?;
        let (d, f) = (m.len(), base.moments.mean.len());
        let k = self.k(eta, d);
        let along = Along { eta: eta[0], k: &k, s, cross: &base.moments.cross };
        let none = (DVector::zeros(d), DMatrix::zeros(d, d));
        let (e, pi) = (eta[0], &base.moments);
        let sc = s * &pi.cross;
        let moments = Moments {
            mean: &pi.mean * e + k.tr_mul(m),
            cov: &pi.cov * (e * e) + k.tr_mul(&(s * &k)) + (k.tr_mul(&sc) + sc.tr_mul(&k)) * e,
            cross: &pi.cross * e + &k,
        };
        let mut input = InputJacobians::zeros(d, f);
        let b = &base.input;
        for j in 0..d {
            let dm = DVector::from_fn(d, |i, _| if i == j { 1.0 } else { 0.0 });
            let moved = along.moments(&column(&b.mean_m, &b.cov_m, &b.cross_m, j, d), &dm, &none.1);
            put((&mut input.mean_m, &mut input.cov_m, &mut input.cross_m), j, &moved);
        }
        for col in 0..d * d {
            let (i, j) = (col % d, col / d);
            let ds = DMatrix::from_fn(d, d, |a, c| 0.5 * (f64::from(a == i && c == j) + f64::from(a == j && c == i)));
            let moved = along.moments(&column(&b.mean_s, &b.cov_s, &b.cross_s, col, d), &none.0, &ds);
            put((&mut input.mean_s, &mut input.cov_s, &mut input.cross_s), col, &moved);
        }
        let params = base.params.map(|p| {
            let mut out = ParamJacobians::zeros(d, f, p.mean_p.ncols());
            for col in 0..p.mean_p.ncols() {
                let moved = along.moments(&column(&p.mean_p, &p.cov_p, &p.cross_p, col, d), &none.0, &none.1);
                put((&mut out.mean_p, &mut out.cov_p, &mut out.cross_p), col, &moved);
            }
            out
        });
        Ok(MomentsWithJacobians { moments, input, params })
    }

    /// The adjoints of u's moments as π̄'s: the mean's scale by η, the covariance's by η², and
    /// the cross's gather η·(C̄ + s K (Σ̄ + Σ̄ᵀ)) through the covariance's η·(Kᵀ s C + Cᵀ s K).
    fn base_point(&self, eta: &DVector<f64>, point: VjpPoint) -> VjpPoint {
        let (e, k) = (eta[0], self.k(eta, point.m.len()));
        let bar = &point.bar;
        let cross = (&bar.cross + &point.s * &k * (&bar.cov + bar.cov.transpose())) * e;
        let bar = Moments { mean: &bar.mean * e, cov: &bar.cov * (e * e), cross };
        VjpPoint { m: point.m, s: point.s, bar }
    }
}
// ANCHOR_END: scaling

#[cfg(test)]
mod tests {
    use super::*;
    use mtpilco::core::check::{check_policy, monte_carlo_policy};
    use mtpilco::core::policy::{BoundedLinearPolicy, LinearPolicy, Squash};
    use mtpilco::core::system::System;
    use num_dual::Dual64;
    use rand::SeedableRng;

    /// A base policy under the parametrization, as one policy, so that core's checkers see
    /// the whole: its moments, their Jacobians, and θ's adjoint product through `base_point`.
    struct Scaled<'a> {
        par: &'a LoadScaling,
        base: &'a dyn Policy,
        eta: DVector<f64>,
    }

    impl Policy for Scaled<'_> {
        fn input_dim(&self) -> usize {
            self.base.input_dim()
        }
        fn control_dim(&self) -> usize {
            self.base.control_dim()
        }
        fn num_params(&self) -> usize {
            self.base.num_params()
        }
        fn params(&self) -> DVector<f64> {
            self.base.params()
        }
        fn set_params(&mut self, _: &DVector<f64>) -> Result<()> {
            unreachable!("the checks never set θ")
        }
        fn act(&self, x: &DVector<f64>) -> DVector<f64> {
            self.par.act(self.base, &self.eta, x)
        }
        fn moments(&self, m: &DVector<f64>, s: &DMatrix<f64>, params: bool) -> Result<MomentsWithJacobians> {
            self.par.moments(self.base, &self.eta, m, s, params)
        }
        fn param_vjp(&self, m: &DVector<f64>, s: &DMatrix<f64>, bar: &Moments) -> Result<DVector<f64>> {
            let point = VjpPoint { m: m.clone(), s: s.clone(), bar: bar.clone() };
            self.base.param_vjp_sum(&[self.par.base_point(&self.eta, point)])
        }
    }

    fn base(squash: Squash) -> BoundedLinearPolicy {
        let linear =
            LinearPolicy { a: DMatrix::from_row_slice(1, 2, &[-0.3, -0.15]), b: DVector::from_element(1, 0.2) };
        BoundedLinearPolicy::new(linear, DVector::from_element(1, 5.0), squash).unwrap()
    }

    /// The moments' derivatives along random directions of m, s and θ, against the same
    /// forward code in dual numbers (u = η·u_max·squash(A x + b) + (1 − η)·f·ẋ), and the moments
    /// themselves against samples of `act`.
    #[test]
    fn its_derivatives_are_those_of_dual_numbers_and_its_moments_those_of_samples() {
        let par = LoadScaling { friction: 1.3, velocity: 1 };
        let m = DVector::from_vec(vec![0.2, -0.4]);
        let s = DMatrix::from_row_slice(2, 2, &[0.04, 0.01, 0.01, 0.09]);
        for squash in [Squash::Sin, Squash::Sat] {
            let base = base(squash);
            for eta in [0.5, 1.0, 3.0] {
                let scaled = Scaled { par: &par, base: &base, eta: DVector::from_element(1, eta) };
                let forward = |m: &DVector<Dual64>, s: &DMatrix<Dual64>, theta: &DVector<Dual64>| {
                    let a = DMatrix::from_column_slice(1, 2, &theta.as_slice()[..2]);
                    let b = DVector::from_column_slice(&theta.as_slice()[2..]);
                    let sq = squash.moments(&(&a * m + b), &(&a * s * a.transpose()), &[5.0]);
                    let pi_cross = a.transpose() * &sq.cross;
                    let k = DMatrix::from_fn(2, 1, |i, _| Dual64::from(if i == 1 { (1.0 - eta) * 1.3 } else { 0.0 }));
                    let e = Dual64::from(eta);
                    let sc = s * &pi_cross;
                    Ok(Moments {
                        mean: sq.mean * e + k.transpose() * m,
                        cov: sq.cov * (e * e)
                            + k.transpose() * s * &k
                            + (k.transpose() * &sc + sc.transpose() * &k) * e,
                        cross: pi_cross * e + k,
                    })
                };
                check_policy(&scaled, forward, &m, &s, 4, 7).unwrap_or_else(|e| panic!("{squash:?}, η {eta}: {e}"));
                monte_carlo_policy(&scaled, &m, &s, 20_000, 0.0, 11)
                    .unwrap_or_else(|e| panic!("{squash:?}, η {eta}: {e}"));
            }
        }
    }

    /// What makes it the carriage's own: a load η times the reference one, driven by
    /// η·π̄ + (1 − η)·f·ẋ, moves as the reference load driven by π̄ — exactly for a force that
    /// follows the velocity, and to a tenth of the paper's η·π̄ deviation with the force held
    /// over each 0.1 s period.
    #[test]
    fn every_load_moves_as_the_reference_load_does() {
        let policy = base(Squash::Sin);
        let run = |mass: f64, par: &dyn TaskParametrization, eta: f64| {
            let mut carriage = crate::Carriage { mass, friction: 1.0, force_limit: 1e3, sensor_sd: [0.0, 0.0] };
            let eta = DVector::from_element(1, eta);
            let mut ctrl = |_: usize, x: &DVector<f64>| par.act(&policy, &eta, x);
            carriage.run_trial(&mut ctrl, 30, &mut rand::rngs::StdRng::seed_from_u64(1)).unwrap()
        };
        let load_scaling = LoadScaling { friction: 1.0, velocity: 1 };
        let reference = run(1.0, &load_scaling, 1.0);
        let deviation = |trial: &mtpilco::core::system::Trajectory| {
            trial.states.iter().zip(&reference.states).map(|(a, b)| (a[0] - b[0]).abs()).fold(0.0, f64::max)
        };
        for mass in [0.5, 3.0] {
            let own = deviation(&run(mass, &load_scaling, mass));
            let paper = deviation(&run(mass, &EtaScaling, mass));
            assert!(own < 0.1 * paper, "{mass} kg: {own} m off the reference load's path, η·π̄ {paper} m");
        }
    }
}
