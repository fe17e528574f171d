//! Exact moments of scaled sines and cosines of Gaussian inputs.
//!
//! One mechanism serves both the sine squashing of controls (`u = u_max·sin(ũ)`, the
//! original's gSin) and the trigonometric augmentation of angle states (`[sin q, cos q]`,
//! gTrig), and the original's trigonometric saturation (gSat, a sum of sin ũ and sin 3ũ):
//! every output is `scale · cos(freq·x_index − phase)`, with phase π/2 for a sine.

use crate::math::linalg::put_sym_row;
use crate::math::moments::{InputJacobians, Moments, MomentsWithJacobians};
use crate::math::scalar::{Scalar, c};
use nalgebra::{DMatrix, DVector};
use std::f64::consts::FRAC_PI_2;

/// One output `scale · cos(freq·x[index] − phase)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrigOutput {
    pub index: usize,
    pub scale: f64,
    pub phase: f64,
    pub freq: f64,
}

impl TrigOutput {
    /// `scale · sin(x[index])`.
    pub fn sin(index: usize, scale: f64) -> Self {
        Self { index, scale, phase: FRAC_PI_2, freq: 1.0 }
    }
    /// `scale · cos(x[index])`.
    pub fn cos(index: usize, scale: f64) -> Self {
        Self { index, scale, phase: 0.0, freq: 1.0 }
    }
    /// `scale · sin(freq·x[index])`.
    pub fn sin_of_multiple(index: usize, scale: f64, freq: f64) -> Self {
        Self { index, scale, phase: FRAC_PI_2, freq }
    }
}

/// Sine squashing of the inputs `indices` with amplitudes `scales` (gSin).
pub fn sin_outputs(indices: &[usize], scales: &[f64]) -> Vec<TrigOutput> {
    indices.iter().zip(scales).map(|(&i, &e)| TrigOutput::sin(i, e)).collect()
}

/// `[sin x_i, cos x_i]` for each angle index, interleaved (gTrig), with unit scale.
pub fn angle_outputs(indices: &[usize]) -> Vec<TrigOutput> {
    indices.iter().flat_map(|&i| [TrigOutput::sin(i, 1.0), TrigOutput::cos(i, 1.0)]).collect()
}

/// Generic forward code: the moments of the outputs under x ~ N(m, s).
pub fn trig_moments<T: Scalar>(m: &DVector<T>, s: &DMatrix<T>, outs: &[TrigOutput]) -> Moments<T> {
    let d = m.len();
    let e = outs.len();
    let half = c::<T>(0.5);
    let mut mean = DVector::<T>::zeros(e);
    let mut cross = DMatrix::<T>::zeros(d, e);
    for (j, o) in outs.iter().enumerate() {
        let (a, sc, ph, k) = (o.index, c::<T>(o.scale), c::<T>(o.phase), c::<T>(o.freq));
        let damp = (-s[(a, a)] * k * k * half).exp();
        mean[j] = sc * damp * (m[a] * k - ph).cos();
        cross[(a, j)] = -sc * k * damp * (m[a] * k - ph).sin();
    }
    let mut cov = DMatrix::<T>::zeros(e, e);
    for (j, oj) in outs.iter().enumerate() {
        for (k, ok) in outs.iter().enumerate() {
            let (a, b) = (oj.index, ok.index);
            let h = c::<T>(oj.scale * ok.scale) * half;
            let (kj, kk) = (c::<T>(oj.freq), c::<T>(ok.freq));
            let vm = s[(a, a)] * kj * kj + s[(b, b)] * kk * kk - (s[(a, b)] + s[(b, a)]) * kj * kk;
            let vp = s[(a, a)] * kj * kj + s[(b, b)] * kk * kk + (s[(a, b)] + s[(b, a)]) * kj * kk;
            let am = m[a] * kj - c(oj.phase) - m[b] * kk + c(ok.phase);
            let ap = m[a] * kj - c(oj.phase) + m[b] * kk - c(ok.phase);
            let ex = h * ((-vm * half).exp() * am.cos() + (-vp * half).exp() * ap.cos());
            cov[(j, k)] = ex - mean[j] * mean[k];
        }
    }
    Moments { mean, cov, cross }
}

/// The same moments with analytic Jacobians w.r.t. m and s.
pub fn trig_moments_jac(m: &DVector<f64>, s: &DMatrix<f64>, outs: &[TrigOutput]) -> MomentsWithJacobians {
    let d = m.len();
    let e = outs.len();
    let mom = trig_moments(m, s, outs);
    let mut jac = InputJacobians::zeros(d, e);
    for (j, o) in outs.iter().enumerate() {
        let (a, k2) = (o.index, o.freq * o.freq);
        jac.mean_m[(j, a)] = mom.cross[(a, j)];
        jac.mean_s[(j, a + d * a)] = -0.5 * k2 * mom.mean[j];
        let row = a + d * j;
        jac.cross_m[(row, a)] = -k2 * mom.mean[j];
        jac.cross_s[(row, a + d * a)] = -0.5 * k2 * mom.cross[(a, j)];
    }
    for (j, oj) in outs.iter().enumerate() {
        for (k, ok) in outs.iter().enumerate() {
            let (a, b) = (oj.index, ok.index);
            let h = 0.5 * oj.scale * ok.scale;
            let (kj, kk) = (oj.freq, ok.freq);
            let vm = s[(a, a)] * kj * kj + s[(b, b)] * kk * kk - (s[(a, b)] + s[(b, a)]) * kj * kk;
            let vp = s[(a, a)] * kj * kj + s[(b, b)] * kk * kk + (s[(a, b)] + s[(b, a)]) * kj * kk;
            let am = kj * m[a] - oj.phase - kk * m[b] + ok.phase;
            let ap = kj * m[a] - oj.phase + kk * m[b] - ok.phase;
            let (em, ep) = ((-0.5 * vm).exp(), (-0.5 * vp).exp());
            let row = j + e * k;
            let mut dm = DVector::zeros(d);
            dm[a] += h * kj * (-em * am.sin() - ep * ap.sin());
            dm[b] += h * kk * (em * am.sin() - ep * ap.sin());
            let gvm = -0.5 * h * em * am.cos();
            let gvp = -0.5 * h * ep * ap.cos();
            let mut g = DMatrix::zeros(d, d);
            g[(a, a)] += kj * kj * (gvm + gvp);
            g[(b, b)] += kk * kk * (gvm + gvp);
            g[(a, b)] += kj * kk * (-gvm + gvp);
            g[(b, a)] += kj * kk * (-gvm + gvp);
            // minus d(M_j M_k)
            let (mj, mk) = (mom.mean[j], mom.mean[k]);
            dm[a] -= mk * jac.mean_m[(j, a)];
            dm[b] -= mj * jac.mean_m[(k, b)];
            g[(a, a)] -= mk * jac.mean_s[(j, a + d * a)];
            g[(b, b)] -= mj * jac.mean_s[(k, b + d * b)];
            jac.cov_m.set_row(row, &dm.transpose());
            put_sym_row(&mut jac.cov_s, row, &g);
        }
    }
    MomentsWithJacobians { moments: mom, input: jac, params: None }
}
