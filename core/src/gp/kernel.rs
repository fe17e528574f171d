//! The squared-exponential ARD kernel k(x, x') = sf² exp(−½ Σ_d (x_d − x'_d)² / ℓ_d²).

use crate::math::scalar::{Scalar, c};
use nalgebra::{DMatrix, DVector};

/// Per-output hyperparameters read from a log-hyperparameter column
/// `[log ℓ_1 … log ℓ_D, log sf, log sn]`.
#[derive(Clone, Debug)]
pub struct SeHyper<T> {
    /// 1/ℓ_d² for each input dimension.
    pub inv_ell2: DVector<T>,
    /// Signal variance sf².
    pub sf2: T,
    /// Noise variance sn².
    pub sn2: T,
}

impl<T: Scalar> SeHyper<T> {
    /// Reads column `output` of a (D+2)×E log-hyperparameter matrix.
    pub fn from_log(loghyp: &DMatrix<T>, output: usize) -> Self {
        let d = loghyp.nrows() - 2;
        let inv_ell2 = DVector::from_fn(d, |k, _| (loghyp[(k, output)] * c::<T>(-2.0)).exp());
        Self {
            inv_ell2,
            sf2: (loghyp[(d, output)] * c::<T>(2.0)).exp(),
            sn2: (loghyp[(d + 1, output)] * c::<T>(2.0)).exp(),
        }
    }
}

/// Kernel matrix between the rows of `a` (n×D) and the rows of `b` (m×D), without noise.
pub fn se_kernel<T: Scalar>(a: &DMatrix<T>, b: &DMatrix<T>, inv_ell2: &DVector<T>, sf2: T) -> DMatrix<T> {
    let d = a.ncols();
    DMatrix::from_fn(a.nrows(), b.nrows(), |i, j| {
        let mut r2 = T::zero();
        for k in 0..d {
            let diff = a[(i, k)] - b[(j, k)];
            r2 += diff * diff * inv_ell2[k];
        }
        sf2 * (r2 * c::<T>(-0.5)).exp()
    })
}
