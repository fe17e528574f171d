//! The paper's EMG processing chain, on a stream of samples so that the simulator and the
//! hardware driver share it: full-wave rectification → 2nd-order Butterworth low-pass
//! (2 Hz at 250 Hz) → mean over each control period → fraction of the MVC.

use mtpilco_core::{Error, Result};

pub mod monitor;

/// Second-order Butterworth low-pass in direct form II transposed (f64: the poles sit close
/// to 1 at 2 Hz / 250 Hz).
#[derive(Clone, Debug)]
pub struct Butterworth2 {
    b: [f64; 3],
    a: [f64; 2],
    z: [f64; 2],
}

impl Butterworth2 {
    /// Bilinear transform with prewarping: cut-off `fc` at sampling rate `fs` (Hz).
    pub fn low_pass(fc: f64, fs: f64) -> Self {
        let k = (std::f64::consts::PI * fc / fs).tan();
        let norm = 1.0 / (1.0 + std::f64::consts::SQRT_2 * k + k * k);
        let b0 = k * k * norm;
        let a1 = 2.0 * (k * k - 1.0) * norm;
        let a2 = (1.0 - std::f64::consts::SQRT_2 * k + k * k) * norm;
        Self { b: [b0, 2.0 * b0, b0], a: [a1, a2], z: [0.0; 2] }
    }

    /// Numerator b and denominator [1, a1, a2] coefficients.
    pub fn coefficients(&self) -> ([f64; 3], [f64; 3]) {
        (self.b, [1.0, self.a[0], self.a[1]])
    }

    /// Puts the filter in the steady state of a constant input `x`.
    pub fn settle(&mut self, x: f64) {
        // With y = x constant (unit DC gain): z1 = y − b0 x, z0 = b2 x − a2 y.
        self.z = [x * (1.0 - self.b[0]), x * (self.b[2] - self.a[1])];
    }

    /// Filters one sample.
    pub fn step(&mut self, x: f64) -> f64 {
        let y = self.b[0] * x + self.z[0];
        self.z[0] = self.b[1] * x - self.a[0] * y + self.z[1];
        self.z[1] = self.b[2] * x - self.a[1] * y;
        y
    }
}

/// EMG sampling rate of the paper (Hz).
pub const EMG_RATE_HZ: f64 = 250.0;
/// Low-pass cut-off of the paper (Hz).
pub const CUTOFF_HZ: f64 = 2.0;

/// The processing chain for several channels. Push raw samples one at a time; every
/// `window` samples it yields the mean filtered envelope of that window per channel, divided
/// by the channel's MVC value (1.0 = MVC).
#[derive(Clone, Debug)]
pub struct EmgPipeline {
    filters: Vec<Butterworth2>,
    mvc: Vec<f64>,
    window: usize,
    sums: Vec<f64>,
    count: usize,
    envelope: Vec<f64>,
}

impl EmgPipeline {
    /// `channels` channels at `fs` Hz, averaged over `window` samples, normalized by `mvc`
    /// (raw envelope units; use 1.0 to get raw envelopes, e.g. in the MVC calibration).
    pub fn new(fs: f64, window: usize, mvc: Vec<f64>) -> Result<Self> {
        if window == 0 {
            return Err(Error::Invalid { what: "EMG pipeline: window".into(), reason: "must be at least 1".into() });
        }
        if let Some((k, v)) = mvc.iter().enumerate().find(|(_, v)| !(v.is_finite() && **v > 0.0)) {
            return Err(Error::Invalid {
                what: format!("EMG pipeline: MVC of channel {k}"),
                reason: format!("must be positive, got {v}"),
            });
        }
        let n = mvc.len();
        Ok(Self {
            filters: vec![Butterworth2::low_pass(CUTOFF_HZ, fs); n],
            mvc,
            window,
            sums: vec![0.0; n],
            count: 0,
            envelope: vec![0.0; n],
        })
    }

    /// Puts every filter at the steady state of a constant rectified level per channel.
    pub fn settle(&mut self, rectified: &[f64]) {
        for ((f, x), e) in self.filters.iter_mut().zip(rectified).zip(&mut self.envelope) {
            f.settle(*x);
            *e = *x;
        }
        self.sums.iter_mut().for_each(|s| *s = 0.0);
        self.count = 0;
    }

    /// Processes one raw sample per channel; at the end of a window, returns the window's
    /// normalized means.
    pub fn push(&mut self, raw: &[f64]) -> Option<Vec<f64>> {
        for (k, x) in raw.iter().enumerate() {
            let y = self.filters[k].step(x.abs());
            self.envelope[k] = y;
            self.sums[k] += y;
        }
        self.count += 1;
        if self.count < self.window {
            return None;
        }
        let out = self.sums.iter().zip(&self.mvc).map(|(s, m)| s / self.window as f64 / m).collect();
        self.sums.iter_mut().for_each(|s| *s = 0.0);
        self.count = 0;
        Some(out)
    }

    /// The latest filtered envelope per channel, normalized by the MVC.
    pub fn envelope(&self) -> Vec<f64> {
        self.envelope.iter().zip(&self.mvc).map(|(e, m)| e / m).collect()
    }

    /// The MVC values.
    pub fn mvc(&self) -> &[f64] {
        &self.mvc
    }
}

/// The MVC value of a channel: the largest window mean of a maximal-contraction recording
/// processed by the same chain (not normalized).
pub fn mvc_from_recording(raw: &[f64], fs: f64, window: usize) -> Result<f64> {
    let mut pipe = EmgPipeline::new(fs, window, vec![1.0])?;
    let peak = raw.iter().filter_map(|x| pipe.push(&[*x])).map(|m| m[0]).fold(0.0, f64::max);
    if peak > 0.0 {
        Ok(peak)
    } else {
        Err(Error::Invalid { what: "MVC calibration".into(), reason: "the recording has no EMG activity".into() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coefficients_match_the_reference_design() {
        // scipy.signal.butter(2, 2, fs=250), as listed in the model notes.
        let (b, a) = Butterworth2::low_pass(2.0, 250.0).coefficients();
        let want_b = [6.0985472e-4, 1.2197094e-3, 6.0985472e-4];
        let want_a = [1.0, -1.9289422633, 0.9313816821];
        for k in 0..3 {
            assert!((b[k] - want_b[k]).abs() < 1e-10, "b{k}: {}", b[k]);
            assert!((a[k] - want_a[k]).abs() < 1e-9, "a{k}: {}", a[k]);
        }
    }

    #[test]
    fn step_response_has_unit_gain_and_the_expected_lag() {
        let mut f = Butterworth2::low_pass(2.0, 250.0);
        let y: Vec<f64> = (0..2000).map(|_| f.step(1.0)).collect();
        assert!((y[1999] - 1.0).abs() < 1e-9);
        // 50 % of a step after ≈ 0.116 s (model notes §6).
        let half = y.iter().position(|v| *v >= 0.5).unwrap() as f64 / 250.0;
        assert!((half - 0.116).abs() < 0.01, "half-rise {half}");
    }

    #[test]
    fn settled_filter_stays_put() {
        let mut f = Butterworth2::low_pass(2.0, 250.0);
        f.settle(0.3);
        for _ in 0..100 {
            assert!((f.step(0.3) - 0.3).abs() < 1e-12);
        }
    }

    #[test]
    fn pipeline_yields_window_means_normalized_by_the_mvc() {
        let mut p = EmgPipeline::new(250.0, 50, vec![2.0, 0.5]).unwrap();
        p.settle(&[0.4, 0.1]);
        let mut outs = vec![];
        for n in 0..150 {
            // Rectification: the sign of the raw sample does not matter.
            let s = if n % 2 == 0 { 1.0 } else { -1.0 };
            if let Some(o) = p.push(&[0.4 * s, 0.1 * s]) {
                outs.push(o);
            }
        }
        assert_eq!(outs.len(), 3);
        for o in outs {
            assert!((o[0] - 0.2).abs() < 1e-9 && (o[1] - 0.2).abs() < 1e-9, "{o:?}");
        }
    }

    #[test]
    fn bad_mvc_is_refused_by_channel() {
        let e = EmgPipeline::new(250.0, 50, vec![1.0, 0.0]).unwrap_err().to_string();
        assert!(e.contains("channel 1"), "{e}");
    }
}
