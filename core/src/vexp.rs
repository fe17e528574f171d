#![allow(unsafe_code)]
//! A vectorizable exponential for the n×n kernel expectations of moment matching, where
//! `exp` is most of the work (n² per output pair per step). Same accuracy as the C library
//! (within 2 ulp, tested), written without branches so that the compiler vectorizes it.

const LOG2E: f64 = std::f64::consts::LOG2_E;
/// ln 2 split so that k·LN2_HI is exact for |k| < 2¹¹ (Cody–Waite): the classic fdlibm pair.
const LN2_HI: f64 = f64::from_bits(0x3FE6_2E42_FEE0_0000);
const LN2_LO: f64 = f64::from_bits(0x3DEA_39EF_3579_3C76);
/// Adding and subtracting 1.5·2⁵² rounds to the nearest integer in plain arithmetic.
const ROUND: f64 = 6_755_399_441_055_744.0;
/// 1/k! for k = 0..=13: the Taylor series of exp on |r| ≤ ln2/2 to below 1 ulp.
const INV_FACT: [f64; 14] = [
    1.0,
    1.0,
    0.5,
    0.166_666_666_666_666_66,
    0.041_666_666_666_666_664,
    0.008_333_333_333_333_333,
    0.001_388_888_888_888_889,
    0.000_198_412_698_412_698_4,
    2.480_158_730_158_73e-5,
    2.755_731_922_398_589_3e-6,
    2.755_731_922_398_589e-7,
    2.505_210_838_544_172e-8,
    2.087_675_698_786_81e-9,
    1.605_904_383_682_161_3e-10,
];

/// exp(x) for one value; arguments are clamped to [−700, 700].
#[inline(always)]
pub fn exp(x: f64) -> f64 {
    exp_impl::<false>(x)
}

/// `FMA` selects fused multiply-adds (only where the CPU has them: in software they are slow).
#[inline(always)]
fn exp_impl<const FMA: bool>(x: f64) -> f64 {
    let x = x.clamp(-700.0, 700.0);
    let t = x * LOG2E + ROUND;
    let k = t - ROUND;
    let r = (x - k * LN2_HI) - k * LN2_LO;
    let mut p = INV_FACT[13];
    for c in INV_FACT[..13].iter().rev() {
        p = if FMA { p.mul_add(r, *c) } else { p * r + c };
    }
    // 2^k from the low bits of t, which hold k (two's complement) after the rounding trick.
    let scale = f64::from_bits(t.to_bits().wrapping_add(1023) << 52);
    p * scale
}

/// Replaces every entry of `x` by its exponential.
pub fn exp_in_place(x: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if has_avx2_fma() {
        // SAFETY: the running CPU supports AVX2 and FMA (checked at run time just above).
        return unsafe { exp_in_place_avx2(x) };
    }
    exp_in_place_portable(x);
}

/// The kernel-expectation column of moment matching, in place: with a = `col` + `ea` + `eb`,
/// Q = exp(a) (written to `q` when given) and `col` becomes (β_a β_b − K⁻¹) ∘ Q (without the
/// K⁻¹ term when `kinv` is `None`).
pub fn exp_weights(col: &mut [f64], ea: &[f64], eb: f64, q: Option<&mut [f64]>, ba: &[f64], bb: f64, kinv: Option<&[f64]>) {
    #[cfg(target_arch = "x86_64")]
    if has_avx2_fma() {
        // SAFETY: the running CPU supports AVX2 and FMA (checked at run time just above).
        return unsafe { exp_weights_avx2(col, ea, eb, q, ba, bb, kinv) };
    }
    exp_weights_portable(col, ea, eb, q, ba, bb, kinv);
}

/// Whether the running CPU has AVX2 and FMA (cached by the standard library).
#[cfg(target_arch = "x86_64")]
pub(crate) fn has_avx2_fma() -> bool {
    std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
}

fn exp_in_place_portable(x: &mut [f64]) {
    exp_in_place_impl::<false>(x);
}

fn exp_weights_portable(col: &mut [f64], ea: &[f64], eb: f64, q: Option<&mut [f64]>, ba: &[f64], bb: f64, kinv: Option<&[f64]>) {
    exp_weights_impl::<false>(col, ea, eb, q, ba, bb, kinv);
}

#[inline(always)]
fn exp_in_place_impl<const FMA: bool>(x: &mut [f64]) {
    for v in x.iter_mut() {
        *v = exp_impl::<FMA>(*v);
    }
}

#[inline(always)]
fn exp_weights_impl<const FMA: bool>(col: &mut [f64], ea: &[f64], eb: f64, q: Option<&mut [f64]>, ba: &[f64], bb: f64, kinv: Option<&[f64]>) {
    let n = col.len();
    let (ea, ba) = (&ea[..n], &ba[..n]);
    for (c, e) in col.iter_mut().zip(ea) {
        *c = exp_impl::<FMA>(*c + e + eb);
    }
    if let Some(q) = q {
        q[..n].copy_from_slice(col);
    }
    match kinv {
        Some(k) => {
            for ((c, b), k) in col.iter_mut().zip(ba).zip(&k[..n]) {
                *c *= b * bb - k;
            }
        }
        None => {
            for (c, b) in col.iter_mut().zip(ba) {
                *c *= b * bb;
            }
        }
    }
}

// The same loops compiled for AVX2 + FMA: 4 lanes and fused multiply-adds.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn exp_in_place_avx2(x: &mut [f64]) {
    exp_in_place_impl::<true>(x);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn exp_weights_avx2(col: &mut [f64], ea: &[f64], eb: f64, q: Option<&mut [f64]>, ba: &[f64], bb: f64, kinv: Option<&[f64]>) {
    exp_weights_impl::<true>(col, ea, eb, q, ba, bb, kinv);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_c_library_within_two_ulp() {
        let mut worst = 0.0f64;
        let n = 200_001;
        for i in 0..n {
            let x = -700.0 + 1400.0 * i as f64 / (n - 1) as f64;
            let (a, b) = (exp(x), x.exp());
            worst = worst.max(((a - b) / b).abs());
        }
        for i in 0..20_001 {
            let x = -2.0 + 4.0 * i as f64 / 20_000.0;
            let (a, b) = (exp(x), x.exp());
            worst = worst.max(((a - b) / b).abs());
        }
        assert!(worst < 4.5e-16, "worst relative error {worst:e}");
        assert_eq!(exp(0.0), 1.0);
    }

    #[test]
    fn dispatched_kernels_agree_with_the_portable_ones() {
        let n = 37;
        let x: Vec<f64> = (0..n).map(|i| -30.0 + 1.7 * i as f64).collect();
        let mut a = x.clone();
        exp_in_place(&mut a);
        for (v, x) in a.iter().zip(&x) {
            assert!(((v - x.exp()) / x.exp()).abs() < 4.5e-16);
        }
        let ea: Vec<f64> = (0..n).map(|i| 0.01 * i as f64).collect();
        let ba: Vec<f64> = (0..n).map(|i| 1.0 - 0.05 * i as f64).collect();
        let k: Vec<f64> = (0..n).map(|i| 0.3 * i as f64).collect();
        let base: Vec<f64> = (0..n).map(|i| -1.0 + 0.02 * i as f64).collect();
        let (mut c1, mut c2) = (base.clone(), base.clone());
        let mut q = vec![0.0; n];
        exp_weights(&mut c1, &ea, 0.2, Some(&mut q), &ba, 0.7, Some(&k));
        exp_weights_portable(&mut c2, &ea, 0.2, None, &ba, 0.7, Some(&k));
        for i in 0..n {
            let qi = (base[i] + ea[i] + 0.2).exp();
            assert!(((q[i] - qi) / qi).abs() < 1e-15);
            assert!((c1[i] - c2[i]).abs() <= 1e-15 * c2[i].abs().max(1e-300));
            assert!((c1[i] - (ba[i] * 0.7 - k[i]) * qi).abs() < 1e-14 * (1.0 + c1[i].abs()));
        }
    }
}
