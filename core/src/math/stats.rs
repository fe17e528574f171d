//! Summaries over repeated runs (seeds, benchmark repetitions).

/// The median of `v` (sorted in place); NaN for no values.
pub fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The mean and the unbiased variance of `v` (0 for one value; NaN for none).
pub fn mean_and_variance(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    (mean, v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0))
}

/// The `level` (e.g. 0.9) percentile-bootstrap interval of the mean of `v`: the means of
/// `resamples` resamplings of `v` with replacement, drawn from `seed`, cut at (1 ∓ level)/2
/// (linear interpolation between order statistics). The same inputs give the same interval.
/// NaN for no values.
pub fn bootstrap_mean_interval(v: &[f64], level: f64, resamples: usize, seed: u64) -> (f64, f64) {
    use rand::{Rng, SeedableRng};
    if v.is_empty() || resamples == 0 {
        return (f64::NAN, f64::NAN);
    }
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let n = v.len();
    let mut means: Vec<f64> =
        (0..resamples).map(|_| (0..n).map(|_| v[rng.random_range(0..n)]).sum::<f64>() / n as f64).collect();
    means.sort_by(f64::total_cmp);
    let at = |q: f64| {
        let x = q * (resamples - 1) as f64;
        let (i, f) = (x.floor() as usize, x - x.floor());
        means[i] + f * (means[(i + 1).min(resamples - 1)] - means[i])
    };
    let tail = 0.5 * (1.0 - level);
    (at(tail), at(1.0 - tail))
}

#[cfg(test)]
mod tests {
    use super::bootstrap_mean_interval;

    #[test]
    fn a_bootstrap_interval_holds_the_mean_is_reproducible_and_narrows_with_more_values() {
        let few: Vec<f64> = (0..10).map(|k| (k as f64 * 0.7).sin()).collect();
        let mean = few.iter().sum::<f64>() / 10.0;
        let (lo, hi) = bootstrap_mean_interval(&few, 0.9, 4000, 7);
        assert!(lo < mean && mean < hi, "{lo} {mean} {hi}");
        assert_eq!((lo, hi), bootstrap_mean_interval(&few, 0.9, 4000, 7));
        let many: Vec<f64> = (0..160).map(|k| (k as f64 * 0.7).sin()).collect();
        let (lo2, hi2) = bootstrap_mean_interval(&many, 0.9, 4000, 7);
        assert!(hi2 - lo2 < 0.5 * (hi - lo), "{lo2}..{hi2} against {lo}..{hi}");
        // Constant values: no spread.
        assert_eq!(bootstrap_mean_interval(&[2.0; 5], 0.9, 100, 1), (2.0, 2.0));
    }

    #[test]
    fn the_median_of_odd_even_and_no_values() {
        assert_eq!(super::median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(super::median(&mut [4.0, 1.0, 3.0, 2.0]), 2.5);
        assert!(super::median(&mut []).is_nan());
    }
}
