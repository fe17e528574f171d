//! Exact moment matching through a GP at N(m, s) with analytic derivatives (f64 hot path).
//!
//! Values agree with [`super::uncertain::uncertain_moments`]; derivatives are tested against
//! dual numbers evaluated through that generic code. Covariance derivatives are sums over n×n
//! weight matrices contracted once (O(n²D) per output pair), never per entry.
//!
//! Derivatives w.r.t. the training set and hyperparameters (needed for the RBF policy) are
//! built from [`Partials`]: the direct partial derivatives of one output scalar plus its
//! partial w.r.t. β = (K + sn²I)⁻¹y, turned into a full derivative by [`GpPosterior::add_partials`].
//! The same partials serve a whole Jacobian (one output at a time) and an adjoint product
//! (outputs weighted and summed first, one solve per GP output).

use super::kernel::{SeHyper, se_kernel};
use super::pair_kernel::{PairExtra, PairInputs, pair_sums};
use super::uncertain::{MEAN_ONLY_JITTER, Variant};
use crate::error::{Result, check_dim};
use crate::math::linalg::{cholesky_inverse, cholesky_jitter_used, inverse, matmul, matmul_tn, put_sym_row, sum};
use crate::math::moments::{InputJacobians, Moments, MomentsWithJacobians, ParamJacobians, VjpPoint};
use crate::math::vexp::exp_in_place;
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

/// Below this many training points, the output pairs of one moment-matching step are done on
/// the calling thread (waking another costs more than the work).
const PARALLEL_MIN_POINTS: usize = 64;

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
    /// The largest jitter (relative to the mean diagonal) its factorizations needed.
    jitter: f64,
}

/// Per-output quantities of the mean and input–output covariance at N(m, s).
struct OutputTerms {
    /// (s + Λ)⁻¹.
    a_mat: DMatrix<f64>,
    /// q_i = sf² |sΛ⁻¹+I|^(−½) exp(−½ ν_iᵀ(s+Λ)⁻¹ν_i).
    q: DVector<f64>,
    /// Rows u_i = (s+Λ)⁻¹ν_i.
    u: DMatrix<f64>,
    /// w = β ∘ q.
    w: DVector<f64>,
    mean: f64,
    /// s⁻¹ cov(x, f).
    v: DVector<f64>,
    /// dM/ds (D×D).
    dmean_ds: DMatrix<f64>,
}

/// What one output pair (a, b) contributes: Σ_ij W̃_ij and its derivatives.
struct PairTerms {
    t: f64,
    dt_dm: DVector<f64>,
    dt_ds: DMatrix<f64>,
    /// Contractions of Q and W̃ for parameter derivatives (when asked for).
    extra: Option<PairExtra>,
    /// W̃·yb and the row and column sums of W̃ = weights ∘ Q.
    wyb: DMatrix<f64>,
    rs: DVector<f64>,
    cs: DVector<f64>,
    psi: DMatrix<f64>,
}

/// Partial derivatives of one output scalar, holding β fixed (`dx`, `dh`), and w.r.t. β of one
/// GP output (`g`).
#[derive(Clone, Debug)]
struct Partials {
    /// ∂/∂β_a (n).
    g: DVector<f64>,
    /// ∂/∂inputs, direct (n×D).
    dx: DMatrix<f64>,
    /// ∂/∂log-hyperparameters of output a, direct (D+2).
    dh: DVector<f64>,
}

impl Partials {
    fn zeros(n: usize, d: usize) -> Self {
        Self { g: DVector::zeros(n), dx: DMatrix::zeros(n, d), dh: DVector::zeros(d + 2) }
    }

    fn axpy(&mut self, w: f64, o: &Partials) {
        self.g.axpy(w, &o.g, 1.0);
        self.dx += &o.dx * w;
        self.dh.axpy(w, &o.dh, 1.0);
    }
}

impl GpPosterior {
    /// The largest jitter (relative to the mean diagonal) its factorizations needed: 0 when
    /// the kernel matrices factored as they are.
    pub fn jitter(&self) -> f64 {
        self.jitter
    }

    /// The same posterior, recording the jitter the solution it was built from needed.
    pub(crate) fn with_jitter(self, jitter: f64) -> Self {
        Self { jitter, ..self }
    }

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
        check_dim(&format!("{name}: hyperparameter columns (outputs)"), targets.ncols(), loghyp.ncols())?;
        let e = targets.ncols();
        let hyp: Vec<SeHyper<f64>> = (0..e).map(|a| SeHyper::from_log(&loghyp, a)).collect();
        let mut beta = DMatrix::zeros(n, e);
        let mut kinv = Vec::with_capacity(e);
        let mut kse = Vec::with_capacity(e);
        let mut jitter = 0.0f64;
        for (a, h) in hyp.iter().enumerate() {
            let k = se_kernel(&inputs, &inputs, &h.inv_ell2, h.sf2);
            let mut kn = k.clone();
            for i in 0..n {
                kn[(i, i)] += h.sn2;
            }
            let (ch, used) = cholesky_jitter_used(&kn, name, a)?;
            jitter = jitter.max(used);
            beta.set_column(a, &ch.solve(&targets.column(a).into_owned()));
            kinv.push(cholesky_inverse(&ch));
            kse.push(k);
        }
        Ok(Self { inputs, beta, loghyp, hyp, kinv, kse, variant, jitter })
    }

    /// A latent-function posterior given by its support points, β and the matrix that
    /// replaces (K + sn²I)⁻¹ in the predictive variance: how a sparse approximation (FITC:
    /// inducing inputs, β = Σ K_uf Λ⁻¹ y and K_uu⁻¹ − Σ) plugs into the same moment matching.
    pub fn from_solution(
        inputs: DMatrix<f64>,
        beta: DMatrix<f64>,
        loghyp: DMatrix<f64>,
        kinv: Vec<DMatrix<f64>>,
    ) -> Result<Self> {
        let (n, d) = inputs.shape();
        let e = beta.ncols();
        check_dim("GP posterior: β rows (support points)", n, beta.nrows())?;
        check_dim("GP posterior: hyperparameter rows (D+2)", d + 2, loghyp.nrows())?;
        check_dim("GP posterior: hyperparameter columns (outputs)", e, loghyp.ncols())?;
        check_dim("GP posterior: variance matrices (outputs)", e, kinv.len())?;
        let hyp: Vec<SeHyper<f64>> = (0..e).map(|a| SeHyper::from_log(&loghyp, a)).collect();
        let kse = hyp.iter().map(|h| se_kernel(&inputs, &inputs, &h.inv_ell2, h.sf2)).collect();
        Ok(Self { inputs, beta, loghyp, hyp, kinv, kse, variant: Variant::Full, jitter: 0.0 })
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
        let xr = DMatrix::from_row_slice(1, x.len(), x.as_slice());
        let mut mean = DVector::zeros(e);
        let mut var = DVector::zeros(e);
        for (a, h) in self.hyp.iter().enumerate() {
            let ks = se_kernel(&self.inputs, &xr, &h.inv_ell2, h.sf2);
            let ks = ks.column(0);
            mean[a] = ks.dot(&self.beta.column(a));
            var[a] = (h.sf2 - (ks.transpose() * &self.kinv[a] * ks)[(0, 0)]).max(0.0);
        }
        (mean, var)
    }

    fn centered(&self, m: &DVector<f64>, s: &DMatrix<f64>) -> Result<DMatrix<f64>> {
        let (n, d) = self.inputs.shape();
        check_dim("GP moment matching: input mean", d, m.len())?;
        check_dim("GP moment matching: input covariance", d, s.nrows())?;
        Ok(DMatrix::from_fn(n, d, |i, k| self.inputs[(i, k)] - m[k]))
    }

    fn output_terms(&self, a: usize, s: &DMatrix<f64>, nu: &DMatrix<f64>) -> Result<OutputTerms> {
        let (n, d) = nu.shape();
        let h = &self.hyp[a];
        let lam = DMatrix::from_diagonal(&h.inv_ell2);
        let b = s * &lam + DMatrix::identity(d, d);
        let a_mat = &lam * inverse(&b, "GP moment matching: I + s Λ⁻¹")?;
        let log_c = h.sf2.ln() - 0.5 * b.determinant().ln();
        let u = matmul(nu, &a_mat);
        let mut q = DVector::from_fn(n, |i, _| log_c - 0.5 * (0..d).map(|k| nu[(i, k)] * u[(i, k)]).sum::<f64>());
        exp_in_place(q.as_mut_slice());
        let w = q.component_mul(&self.beta.column(a));
        let mean = w.sum();
        let v = matmul_tn(&u, &col(&w)).column(0).into_owned();
        let dmean_ds = (matmul_tn(&scale_rows(&u, &w), &u) - &a_mat * mean) * 0.5;
        Ok(OutputTerms { a_mat, q, u, w, mean, v, dmean_ds })
    }

    fn var_offset(&self, a: usize) -> f64 {
        match self.variant {
            Variant::Full => self.hyp[a].sf2,
            Variant::MeanOnly => MEAN_ONLY_JITTER,
        }
    }

    /// Moments at N(m, s) with Jacobians w.r.t. m and s; with `params`, also w.r.t.
    /// [vec(inputs); vec(targets); vec(loghyp)].
    pub fn moments(&self, m: &DVector<f64>, s: &DMatrix<f64>, params: bool) -> Result<MomentsWithJacobians> {
        let (n, d) = self.inputs.shape();
        let e = self.output_dim();
        let nu = self.centered(m, s)?;
        let mut mom = Moments { mean: DVector::zeros(e), cov: DMatrix::zeros(e, e), cross: DMatrix::zeros(d, e) };
        let mut jac = InputJacobians::zeros(d, e);
        let mut pj = params.then(|| ParamJacobians::zeros(d, e, self.num_params()));

        let outs: Vec<OutputTerms> = (0..e).map(|a| self.output_terms(a, s, &nu)).collect::<Result<_>>()?;
        for (a, o) in outs.iter().enumerate() {
            mom.mean[a] = o.mean;
            mom.cross.set_column(a, &o.v);
            jac.mean_m.set_row(a, &o.v.transpose());
            put_sym_row(&mut jac.mean_s, a, &o.dmean_ds);
            for r in 0..d {
                for k in 0..d {
                    jac.cross_m[(r + d * a, k)] = 2.0 * o.dmean_ds[(r, k)];
                }
            }
            // dV_r/ds_kl = ½ Σ_i w_i u_ir u_ik u_il − A_rk V_l − ½ A_kl V_r
            for r in 0..d {
                let wr = DVector::from_fn(n, |i, _| 0.5 * o.w[i] * o.u[(i, r)]);
                let mut g = matmul_tn(&scale_rows(&o.u, &wr), &o.u);
                for l in 0..d {
                    for k in 0..d {
                        g[(k, l)] -= o.a_mat[(r, k)] * o.v[l] + 0.5 * o.a_mat[(k, l)] * o.v[r];
                    }
                }
                put_sym_row(&mut jac.cross_s, r + d * a, &g);
            }
            if let Some(pj) = pj.as_mut() {
                self.add_partials(&mut pj.mean_p, a, a, &self.mean_partials(a, o));
                for r in 0..d {
                    let mut vbar = DVector::zeros(d);
                    vbar[r] = 1.0;
                    self.add_partials(&mut pj.cross_p, r + d * a, a, &self.cross_partials(a, o, &vbar));
                }
            }
        }

        let pairs: Vec<(usize, usize)> = (0..e).flat_map(|a| (0..=a).map(move |b| (a, b))).collect();
        let keep_q = params;
        let pair = |&(a, b): &(usize, usize)| self.pair_terms(a, b, s, &nu, keep_q);
        let terms: Vec<PairTerms> = if self.parallel_worth_it() {
            pairs.par_iter().map(pair).collect::<Result<_>>()?
        } else {
            pairs.iter().map(pair).collect::<Result<_>>()?
        };
        for (&(a, b), pt) in pairs.iter().zip(&terms) {
            let (oa, ob) = (&outs[a], &outs[b]);
            let mut v = pt.t - oa.mean * ob.mean;
            if a == b {
                v += self.var_offset(a);
            }
            mom.cov[(a, b)] = v;
            mom.cov[(b, a)] = v;
            let dm = &pt.dt_dm - &oa.v * ob.mean - &ob.v * oa.mean;
            let ds = &pt.dt_ds - &oa.dmean_ds * ob.mean - &ob.dmean_ds * oa.mean;
            for row in [a + e * b, b + e * a] {
                jac.cov_m.set_row(row, &dm.transpose());
                put_sym_row(&mut jac.cov_s, row, &ds);
            }
            if let Some(pj) = pj.as_mut() {
                let (pa, pb) = self.pair_partials(a, b, pt, &nu, &outs);
                let row = a + e * b;
                self.add_partials(&mut pj.cov_p, row, a, &pa);
                if let Some(pb) = pb {
                    self.add_partials(&mut pj.cov_p, row, b, &pb);
                }
                let copy = pj.cov_p.row(row).into_owned();
                pj.cov_p.set_row(b + e * a, &copy);
            }
        }
        Ok(MomentsWithJacobians { moments: mom, input: jac, params: pj })
    }

    /// Whether a step's n×n work is large enough to pay for handing it to other threads.
    fn parallel_worth_it(&self) -> bool {
        self.inputs.nrows() >= PARALLEL_MIN_POINTS
    }

    /// Number of entries of [vec(inputs); vec(targets); vec(loghyp)].
    pub fn num_params(&self) -> usize {
        let (n, d) = self.inputs.shape();
        let e = self.output_dim();
        n * d + n * e + (d + 2) * e
    }

    /// The adjoint product Σ bar · ∂moments/∂[vec(inputs); vec(targets); vec(loghyp)] at
    /// N(m, s), where `bar` holds the adjoints of the mean, the covariance and the
    /// input–output covariance.
    pub fn param_vjp(&self, m: &DVector<f64>, s: &DMatrix<f64>, bar: &Moments) -> Result<DVector<f64>> {
        self.param_vjp_sum(&[VjpPoint { m: m.clone(), s: s.clone(), bar: bar.clone() }])
    }

    /// Σ_k of the adjoint products at several points (the steps of a horizon). The points are
    /// independent work; the part through β = (K + sn²I)⁻¹y is done once per GP output for
    /// the whole sum.
    pub fn param_vjp_sum(&self, points: &[VjpPoint]) -> Result<DVector<f64>> {
        let inputs: Vec<(DVector<f64>, DMatrix<f64>)> = points.iter().map(|p| (p.m.clone(), p.s.clone())).collect();
        self.param_vjp_sum_with(&inputs, &|k, _| points[k].bar.clone())
    }

    /// Like [`Self::param_vjp_sum`], with the adjoints at point k computed by `adjoint(k,
    /// moments)` from this GP's output moments there (so that a caller who chains a map after
    /// the GP, like the policy's squashing, needs no second pass through the GP).
    pub fn param_vjp_sum_with(
        &self,
        inputs: &[(DVector<f64>, DMatrix<f64>)],
        adjoint: &(dyn Fn(usize, &Moments) -> Moments + Sync),
    ) -> Result<DVector<f64>> {
        let (n, d) = self.inputs.shape();
        let e = self.output_dim();
        let point =
            |(k, (m, s)): (usize, &(DVector<f64>, DMatrix<f64>))| self.weighted_partials(m, s, &|mom| adjoint(k, mom));
        let per_point: Vec<Vec<Partials>> = if self.parallel_worth_it() {
            inputs.par_iter().enumerate().map(point).collect::<Result<_>>()?
        } else {
            inputs.iter().enumerate().map(point).collect::<Result<_>>()?
        };
        // Summed in point order, so that the result does not depend on how threads split the
        // work (a session must replay bit for bit).
        let mut acc: Vec<Partials> = (0..e).map(|_| Partials::zeros(n, d)).collect();
        for p in &per_point {
            for (a, b) in acc.iter_mut().zip(p) {
                a.axpy(1.0, b);
            }
        }
        let mut row = DMatrix::zeros(1, self.num_params());
        for (a, p) in acc.iter().enumerate() {
            self.add_partials(&mut row, 0, a, p);
        }
        Ok(DVector::from_row_slice(row.as_slice()))
    }

    /// The partials of bar · moments at one point, summed per GP output; `adjoint` gives bar
    /// from the moments.
    fn weighted_partials(
        &self,
        m: &DVector<f64>,
        s: &DMatrix<f64>,
        adjoint: &dyn Fn(&Moments) -> Moments,
    ) -> Result<Vec<Partials>> {
        let (n, d) = self.inputs.shape();
        let e = self.output_dim();
        let nu = self.centered(m, s)?;
        let outs: Vec<OutputTerms> = (0..e).map(|a| self.output_terms(a, s, &nu)).collect::<Result<_>>()?;
        let mut pairs = Vec::with_capacity(e * (e + 1) / 2);
        let mut mom = Moments { mean: DVector::zeros(e), cov: DMatrix::zeros(e, e), cross: DMatrix::zeros(d, e) };
        for (a, o) in outs.iter().enumerate() {
            mom.mean[a] = o.mean;
            mom.cross.set_column(a, &o.v);
        }
        for a in 0..e {
            for b in 0..=a {
                let pt = self.pair_terms(a, b, s, &nu, true)?;
                let mut v = pt.t - outs[a].mean * outs[b].mean;
                if a == b {
                    v += self.var_offset(a);
                }
                mom.cov[(a, b)] = v;
                mom.cov[(b, a)] = v;
                pairs.push((a, b, pt));
            }
        }
        let bar = adjoint(&mom);
        let mut acc: Vec<Partials> = (0..e).map(|_| Partials::zeros(n, d)).collect();
        for (a, o) in outs.iter().enumerate() {
            acc[a].axpy(bar.mean[a], &self.mean_partials(a, o));
            acc[a].axpy(1.0, &self.cross_partials(a, o, &bar.cross.column(a).into_owned()));
        }
        for (a, b, pt) in &pairs {
            let (a, b) = (*a, *b);
            let weight = if a == b { bar.cov[(a, a)] } else { bar.cov[(a, b)] + bar.cov[(b, a)] };
            if weight != 0.0 {
                let (pa, pb) = self.pair_partials(a, b, pt, &nu, &outs);
                acc[a].axpy(weight, &pa);
                if let Some(pb) = pb {
                    acc[b].axpy(weight, &pb);
                }
            }
        }
        Ok(acc)
    }

    /// Partials of the mean M_a.
    fn mean_partials(&self, a: usize, o: &OutputTerms) -> Partials {
        let (n, d) = self.inputs.shape();
        let ell2 = self.hyp[a].inv_ell2.map(|x| 1.0 / x);
        let mut p = Partials { g: o.q.clone(), dx: -scale_rows(&o.u, &o.w), dh: DVector::zeros(d + 2) };
        for k in 0..d {
            let base = -(ell2[k] * o.a_mat[(k, k)] - 1.0);
            p.dh[k] = (0..n).map(|i| o.w[i] * (base + ell2[k] * o.u[(i, k)].powi(2))).sum();
        }
        p.dh[d] = 2.0 * o.mean;
        p
    }

    /// Partials of Σ_r vbar_r V_ra (the input–output covariance of output a, weighted).
    fn cross_partials(&self, a: usize, o: &OutputTerms, vbar: &DVector<f64>) -> Partials {
        let (n, d) = self.inputs.shape();
        let ell2 = self.hyp[a].inv_ell2.map(|x| 1.0 / x);
        let uv = matmul(&o.u, &col(vbar)).column(0).into_owned(); // (u V̄)_i
        let av = &o.a_mat * vbar;
        let mut p = Partials { g: o.q.component_mul(&uv), dx: DMatrix::zeros(n, d), dh: DVector::zeros(d + 2) };
        for k in 0..d {
            for i in 0..n {
                p.dx[(i, k)] = o.w[i] * (av[k] - uv[i] * o.u[(i, k)]);
            }
            let base = -(ell2[k] * o.a_mat[(k, k)] - 1.0);
            p.dh[k] = -2.0 * ell2[k] * av[k] * o.v[k]
                + (0..n).map(|i| o.w[i] * uv[i] * (base + ell2[k] * o.u[(i, k)].powi(2))).sum::<f64>();
        }
        p.dh[d] = 2.0 * vbar.dot(&o.v);
        p
    }

    /// Σ_ij W̃_ij Q_ij for the output pair (a, b) and its derivatives w.r.t. m and s.
    fn pair_terms(&self, a: usize, b: usize, s: &DMatrix<f64>, nu: &DMatrix<f64>, keep_q: bool) -> Result<PairTerms> {
        let (n, d) = nu.shape();
        let (ha, hb) = (&self.hyp[a], &self.hyp[b]);
        let lab = &ha.inv_ell2 + &hb.inv_ell2;
        let r = s * DMatrix::from_diagonal(&lab) + DMatrix::identity(d, d);
        let ri = inverse(&r, "GP moment matching: I + s(Λa⁻¹+Λb⁻¹)")?;
        let psi = {
            let p = &ri * s;
            (&p + p.transpose()) * 0.5
        };
        let log_inv_sqrt_det = -0.5 * r.determinant().ln();
        let ya = scale_cols(nu, &ha.inv_ell2);
        let yb = scale_cols(nu, &hb.inv_ell2);
        let za = matmul(&ya, &psi);
        let zb = matmul(&yb, &psi);
        let log_k = |h: &SeHyper<f64>, y: &DMatrix<f64>, z: &DMatrix<f64>| {
            DVector::from_fn(n, |i, _| {
                h.sf2.ln() + (0..d).map(|k| y[(i, k)] * (0.5 * z[(i, k)] - 0.5 * nu[(i, k)])).sum::<f64>()
            })
        };
        let ea = log_k(ha, &ya, &za);
        let eb = if a == b { ea.clone() } else { log_k(hb, &yb, &zb) };
        // Q_ij = exp(ea_i + eb_j + za_i·yb_j) / √det R and W̃ = (β_a β_bᵀ [− K⁻¹]) ∘ Q, reduced
        // column by column (Q is symmetric when a = b, but skipping a triangle does not pay).
        let eb_det: Vec<f64> = eb.iter().map(|e| e + log_inv_sqrt_det).collect();
        let (ba, bb) = (self.beta.column(a).into_owned(), self.beta.column(b).into_owned());
        let sums = pair_sums(
            &PairInputs {
                za: &za,
                yb: &yb,
                ya: &ya,
                zb: &zb,
                ea: ea.as_slice(),
                eb: &eb_det,
                ba: ba.as_slice(),
                bb: bb.as_slice(),
                kinv: (self.variant == Variant::Full && a == b).then(|| &self.kinv[a]),
            },
            keep_q,
        );
        let (rs, cs) = (sums.rs, sums.cs);
        let t = sum(rs.as_slice());
        let dt_dm = ri.transpose() * (matmul_tn(&ya, &col(&rs)) + matmul_tn(&yb, &col(&cs))).column(0);
        let h = matmul_tn(&ya, &sums.wyb);
        let g = matmul_tn(&scale_rows(&ya, &rs), &ya) + matmul_tn(&scale_rows(&yb, &cs), &yb) + &h + h.transpose();
        let dt_ds = ri.transpose() * g * &ri * 0.5 - ri.transpose() * DMatrix::from_diagonal(&lab) * (0.5 * t);
        Ok(PairTerms { t, dt_dm, dt_ds, extra: sums.extra, wyb: sums.wyb, rs, cs, psi })
    }

    /// Partials of cov(a, b) = T_ab − M_a M_b (+ const): for output a and, when b ≠ a, for b
    /// (the input derivative is carried by a's partials).
    fn pair_partials(
        &self,
        a: usize,
        b: usize,
        pt: &PairTerms,
        nu: &DMatrix<f64>,
        outs: &[OutputTerms],
    ) -> (Partials, Option<Partials>) {
        let (n, d) = nu.shape();
        let (ha, hb) = (&self.hyp[a], &self.hyp[b]);
        let x = pt.extra.as_ref().expect("pair terms kept the contractions for parameter derivatives");
        let ya = scale_cols(nu, &ha.inv_ell2);
        let yb = scale_cols(nu, &hb.inv_ell2);
        let za = matmul(&ya, &pt.psi);
        let zb = matmul(&yb, &pt.psi);
        let (rs, cs) = (&pt.rs, &pt.cs);
        let (wzb, wtza, wtya) = (&x.wzb, &x.wtza, &x.wtya);
        // Direct derivative of T w.r.t. the inputs, as the a-point and as the b-point.
        let ta = matmul(&(scale_rows(&ya, rs) + &pt.wyb), &pt.psi);
        let tb = matmul(&(scale_rows(&yb, cs) + wtya), &pt.psi);
        let dx_t = DMatrix::from_fn(n, d, |i, k| {
            -(rs[i] * nu[(i, k)] - ta[(i, k)]) * ha.inv_ell2[k] - (cs[i] * nu[(i, k)] - tb[(i, k)]) * hb.inv_ell2[k]
        });
        // Direct derivative of T w.r.t. log ℓ of each side (through 1/ℓ²).
        let mut dla = DVector::zeros(d);
        let mut dlb = DVector::zeros(d);
        for k in 0..d {
            let (mut s2, mut sa, mut sb, mut na, mut nb) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for i in 0..n {
                let (x, y) = (za[(i, k)], zb[(i, k)]);
                s2 += rs[i] * x * x + cs[i] * y * y + 2.0 * x * wzb[(i, k)];
                sa += nu[(i, k)] * (rs[i] * x + wzb[(i, k)]);
                sb += nu[(i, k)] * (cs[i] * y + wtza[(i, k)]);
                na += rs[i] * nu[(i, k)].powi(2);
                nb += cs[i] * nu[(i, k)].powi(2);
            }
            let common = -0.5 * pt.t * pt.psi[(k, k)] - 0.5 * s2;
            dla[k] = -2.0 * ha.inv_ell2[k] * (-0.5 * na + common + sa);
            dlb[k] = -2.0 * hb.inv_ell2[k] * (-0.5 * nb + common + sb);
        }
        let (oa, ob) = (&outs[a], &outs[b]);
        let ma_p = self.mean_partials(a, oa);
        if a == b {
            // T_aa − M_a²: both roles belong to output a.
            let mut p = Partials { g: &x.q_bb * 2.0, dx: dx_t, dh: DVector::zeros(d + 2) };
            for k in 0..d {
                p.dh[k] = dla[k] + dlb[k];
            }
            p.dh[d] = 4.0 * pt.t;
            p.axpy(-2.0 * oa.mean, &ma_p);
            (p, None)
        } else {
            let mb_p = self.mean_partials(b, ob);
            let mut pa = Partials { g: x.q_bb.clone(), dx: dx_t, dh: DVector::zeros(d + 2) };
            let mut pb = Partials { g: x.qt_ba.clone(), dx: DMatrix::zeros(n, d), dh: DVector::zeros(d + 2) };
            for k in 0..d {
                pa.dh[k] = dla[k];
                pb.dh[k] = dlb[k];
            }
            pa.dh[d] = 2.0 * pt.t;
            pb.dh[d] = 2.0 * pt.t;
            pa.axpy(-ob.mean, &ma_p);
            pb.axpy(-oa.mean, &mb_p);
            (pa, Some(pb))
        }
    }

    /// Adds to row `row` of `jac` the full derivative of an output scalar with partials `p`
    /// w.r.t. β and the hyperparameters of GP output `a`: the direct parts plus the part
    /// through β = (K + sn²I)⁻¹ y.
    fn add_partials(&self, jac: &mut DMatrix<f64>, row: usize, a: usize, p: &Partials) {
        let (n, d) = self.inputs.shape();
        let e = self.output_dim();
        let (off_t, off_h) = (n * d, n * d + n * e);
        let h = &self.kinv[a] * &p.g;
        let beta = self.beta.column(a);
        let k = &self.kse[a];
        let lam = &self.hyp[a].inv_ell2;
        // ∂/∂K̃ = −h βᵀ; with Γ = (hβᵀ + βhᵀ) ∘ K the input and length-scale parts are
        // contractions of Γ with the inputs.
        let mut gamma = k.clone();
        for (j, mut c) in gamma.column_iter_mut().enumerate() {
            let (hj, bj) = (h[j], beta[j]);
            for (i, gv) in c.iter_mut().enumerate() {
                *gv *= h[i] * bj + beta[i] * hj;
            }
        }
        let g1 = row_sums(&gamma);
        let gx = matmul(&gamma, &self.inputs);
        for kk in 0..d {
            for i in 0..n {
                let via = lam[kk] * (g1[i] * self.inputs[(i, kk)] - gx[(i, kk)]);
                jac[(row, i + n * kk)] += p.dx[(i, kk)] + via;
            }
        }
        for i in 0..n {
            jac[(row, off_t + i + n * a)] += h[i];
        }
        let hrow = off_h + (d + 2) * a;
        for kk in 0..d {
            let xd = self.inputs.column(kk);
            let quad: f64 = (0..n).map(|i| xd[i] * xd[i] * g1[i]).sum::<f64>() - xd.dot(&gx.column(kk));
            jac[(row, hrow + kk)] += p.dh[kk] - lam[kk] * quad;
        }
        jac[(row, hrow + d)] += p.dh[d] - 2.0 * h.dot(&(k * beta));
        jac[(row, hrow + d + 1)] += p.dh[d + 1] - 2.0 * self.hyp[a].sn2 * h.dot(&beta);
    }
}

fn col(v: &DVector<f64>) -> DMatrix<f64> {
    DMatrix::from_column_slice(v.len(), 1, v.as_slice())
}

fn scale_cols(x: &DMatrix<f64>, f: &DVector<f64>) -> DMatrix<f64> {
    DMatrix::from_fn(x.nrows(), x.ncols(), |i, k| x[(i, k)] * f[k])
}

fn scale_rows(x: &DMatrix<f64>, f: &DVector<f64>) -> DMatrix<f64> {
    DMatrix::from_fn(x.nrows(), x.ncols(), |i, k| x[(i, k)] * f[i])
}

fn row_sums(x: &DMatrix<f64>) -> DVector<f64> {
    let mut r = DVector::zeros(x.nrows());
    for c in x.column_iter() {
        r += c;
    }
    r
}
