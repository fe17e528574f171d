//! A vectorizable exponential for the n×n kernel expectations of moment matching, where
//! `exp` is most of the work (n² per output pair per step). Same accuracy as the C library
//! (within 2 ulp, tested), written without branches so that the compiler vectorizes it.

use super::simd;

/// 32/ln 2: x = (k/32)·ln 2 + r with |r| ≤ ln2/64.
const INV_LN2_32: f64 = 46.166_241_308_446_83;
/// ln2/32 split so that k·LN2_32_HI is exact for the k that occur (Cody–Waite).
const LN2_32_HI: f64 = f64::from_bits(0x3F96_2E42_FE00_0000);
const LN2_32_LO: f64 = f64::from_bits(0x3DCF_473D_E6AF_278F);
/// Adding and subtracting 1.5·2⁵² rounds to the nearest integer in plain arithmetic; the low
/// mantissa bits of the sum then hold that integer.
const ROUND: f64 = 6_755_399_441_055_744.0;
/// 2^(j/32), j = 0..32.
const POW2_32: [f64; 32] = [
    1.0,
    1.021_897_148_654_116_6,
    1.044_273_782_427_413_8,
    1.067_140_400_676_823_7,
    1.090_507_732_665_257_7,
    1.114_386_742_595_892_4,
    1.138_788_634_756_691_6,
    1.163_724_858_777_577_5,
    1.189_207_115_002_721,
    1.215_247_359_980_469,
    1.241_857_812_073_484,
    1.269_050_957_191_733_2,
    1.296_839_554_651_009_6,
    1.325_236_643_159_741_3,
    1.354_255_546_936_892_7,
    1.383_909_881_963_832,
    std::f64::consts::SQRT_2,
    1.445_180_806_977_046_7,
    1.476_826_145_939_499_3,
    1.509_164_427_593_422_8,
    1.542_210_825_407_940_7,
    1.575_980_845_107_886_5,
    1.610_490_331_949_254_3,
    1.645_755_478_153_965,
    1.681_792_830_507_429,
    1.718_619_298_122_478,
    1.756_252_160_373_299_5,
    1.794_709_075_003_107_2,
    1.834_008_086_409_342_4,
    1.874_167_634_110_3,
    1.915_206_561_397_147_4,
    1.957_144_124_175_400_2,
];
/// 1/k! for k = 2..=6: exp(r) = 1 + r + Σ r^k/k!, below half an ulp for |r| ≤ ln2/64.
const INV_FACT: [f64; 5] =
    [0.5, 0.166_666_666_666_666_66, 0.041_666_666_666_666_664, 0.008_333_333_333_333_333, 0.001_388_888_888_888_889];

/// exp(x) for one value; arguments are clamped to [−700, 700].
#[inline(always)]
pub fn exp(x: f64) -> f64 {
    exp_impl::<false>(x)
}

/// `FMA` selects fused multiply-adds (only where the CPU has them: in software they are slow).
#[inline(always)]
pub(crate) fn exp_impl<const FMA: bool>(x: f64) -> f64 {
    let fma = |a: f64, b: f64, c: f64| if FMA { a.mul_add(b, c) } else { a * b + c };
    let x = x.clamp(-700.0, 700.0);
    let t = fma(x, INV_LN2_32, ROUND);
    let k = t - ROUND;
    let r = fma(-k, LN2_32_LO, fma(-k, LN2_32_HI, x));
    let mut p = INV_FACT[4];
    for c in INV_FACT[..4].iter().rev() {
        p = fma(p, r, *c);
    }
    let p = fma(fma(p, r, 1.0), r, 1.0);
    // t's low bits hold k = 32e + j; 2^(k/32) = 2^e · 2^(j/32). Adding 1023·32 first keeps the
    // shift logical: ((bits + 32736) >> 5) mod 2¹² = e + 1023 for every k ≥ −32736.
    let bits = t.to_bits();
    let j = (bits & 31) as usize;
    let scale = f64::from_bits((bits.wrapping_add(1023 << 5) >> 5) << 52);
    p * POW2_32[j] * scale
}

/// Replaces every entry of `x` by its exponential.
pub fn exp_in_place(x: &mut [f64]) {
    exp_in_place_at(simd::level(), x);
}

/// [`exp_in_place`] with the build `level` (which the CPU must support).
pub fn exp_in_place_at(level: simd::Level, x: &mut [f64]) {
    simd::dispatch!(
        level,
        fn kernel<FMA>(x: &mut [f64]) -> () {
            for v in x.iter_mut() {
                *v = exp_impl::<FMA>(*v);
            }
        }
    )
}

/// What turns column j of the kernel expectations into its weights: the row terms `ea` and
/// `ba` (one per training point), the column's `eb` and `bb`, and K⁻¹'s column when the
/// pair needs it.
pub(crate) struct ColumnTerms<'a> {
    pub ea: &'a [f64],
    pub eb: f64,
    pub ba: &'a [f64],
    pub bb: f64,
    pub kinv: Option<&'a [f64]>,
}

/// The kernel-expectation column of moment matching, in place: with a = `col` + `ea` + `eb`,
/// Q = exp(a) (written to `q` when given) and `col` becomes (β_a β_b − K⁻¹) ∘ Q (without the
/// K⁻¹ term when `kinv` is `None`). Its own function per build: inlined into the caller's
/// loop over columns, the compiler no longer vectorizes it (the objective ran 1.9× slower).
pub(crate) fn exp_weights_at(level: simd::Level, col: &mut [f64], q: Option<&mut [f64]>, t: &ColumnTerms) {
    simd::dispatch!(
        level,
        fn kernel<FMA>(col: &mut [f64], q: Option<&mut [f64]>, t: &ColumnTerms) -> () {
            let n = col.len();
            let (ea, ba, eb, bb) = (&t.ea[..n], &t.ba[..n], t.eb, t.bb);
            for (c, e) in col.iter_mut().zip(ea) {
                *c = exp_impl::<FMA>(*c + e + eb);
            }
            if let Some(q) = q {
                q[..n].copy_from_slice(col);
            }
            match t.kinv {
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
    )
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
    fn every_build_the_cpu_runs_matches_the_c_library() {
        let grid: Vec<f64> = (0..400_001).map(|i| -700.0 + 1400.0 * i as f64 / 400_000.0).collect();
        for level in simd::runnable() {
            let mut a = grid.clone();
            exp_in_place_at(level, &mut a);
            let worst = a.iter().zip(&grid).map(|(v, x)| ((v - x.exp()) / x.exp()).abs()).fold(0.0, f64::max);
            assert!(worst < 4.5e-16, "{} exp: worst relative error {worst:e}", level.name());
        }
    }

    #[test]
    fn the_weights_are_the_kernel_column_times_beta_beta_minus_kinv() {
        let n = 37;
        let ea: Vec<f64> = (0..n).map(|i| 0.01 * i as f64).collect();
        let ba: Vec<f64> = (0..n).map(|i| 1.0 - 0.05 * i as f64).collect();
        let k: Vec<f64> = (0..n).map(|i| 0.3 * i as f64).collect();
        let base: Vec<f64> = (0..n).map(|i| -1.0 + 0.02 * i as f64).collect();
        for level in simd::runnable() {
            let mut c = base.clone();
            let mut q = vec![0.0; n];
            exp_weights_at(
                level,
                &mut c,
                Some(&mut q),
                &ColumnTerms { ea: &ea, eb: 0.2, ba: &ba, bb: 0.7, kinv: Some(&k) },
            );
            for i in 0..n {
                let qi = (base[i] + ea[i] + 0.2).exp();
                assert!(((q[i] - qi) / qi).abs() < 1e-15, "{}", level.name());
                assert!((c[i] - (ba[i] * 0.7 - k[i]) * qi).abs() < 1e-14 * (1.0 + c[i].abs()), "{}", level.name());
            }
        }
    }
}
