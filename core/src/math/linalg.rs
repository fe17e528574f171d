//! Small linear-algebra helpers shared by the numeric modules.

use crate::error::{Error, Result};
use crate::math::scalar::{Scalar, c};
use crate::math::simd;
use nalgebra::{Cholesky, DMatrix, Dyn};

/// Jitters tried, in order, when a kernel matrix is not numerically positive definite.
pub const JITTERS: [f64; 6] = [0.0, 1e-10, 1e-8, 1e-6, 1e-4, 1e-2];

/// Cholesky factor of `k`, adding escalating jitter (relative to the mean diagonal) when the
/// plain factorization fails. The error names `model` and `output`.
pub fn cholesky_jitter<T: Scalar>(k: &DMatrix<T>, model: &str, output: usize) -> Result<Cholesky<T, Dyn>> {
    Ok(cholesky_jitter_used(k, model, output)?.0)
}

/// [`cholesky_jitter`] with the jitter it needed (relative to the mean diagonal; 0 when the
/// plain factorization worked), so that a model can report it.
pub fn cholesky_jitter_used<T: Scalar>(k: &DMatrix<T>, model: &str, output: usize) -> Result<(Cholesky<T, Dyn>, f64)> {
    let n = k.nrows();
    let scale = (0..n).map(|i| k[(i, i)].value().abs()).sum::<f64>() / n.max(1) as f64;
    for &j in &JITTERS {
        let mut kj = k.clone();
        if j > 0.0 {
            for i in 0..n {
                kj[(i, i)] += c::<T>(j * scale.max(1e-300));
            }
        }
        if let Some(ch) = kj.cholesky() {
            return Ok((ch, j));
        }
    }
    Err(Error::NotPositiveDefinite { model: model.to_string(), output, jitter: JITTERS[JITTERS.len() - 1] * scale })
}

/// Inverse of a small square matrix, or an error naming `what`.
pub fn inverse<T: Scalar>(a: &DMatrix<T>, what: &str) -> Result<DMatrix<T>> {
    a.clone().try_inverse().ok_or_else(|| Error::Singular { what: what.to_string() })
}

/// Writes the symmetric D×D derivative matrix `g` (entry (k,l) = d/ds_kl) as a row of a
/// Jacobian over vec(s), symmetrized so that J·vec(ds) is right for symmetric ds.
pub fn put_sym_row(jac: &mut DMatrix<f64>, row: usize, g: &DMatrix<f64>) {
    let d = g.nrows();
    for l in 0..d {
        for k in 0..d {
            jac[(row, k + d * l)] = 0.5 * (g[(k, l)] + g[(l, k)]);
        }
    }
}

/// Symmetrizes the s-columns of a Jacobian over vec(s) of a D×D matrix, in place.
pub fn symmetrize_columns(jac: &mut DMatrix<f64>, d: usize, offset: usize) {
    for r in 0..jac.nrows() {
        for l in 0..d {
            for k in (l + 1)..d {
                let a = offset + k + d * l;
                let b = offset + l + d * k;
                let mean = 0.5 * (jac[(r, a)] + jac[(r, b)]);
                jac[(r, a)] = mean;
                jac[(r, b)] = mean;
            }
        }
    }
}

/// `a · b` for column-major f64 matrices. The moment-matching products are thin (inner or
/// outer size D ≤ 5), where nalgebra falls back to a slow generic loop; contiguous column
/// axpys are vectorized by the compiler (in the CPU's best build, [`simd`]).
pub fn matmul(a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    assert_eq!(a.ncols(), b.nrows(), "matmul: inner dimensions");
    let mut c = DMatrix::zeros(a.nrows(), b.ncols());
    axpy_columns(c.as_mut_slice(), a, &|l, j| b[(l, j)]);
    c
}

/// `a · bᵀ`.
pub fn matmul_nt(a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    assert_eq!(a.ncols(), b.ncols(), "matmul_nt: inner dimensions");
    let mut c = DMatrix::zeros(a.nrows(), b.nrows());
    axpy_columns(c.as_mut_slice(), a, &|l, j| b[(j, l)]);
    c
}

/// `aᵀ · b` (columns of both are contiguous, so every entry is one dot product).
pub fn matmul_tn(a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    assert_eq!(a.nrows(), b.nrows(), "matmul_tn: inner dimensions");
    let mut out = DMatrix::zeros(a.ncols(), b.ncols());
    let c = &mut out;
    simd::dispatch!(
        simd::level(),
        fn kernel<FMA>(c: &mut DMatrix<f64>, a: &DMatrix<f64>, b: &DMatrix<f64>) -> () {
            let n = a.nrows();
            let (asl, bsl) = (a.as_slice(), b.as_slice());
            for j in 0..c.ncols() {
                for p in 0..c.nrows() {
                    c[(p, j)] = dot(&asl[p * n..(p + 1) * n], &bsl[j * n..(j + 1) * n]);
                }
            }
        }
    );
    out
}

/// c[:, j] = Σ_l a[:, l] · coef(l, j) for every column j of c (n rows).
fn axpy_columns(c: &mut [f64], a: &DMatrix<f64>, coef: &dyn Fn(usize, usize) -> f64) {
    simd::dispatch!(
        simd::level(),
        fn kernel<FMA>(c: &mut [f64], a: &DMatrix<f64>, coef: &dyn Fn(usize, usize) -> f64) -> () {
            let (n, k) = a.shape();
            if n == 0 {
                return;
            }
            let asl = a.as_slice();
            for (j, cj) in c.chunks_exact_mut(n).enumerate() {
                for l in 0..k {
                    let w = coef(l, j);
                    if w != 0.0 {
                        for (ci, ai) in cj.iter_mut().zip(&asl[l * n..(l + 1) * n]) {
                            *ci += ai * w;
                        }
                    }
                }
            }
        }
    )
}

/// Dot product with eight independent partial sums, so that it vectorizes (a plain `sum()`
/// of f64 is one sequential chain of additions).
#[inline(always)]
pub fn dot(x: &[f64], y: &[f64]) -> f64 {
    let mut acc = [0.0; 8];
    let (xc, yc) = (x.chunks_exact(8), y.chunks_exact(8));
    let (xr, yr) = (xc.remainder(), yc.remainder());
    for (a, b) in xc.zip(yc) {
        for k in 0..8 {
            acc[k] += a[k] * b[k];
        }
    }
    let tail: f64 = xr.iter().zip(yr).map(|(a, b)| a * b).sum();
    acc.iter().sum::<f64>() + tail
}

/// Sum with eight independent partial sums (see [`dot`]).
#[inline(always)]
pub fn sum(x: &[f64]) -> f64 {
    let mut acc = [0.0; 8];
    let xc = x.chunks_exact(8);
    let tail: f64 = xc.remainder().iter().sum();
    for a in xc {
        for k in 0..8 {
            acc[k] += a[k];
        }
    }
    acc.iter().sum::<f64>() + tail
}

/// From this size on, triangular inverses and the products of large factors go through faer,
/// faster than nalgebra's there (the book's performance section has the figures); the small
/// matrices of moment matching stay in nalgebra.
pub const FAER_FROM: usize = 150;

/// From this size on, K⁻¹ from its Cholesky factor goes through faer: already at the size of
/// a GP's training set (n = 100) it is faster than nalgebra's solves (`bench_pieces`).
pub const INVERSE_FAER_FROM: usize = 64;

/// Runs a faer computation, then clears the upper halves of the vector registers. faer's x86
/// kernels return with them dirty (no `vzeroupper`), which makes every later SSE instruction
/// wait on them: glibc's `exp` runs an order of magnitude slower after one faer product.
fn with_faer<R>(f: impl FnOnce() -> R) -> R {
    let r = f();
    clear_upper_state();
    r
}

#[allow(unsafe_code)]
fn clear_upper_state() {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        #[target_feature(enable = "avx")]
        fn zero_upper() {
            std::arch::x86_64::_mm256_zeroupper()
        }
        // SAFETY: the CPU has AVX (checked above).
        unsafe { zero_upper() }
    }
}

fn to_faer(a: &DMatrix<f64>) -> faer::Mat<f64> {
    faer::Mat::from_fn(a.nrows(), a.ncols(), |i, j| a[(i, j)])
}

fn from_faer(a: faer::MatRef<'_, f64>) -> DMatrix<f64> {
    DMatrix::from_fn(a.nrows(), a.ncols(), |i, j| a[(i, j)])
}

/// L⁻¹ of a lower-triangular `l` with a nonzero diagonal (a Cholesky factor).
pub fn lower_inverse(l: &DMatrix<f64>) -> DMatrix<f64> {
    let n = l.nrows();
    if n < INVERSE_FAER_FROM {
        return l.solve_lower_triangular(&DMatrix::identity(n, n)).expect("a Cholesky factor is invertible");
    }
    from_faer(faer_lower_inverse(l).as_ref())
}

/// L⁻¹ through faer from the lower triangle of `l` (the upper is not read), its upper
/// triangle 0.
fn faer_lower_inverse(l: &DMatrix<f64>) -> faer::Mat<f64> {
    let n = l.nrows();
    let lower = faer::Mat::from_fn(n, n, |i, j| if i >= j { l[(i, j)] } else { 0.0 });
    let mut inv = faer::Mat::zeros(n, n);
    with_faer(|| {
        faer::linalg::triangular_inverse::invert_lower_triangular(inv.as_mut(), lower.as_ref(), faer::Par::Seq)
    });
    // Only the lower triangle is written; the upper is held at 0 whatever faer leaves there.
    for j in 1..n {
        for i in 0..j {
            inv[(i, j)] = 0.0;
        }
    }
    inv
}

/// `aᵀ b`, through faer for large operands.
pub fn tr_mul(a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    if a.nrows().max(a.ncols()).max(b.ncols()) < FAER_FROM {
        return a.tr_mul(b);
    }
    let (fa, fb) = (to_faer(a), to_faer(b));
    with_faer(|| from_faer((fa.transpose() * fb).as_ref()))
}

/// `a b`, through faer for large operands.
pub fn mul(a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    if a.nrows().max(a.ncols()).max(b.ncols()) < FAER_FROM {
        return a * b;
    }
    let (fa, fb) = (to_faer(a), to_faer(b));
    with_faer(|| from_faer((fa * fb).as_ref()))
}

/// `a bᵀ`, through faer for large operands.
pub fn mul_tr(a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    if a.nrows().max(a.ncols()).max(b.nrows()) < FAER_FROM {
        return a * b.transpose();
    }
    let (fa, fb) = (to_faer(a), to_faer(b));
    with_faer(|| from_faer((fa * fb.transpose()).as_ref()))
}

/// K⁻¹ from the Cholesky factorization of K (L⁻ᵀ L⁻¹ through faer when large).
pub fn cholesky_inverse(ch: &Cholesky<f64, Dyn>) -> DMatrix<f64> {
    let n = ch.l_dirty().nrows();
    if n < INVERSE_FAER_FROM {
        return ch.inverse();
    }
    // L⁻¹ and the product stay in faer; one conversion back, exactly symmetric as nalgebra's is.
    let li = faer_lower_inverse(ch.l_dirty());
    let inverse = with_faer(|| li.transpose() * &li);
    DMatrix::from_fn(n, n, |i, j| if i >= j { inverse[(i, j)] } else { inverse[(j, i)] })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spd(n: usize) -> DMatrix<f64> {
        let b = DMatrix::from_fn(n, n, |i, j| ((i * 7 + j * 3) as f64 * 0.61).sin());
        &b * b.transpose() + DMatrix::identity(n, n) * n as f64
    }

    fn max_abs(a: &DMatrix<f64>) -> f64 {
        a.iter().fold(0.0, |m, v| m.max(v.abs()))
    }

    #[test]
    fn faer_paths_agree_with_nalgebra_past_the_switch() {
        for n in [FAER_FROM - 10, FAER_FROM + 50] {
            let k = spd(n);
            let ch = k.clone().cholesky().unwrap();
            let inv = cholesky_inverse(&ch);
            assert!(max_abs(&(&inv * &k - DMatrix::identity(n, n))) < 1e-12, "K⁻¹K ≠ I at n = {n}");
            let li = lower_inverse(&ch.l());
            assert!(max_abs(&(&li * ch.l() - DMatrix::identity(n, n))) < 1e-12, "L⁻¹L ≠ I at n = {n}");
            assert_eq!(li.upper_triangle().sum() - li.diagonal().sum(), 0.0, "L⁻¹ not lower at n = {n}");
            let b = DMatrix::from_fn(n, 7, |i, j| (i + 2 * j) as f64 * 0.01);
            assert!(max_abs(&(tr_mul(&k, &b) - k.transpose() * &b)) < 1e-9);
            assert!(max_abs(&(mul(&k, &b) - &k * &b)) < 1e-9);
            assert!(max_abs(&(mul_tr(&b.transpose(), &k) - b.transpose() * k.transpose())) < 1e-9);
        }
    }
}
