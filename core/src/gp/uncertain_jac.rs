//! Exact moment matching through a GP at N(m, s) with analytic derivatives (f64 hot path).
//!
//! Values agree with [`super::uncertain::uncertain_moments`]; derivatives are tested against
//! dual numbers evaluated through that generic code. The derivatives of the covariance are
//! sums over n×n weight matrices contracted once (O(n²D) per output pair), never per entry.

use super::kernel::{SeHyper, se_kernel};
use super::uncertain::{MEAN_ONLY_JITTER, Variant};
use crate::error::{Result, check_dim};
use crate::linalg::{cholesky_jitter, inverse, matmul, matmul_nt, matmul_tn, put_sym_row};
use crate::moments::{InputJacobians, Moments, MomentsWithJacobians, ParamJacobians};
use crate::vexp::exp_in_place;
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

/// A GP posterior ready for repeated moment matching: the training solve is done once.
#[derive(Clone, Debug)]
pub struct GpPosterior {
    /// Training inputs (n×D).
    pub inputs: DMatrix<f64>,
    /// (K + sn²I)⁻¹ y per output (n×E).
    pub beta: DMatrix<f64>,
    /// Log-hyperparameters ((D+2)×E).
    pub loghyp: DMatrix<f64>,
    hyp: Vec<SeHyper<f64>>,
    /// (K + sn²I)⁻¹ per output.
    kinv: Vec<DMatrix<f64>>,
    /// Noise-free kernel matrix per output (needed for derivatives w.r.t. the training set).
    kse: Vec<DMatrix<f64>>,
    variant: Variant,
}

/// What one output pair (a, b) contributes: the Q-weighted sums and their derivatives.
struct PairTerms {
    t: f64,
    dt_dm: DVector<f64>,
    dt_ds: DMatrix<f64>,
    /// Q and the pieces needed for parameter derivatives (mean-only variant).
    q: DMatrix<f64>,
    wq: DMatrix<f64>,
    psi: DMatrix<f64>,
}

impl GpPosterior {
    /// Solves the training system for every output. `name` is used in errors.
    pub fn new(
        inputs: DMatrix<f64>,
        targets: &DMatrix<f64>,
        loghyp: DMatrix<f64>,
        variant: Variant,
        name: &str,
    ) -> Result<Self> {
        let (n, d) = inputs.shape();
        check_dim(&format!("{name}: training targets rows"), n, targets.nrows())?;
        check_dim(&format!("{name}: hyperparameter rows (D+2)"), d + 2, loghyp.nrows())?;
        check_dim(
            &format!("{name}: hyperparameter columns (outputs)"),
            targets.ncols(),
            loghyp.ncols(),
        )?;
        let e = targets.ncols();
        let hyp: Vec<SeHyper<f64>> = (0..e).map(|a| SeHyper::from_log(&loghyp, a)).collect();
        let mut beta = DMatrix::zeros(n, e);
        let mut kinv = Vec::with_capacity(e);
        let mut kse = Vec::with_capacity(e);
        for (a, h) in hyp.iter().enumerate() {
            let k = se_kernel(&inputs, &inputs, &h.inv_ell2, h.sf2);
            let mut kn = k.clone();
            for i in 0..n {
                kn[(i, i)] += h.sn2;
            }
            let ch = cholesky_jitter(&kn, name, a)?;
            beta.set_column(a, &ch.solve(&targets.column(a).into_owned()));
            kinv.push(ch.inverse());
            kse.push(k);
        }
        Ok(Self {
            inputs,
            beta,
            loghyp,
            hyp,
            kinv,
            kse,
            variant,
        })
    }

    /// Input dimension D.
    pub fn input_dim(&self) -> usize {
        self.inputs.ncols()
    }

    /// Number of outputs E.
    pub fn output_dim(&self) -> usize {
        self.beta.ncols()
    }

    /// Noise variances sn² per output.
    pub fn noise_variances(&self) -> DVector<f64> {
        DVector::from_iterator(self.hyp.len(), self.hyp.iter().map(|h| h.sn2))
    }

    /// Mean and variance of each output at a deterministic input (variance of the latent f).
    pub fn predict(&self, x: &DVector<f64>) -> (DVector<f64>, DVector<f64>) {
        let e = self.output_dim();
        let xr = x.transpose();
        let mut mean = DVector::zeros(e);
        let mut var = DVector::zeros(e);
        for (a, h) in self.hyp.iter().enumerate() {
            let ks = se_kernel(
                &self.inputs,
                &DMatrix::from_row_slice(1, x.len(), xr.as_slice()),
                &h.inv_ell2,
                h.sf2,
            );
            let ks = ks.column(0);
            mean[a] = ks.dot(&self.beta.column(a));
            var[a] = (h.sf2 - (ks.transpose() * &self.kinv[a] * ks)[(0, 0)]).max(0.0);
        }
        (mean, var)
    }

    /// Moments at N(m, s) with Jacobians w.r.t. m and s; with `params`, also w.r.t.
    /// [vec(inputs); vec(targets); vec(loghyp)] (mean-only variant only).
    pub fn moments(&self, m: &DVector<f64>, s: &DMatrix<f64>, params: bool) -> Result<MomentsWithJacobians> {
        let x = &self.inputs;
        let (n, d) = x.shape();
        let e = self.output_dim();
        check_dim("GP moment matching: input mean", d, m.len())?;
        check_dim("GP moment matching: input covariance", d, s.nrows())?;
        let nu = DMatrix::from_fn(n, d, |i, k| x[(i, k)] - m[k]);
        let eye = DMatrix::<f64>::identity(d, d);

        let mut mom = Moments {
            mean: DVector::zeros(e),
            cov: DMatrix::zeros(e, e),
            cross: DMatrix::zeros(d, e),
        };
        let mut jac = InputJacobians::zeros(d, e);
        let np = n * d + n * e + (d + 2) * e;
        let mut pj = params.then(|| ParamJacobians::zeros(d, e, np));
        let off_t = n * d;
        let off_h = n * d + n * e;

        // Per-output mean terms.
        let mut a_mats = Vec::with_capacity(e);
        let mut qs = Vec::with_capacity(e);
        let mut us = Vec::with_capacity(e);
        let mut dmean_ds = Vec::with_capacity(e);
        for (a, h) in self.hyp.iter().enumerate() {
            let lam = DMatrix::from_diagonal(&h.inv_ell2);
            let b = s * &lam + &eye;
            let a_mat = &lam * inverse(&b, "GP moment matching: I + s Λ⁻¹")?;
            let cst = h.sf2 / b.determinant().sqrt();
            let u = matmul(&nu, &a_mat);
            let q = DVector::from_fn(n, |i, _| cst * (-0.5 * nu.row(i).dot(&u.row(i))).exp());
            let w = q.component_mul(&self.beta.column(a));
            let mean = w.sum();
            let v = matmul_tn(&u, &DMatrix::from_column_slice(n, 1, w.as_slice()))
                .column(0)
                .into_owned();
            let nmat = matmul_tn(&scale_rows(&u, &w), &u);
            let dv_dm = &nmat - &a_mat * mean;
            mom.mean[a] = mean;
            mom.cross.set_column(a, &v);
            jac.mean_m.set_row(a, &v.transpose());
            let dmds = &dv_dm * 0.5;
            put_sym_row(&mut jac.mean_s, a, &dmds);
            for r in 0..d {
                for k in 0..d {
                    jac.cross_m[(r + d * a, k)] = dv_dm[(r, k)];
                }
            }
            // dV_r/ds_kl = −A_rk V_l + ½ Σ_i w_i u_ir u_ik u_il − ½ A_kl V_r
            for r in 0..d {
                let mut g = DMatrix::zeros(d, d);
                for i in 0..n {
                    let wr = w[i] * u[(i, r)];
                    for l in 0..d {
                        for k in 0..d {
                            g[(k, l)] += 0.5 * wr * u[(i, k)] * u[(i, l)];
                        }
                    }
                }
                for l in 0..d {
                    for k in 0..d {
                        g[(k, l)] -= a_mat[(r, k)] * v[l] + 0.5 * a_mat[(k, l)] * v[r];
                    }
                }
                put_sym_row(&mut jac.cross_s, r + d * a, &g);
            }
            if let Some(pj) = pj.as_mut() {
                let ell2 = h.inv_ell2.map(|x| 1.0 / x);
                let dlq = DMatrix::from_fn(n, d, |i, k| {
                    -(ell2[k] * a_mat[(k, k)] - 1.0) + ell2[k] * u[(i, k)].powi(2)
                });
                // Mean M_a.
                let mut dx = DMatrix::zeros(n, d);
                for i in 0..n {
                    for k in 0..d {
                        dx[(i, k)] = -w[i] * u[(i, k)];
                    }
                }
                let mut dh = DVector::zeros(d + 2);
                for k in 0..d {
                    dh[k] = (0..n).map(|i| w[i] * dlq[(i, k)]).sum();
                }
                dh[d] = 2.0 * mean;
                self.add_param_row(&mut pj.mean_p, a, a, &q, &dx, &dh, off_t, off_h);
                // Cross V_ra.
                for r in 0..d {
                    let g = q.component_mul(&u.column(r));
                    let mut dx = DMatrix::zeros(n, d);
                    for i in 0..n {
                        for k in 0..d {
                            dx[(i, k)] = w[i] * (a_mat[(r, k)] - u[(i, r)] * u[(i, k)]);
                        }
                    }
                    let mut dh = DVector::zeros(d + 2);
                    for k in 0..d {
                        dh[k] = -2.0 * ell2[k] * a_mat[(r, k)] * v[k]
                            + (0..n).map(|i| w[i] * u[(i, r)] * dlq[(i, k)]).sum::<f64>();
                    }
                    dh[d] = 2.0 * v[r];
                    self.add_param_row(&mut pj.cross_p, r + d * a, a, &g, &dx, &dh, off_t, off_h);
                }
            }
            a_mats.push(a_mat);
            qs.push(q);
            us.push(u);
            dmean_ds.push(dmds);
        }

        // Output pairs, independent work.
        let pairs: Vec<(usize, usize)> = (0..e).flat_map(|a| (0..=a).map(move |b| (a, b))).collect();
        let terms: Vec<PairTerms> = pairs
            .par_iter()
            .map(|&(a, b)| self.pair_terms(a, b, s, &nu))
            .collect::<Result<_>>()?;
        for (&(a, b), pt) in pairs.iter().zip(&terms) {
            {
                let mut v = pt.t - mom.mean[a] * mom.mean[b];
                if a == b {
                    v += match self.variant {
                        Variant::Full => self.hyp[a].sf2,
                        Variant::MeanOnly => MEAN_ONLY_JITTER,
                    };
                }
                mom.cov[(a, b)] = v;
                mom.cov[(b, a)] = v;
                let (ma, mb) = (mom.mean[a], mom.mean[b]);
                let dm = &pt.dt_dm - mom.cross.column(a) * mb - mom.cross.column(b) * ma;
                let ds = &pt.dt_ds - &dmean_ds[a] * mb - &dmean_ds[b] * ma;
                for row in [a + e * b, b + e * a] {
                    jac.cov_m.set_row(row, &dm.transpose());
                    put_sym_row(&mut jac.cov_s, row, &ds);
                }
                if let Some(pj) = pj.as_mut() {
                    let row = self.pair_param_row(a, b, pt, &nu, &mom, &qs, &us, &a_mats, np, off_t, off_h);
                    pj.cov_p.set_row(a + e * b, &row.transpose());
                    pj.cov_p.set_row(b + e * a, &row.transpose());
                }
            }
        }
        Ok(MomentsWithJacobians {
            moments: mom,
            input: jac,
            params: pj,
        })
    }

    /// Σ_ij W_ij Q_ij for the output pair (a, b) and its derivatives w.r.t. m and s.
    fn pair_terms(&self, a: usize, b: usize, s: &DMatrix<f64>, nu: &DMatrix<f64>) -> Result<PairTerms> {
        let (n, d) = nu.shape();
        let (ha, hb) = (&self.hyp[a], &self.hyp[b]);
        let lab = &ha.inv_ell2 + &hb.inv_ell2;
        let r = s * DMatrix::from_diagonal(&lab) + DMatrix::identity(d, d);
        let ri = inverse(&r, "GP moment matching: I + s(Λa⁻¹+Λb⁻¹)")?;
        let psi = {
            let p = &ri * s;
            (&p + p.transpose()) * 0.5
        };
        let det_r = r.determinant();
        let ya = scale_cols(nu, &ha.inv_ell2);
        let yb = scale_cols(nu, &hb.inv_ell2);
        let za = matmul(&ya, &psi);
        let ea = DVector::from_fn(n, |i, _| {
            ha.sf2.ln() - 0.5 * nu.row(i).dot(&ya.row(i)) + 0.5 * ya.row(i).dot(&za.row(i))
        });
        let eb = if a == b {
            ea.clone()
        } else {
            let zb = matmul(&yb, &psi);
            DVector::from_fn(n, |j, _| {
                hb.sf2.ln() - 0.5 * nu.row(j).dot(&yb.row(j)) + 0.5 * yb.row(j).dot(&zb.row(j))
            })
        };
        // Q_ij = exp(ea_i + eb_j + za_i·yb_j) / √det R, and W̃ = (β_a β_bᵀ [− K⁻¹]) ∘ Q, in one
        // pass over the column-major storage (Q is symmetric when a = b: half the exps).
        let mut q = matmul_nt(&za, &yb);
        let log_inv_sqrt_det = -0.5 * det_r.ln();
        let ba = self.beta.column(a);
        let bb = self.beta.column(b);
        let kinv = (self.variant == Variant::Full && a == b).then(|| self.kinv[a].as_slice());
        let mut wq = DMatrix::zeros(n, n);
        let mut rs = DVector::zeros(n);
        let mut cs = DVector::zeros(n);
        {
            let qs = q.as_mut_slice();
            let ws = wq.as_mut_slice();
            let bav = ba.as_slice();
            let bbv = bb.as_slice();
            for j in 0..n {
                let top = if a == b { j + 1 } else { n };
                let (eb_j, bb_j) = (eb[j], bbv[j]);
                let qcol = &mut qs[n * j..n * j + top];
                for (i, qv) in qcol.iter_mut().enumerate() {
                    *qv += ea[i] + eb_j + log_inv_sqrt_det;
                }
                exp_in_place(qcol);
                let mut csum = 0.0;
                for i in 0..top {
                    let idx = i + n * j;
                    let wv = (bav[i] * bb_j - kinv.map_or(0.0, |k| k[idx])) * qs[idx];
                    ws[idx] = wv;
                    rs[i] += wv;
                    csum += wv;
                }
                cs[j] += csum;
            }
            if a == b {
                // Mirror the strict upper triangle into the lower one.
                for j in 0..n {
                    for i in 0..j {
                        let (up, lo) = (i + n * j, j + n * i);
                        qs[lo] = qs[up];
                        ws[lo] = ws[up];
                        rs[j] += ws[up];
                        cs[i] += ws[up];
                    }
                }
            }
        }
        let t = rs.sum();
        let dt_dm = ri.transpose() * (matmul_tn(&ya, &col(&rs)) + matmul_tn(&yb, &col(&cs))).column(0);
        let h = matmul_tn(&ya, &matmul(&wq, &yb));
        let g = matmul_tn(&scale_rows(&ya, &rs), &ya) + matmul_tn(&scale_rows(&yb, &cs), &yb) + &h + h.transpose();
        let dt_ds = ri.transpose() * g * &ri * 0.5 - ri.transpose() * DMatrix::from_diagonal(&lab) * (0.5 * t);
        Ok(PairTerms {
            t,
            dt_dm,
            dt_ds,
            q,
            wq,
            psi,
        })
    }

    /// Adds to row `row` of `jac` the derivative of an output whose partial derivatives are:
    /// `g` w.r.t. β of output `a`, `dx` w.r.t. the inputs (direct), `dh` w.r.t. the
    /// log-hyperparameters of output `a` (direct). The part through β = (K + sn²I)⁻¹y is
    /// added here.
    #[allow(clippy::too_many_arguments)]
    fn add_param_row(
        &self,
        jac: &mut DMatrix<f64>,
        row: usize,
        a: usize,
        g: &DVector<f64>,
        dx: &DMatrix<f64>,
        dh: &DVector<f64>,
        off_t: usize,
        off_h: usize,
    ) {
        let (n, d) = self.inputs.shape();
        let h = &self.kinv[a] * g;
        let beta = self.beta.column(a);
        let k = &self.kse[a];
        let lam = &self.hyp[a].inv_ell2;
        // Γ = (hβᵀ + βhᵀ) ∘ K
        let mut gamma = k.clone();
        for (j, mut col) in gamma.column_iter_mut().enumerate() {
            let (hj, bj) = (h[j], beta[j]);
            for (i, g) in col.iter_mut().enumerate() {
                *g *= h[i] * bj + beta[i] * hj;
            }
        }
        let g1 = row_sums(&gamma);
        let gx = matmul(&gamma, &self.inputs);
        for kk in 0..d {
            for i in 0..n {
                let via = lam[kk] * (g1[i] * self.inputs[(i, kk)] - gx[(i, kk)]);
                jac[(row, i + n * kk)] += dx[(i, kk)] + via;
            }
        }
        for i in 0..n {
            jac[(row, off_t + i + n * a)] += h[i];
        }
        let hrow = off_h + (d + 2) * a;
        for kk in 0..d {
            let xd = self.inputs.column(kk);
            let quad: f64 = (0..n).map(|i| xd[i] * xd[i] * g1[i]).sum::<f64>() - xd.dot(&gx.column(kk));
            jac[(row, hrow + kk)] += dh[kk] - lam[kk] * quad;
        }
        let kb = k * beta;
        jac[(row, hrow + d)] += dh[d] - 2.0 * h.dot(&kb);
        jac[(row, hrow + d + 1)] += dh[d + 1] - 2.0 * self.hyp[a].sn2 * h.dot(&beta);
    }

    /// The parameter-Jacobian row of cov(a, b) (mean-only variant).
    #[allow(clippy::too_many_arguments)]
    fn pair_param_row(
        &self,
        a: usize,
        b: usize,
        pt: &PairTerms,
        nu: &DMatrix<f64>,
        mom: &Moments,
        qs: &[DVector<f64>],
        us: &[DMatrix<f64>],
        a_mats: &[DMatrix<f64>],
        np: usize,
        off_t: usize,
        off_h: usize,
    ) -> DVector<f64> {
        let (n, d) = nu.shape();
        let (ha, hb) = (&self.hyp[a], &self.hyp[b]);
        let ya = scale_cols(nu, &ha.inv_ell2);
        let yb = scale_cols(nu, &hb.inv_ell2);
        let za = matmul(&ya, &pt.psi);
        let zb = matmul(&yb, &pt.psi);
        let wq = &pt.wq;
        let rs = row_sums(wq);
        let cs = col_sums(wq);
        let wzb = matmul(wq, &zb);
        let wtza = matmul_tn(wq, &za);
        let wyb = matmul(wq, &yb);
        let wtya = matmul_tn(wq, &ya);
        // Direct derivative of T w.r.t. the inputs (both roles).
        let mut dx = DMatrix::zeros(n, d);
        let ta = matmul(&(scale_rows(&ya, &rs) + wyb), &pt.psi);
        let tb = matmul(&(scale_rows(&yb, &cs) + wtya), &pt.psi);
        for k in 0..d {
            for i in 0..n {
                dx[(i, k)] = -(rs[i] * nu[(i, k)] - ta[(i, k)]) * ha.inv_ell2[k]
                    - (cs[i] * nu[(i, k)] - tb[(i, k)]) * hb.inv_ell2[k];
            }
        }
        // Direct derivative of T w.r.t. 1/ℓ² of each side, then log ℓ.
        let mut dla = DVector::zeros(d);
        let mut dlb = DVector::zeros(d);
        for k in 0..d {
            let mut s2 = 0.0;
            let mut sa = 0.0;
            let mut sb = 0.0;
            let mut na = 0.0;
            let mut nb = 0.0;
            for i in 0..n {
                s2 += rs[i] * za[(i, k)].powi(2) + cs[i] * zb[(i, k)].powi(2) + 2.0 * za[(i, k)] * wzb[(i, k)];
                sa += nu[(i, k)] * (rs[i] * za[(i, k)] + wzb[(i, k)]);
                sb += nu[(i, k)] * (cs[i] * zb[(i, k)] + wtza[(i, k)]);
                na += rs[i] * nu[(i, k)].powi(2);
                nb += cs[i] * nu[(i, k)].powi(2);
            }
            let common = -0.5 * pt.t * pt.psi[(k, k)] - 0.5 * s2;
            dla[k] = -2.0 * ha.inv_ell2[k] * (-0.5 * na + common + sa);
            dlb[k] = -2.0 * hb.inv_ell2[k] * (-0.5 * nb + common + sb);
        }
        let mut row = DMatrix::zeros(1, np);
        let (ma, mb) = (mom.mean[a], mom.mean[b]);
        // Partials of −M_a M_b through the mean terms of each side.
        let mean_direct = |side: usize| -> (DMatrix<f64>, DVector<f64>) {
            let h = &self.hyp[side];
            let u = &us[side];
            let w = qs[side].component_mul(&self.beta.column(side));
            let am = &a_mats[side];
            let mut dxm = DMatrix::zeros(n, d);
            let mut dhm = DVector::zeros(d + 2);
            for k in 0..d {
                let ell2 = 1.0 / h.inv_ell2[k];
                for i in 0..n {
                    dxm[(i, k)] = -w[i] * u[(i, k)];
                    dhm[k] += w[i] * (-(ell2 * am[(k, k)] - 1.0) + ell2 * u[(i, k)].powi(2));
                }
            }
            dhm[d] = 2.0 * mom.mean[side];
            (dxm, dhm)
        };
        let (dxa, dha) = mean_direct(a);
        let qb = &pt.q * self.beta.column(b);
        if a == b {
            let g = &qb * 2.0 - &qs[a] * (2.0 * ma);
            let dxt = &dx - &dxa * (2.0 * ma);
            let mut dh = DVector::zeros(d + 2);
            for k in 0..d {
                dh[k] = dla[k] + dlb[k] - 2.0 * ma * dha[k];
            }
            dh[d] = 4.0 * pt.t - 2.0 * ma * dha[d];
            self.add_param_row(&mut row, 0, a, &g, &dxt, &dh, off_t, off_h);
        } else {
            let (dxb, dhb) = mean_direct(b);
            let qta = pt.q.transpose() * self.beta.column(a);
            let ga = &qb - &qs[a] * mb;
            let gb = &qta - &qs[b] * ma;
            let mut dha_t = DVector::zeros(d + 2);
            let mut dhb_t = DVector::zeros(d + 2);
            for k in 0..d {
                dha_t[k] = dla[k] - mb * dha[k];
                dhb_t[k] = dlb[k] - ma * dhb[k];
            }
            dha_t[d] = 2.0 * pt.t - mb * dha[d];
            dhb_t[d] = 2.0 * pt.t - ma * dhb[d];
            let dxt = &dx - &dxa * mb - &dxb * ma;
            self.add_param_row(&mut row, 0, a, &ga, &dxt, &dha_t, off_t, off_h);
            self.add_param_row(&mut row, 0, b, &gb, &DMatrix::zeros(n, d), &dhb_t, off_t, off_h);
        }
        row.row(0).transpose()
    }
}

fn scale_cols(x: &DMatrix<f64>, f: &DVector<f64>) -> DMatrix<f64> {
    DMatrix::from_fn(x.nrows(), x.ncols(), |i, k| x[(i, k)] * f[k])
}

fn col(v: &DVector<f64>) -> DMatrix<f64> {
    DMatrix::from_column_slice(v.len(), 1, v.as_slice())
}

fn scale_rows(x: &DMatrix<f64>, f: &DVector<f64>) -> DMatrix<f64> {
    DMatrix::from_fn(x.nrows(), x.ncols(), |i, k| x[(i, k)] * f[i])
}

fn row_sums(x: &DMatrix<f64>) -> DVector<f64> {
    let mut r = DVector::zeros(x.nrows());
    for col in x.column_iter() {
        r += col;
    }
    r
}

fn col_sums(x: &DMatrix<f64>) -> DVector<f64> {
    DVector::from_iterator(x.ncols(), x.column_iter().map(|c| c.sum()))
}
