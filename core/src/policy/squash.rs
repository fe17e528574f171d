//! Sine squashing of a control distribution: u = u_max · sin(ũ), chained with the moments of ũ.

use crate::moments::{InputJacobians, Moments, MomentsWithJacobians, ParamJacobians};
use crate::trig::{sin_outputs, trig_moments_jac};
use nalgebra::{DMatrix, DVector};

/// Squashes the moments of ũ (with their Jacobians w.r.t. the state moments and θ) through
/// u = u_max·sin(ũ). The input–output covariance follows the original's conCat:
/// s⁻¹cov(x, u) = s⁻¹cov(x, ũ) · S̃⁻¹cov(ũ, u).
pub fn squash_sin(inner: &MomentsWithJacobians, u_max: &DVector<f64>) -> MomentsWithJacobians {
    let f = inner.moments.mean.len();
    let d = inner.moments.cross.nrows();
    let idx: Vec<usize> = (0..f).collect();
    let sq = trig_moments_jac(&inner.moments.mean, &inner.moments.cov, &sin_outputs(&idx, u_max.as_slice()));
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
/// given the moments of ũ: the reverse of [`squash_sin`].
pub fn squash_sin_adjoint(inner: &Moments, u_max: &DVector<f64>, bar: &Moments) -> Moments {
    let f = inner.mean.len();
    let idx: Vec<usize> = (0..f).collect();
    let sq = trig_moments_jac(&inner.mean, &inner.cov, &sin_outputs(&idx, u_max.as_slice()));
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
