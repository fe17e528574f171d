//! The inner loop of moment matching through a GP, for one output pair (a, b): one column of
//! the n×n kernel-expectation matrix at a time, kept in L1 cache, reduced to the sums the
//! derivatives need; with `extra`, also the further contractions the RBF policy's parameter
//! derivatives need. No n×n matrix is ever stored.
#![allow(unsafe_code)]

use crate::math::vexp::exp_weights;
use nalgebra::{DMatrix, DVector};

/// What the pair's derivatives need from W̃ = weights ∘ Q.
pub(super) struct PairSums {
    /// Row sums W̃·1.
    pub rs: DVector<f64>,
    /// Column sums W̃ᵀ·1.
    pub cs: DVector<f64>,
    /// W̃ · yb (n×D).
    pub wyb: DMatrix<f64>,
    /// The contractions for parameter derivatives, when requested.
    pub extra: Option<PairExtra>,
}

/// Q·β_b, Qᵀ·β_a, W̃·zb, W̃ᵀ·za and W̃ᵀ·ya.
pub(super) struct PairExtra {
    pub q_bb: DVector<f64>,
    pub qt_ba: DVector<f64>,
    pub wzb: DMatrix<f64>,
    pub wtza: DMatrix<f64>,
    pub wtya: DMatrix<f64>,
}

/// Column j of Q: exp(ea_i + eb_j + za_i·yb_j); of W̃: (β_a,i β_b,j − K⁻¹_ij) Q_ij.
/// `eb` already holds the −½ log det R term.
pub(super) struct PairInputs<'a> {
    pub za: &'a DMatrix<f64>,
    pub yb: &'a DMatrix<f64>,
    /// Needed for the extra contractions only.
    pub ya: &'a DMatrix<f64>,
    pub zb: &'a DMatrix<f64>,
    pub ea: &'a [f64],
    pub eb: &'a [f64],
    pub ba: &'a [f64],
    pub bb: &'a [f64],
    pub kinv: Option<&'a DMatrix<f64>>,
}

pub(super) fn pair_sums(p: &PairInputs, keep: bool) -> PairSums {
    #[cfg(target_arch = "x86_64")]
    if crate::math::vexp::has_avx2_fma() {
        // SAFETY: the running CPU supports AVX2 and FMA (checked at run time just above).
        return unsafe { pair_sums_avx2(p, keep) };
    }
    pair_sums_impl(p, keep)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn pair_sums_avx2(p: &PairInputs, keep: bool) -> PairSums {
    pair_sums_impl(p, keep)
}

#[inline(always)]
fn pair_sums_impl(p: &PairInputs, keep: bool) -> PairSums {
    let (n, d) = p.za.shape();
    let za = p.za.as_slice();
    let mut rs = vec![0.0; n];
    let mut cs = vec![0.0; n];
    let mut wyb = DMatrix::zeros(n, d);
    let mut extra = keep.then(|| PairExtra {
        q_bb: DVector::zeros(n),
        qt_ba: DVector::zeros(n),
        wzb: DMatrix::zeros(n, d),
        wtza: DMatrix::zeros(n, d),
        wtya: DMatrix::zeros(n, d),
    });
    let mut col = vec![0.0; n];
    let mut qcol = vec![0.0; n];
    for (j, csj) in cs.iter_mut().enumerate() {
        col.fill(0.0);
        for k in 0..d {
            let y = p.yb[(j, k)];
            for (c, z) in col.iter_mut().zip(&za[k * n..(k + 1) * n]) {
                *c += z * y;
            }
        }
        let kj = p.kinv.map(|k| &k.as_slice()[n * j..n * (j + 1)]);
        exp_weights(&mut col, p.ea, p.eb[j], keep.then_some(&mut qcol[..]), p.ba, p.bb[j], kj);
        *csj = crate::math::linalg::sum(&col);
        for (r, c) in rs.iter_mut().zip(&col) {
            *r += c;
        }
        let w = wyb.as_mut_slice();
        for k in 0..d {
            let y = p.yb[(j, k)];
            for (o, c) in w[k * n..(k + 1) * n].iter_mut().zip(&col) {
                *o += c * y;
            }
        }
        if let Some(x) = extra.as_mut() {
            let (bb, ba) = (p.bb[j], p.ba);
            for (o, q) in x.q_bb.iter_mut().zip(&qcol) {
                *o += q * bb;
            }
            x.qt_ba[j] = crate::math::linalg::dot(&qcol, &ba[..n]);
            let (ya, zb) = (p.ya.as_slice(), p.zb);
            let wz = x.wzb.as_mut_slice();
            for k in 0..d {
                let z = zb[(j, k)];
                for (o, c) in wz[k * n..(k + 1) * n].iter_mut().zip(&col) {
                    *o += c * z;
                }
                x.wtza[(j, k)] = crate::math::linalg::dot(&col, &za[k * n..(k + 1) * n]);
                x.wtya[(j, k)] = crate::math::linalg::dot(&col, &ya[k * n..(k + 1) * n]);
            }
        }
    }
    PairSums { rs: DVector::from_vec(rs), cs: DVector::from_vec(cs), wyb, extra }
}
