//! Squashing of a control distribution into |u| ≤ u_max (sine or the original's trigonometric
//! saturation), chained with the moments of the unbounded ũ.

use crate::math::moments::{InputJacobians, Moments, MomentsWithJacobians, ParamJacobians};
use crate::math::scalar::{Scalar, c};
use crate::math::trig::{TrigOutput, sin_outputs, trig_moments, trig_moments_jac};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// How a policy bounds its output ũ to |u| ≤ u_max.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Squash {
    /// u = u_max·sin ũ (the original's gSin; the paper's policy).
    #[default]
    Sin,
    /// u = u_max·(9 sin ũ + sin 3ũ)/8 (the original's gSat, its cart-pole setting): flat at
    /// ±u_max up to the second derivative, so a policy reaches full force over a wider band of
    /// ũ than with a sine.
    Sat,
}

impl Squash {
    /// The bounded control at a deterministic ũ.
    pub fn apply(self, v: f64, u_max: f64) -> f64 {
        match self {
            Squash::Sin => u_max * v.sin(),
            Squash::Sat => u_max * (9.0 * v.sin() + (3.0 * v).sin()) / 8.0,
        }
    }

    /// The trigonometric terms whose sums per control are the controls: one per control for
    /// a sine, two (sin ũ, sin 3ũ) for the saturation.
    fn terms(self, u_max: &[f64]) -> Vec<TrigOutput> {
        let idx: Vec<usize> = (0..u_max.len()).collect();
        match self {
            Squash::Sin => sin_outputs(&idx, u_max),
            Squash::Sat => idx
                .iter()
                .flat_map(|&i| {
                    [TrigOutput::sin(i, 9.0 * u_max[i] / 8.0), TrigOutput::sin_of_multiple(i, u_max[i] / 8.0, 3.0)]
                })
                .collect(),
        }
    }

    fn terms_per_control(self) -> usize {
        match self {
            Squash::Sin => 1,
            Squash::Sat => 2,
        }
    }

    /// Generic forward code: the moments of u under ũ ~ N(m, s) (`cross` = s⁻¹cov(ũ, u)).
    pub fn moments<T: Scalar>(self, m: &DVector<T>, s: &DMatrix<T>, u_max: &[f64]) -> Moments<T> {
        let t = trig_moments(m, s, &self.terms(u_max));
        let r = self.terms_per_control();
        let f = u_max.len();
        let sum = |i: usize, v: &dyn Fn(usize) -> T| (0..r).fold(c::<T>(0.0), |acc, q| acc + v(r * i + q));
        Moments {
            mean: DVector::from_fn(f, |i, _| sum(i, &|j| t.mean[j])),
            cov: DMatrix::from_fn(f, f, |i, k| sum(i, &|j| sum(k, &|l| t.cov[(j, l)]))),
            cross: DMatrix::from_fn(m.len(), f, |a, i| sum(i, &|j| t.cross[(a, j)])),
        }
    }

    /// The same moments with analytic Jacobians w.r.t. m and s: the terms' Jacobians summed
    /// per control.
    pub fn moments_jac(self, m: &DVector<f64>, s: &DMatrix<f64>, u_max: &[f64]) -> MomentsWithJacobians {
        let t = trig_moments_jac(m, s, &self.terms(u_max));
        let r = self.terms_per_control();
        if r == 1 {
            return t;
        }
        let (d, f, e) = (m.len(), u_max.len(), r * u_max.len());
        // Row maps of the summation: control i ← terms r·i..r·i+r; covariance entry (i, k) ←
        // (j, l); cross entry (a, i) ← (a, j); all column-major vecs.
        let mean_rows = |i: usize| (0..r).map(move |q| r * i + q);
        let sum_rows = |src: &DMatrix<f64>, rows: usize, from: &dyn Fn(usize) -> Vec<usize>| {
            let maps: Vec<Vec<usize>> = (0..rows).map(from).collect();
            DMatrix::from_fn(rows, src.ncols(), |row, col| maps[row].iter().map(|&o| src[(o, col)]).sum())
        };
        let mean_from = |i: usize| mean_rows(i).collect::<Vec<_>>();
        let cov_from = |row: usize| {
            let (i, k) = (row % f, row / f);
            mean_rows(i).flat_map(|j| mean_rows(k).map(move |l| j + e * l)).collect::<Vec<_>>()
        };
        let cross_from = |row: usize| {
            let (a, i) = (row % d, row / d);
            mean_rows(i).map(|j| a + d * j).collect::<Vec<_>>()
        };
        let ti = &t.input;
        MomentsWithJacobians {
            moments: self.moments(m, s, u_max),
            input: InputJacobians {
                mean_m: sum_rows(&ti.mean_m, f, &mean_from),
                mean_s: sum_rows(&ti.mean_s, f, &mean_from),
                cov_m: sum_rows(&ti.cov_m, f * f, &cov_from),
                cov_s: sum_rows(&ti.cov_s, f * f, &cov_from),
                cross_m: sum_rows(&ti.cross_m, d * f, &cross_from),
                cross_s: sum_rows(&ti.cross_s, d * f, &cross_from),
            },
            params: None,
        }
    }
}

/// Squashes the moments of ũ (with their Jacobians w.r.t. the state moments and θ) through
/// `squash`. The input–output covariance follows the original's conCat:
/// s⁻¹cov(x, u) = s⁻¹cov(x, ũ) · S̃⁻¹cov(ũ, u).
pub fn squash_moments(inner: &MomentsWithJacobians, u_max: &DVector<f64>, squash: Squash) -> MomentsWithJacobians {
    let f = inner.moments.mean.len();
    let d = inner.moments.cross.nrows();
    let sq = squash.moments_jac(&inner.moments.mean, &inner.moments.cov, u_max.as_slice());
    let sj = &sq.input;
    let ct = &inner.moments.cross; // d×F
    let cs = &sq.moments.cross; // F×F
    let mean = sq.moments.mean.clone();
    let cov = sq.moments.cov.clone();
    let cross = ct * cs;

    // Chains one block of inner tangents (mean: F×K, cov: F²×K, cross: dF×K).
    let chain = |dm: &DMatrix<f64>, ds: &DMatrix<f64>, dc: &DMatrix<f64>| {
        let k = dm.ncols();
        let om = &sj.mean_m * dm + &sj.mean_s * ds;
        let os = &sj.cov_m * dm + &sj.cov_s * ds;
        let dcs = &sj.cross_m * dm + &sj.cross_s * ds; // F²×K, vec of F×F
        let mut oc = DMatrix::zeros(d * f, k);
        for j in 0..f {
            for r in 0..d {
                let row = r + d * j;
                for l in 0..f {
                    let a = cs[(l, j)];
                    let b = ct[(r, l)];
                    for col in 0..k {
                        oc[(row, col)] += dc[(r + d * l, col)] * a + b * dcs[(l + f * j, col)];
                    }
                }
            }
        }
        (om, os, oc)
    };
    let ij = &inner.input;
    let (mean_m, cov_m, cross_m) = chain(&ij.mean_m, &ij.cov_m, &ij.cross_m);
    let (mean_s, cov_s, cross_s) = chain(&ij.mean_s, &ij.cov_s, &ij.cross_s);
    let params = inner.params.as_ref().map(|p| {
        let (mean_p, cov_p, cross_p) = chain(&p.mean_p, &p.cov_p, &p.cross_p);
        ParamJacobians { mean_p, cov_p, cross_p }
    });
    MomentsWithJacobians {
        moments: Moments { mean, cov, cross },
        input: InputJacobians { mean_m, mean_s, cov_m, cov_s, cross_m, cross_s },
        params,
    }
}

/// Pulls the adjoints of the squashed moments (u) back to the adjoints of the moments of ũ,
/// given the moments of ũ: the reverse of [`squash_moments`].
pub fn squash_adjoint(inner: &Moments, u_max: &DVector<f64>, squash: Squash, bar: &Moments) -> Moments {
    let f = inner.mean.len();
    let sq = squash.moments_jac(&inner.mean, &inner.cov, u_max.as_slice());
    let sj = &sq.input;
    // cross = C̃ · Cs: adjoints of C̃ and of Cs.
    let cross = &bar.cross * sq.moments.cross.transpose();
    let bar_cs = inner.cross.transpose() * &bar.cross;
    let vm = DVector::from_column_slice(bar.cov.as_slice());
    let vc = DVector::from_column_slice(bar_cs.as_slice());
    let mean = sj.mean_m.tr_mul(&bar.mean) + sj.cov_m.tr_mul(&vm) + sj.cross_m.tr_mul(&vc);
    let cov = sj.mean_s.tr_mul(&bar.mean) + sj.cov_s.tr_mul(&vm) + sj.cross_s.tr_mul(&vc);
    Moments { mean, cov: DMatrix::from_column_slice(f, f, cov.as_slice()), cross }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::system::standard_normal;
    use rand::SeedableRng;
    use rand::rngs::StdRng;

    /// The analytic moments of both squashings against 4·10⁵ samples of a correlated 2-D ũ:
    /// mean, covariance and s⁻¹cov(ũ, u) within 4 standard errors (the formulas themselves;
    /// their derivatives are checked against dual numbers in the dual checks).
    #[test]
    fn squashed_moments_agree_with_monte_carlo() {
        let m = DVector::from_vec(vec![0.9, -0.4]);
        let s = DMatrix::from_row_slice(2, 2, &[0.3, 0.1, 0.1, 0.5]);
        let u_max = [2.0, 0.5];
        let chol = s.clone().cholesky().unwrap().l();
        for squash in [Squash::Sin, Squash::Sat] {
            let got = squash.moments(&m, &s, &u_max);
            let mut rng = StdRng::seed_from_u64(11);
            let n = 400_000;
            let samples: Vec<(DVector<f64>, DVector<f64>)> = (0..n)
                .map(|_| {
                    let x = &m + &chol * DVector::from_fn(2, |_, _| standard_normal(&mut rng));
                    let u = DVector::from_fn(2, |i, _| squash.apply(x[i], u_max[i]));
                    (x, u)
                })
                .collect();
            let nf = n as f64;
            let mean = samples.iter().fold(DVector::zeros(2), |acc, (_, u)| acc + u) / nf;
            for i in 0..2 {
                for k in 0..2 {
                    let prod: Vec<f64> = samples.iter().map(|(_, u)| (u[i] - mean[i]) * (u[k] - mean[k])).collect();
                    let cov = prod.iter().sum::<f64>() / nf;
                    let se = (prod.iter().map(|p| (p - cov).powi(2)).sum::<f64>() / nf / nf).sqrt();
                    assert!(
                        (got.cov[(i, k)] - cov).abs() < 4.0 * se,
                        "{squash:?} cov {i}{k}: {} vs {cov} ± {se}",
                        got.cov[(i, k)]
                    );
                    // s⁻¹cov(ũ, u): the cross-covariance sampled, then s⁻¹ applied.
                    let cross_sampled = samples.iter().map(|(x, u)| (x[k] - m[k]) * (u[i] - mean[i])).sum::<f64>() / nf;
                    let cross_analytic = (&s * got.cross.column(i))[k];
                    let scale = (s[(k, k)] * got.cov[(i, i)] / nf).sqrt();
                    assert!(
                        (cross_analytic - cross_sampled).abs() < 4.0 * scale,
                        "{squash:?} cov(ũ_{k}, u_{i}): {cross_analytic} vs {cross_sampled} ± {scale}"
                    );
                }
                let se = (got.cov[(i, i)] / nf).sqrt();
                assert!(
                    (got.mean[i] - mean[i]).abs() < 4.0 * se,
                    "{squash:?} mean {i}: {} vs {} ± {se}",
                    got.mean[i],
                    mean[i]
                );
            }
        }
    }

    #[test]
    fn the_saturation_is_flat_at_the_bound_and_within_it() {
        let h = std::f64::consts::FRAC_PI_2;
        assert!((Squash::Sat.apply(h, 3.0) - 3.0).abs() < 1e-15);
        // The first and second derivatives vanish at π/2, the sine's second does not.
        let d2 = |sq: Squash| (sq.apply(h + 1e-3, 1.0) - 2.0 * sq.apply(h, 1.0) + sq.apply(h - 1e-3, 1.0)) / 1e-6;
        assert!(d2(Squash::Sat).abs() < 1e-4 && (d2(Squash::Sin) + 1.0).abs() < 1e-4);
        assert!((0..1000).all(|k| Squash::Sat.apply(k as f64 * 0.01 - 5.0, 2.0).abs() <= 2.0));
    }
}
