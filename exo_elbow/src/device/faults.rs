//! The emulator's seeded fault plan (TOML): link, device, sensor and pneumatic faults at set
//! times, so that every reaction of the host can be provoked and tested. Same plan and seed →
//! the same bytes.
//!
//! ```toml
//! [[fault]]
//! at = 12.0          # s after the device boots
//! for = 2.0          # s (0: an instant event, e.g. a reset)
//! fault = "drop"     # what goes wrong
//! p = 0.3            # per frame, for the link faults (default 1)
//! value = 0.2        # size, where a fault has one (MPa, s, rad)
//! ```

use crate::device::firmware::{Firmware, Mark, Plant};
use crate::trial::TickSample;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Everything a plan can inject.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    // Link, both directions unless named.
    Drop,
    Duplicate,
    Bitflip,
    Truncate,
    Garbage,
    Oversize,
    Reorder,
    /// Device → host frames held back by `value` s.
    Delay,
    /// Nothing passes either way.
    Stall,
    /// The cable is pulled: the transport reports end of file.
    Unplug,
    /// Device → host frames carry another session id.
    WrongSession,
    // Device.
    WatchdogDisabled,
    Reset,
    Estop,
    ClampMissing,
    /// The device's clock runs `value` ppm fast (negative: slow) while the fault lasts.
    ClockDrift,
    // Sensors.
    EmgFlat,
    EmgClipping,
    EmgMains,
    EmgSpikes,
    ChannelSwap,
    EncoderStuck,
    EncoderJump,
    EncoderSign,
    PressureOffset,
    PressureStuck,
    // Pneumatics.
    Leak,
    SupplyLoss,
    /// The proportional valve's opening frozen where it was at the onset.
    ValveStuck,
    /// The valve answers with an extra lag of `value` s (a sticky spool, a clogged silencer).
    ValveSlow,
}

/// One entry of the plan.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannedFault {
    pub at: f64,
    #[serde(default, rename = "for")]
    pub duration: f64,
    pub fault: FaultKind,
    #[serde(default = "one")]
    pub p: f64,
    #[serde(default)]
    pub value: f64,
}

fn one() -> f64 {
    1.0
}

/// A fault plan.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultPlan {
    #[serde(default)]
    pub fault: Vec<PlannedFault>,
}

impl FaultPlan {
    /// Parses a plan, naming the entry and field that is wrong.
    pub fn from_toml(text: &str) -> mtpilco_core::Result<Self> {
        let plan: FaultPlan = toml::from_str(text)
            .map_err(|e| mtpilco_core::Error::Invalid { what: "fault plan".into(), reason: e.to_string() })?;
        for (i, f) in plan.fault.iter().enumerate() {
            let bad = |field: &str, why: &str| mtpilco_core::Error::Invalid {
                what: format!("fault plan: fault[{i}].{field}"),
                reason: why.into(),
            };
            if !(f.at.is_finite() && f.at >= 0.0) {
                return Err(bad("at", "must be a time ≥ 0 s"));
            }
            if !(f.duration.is_finite() && f.duration >= 0.0) {
                return Err(bad("for", "must be a duration ≥ 0 s"));
            }
            if !(0.0..=1.0).contains(&f.p) {
                return Err(bad("p", "must be a probability in [0, 1]"));
            }
            if !f.value.is_finite() {
                return Err(bad("value", "must be a number"));
            }
        }
        Ok(plan)
    }

    fn active(&self, kind: FaultKind, now_us: u64) -> Option<&PlannedFault> {
        let t = now_us as f64 * 1e-6;
        self.fault.iter().find(|f| f.fault == kind && t >= f.at && t < f.at + f.duration.max(1e-9))
    }
}

/// The plan at work: decides, frame by frame and tick by tick, what goes wrong.
pub struct Injector {
    plan: FaultPlan,
    rng: StdRng,
    delayed: VecDeque<(u64, Vec<u8>)>,
    held: Option<Vec<u8>>,
    resets_done: usize,
    /// Defects held whatever the plan says (a conformance test's causes, a broken rule); the
    /// plan's own add to them at every tick.
    pub forced: crate::device::firmware::Defects,
}

impl Injector {
    pub fn new(plan: FaultPlan, seed: u64) -> Self {
        Self {
            plan,
            rng: StdRng::seed_from_u64(seed ^ 0x0066_6175_6c74),
            delayed: VecDeque::new(),
            held: None,
            resets_done: 0,
            forced: Default::default(),
        }
    }

    /// The next moment something held back is due (µs).
    pub fn next_event_us(&self) -> u64 {
        self.delayed.front().map(|d| d.0).unwrap_or(u64::MAX)
    }

    /// Whether the link is unplugged at `now_us`.
    pub fn unplugged(&self, now_us: u64) -> bool {
        self.plan.active(FaultKind::Unplug, now_us).is_some()
    }

    /// Device-side faults due before the tick ending at `now_us`.
    pub fn before_tick<P: Plant>(&mut self, fw: &mut Firmware<Faulty<P>>, now_us: u64) {
        let resets: Vec<f64> = self.plan.fault.iter().filter(|f| f.fault == FaultKind::Reset).map(|f| f.at).collect();
        let due = resets.iter().filter(|&&at| at <= now_us as f64 * 1e-6).count();
        if due > self.resets_done {
            self.resets_done = due;
            let id = fw.boot_id().wrapping_add(1);
            fw.reset(id);
        }
        let forced = self.forced;
        let planned = |k| self.plan.active(k, now_us).is_some();
        fw.defects = crate::device::firmware::Defects {
            watchdog_disabled: forced.watchdog_disabled || planned(FaultKind::WatchdogDisabled),
            clamp_missing: forced.clamp_missing || planned(FaultKind::ClampMissing),
            estop: forced.estop || planned(FaultKind::Estop),
            clock_ppm: self.plan.active(FaultKind::ClockDrift, now_us).map_or(forced.clock_ppm, |f| f.value),
            ..forced
        };
        let sensor = |k| self.plan.active(k, now_us).map(|f| f.value);
        fw.plant.now_us = now_us;
        fw.plant.active = SensorFaults {
            emg_flat: sensor(FaultKind::EmgFlat).is_some(),
            emg_clipping: sensor(FaultKind::EmgClipping).is_some(),
            emg_mains: sensor(FaultKind::EmgMains).is_some(),
            emg_spikes: sensor(FaultKind::EmgSpikes).is_some(),
            channel_swap: sensor(FaultKind::ChannelSwap).is_some(),
            encoder_stuck: sensor(FaultKind::EncoderStuck).is_some(),
            encoder_jump: sensor(FaultKind::EncoderJump),
            encoder_sign: sensor(FaultKind::EncoderSign).is_some(),
            pressure_offset: sensor(FaultKind::PressureOffset),
            pressure_stuck: sensor(FaultKind::PressureStuck).is_some(),
            leak: sensor(FaultKind::Leak),
            supply: sensor(FaultKind::SupplyLoss),
            valve_stuck: sensor(FaultKind::ValveStuck).is_some(),
            valve_lag: sensor(FaultKind::ValveSlow),
        };
    }

    /// Bytes toward the device, after the link faults (None: nothing arrives).
    pub fn to_device(&mut self, bytes: &[u8], now_us: u64) -> Option<Vec<u8>> {
        if self.plan.active(FaultKind::Stall, now_us).is_some() || self.unplugged(now_us) {
            return None;
        }
        Some(self.mangle(bytes, now_us, false))
    }

    /// Bytes toward the host, after the link faults.
    pub fn to_host(&mut self, bytes: &[u8], now_us: u64) -> Vec<u8> {
        if bytes.is_empty() || self.plan.active(FaultKind::Stall, now_us).is_some() || self.unplugged(now_us) {
            return vec![];
        }
        let out = self.mangle(bytes, now_us, true);
        let held = self.plan.active(FaultKind::Delay, now_us).map(|d| now_us + (d.value.max(0.0) * 1e6) as u64);
        // A link that holds frames back still delivers them in order: what comes after a held
        // frame waits behind it (reordering is a fault of its own).
        let behind = self.delayed.back().map(|d| d.0);
        if let Some(due) = held.max(behind) {
            self.delayed.push_back((due, out));
            return vec![];
        }
        out
    }

    /// Held-back bytes whose time has come.
    pub fn release(&mut self, now_us: u64) -> Vec<u8> {
        let mut out = vec![];
        while self.delayed.front().is_some_and(|d| d.0 <= now_us) {
            out.extend(self.delayed.pop_front().map(|d| d.1).unwrap_or_default());
        }
        out
    }

    fn mangle(&mut self, bytes: &[u8], now_us: u64, to_host: bool) -> Vec<u8> {
        let hit = |inj: &mut Self, kind| inj.plan.active(kind, now_us).is_some_and(|f| inj.rng.random::<f64>() < f.p);
        let mut out = Vec::with_capacity(bytes.len());
        for frame in bytes.split_inclusive(|&b| b == 0) {
            let mut f = frame.to_vec();
            if hit(self, FaultKind::Drop) {
                continue;
            }
            if to_host && hit(self, FaultKind::WrongSession) {
                f = with_session(&f, 0xDEAD_BEEF).unwrap_or(f);
            }
            if hit(self, FaultKind::Bitflip) && f.len() > 1 {
                let at = self.rng.random_range(0..f.len() - 1);
                f[at] ^= 1 << self.rng.random_range(0..8);
            }
            if hit(self, FaultKind::Truncate) && f.len() > 2 {
                let keep = self.rng.random_range(1..f.len() - 1);
                f.truncate(keep);
                f.push(0);
            }
            if hit(self, FaultKind::Garbage) {
                let n = self.rng.random_range(1..40);
                out.extend((0..n).map(|_| self.rng.random_range(1..=255u8)));
                out.push(0);
            }
            if hit(self, FaultKind::Oversize) {
                out.extend(std::iter::repeat_n(0x42u8, 600));
                out.push(0);
            }
            if hit(self, FaultKind::Reorder) {
                if let Some(prev) = self.held.replace(f) {
                    out.extend(prev);
                }
                continue;
            }
            out.extend(&f);
            if let Some(prev) = self.held.take() {
                out.extend(prev);
            }
            if hit(self, FaultKind::Duplicate) {
                out.extend(&f);
            }
        }
        out
    }
}

/// Re-encodes a frame with another session id (what a device of another session would send).
fn with_session(wire: &[u8], session: u32) -> Option<Vec<u8>> {
    use crate::wire::protocol::{Decoder, MAX_WIRE, encode};
    let mut d = Decoder::default();
    let mut frame = None;
    d.feed(wire, |r| frame = r.ok());
    let mut f = frame?;
    f.session = session;
    let mut buf = [0u8; MAX_WIRE];
    let n = encode(&f, &mut buf);
    Some(buf[..n].to_vec())
}

/// Sensor and pneumatic faults active in a tick.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SensorFaults {
    pub emg_flat: bool,
    pub emg_clipping: bool,
    pub emg_mains: bool,
    pub emg_spikes: bool,
    pub channel_swap: bool,
    pub encoder_stuck: bool,
    pub encoder_jump: Option<f64>,
    pub encoder_sign: bool,
    pub pressure_offset: Option<f64>,
    pub pressure_stuck: bool,
    pub leak: Option<f64>,
    pub supply: Option<f64>,
    pub valve_stuck: bool,
    pub valve_lag: Option<f64>,
}

/// A plant whose sensors and pneumatics can fail.
pub struct Faulty<P> {
    pub inner: P,
    pub active: SensorFaults,
    pub now_us: u64,
    last: Option<TickSample>,
    /// What the valve is driven to: the target, or where a stuck or slow valve is.
    valve: Option<f64>,
}

impl<P> Faulty<P> {
    pub fn new(inner: P) -> Self {
        Self { inner, active: SensorFaults::default(), now_us: 0, last: None, valve: None }
    }
}

impl<P: Plant> Plant for Faulty<P> {
    fn tick(&mut self, target: f64, vent: bool) -> TickSample {
        let a = self.active;
        let target = match a.supply {
            Some(max) => target.min(max.max(0.0)),
            None => target,
        };
        let target = match (a.valve_stuck, a.valve_lag) {
            (true, _) => *self.valve.get_or_insert(target),
            (false, Some(lag)) => {
                let previous = self.valve.unwrap_or(target);
                let r = (-crate::trial::TICK / lag.max(1e-3)).exp();
                *self.valve.insert(r * previous + (1.0 - r) * target)
            }
            (false, None) => *self.valve.insert(target),
        };
        let mut s = self.inner.tick(target, vent);
        let t = self.now_us as f64 * 1e-6;
        for (k, e) in s.emg.iter_mut().take(s.emg_count).enumerate() {
            if a.emg_flat {
                *e = [0.0, 0.0];
            }
            if a.emg_clipping {
                // A saturated amplifier (an electrode's DC offset, a lead off): every sample at a rail.
                *e = e.map(|v| v.signum() * crate::emg::monitor::FULL_SCALE_MV);
            }
            if a.emg_mains {
                let hum = 2.0 * (2.0 * std::f64::consts::PI * 50.0 * (t + k as f64 * 0.004)).sin();
                *e = e.map(|v| v + hum);
            }
            if a.emg_spikes && k == 0 {
                *e = [5.0, -5.0];
            }
            if a.channel_swap {
                *e = [e[1], e[0]];
            }
        }
        if a.encoder_stuck
            && let Some(last) = self.last
        {
            s.angle = last.angle;
            s.velocity = 0.0;
        }
        if let Some(j) = a.encoder_jump {
            s.angle += j;
        }
        if a.encoder_sign {
            s.angle = -s.angle;
            s.velocity = -s.velocity;
        }
        if let Some(leak) = a.leak {
            s.pressure = (s.pressure - leak).max(0.0);
        }
        if let Some(offset) = a.pressure_offset {
            s.pressure += offset;
        }
        if a.pressure_stuck
            && let Some(last) = self.last
        {
            s.pressure = last.pressure;
        }
        self.last = Some(s);
        s
    }
    fn mark(&mut self, m: &Mark) {
        self.inner.mark(m)
    }
    fn busy(&self) -> bool {
        self.inner.busy()
    }
}
