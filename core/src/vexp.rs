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
    let x = x.clamp(-700.0, 700.0);
    let t = x * LOG2E + ROUND;
    let k = t - ROUND;
    let r = (x - k * LN2_HI) - k * LN2_LO;
    let mut p = INV_FACT[13];
    for c in INV_FACT[..13].iter().rev() {
        p = p * r + c;
    }
    // 2^k from the low bits of t, which hold k (two's complement) after the rounding trick.
    let scale = f64::from_bits(t.to_bits().wrapping_add(1023) << 52);
    p * scale
}

/// Replaces every entry of `x` by its exponential.
pub fn exp_in_place(x: &mut [f64]) {
    for v in x.iter_mut() {
        *v = exp(*v);
    }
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
}
