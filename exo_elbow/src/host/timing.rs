//! Timing of the host–device loop: every stage stamped, summarised as p50 / p99 / max with
//! the counters, and written with each session.

use serde::{Deserialize, Serialize};

/// The raw samples (s) and counters of one connection.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Timing {
    /// TIME_SYNC round trips.
    pub round_trip: Vec<f64>,
    /// Host tick to host tick.
    pub tick_period: Vec<f64>,
    /// Age of the newest sensor batch when a decision is made: from the device's stamp on the
    /// host's clock ([`crate::host::clock::ClockSync`]), from its arrival until a TIME_SYNC came back.
    pub sensor_age: Vec<f64>,
    /// A batch sampled at the device → received by the host (one way, through the clock fit).
    #[serde(default)]
    pub device_to_host: Vec<f64>,
    /// The device clock's drift against the host's (ppm), as last fitted.
    #[serde(default)]
    pub clock_drift_ppm: Option<f64>,
    /// A command sent → the first batch that reports it applied.
    pub command_to_apply: Vec<f64>,
    /// Batch arrival to batch arrival.
    pub batch_interval: Vec<f64>,
    /// The policy's time to answer at each control period.
    pub policy_time: Vec<f64>,
    /// Ticks that started after their deadline.
    pub overruns: u64,
    /// Control periods whose policy answer came after the period's first tick deadline.
    pub missed_policy_deadlines: u64,
    /// Times the link was lost and reconnected.
    #[serde(default)]
    pub reconnects: u64,
    #[serde(skip)]
    pub last_tick_end: Option<f64>,
}

/// p50, p99 and max of one series (s), with its count.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    pub count: usize,
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
}

/// The `q` quantile of `values` (nearest rank; NaN for none).
pub fn percentile(values: &[f64], q: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let k = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
    v[k]
}

fn spread(v: &[f64]) -> Spread {
    Spread {
        count: v.len(),
        p50: percentile(v, 0.5),
        p99: percentile(v, 0.99),
        max: v.iter().cloned().fold(f64::NAN, f64::max),
    }
}

/// What a session folder gets.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TimingSummary {
    pub round_trip: Spread,
    pub tick_period: Spread,
    pub sensor_age: Spread,
    pub device_to_host: Spread,
    pub command_to_apply: Spread,
    pub batch_interval: Spread,
    pub policy_time: Spread,
    pub overruns: u64,
    pub missed_policy_deadlines: u64,
    pub reconnects: u64,
    pub clock_drift_ppm: Option<f64>,
    pub link: crate::safety::gate::LinkCounters,
}

impl Timing {
    pub fn summary(&self, link: crate::safety::gate::LinkCounters) -> TimingSummary {
        TimingSummary {
            round_trip: spread(&self.round_trip),
            tick_period: spread(&self.tick_period),
            sensor_age: spread(&self.sensor_age),
            device_to_host: spread(&self.device_to_host),
            command_to_apply: spread(&self.command_to_apply),
            batch_interval: spread(&self.batch_interval),
            policy_time: spread(&self.policy_time),
            overruns: self.overruns,
            missed_policy_deadlines: self.missed_policy_deadlines,
            reconnects: self.reconnects,
            clock_drift_ppm: self.clock_drift_ppm,
            link,
        }
    }
}

impl std::fmt::Display for TimingSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let row = |f: &mut std::fmt::Formatter<'_>, name: &str, s: &Spread| {
            writeln!(f, "{name:<18} {:>7} {:>9.3} {:>9.3} {:>9.3}", s.count, s.p50 * 1e3, s.p99 * 1e3, s.max * 1e3)
        };
        writeln!(f, "{:<18} {:>7} {:>9} {:>9} {:>9}", "(ms)", "count", "p50", "p99", "max")?;
        row(f, "round trip", &self.round_trip)?;
        row(f, "tick period", &self.tick_period)?;
        row(f, "sensor age", &self.sensor_age)?;
        row(f, "device to host", &self.device_to_host)?;
        row(f, "command to apply", &self.command_to_apply)?;
        row(f, "batch interval", &self.batch_interval)?;
        row(f, "policy time", &self.policy_time)?;
        writeln!(
            f,
            "overruns {}, missed policy deadlines {}, reconnects {}, device clock {}, frames accepted {}, CRC errors {}, framing {}, gaps {}, stale session {}, duplicates or old {}",
            self.overruns,
            self.missed_policy_deadlines,
            self.reconnects,
            self.clock_drift_ppm.map_or("not synchronised".into(), |d| format!("{d:+.1} ppm")),
            self.link.accepted,
            self.link.crc,
            self.link.framing,
            self.link.gaps,
            self.link.stale_session,
            self.link.duplicate_or_old
        )
    }
}
