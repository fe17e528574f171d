//! Whether an EMG channel still measures a muscle: a flat line (electrode off, amplifier
//! dead), clipping (saturated amplifier) or mains interference over a 0.5 s block makes every
//! action computed from it garbage, so the supervisor stops on it.

/// Full scale of the EMG front end (mV): samples at 99 % of it count as clipped.
pub const FULL_SCALE_MV: f64 = 10.0;
/// A block whose standard deviation is below this (mV) is a flat line: the amplifier's own
/// noise floor is about 15 µV.
const FLAT_MV: f64 = 1e-3;
/// Fraction of clipped samples that makes a block clipped.
const CLIPPED_FRACTION: f64 = 0.05;
/// Fraction of a block's power at 50 or 60 Hz that makes it mains dominated (an EMG's share
/// of one bin is about 2/N ≈ 1.6 %).
const MAINS_FRACTION: f64 = 0.5;

/// What is wrong with a block.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EmgProblem {
    FlatLine,
    Clipping,
    Mains,
    NotFinite,
}

/// One channel's monitor: fixed 0.5 s blocks, no allocation after construction.
#[derive(Clone, Debug)]
pub struct EmgMonitor {
    rate: f64,
    block: Vec<f64>,
    last: Option<EmgProblem>,
}

impl EmgMonitor {
    pub fn new(rate: f64) -> Self {
        let n = (0.5 * rate).round().max(8.0) as usize;
        Self { rate, block: Vec::with_capacity(n), last: None }
    }

    /// A fresh monitor at the same rate.
    pub fn reset(&self) -> Self {
        Self::new(self.rate)
    }

    /// Adds a sample (mV); a completed block that shows a problem returns it.
    pub fn push(&mut self, sample: f64) -> Option<EmgProblem> {
        if !sample.is_finite() {
            self.block.clear();
            self.last = Some(EmgProblem::NotFinite);
            return self.last;
        }
        self.block.push(sample);
        if self.block.len() < self.block.capacity() {
            return None;
        }
        let problem = self.judge();
        self.block.clear();
        self.last = problem;
        problem
    }

    /// The judgement of the last complete block (None: fine, or none complete yet).
    pub fn last_problem(&self) -> Option<EmgProblem> {
        self.last
    }

    fn judge(&self) -> Option<EmgProblem> {
        let n = self.block.len() as f64;
        let mean = self.block.iter().sum::<f64>() / n;
        let power = self.block.iter().map(|v| (v - mean).powi(2)).sum::<f64>();
        if (power / n).sqrt() < FLAT_MV {
            return Some(EmgProblem::FlatLine);
        }
        let clipped = self.block.iter().filter(|v| v.abs() >= 0.99 * FULL_SCALE_MV).count() as f64;
        if clipped / n > CLIPPED_FRACTION {
            return Some(EmgProblem::Clipping);
        }
        let mains = [50.0, 60.0].iter().map(|&f| self.bin_power(f, mean)).fold(0.0, f64::max);
        if mains > MAINS_FRACTION * power {
            return Some(EmgProblem::Mains);
        }
        None
    }

    /// The block's power at `freq` (Goertzel), on the same scale as the sum of squares.
    fn bin_power(&self, freq: f64, mean: f64) -> f64 {
        let n = self.block.len() as f64;
        let w = 2.0 * std::f64::consts::PI * freq / self.rate;
        let coeff = 2.0 * w.cos();
        let (mut s1, mut s2) = (0.0, 0.0);
        for v in &self.block {
            let s = (v - mean) + coeff * s1 - s2;
            s2 = s1;
            s1 = s;
        }
        // |X(f)|², scaled so that a pure tone's bin power equals its sum of squares.
        2.0 * (s1 * s1 + s2 * s2 - coeff * s1 * s2) / n
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    fn judge_block(f: impl Fn(usize, &mut StdRng) -> f64) -> Option<EmgProblem> {
        let mut m = EmgMonitor::new(250.0);
        let mut rng = StdRng::seed_from_u64(3);
        (0..125).filter_map(|i| m.push(f(i, &mut rng))).last()
    }

    fn emg(rng: &mut StdRng) -> f64 {
        0.3 * (rng.random::<f64>() - 0.5)
    }

    #[test]
    fn a_muscle_passes_and_each_problem_is_named() {
        assert_eq!(judge_block(|_, r| emg(r)), None);
        assert_eq!(judge_block(|_, _| 0.002), Some(EmgProblem::FlatLine));
        assert_eq!(judge_block(|i, r| if i % 10 == 0 { FULL_SCALE_MV } else { emg(r) }), Some(EmgProblem::Clipping));
        let hum = |i: usize, r: &mut StdRng| {
            0.5 * (2.0 * std::f64::consts::PI * 50.0 * i as f64 / 250.0 + 0.3).sin() + 0.1 * emg(r)
        };
        assert_eq!(judge_block(hum), Some(EmgProblem::Mains));
        let hum60 = |i: usize, r: &mut StdRng| {
            0.5 * (2.0 * std::f64::consts::PI * 60.0 * i as f64 / 250.0).cos() + 0.1 * emg(r)
        };
        assert_eq!(judge_block(hum60), Some(EmgProblem::Mains));
        let mut m = EmgMonitor::new(250.0);
        assert_eq!(m.push(f64::NAN), Some(EmgProblem::NotFinite));
    }
}
