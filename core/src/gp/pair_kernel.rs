//! The inner loop of moment matching through a GP, for one output pair (a, b): one column of
//! the n×n kernel-expectation matrix at a time, kept in L1 cache, reduced to the sums the
//! derivatives need; with `extra`, also the further contractions the RBF policy's parameter
//! derivatives need. No n×n matrix is ever stored.

use crate::math::simd;
use crate::math::vexp::{ColumnTerms, exp_weights_at};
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

/// The sums of one output pair, with the best build of the kernel the CPU runs.
pub(super) fn pair_sums(p: &PairInputs, keep: bool) -> PairSums {
    pair_sums_at(simd::level(), p, keep)
}

/// [`pair_sums`] with the build `level` (which the CPU must support).
pub(super) fn pair_sums_at(level: simd::Level, p: &PairInputs, keep: bool) -> PairSums {
    simd::dispatch!(
        level,
        fn kernel<FMA>(level: simd::Level, p: &PairInputs, keep: bool) -> PairSums {
            pair_sums_impl(level, p, keep)
        }
    )
}

#[inline(always)]
fn pair_sums_impl(level: simd::Level, p: &PairInputs, keep: bool) -> PairSums {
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
        let terms = ColumnTerms { ea: p.ea, eb: p.eb[j], ba: p.ba, bb: p.bb[j], kinv: kj };
        exp_weights_at(level, &mut col, keep.then_some(&mut qcol[..]), &terms);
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Every build the CPU runs gives the portable build's sums (to rounding: FMA rounds once).
    #[test]
    fn every_build_gives_the_portable_sums() {
        let (n, d) = (37, 3);
        let m = |seed: f64| DMatrix::from_fn(n, d, |i, k| (seed * (i * d + k + 1) as f64).sin() * 0.8);
        let v = |seed: f64| (0..n).map(|i| (seed * (i + 1) as f64).cos() * 0.5).collect::<Vec<_>>();
        let (za, yb, ya, zb) = (m(0.37), m(0.71), m(1.13), m(1.57));
        let (ea, eb, ba, bb) = (v(0.3), v(0.9), v(1.7), v(2.3));
        let kinv = DMatrix::from_fn(n, n, |i, j| 0.01 * ((i + 2 * j) as f64).sin());
        let inputs =
            PairInputs { za: &za, yb: &yb, ya: &ya, zb: &zb, ea: &ea, eb: &eb, ba: &ba, bb: &bb, kinv: Some(&kinv) };
        let flat = |s: &PairSums| {
            let x = s.extra.as_ref().expect("kept");
            [&s.rs, &s.cs, &x.q_bb, &x.qt_ba]
                .iter()
                .flat_map(|v| v.iter().copied())
                .chain([&s.wyb, &x.wzb, &x.wtza, &x.wtya].iter().flat_map(|m| m.iter().copied()))
                .collect::<Vec<f64>>()
        };
        let reference = flat(&pair_sums_at(simd::Level::Portable, &inputs, true));
        let scale = reference.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        for level in simd::runnable() {
            let got = flat(&pair_sums_at(level, &inputs, true));
            let worst = got.iter().zip(&reference).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(worst <= 1e-13 * scale, "{}: differs from portable by {worst:e} (scale {scale:e})", level.name());
        }
    }
}
