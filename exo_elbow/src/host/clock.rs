//! The device's clock seen from the host. A device stamps its sensor batches with its own
//! microsecond clock, which starts at its boot and runs a little fast or slow (a crystal's tens
//! of ppm); one-way times (how old a sample is when the policy decides, how long a batch took to
//! arrive) need it on the host's clock. TIME_SYNC exchanges, one a second, give pairs (host
//! mid-time, device mid-time); a least-squares line through the recent ones gives the offset and
//! the drift. Round trips need none of this.

use std::collections::VecDeque;

/// Exchanges kept for the fit (two minutes at one a second).
const WINDOW: usize = 120;

/// One TIME_SYNC exchange: host send t1 and receipt t4 (host s), device receipt t2 and reply t3
/// (device µs).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Exchange {
    host_mid: f64,
    device_mid: f64,
    /// The host-side round trip less the device's own time: the midpoint's uncertainty is
    /// half of it.
    delay: f64,
}

/// The fitted line device = α + β·host (s), from the exchanges whose delay was near the
/// fastest seen (a slow exchange's midpoint is off by up to half its delay).
#[derive(Clone, Debug, Default)]
pub struct ClockSync {
    exchanges: VecDeque<Exchange>,
    fit: Option<(f64, f64)>,
}

impl ClockSync {
    /// Adds an exchange and refits.
    pub fn add(&mut self, t1: f64, t2_us: u64, t3_us: u64, t4: f64) {
        let (t2, t3) = (t2_us as f64 * 1e-6, t3_us as f64 * 1e-6);
        let delay = ((t4 - t1) - (t3 - t2)).max(0.0);
        self.exchanges.push_back(Exchange { host_mid: 0.5 * (t1 + t4), device_mid: 0.5 * (t2 + t3), delay });
        while self.exchanges.len() > WINDOW {
            self.exchanges.pop_front();
        }
        self.fit = self.refit();
    }

    fn refit(&self) -> Option<(f64, f64)> {
        let fastest = self.exchanges.iter().map(|e| e.delay).fold(f64::INFINITY, f64::min);
        // Within 1 ms of the fastest, or twice it: the rest are queued behind something.
        let keep = |e: &&Exchange| e.delay <= (2.0 * fastest).max(fastest + 1e-3);
        let used: Vec<&Exchange> = self.exchanges.iter().filter(keep).collect();
        let n = used.len() as f64;
        let first = used.first()?;
        // Centred on the first exchange, so that large clock values lose no precision.
        let (x0, y0) = (first.host_mid, first.device_mid);
        let xm = used.iter().map(|e| e.host_mid - x0).sum::<f64>() / n;
        let ym = used.iter().map(|e| e.device_mid - y0).sum::<f64>() / n;
        let sxx: f64 = used.iter().map(|e| (e.host_mid - x0 - xm).powi(2)).sum();
        let sxy: f64 = used.iter().map(|e| (e.host_mid - x0 - xm) * (e.device_mid - y0 - ym)).sum();
        // Until the exchanges span a second, the drift is unknown: assume none.
        let beta = if used.len() >= 3 && sxx >= 1.0 { sxy / sxx } else { 1.0 };
        let alpha = (y0 + ym) - beta * (x0 + xm);
        Some((alpha, beta))
    }

    /// The host time (s) of a device stamp (µs), once an exchange has been made.
    pub fn to_host(&self, device_us: u64) -> Option<f64> {
        self.fit.map(|(alpha, beta)| (device_us as f64 * 1e-6 - alpha) / beta)
    }

    /// How much faster the device's clock runs than the host's (ppm), once fitted.
    pub fn drift_ppm(&self) -> Option<f64> {
        self.fit.map(|(_, beta)| (beta - 1.0) * 1e6)
    }

    /// Exchanges in the current window.
    pub fn exchanges(&self) -> usize {
        self.exchanges.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    #[test]
    fn offset_and_drift_are_recovered_from_noisy_exchanges() {
        // A device booted 12.3 s after the host's clock started, running 150 ppm fast; link
        // delays 0.2–3 ms each way, the device answering within 50 µs.
        let (offset, drift) = (-12.3, 150e-6);
        let device = |host: f64| ((host + offset) * (1.0 + drift) * 1e6) as u64;
        let mut rng = StdRng::seed_from_u64(4);
        let mut sync = ClockSync::default();
        for k in 0..90 {
            let t1 = 20.0 + k as f64 + rng.random_range(0.0..0.01);
            let up = rng.random_range(0.2e-3..3e-3);
            let t2 = device(t1 + up);
            let t3 = t2 + rng.random_range(0..50);
            let t4 = t1 + up + (t3 - t2) as f64 * 1e-6 + rng.random_range(0.2e-3..3e-3);
            sync.add(t1, t2, t3, t4);
        }
        let ppm = sync.drift_ppm().unwrap();
        assert!((ppm - 150.0).abs() < 5.0, "drift {ppm} ppm");
        for host in [25.0, 60.0, 109.0] {
            let back = sync.to_host(device(host)).unwrap();
            assert!((back - host).abs() < 1e-3, "{host} s read back as {back}");
        }
        // Without the drift term a single exchange at the start would be 13 ms off at the end.
        let mut first = ClockSync::default();
        first.add(20.0, device(20.0), device(20.0), 20.0);
        assert!((first.to_host(device(109.0)).unwrap() - 109.0).abs() > 0.01);
    }
}
