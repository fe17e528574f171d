//! The GP training objective: negative log marginal likelihood of one output, plus the
//! original PILCO's penalty (hypCurb) on extreme length scales and signal-to-noise ratios.

use super::kernel::se_kernel;
use crate::error::{Result, check_dim};
use crate::math::linalg::{cholesky_inverse, cholesky_jitter};
use crate::math::scalar::{Scalar, c};
use nalgebra::{DMatrix, DVector};

/// The penalty that keeps hyperparameters in a sensible range:
/// Σ_d ((log ℓ_d − log std_d)/log ls)^p + ((log sf − log sn)/log snr)^p with p = 30.
#[derive(Clone, Debug)]
pub struct Curb {
    /// Largest typical signal-to-noise ratio (PILCO: 1000 in training, 500 by default).
    pub snr: f64,
    /// Largest typical ratio of a length scale to the input's spread (PILCO: 100).
    pub ls: f64,
    /// Spread of each input dimension (sample std, n−1 normalization).
    pub std: DVector<f64>,
}

const CURB_POWER: i32 = 30;

/// Refuses targets and hyperparameters that do not fit the n×D inputs (and a curb that does
/// not have D input spreads).
fn check_args(x_shape: (usize, usize), y_len: usize, h_len: usize, curb: Option<&Curb>) -> Result<()> {
    let (n, d) = x_shape;
    check_dim("GP training: targets (one per input row)", n, y_len)?;
    check_dim("GP training: log-hyperparameters (D + 2)", d + 2, h_len)?;
    if let Some(cb) = curb {
        check_dim("GP training: curb input spreads (D)", d, cb.std.len())?;
    }
    Ok(())
}

/// Generic forward code: NLML of targets `y` at inputs `x` with log-hyperparameters
/// `[log ℓ_1..D, log sf, log sn]`, plus the curb penalty when given.
pub fn nlml_generic<T: Scalar>(x: &DMatrix<T>, y: &DVector<T>, loghyp: &DVector<T>, curb: Option<&Curb>) -> Result<T> {
    check_args(x.shape(), y.len(), loghyp.len(), curb)?;
    let (n, d) = x.shape();
    let inv_ell2 = DVector::from_fn(d, |k, _| (loghyp[k] * c::<T>(-2.0)).exp());
    let sf2 = (loghyp[d] * c::<T>(2.0)).exp();
    let sn2 = (loghyp[d + 1] * c::<T>(2.0)).exp();
    let mut k = se_kernel(x, x, &inv_ell2, sf2);
    for i in 0..n {
        k[(i, i)] += sn2;
    }
    let ch = cholesky_jitter(&k, "GP training", 0)?;
    let alpha = ch.solve(y);
    let logdet: T = (0..n).map(|i| ch.l_dirty()[(i, i)].ln()).fold(T::zero(), |a, b| a + b);
    let mut f = y.dot(&alpha) * c::<T>(0.5) + logdet + c::<T>(0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln());
    if let Some(cb) = curb {
        for k in 0..d {
            f += ((loghyp[k] - c::<T>(cb.std[k].ln())) / c::<T>(cb.ls.ln())).powi(CURB_POWER);
        }
        f += ((loghyp[d] - loghyp[d + 1]) / c::<T>(cb.snr.ln())).powi(CURB_POWER);
    }
    Ok(f)
}

/// What the NLML's gradient and Hessian share: the kernel, the solve and the value.
struct Solved {
    inv_ell2: DVector<f64>,
    sn2: f64,
    /// The SE kernel matrix without the noise.
    kse: DMatrix<f64>,
    /// (K + sn²I)⁻¹ y.
    alpha: DVector<f64>,
    /// (K + sn²I)⁻¹.
    kinv: DMatrix<f64>,
    value: f64,
}

fn solve(x: &DMatrix<f64>, y: &DVector<f64>, loghyp: &DVector<f64>) -> Result<Solved> {
    let (n, d) = x.shape();
    let inv_ell2 = DVector::from_fn(d, |k, _| (-2.0 * loghyp[k]).exp());
    let sf2 = (2.0 * loghyp[d]).exp();
    let sn2 = (2.0 * loghyp[d + 1]).exp();
    let kse = se_kernel(x, x, &inv_ell2, sf2);
    let mut k = kse.clone();
    for i in 0..n {
        k[(i, i)] += sn2;
    }
    let ch = cholesky_jitter(&k, "GP training", 0)?;
    let alpha = ch.solve(y);
    let logdet: f64 = (0..n).map(|i| ch.l_dirty()[(i, i)].ln()).sum();
    let value = 0.5 * y.dot(&alpha) + logdet + 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln();
    Ok(Solved { inv_ell2, sn2, kse, alpha, kinv: cholesky_inverse(&ch), value })
}

/// NLML and its analytic gradient w.r.t. the log-hyperparameters.
pub fn nlml(x: &DMatrix<f64>, y: &DVector<f64>, loghyp: &DVector<f64>) -> Result<(f64, DVector<f64>)> {
    check_args(x.shape(), y.len(), loghyp.len(), None)?;
    let (n, d) = x.shape();
    let Solved { inv_ell2, sn2, kse, alpha, kinv, value: f } = solve(x, y, loghyp)?;
    // dF/dθ = ½ tr((K⁻¹ − ααᵀ) dK/dθ)
    let w = kinv - &alpha * alpha.transpose();
    let wk = w.component_mul(&kse);
    let mut g = DVector::zeros(d + 2);
    // Row sums of W∘K, the same for every input dimension.
    let r = DVector::from_fn(n, |i, _| wk.row(i).sum());
    for kk in 0..d {
        let xd = x.column(kk);
        // Σ_ij W_ij K_ij (x_i − x_j)² / ℓ²
        let quad: f64 = 2.0 * (0..n).map(|i| xd[i] * xd[i] * r[i]).sum::<f64>() - 2.0 * xd.dot(&(&wk * xd));
        g[kk] = 0.5 * quad * inv_ell2[kk];
    }
    g[d] = wk.sum();
    g[d + 1] = sn2 * w.trace();
    Ok((f, g))
}

/// NLML plus the curb penalty with its gradient and Hessian w.r.t. the log-hyperparameters:
/// what GP training's Newton steps need. With W = K⁻¹ − ααᵀ and K_i = ∂K/∂θ_i,
/// H_ij = ½ tr(W K_ij) − ½ tr(K⁻¹K_i K⁻¹K_j) + αᵀK_i K⁻¹K_j α.
pub fn nlml_with_curb_hessian(
    x: &DMatrix<f64>,
    y: &DVector<f64>,
    loghyp: &DVector<f64>,
    curb: &Curb,
) -> Result<(f64, DVector<f64>, DMatrix<f64>)> {
    check_args(x.shape(), y.len(), loghyp.len(), Some(curb))?;
    let (n, d) = x.shape();
    let p = d + 2;
    let Solved { inv_ell2, sn2, kse, alpha, kinv, value: mut f } = solve(x, y, loghyp)?;
    let w = &kinv - &alpha * alpha.transpose();
    // D_i = (x_ai − x_bi)²/ℓ_i², so ∂K/∂log ℓ_i = K∘D_i; ∂K/∂log sf = 2K; ∂K/∂log sn = 2sn²I.
    let dist: Vec<DMatrix<f64>> =
        (0..d).map(|i| DMatrix::from_fn(n, n, |a, b| (x[(a, i)] - x[(b, i)]).powi(2) * inv_ell2[i])).collect();
    let mut kd: Vec<DMatrix<f64>> = dist.iter().map(|di| kse.component_mul(di)).collect();
    kd.push(&kse * 2.0);
    let wk: Vec<DMatrix<f64>> = kd.iter().map(|ki| w.component_mul(ki)).collect();
    let mut g = DVector::zeros(p);
    for i in 0..=d {
        g[i] = 0.5 * wk[i].sum();
    }
    g[d + 1] = sn2 * w.trace();
    // K⁻¹K_i (for the noise, 2sn²K⁻¹), K_i α and K⁻¹K_i α.
    let mut a: Vec<DMatrix<f64>> = kd.iter().map(|ki| &kinv * ki).collect();
    a.push(&kinv * (2.0 * sn2));
    let b: Vec<DVector<f64>> = kd.iter().map(|ki| ki * &alpha).chain(std::iter::once(&alpha * (2.0 * sn2))).collect();
    let c: Vec<DVector<f64>> = b.iter().map(|bi| &kinv * bi).collect();
    let mut h = DMatrix::zeros(p, p);
    for i in 0..p {
        for j in 0..=i {
            // ½ tr(W K_ij), from the second derivatives of the kernel.
            let second = if i == d + 1 || j == d + 1 {
                if i == j { 2.0 * g[d + 1] } else { 0.0 }
            } else if i == d && j == d {
                2.0 * g[d]
            } else if i == d {
                2.0 * g[j]
            } else if i == j {
                0.5 * wk[i].component_mul(&dist[i]).sum() - 2.0 * g[i]
            } else {
                0.5 * wk[i].component_mul(&dist[j]).sum()
            };
            let trace = a[i].component_mul(&a[j].transpose()).sum();
            h[(i, j)] = second - 0.5 * trace + b[i].dot(&c[j]);
            h[(j, i)] = h[(i, j)];
        }
    }
    add_curb(loghyp, curb, &mut f, &mut g, Some(&mut h));
    Ok((f, g, h))
}

/// Adds the curb penalty to the NLML `f`, its gradient `g` and, when given, its Hessian `h`.
fn add_curb(loghyp: &DVector<f64>, curb: &Curb, f: &mut f64, g: &mut DVector<f64>, mut h: Option<&mut DMatrix<f64>>) {
    let d = curb.std.len();
    let pw = CURB_POWER as f64;
    let lls = curb.ls.ln();
    for k in 0..d {
        let t = (loghyp[k] - curb.std[k].ln()) / lls;
        *f += t.powi(CURB_POWER);
        g[k] += pw * t.powi(CURB_POWER - 1) / lls;
        if let Some(h) = h.as_deref_mut() {
            h[(k, k)] += pw * (pw - 1.0) * t.powi(CURB_POWER - 2) / (lls * lls);
        }
    }
    let lsnr = curb.snr.ln();
    let t = (loghyp[d] - loghyp[d + 1]) / lsnr;
    *f += t.powi(CURB_POWER);
    g[d] += pw * t.powi(CURB_POWER - 1) / lsnr;
    g[d + 1] -= pw * t.powi(CURB_POWER - 1) / lsnr;
    if let Some(h) = h {
        let hs = pw * (pw - 1.0) * t.powi(CURB_POWER - 2) / (lsnr * lsnr);
        h[(d, d)] += hs;
        h[(d + 1, d + 1)] += hs;
        h[(d, d + 1)] -= hs;
        h[(d + 1, d)] -= hs;
    }
}

/// NLML plus the curb penalty, with gradient.
pub fn nlml_with_curb(
    x: &DMatrix<f64>,
    y: &DVector<f64>,
    loghyp: &DVector<f64>,
    curb: &Curb,
) -> Result<(f64, DVector<f64>)> {
    check_args(x.shape(), y.len(), loghyp.len(), Some(curb))?;
    let (mut f, mut g) = nlml(x, y, loghyp)?;
    add_curb(loghyp, curb, &mut f, &mut g, None);
    Ok((f, g))
}
