//! The host's driver: the device lifecycle (unconfigured → inactive → active, faults latched,
//! operator clear, re-arm only after a passed self-test, bumpless ramp-in), the 50 Hz fast loop
//! against absolute deadlines that feeds the device watchdog with a command every tick, and
//! the sensor stream turned into what the supervisor and the EMG chain read.
//!
//! Over 600 lines: the session's life cycle is one state machine (connect,
//! configure, arm, disarm, clear, reconnect), read best in one place; the self-test and the
//! tick exchange are in their own files.

use crate::emg::{EMG_RATE_HZ, mvc_from_recording};
use crate::host::clock::ClockSync;
use crate::host::timing::Timing;
use crate::host::transport::Transport;
use crate::host::trial_loop::{DeviceTick, TickDevice};
use crate::safety::gate::{LinkCounters, SequenceGate};
use crate::safety::supervisor::{ArmPermit, LinkHealth, SafetySupervisor, SupervisorState, TickInput, ValveCommand};
use crate::trial::limits::SafetyLimits;
use crate::trial::{TICK, TICK_EMG_CAPACITY, TickSample};
use crate::wire::protocol::{
    self, BATCH_SAMPLES, Decoder, DeviceConfig, Frame, MAX_WIRE, Message, SensorBatch, fault, mark, refusal, selftest,
    status,
};
use mtpilco_core::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::io::Write;

mod exchange;
mod publish;
mod self_test;

use exchange::{CATCH_UP_TICKS, QueuedSample};
pub use publish::TrialView;
pub use self_test::{Check, SelfTestReport};

/// How the host drives a device.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriverConfig {
    /// The supervisor's limits (checked: may only be lowered).
    pub limits: SafetyLimits,
    /// The muscle's rated pressure (MPa): the cap is min(0.8, this, `limits.pressure_cap`).
    pub muscle_rating: f64,
    /// The device's communication watchdog (ms): within [40, 100], never off.
    pub watchdog_ms: u16,
    /// Life of a command on the device (ms); below the watchdog.
    pub ttl_ms: u16,
    /// Firmware hashes this host accepts (empty: any, with a warning in the self-test report).
    pub firmware_hashes: Vec<u32>,
    /// The self-test's link check: round-trip p99 at most this (s), over `pings` pings.
    pub max_round_trip: f64,
    pub pings: usize,
}

impl Default for DriverConfig {
    fn default() -> Self {
        Self {
            limits: SafetyLimits::default(),
            muscle_rating: crate::trial::limits::ABSOLUTE_PRESSURE_CAP,
            watchdog_ms: 100,
            ttl_ms: 60,
            firmware_hashes: vec![],
            max_round_trip: 0.010,
            pings: 200,
        }
    }
}

impl DriverConfig {
    /// Reads a driver configuration (TOML, the fields of [`DriverConfig`]; what is left out
    /// keeps its default) and checks it, naming the field that is wrong.
    pub fn from_toml(text: &str) -> Result<Self> {
        let config: DriverConfig =
            toml::from_str(text).map_err(|e| Error::Invalid { what: "device config".into(), reason: e.to_string() })?;
        config.checked_limits()?;
        Ok(config)
    }

    /// The supervisor's limits this configuration gives (lowered to the muscle's rating), or
    /// what is wrong with it.
    pub fn checked_limits(&self) -> Result<SafetyLimits> {
        let bad = |field: &str, reason: String| Error::Invalid { what: format!("device config: {field}"), reason };
        if !(self.muscle_rating.is_finite() && self.muscle_rating > 0.0) {
            return Err(bad("muscle_rating", format!("{}: must be a positive pressure (MPa)", self.muscle_rating)));
        }
        let limits = self
            .limits
            .lowered(self.muscle_rating)
            .map_err(|e| bad(&format!("limits.{}", e.field), format!("{}: {}", e.value, e.reason)))?;
        if !(protocol::WATCHDOG_MIN_MS..=protocol::WATCHDOG_MAX_MS).contains(&self.watchdog_ms) {
            return Err(bad(
                "watchdog_ms",
                format!(
                    "{} ms: the device watchdog must be on, at least twice the 20 ms command period and at most {} ms",
                    self.watchdog_ms,
                    protocol::WATCHDOG_MAX_MS
                ),
            ));
        }
        if self.ttl_ms == 0 || self.ttl_ms >= self.watchdog_ms {
            return Err(bad(
                "ttl_ms",
                format!("{} ms: must be positive and below the watchdog ({} ms)", self.ttl_ms, self.watchdog_ms),
            ));
        }
        if !(self.max_round_trip.is_finite() && self.max_round_trip > 0.0 && self.max_round_trip <= 0.1) {
            return Err(bad("max_round_trip", format!("{} s: must be within (0, 0.1] s", self.max_round_trip)));
        }
        if !(1..=10_000).contains(&self.pings) {
            return Err(bad("pings", format!("{}: must be within [1, 10000]", self.pings)));
        }
        Ok(limits)
    }
}

/// What the device said about itself.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DeviceInfo {
    pub fw_version: u16,
    pub fw_hash: u32,
    pub device_id: u32,
    pub boot_id: u32,
    /// The device's hardware pressure cap (MPa).
    pub hw_p_cap: f64,
}

/// The driver of one device.
pub struct Driver {
    transport: Box<dyn Transport>,
    decoder: Decoder,
    rx: SequenceGate,
    /// The session the device chose (0 until its HELLO_ACK), and the state the HELLO nonces
    /// are drawn from.
    session: u32,
    nonce_state: u32,
    hello_nonces: Vec<u32>,
    tx_seq: u32,
    supervisor: SafetySupervisor,
    config: DriverConfig,
    device_config: DeviceConfig,
    device: Option<DeviceInfo>,
    latest: Option<(SensorBatch, f64)>,
    samples: VecDeque<QueuedSample>,
    expected_counter: Option<u32>,
    lost_at: VecDeque<f64>,
    replies: VecDeque<(Message, f64)>,
    cmd_id: u32,
    sent_at: VecDeque<(u32, f64)>,
    last_applied_id: u32,
    next_tick: f64,
    link_lost: Option<String>,
    feeding: bool,
    permit: Option<ArmPermit>,
    pub timing: Timing,
    log: Option<std::io::BufWriter<std::fs::File>>,
    clock: ClockSync,
    /// TIME_SYNCs in flight: t1, when sent, and whether someone awaits the reply.
    syncs_sent: VecDeque<(u64, f64, bool)>,
    last_sync: f64,
    /// What the session shows as it runs, and who may stop it (none: nobody watches).
    watch: publish::Watch,
}

/// Seconds between the fast loop's TIME_SYNC exchanges.
const SYNC_PERIOD: f64 = 1.0;

/// How long a handshake repeats its HELLO (s), and how often: a device refuses HELLOs for
/// half a second after the last frame of a session a host left without CLOSE.
const HELLO_WITHIN: f64 = 2.0;
const HELLO_RETRY: f64 = 0.1;

/// Seconds between reconnection attempts.
const RECONNECT_RETRY: f64 = 0.2;

/// How far from the start posture a trial may begin (rad; 5°): the simulator's trials begin
/// exactly there, and the model's initial state distribution is theirs.
pub const POSTURE_TOLERANCE: f64 = 5.0 * std::f64::consts::PI / 180.0;

/// Below this speed (rad/s; 6°/s) the arm is at rest.
pub const REST_SPEED: f64 = 0.1;

/// What an ACK's refusal code says, for an error message.
pub fn refusal_name(code: u8) -> &'static str {
    match code {
        refusal::DONE => "done",
        refusal::CAP => "p_cap is 0 or above the device's cap",
        refusal::ROM => "rom_min is not below rom_max",
        refusal::WATCHDOG => "watchdog_ms outside [40, 100]",
        refusal::TTL => "ttl_ms is 0 or not below watchdog_ms",
        refusal::SLEW => "slew is 0",
        refusal::NOT_CONFIGURED => "not configured",
        refusal::CONFIG_CRC => "config_crc is not the stored configuration's",
        refusal::FAULT_LATCHED => "a fault is latched",
        refusal::NOT_SYNCED => "no TIME_SYNC yet in this session",
        refusal::OUTSIDE_ROM => "the joint is outside the range of motion",
        refusal::CAUSE_PRESENT => "the cause of a latched fault is present",
        _ => "an unknown refusal code",
    }
}

fn link_error(what: &str, e: impl std::fmt::Display) -> Error {
    Error::Invalid { what: format!("device link: {what}"), reason: e.to_string() }
}

/// Only the watchdog latched, on a disarmed and vented device: what a quiet host causes.
fn quiet_latch(faults: u32, device_status: u16) -> bool {
    faults == fault::WATCHDOG && device_status & status::ARMED == 0 && device_status & status::VENTED != 0
}

impl Driver {
    /// Connects: a new session (HELLO with a fresh nonce drawn from `nonce_seed`; the device
    /// chooses the session), the device's identity, and its configuration sent and read back.
    /// The device is then inactive: streaming, vented.
    pub fn connect(transport: Box<dyn Transport>, config: DriverConfig, nonce_seed: u32) -> Result<Self> {
        let limits = config.checked_limits()?;
        let device_config = DeviceConfig {
            p_cap: protocol::pressure_to_wire(limits.pressure_cap),
            rom_min: protocol::angle_to_wire(limits.rom_min),
            rom_max: protocol::angle_to_wire(limits.rom_max),
            watchdog_ms: config.watchdog_ms,
            ttl_ms: config.ttl_ms,
            slew_kpa_s: (limits.slew * 1000.0).round().min(u16::MAX as f64) as u16,
        };
        let now = transport.now();
        let mut d = Self {
            transport,
            decoder: Decoder::default(),
            rx: SequenceGate::default(),
            session: 0,
            nonce_state: nonce_seed | 1,
            hello_nonces: vec![],
            tx_seq: 0,
            supervisor: SafetySupervisor::new(limits, EMG_RATE_HZ),
            config,
            device_config,
            device: None,
            latest: None,
            samples: VecDeque::new(),
            expected_counter: None,
            lost_at: VecDeque::new(),
            replies: VecDeque::new(),
            cmd_id: 0,
            sent_at: VecDeque::new(),
            last_applied_id: 0,
            next_tick: now,
            link_lost: None,
            feeding: true,
            permit: None,
            timing: Timing::default(),
            log: None,
            clock: ClockSync::default(),
            syncs_sent: VecDeque::new(),
            last_sync: f64::NEG_INFINITY,
            watch: publish::Watch::default(),
        };
        d.handshake()?;
        Ok(d)
    }

    /// A fresh HELLO nonce (xorshift32, never 0).
    fn next_nonce(&mut self) -> u32 {
        let mut x = self.nonce_state;
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        self.nonce_state = x;
        x
    }

    /// HELLO until the device answers (it refuses one while an earlier session is still live,
    /// up to [`protocol::SESSION_HOLD_MS`] after that session's last frame), the session the
    /// device chose, its identity, and the configuration sent and read back.
    fn handshake(&mut self) -> Result<DeviceInfo> {
        self.session = 0;
        self.rx.close();
        self.hello_nonces.clear();
        let until = self.transport.now() + HELLO_WITHIN;
        let ack = loop {
            let nonce = self.next_nonce();
            self.hello_nonces.push(nonce);
            self.session = 0;
            self.send(Message::Hello { nonce })?;
            let wait = HELLO_RETRY.min((until - self.transport.now()).max(0.0));
            match self.await_reply(wait, |m| matches!(m, Message::HelloAck { .. })) {
                Ok(ack) => break ack,
                Err(e) if self.link_lost.is_none() && self.transport.now() < until => drop(e),
                Err(_) if self.link_lost.is_none() => {
                    return Err(link_error(
                        "handshake",
                        format!(
                            "no HELLO_ACK within {HELLO_WITHIN} s from {}: no device there, or another host's session is live on it",
                            self.transport.describe()
                        ),
                    ));
                }
                Err(e) => return Err(e),
            }
        };
        self.hello_nonces.clear();
        let Message::HelloAck { fw_version, device_id, hw_p_cap, boot_id, fw_hash, .. } = ack else { unreachable!() };
        let info =
            DeviceInfo { fw_version, fw_hash, device_id, boot_id, hw_p_cap: protocol::pressure_from_wire(hw_p_cap) };
        self.device = Some(info.clone());
        // The host's supervisor holds the device's own cap too (the configured cap is lowered
        // to it in `configure`).
        self.supervisor.lower_pressure_cap(info.hw_p_cap);
        self.configure()?;
        Ok(info)
    }

    /// Whether the link is lost (unplugged, reset, or another session's frames), and why.
    pub fn link_lost(&self) -> Option<&str> {
        self.link_lost.as_deref()
    }

    /// After a lost link: opens it again and repeats the handshake in a new session until it
    /// succeeds or `within` seconds pass. The device must be the one it was (same id); what the
    /// supervisor latched stays latched, so the next arm still needs the operator's clear and a
    /// passed self-test. Frames of the old session are refused from now on.
    pub fn reconnect(&mut self, within: f64) -> Result<DeviceInfo> {
        let before = self.device.clone();
        let why = self.link_lost.clone().unwrap_or_else(|| "asked to".into());
        let until = self.transport.now() + within;
        loop {
            let failed = match self.reconnect_once(before.as_ref()) {
                Ok(info) => {
                    self.timing.reconnects += 1;
                    return Ok(info);
                }
                Err(e) => e,
            };
            let now = self.transport.now();
            if now >= until {
                return Err(link_error(
                    "reconnect",
                    format!("{} gone ({why}); not back within {within} s: {failed}", self.transport.describe()),
                ));
            }
            self.transport.wait_until((now + RECONNECT_RETRY).min(until));
        }
    }

    fn reconnect_once(&mut self, before: Option<&DeviceInfo>) -> std::result::Result<DeviceInfo, String> {
        self.transport.reopen().map_err(|e| e.to_string())?;
        let counters = self.rx.counters;
        self.rx = SequenceGate::default();
        self.rx.counters = counters;
        self.decoder = Decoder::default();
        self.session = 0;
        self.tx_seq = 0;
        self.latest = None;
        self.samples.clear();
        self.expected_counter = None;
        self.lost_at.clear();
        self.replies.clear();
        self.sent_at.clear();
        self.syncs_sent.clear();
        // A device that rebooted meanwhile has a new clock.
        self.clock = ClockSync::default();
        self.link_lost = None;
        self.feeding = true;
        self.permit = None;
        self.next_tick = self.transport.now();
        // A device that rebooted meanwhile announces it: not a reset under this session.
        self.device = None;
        let info = self.handshake().map_err(|e| e.to_string())?;
        match before {
            Some(b) if b.device_id != info.device_id => {
                let e = format!("device {:08x} answered where {:08x} was", info.device_id, b.device_id);
                self.link_lost = Some(e.clone());
                Err(e)
            }
            _ => Ok(info),
        }
    }

    /// The fault the supervisor latched, if any (cleared only by [`Driver::clear`]).
    pub fn latched_fault(&self) -> Option<String> {
        self.supervisor.latched().map(|f| f.to_string())
    }

    /// Sends the configuration and accepts it only if the device reads it back equal.
    pub fn configure(&mut self) -> Result<()> {
        let sent = self.device_config;
        if let Some(info) = &self.device
            && protocol::pressure_from_wire(sent.p_cap) > info.hw_p_cap + 1e-9
        {
            self.device_config.p_cap = protocol::pressure_to_wire(info.hw_p_cap);
        }
        let sent = self.device_config;
        self.send(Message::Config(sent))?;
        let reply =
            self.await_reply(0.5, |m| matches!(m, Message::ConfigAck { .. } | Message::Ack { kind: 0x02, .. }))?;
        if let Message::Ack { result, detail, .. } = reply {
            return Err(Error::Invalid {
                what: "device configuration".into(),
                reason: format!("refused {sent:?}: {} (detail {detail})", refusal_name(result)),
            });
        }
        let Message::ConfigAck { config, config_crc } = reply else { unreachable!() };
        if config != sent || config_crc != sent.crc() {
            return Err(Error::Invalid {
                what: "device configuration".into(),
                reason: format!("read back {config:?} (CRC {config_crc:08x}), sent {sent:?} (CRC {:08x})", sent.crc()),
            });
        }
        self.supervisor.configured(config_crc);
        Ok(())
    }

    /// Writes every sensor batch, as it arrives, to `path` (CSV, one line per batch).
    pub fn log_batches_to(&mut self, path: &std::path::Path) -> Result<()> {
        let f = std::fs::File::create(path).map_err(|e| link_error("batch log", format!("{}: {e}", path.display())))?;
        let mut w = std::io::BufWriter::new(f);
        let header = "host_time_s,sample_counter,device_time_us,angle_cdeg,velocity_cdeg_s,p_measured_dkpa,p_applied_dkpa,last_cmd_id,status,faults,emg_b0,emg_b1,emg_b2,emg_b3,emg_b4,emg_t0,emg_t1,emg_t2,emg_t3,emg_t4";
        writeln!(w, "{header}").map_err(|e| link_error("batch log", e))?;
        self.log = Some(w);
        Ok(())
    }

    /// The limits the supervisor holds (the configured ones, lowered to the device's cap).
    pub fn supervisor_limits(&self) -> SafetyLimits {
        *self.supervisor.limits()
    }
    /// The device's communication watchdog as configured (ms).
    pub fn watchdog_ms(&self) -> u16 {
        self.config.watchdog_ms
    }
    pub fn supervisor_state(&self) -> SupervisorState {
        self.supervisor.state()
    }
    pub fn device(&self) -> Option<&DeviceInfo> {
        self.device.as_ref()
    }
    /// The fault bits of the latest sensor batch (0 before any).
    pub fn device_faults(&self) -> u32 {
        self.latest.as_ref().map_or(0, |(b, _)| b.faults)
    }
    pub fn counters(&self) -> LinkCounters {
        self.rx.counters
    }
    pub fn now(&self) -> f64 {
        self.transport.now()
    }
    pub fn describe(&self) -> String {
        self.transport.describe()
    }

    fn send(&mut self, message: Message) -> Result<()> {
        let mut buf = [0u8; MAX_WIRE];
        let n = protocol::encode_next(self.session, &mut self.tx_seq, message, &mut buf);
        if let Err(e) = self.transport.send(&buf[..n]) {
            self.link_lost.get_or_insert(format!("send failed: {e}"));
        }
        Ok(())
    }

    /// Sends a TIME_SYNC whose reply feeds the clock fit (and the replies, if `awaited`).
    fn send_time_sync(&mut self, t1: u64, awaited: bool) -> Result<()> {
        self.syncs_sent.push_back((t1, self.transport.now(), awaited));
        // Unanswered ones are not kept for ever.
        while self.syncs_sent.len() > 32 {
            self.syncs_sent.pop_front();
        }
        self.send(Message::TimeSync { t1 })
    }

    /// The device's clock as fitted from the TIME_SYNC exchanges.
    pub fn clock(&self) -> &ClockSync {
        &self.clock
    }

    /// Reads and handles everything that arrives until `deadline`.
    fn pump(&mut self, deadline: f64) {
        let mut buf = [0u8; 4096];
        loop {
            match self.transport.recv_until(&mut buf, deadline) {
                Ok(0) => return,
                Ok(n) => {
                    let now = self.transport.now();
                    let mut frames = Vec::new();
                    let mut errors = Vec::new();
                    self.decoder.feed(&buf[..n], |r| match r {
                        Ok(f) => frames.push(f),
                        Err(e) => errors.push(e),
                    });
                    for e in errors {
                        self.rx.counters.count_error(e);
                    }
                    for f in frames {
                        self.handle(f, now);
                    }
                }
                Err(e) => {
                    self.link_lost.get_or_insert(format!("{}: {e}", self.transport.describe()));
                    return;
                }
            }
        }
    }

    fn handle(&mut self, frame: Frame, now: f64) {
        if let Message::Boot { boot_id, .. } = frame.message {
            // Before the handshake, the boot of a device just powered (its HELLO_ACK says the
            // same); after it, the device reset under us.
            if let Some(info) = &mut self.device {
                info.boot_id = boot_id;
                self.link_lost.get_or_insert(format!("device reset (boot id {boot_id:08x})"));
            }
            return;
        }
        if let Message::HelloAck { nonce, session, .. } = frame.message {
            // The answer to one of this handshake's HELLOs opens the session the device chose;
            // any other (a stale or foreign one) is refused and counted.
            if self.session == 0 && session != 0 && frame.session == session && self.hello_nonces.contains(&nonce) {
                self.session = session;
                self.rx.open_after(session, frame.seq);
                self.rx.counters.accepted += 1;
                self.replies.push_back((frame.message, now));
            } else {
                self.rx.counters.stale_session += 1;
            }
            return;
        }
        if let Err(e) = self.rx.admit(&frame) {
            if let crate::safety::gate::GateRefusal::StaleSession { got, .. } = e
                && got != self.session
                && self.supervisor.state() == SupervisorState::Active
                && self.rx.counters.stale_session > 2
            {
                self.link_lost.get_or_insert(format!("frames of another session ({got:08x})"));
            }
            return;
        }
        match frame.message {
            Message::Sensors(b) => self.on_batch(b, now),
            Message::TimeSyncReply { t1, t2, t3 } => {
                let Some(i) = self.syncs_sent.iter().position(|s| s.0 == t1) else { return };
                let (_, sent, awaited) = self.syncs_sent.remove(i).expect("found");
                self.clock.add(sent, t2, t3, now);
                self.timing.clock_drift_ppm = self.clock.drift_ppm();
                if awaited {
                    self.replies.push_back((frame.message, now));
                }
            }
            other => self.replies.push_back((other, now)),
        }
    }

    /// Waits up to `seconds` for a reply `want`, ticking (and feeding the watchdog) meanwhile.
    fn await_reply(&mut self, seconds: f64, want: impl Fn(&Message) -> bool) -> Result<Message> {
        self.await_reply_at(seconds, want).map(|r| r.0)
    }

    /// [`Driver::await_reply`] with the reply's arrival time (host clock).
    fn await_reply_at(&mut self, seconds: f64, want: impl Fn(&Message) -> bool) -> Result<(Message, f64)> {
        let until = self.transport.now() + seconds;
        loop {
            if let Some(i) = self.replies.iter().position(|(m, _)| want(m)) {
                return Ok(self.replies.remove(i).expect("found"));
            }
            if let Some(why) = &self.link_lost {
                return Err(link_error("lost", why));
            }
            if self.transport.now() >= until {
                return Err(link_error(
                    "timeout",
                    format!("no answer within {seconds} s from {}", self.transport.describe()),
                ));
            }
            self.idle_tick()?;
        }
    }

    /// Arms with the last self-test's permit: the supervisor refuses unless it passed in this
    /// fault epoch with this configuration; the device is armed, and the pressure ramps in.
    pub fn arm(&mut self) -> Result<()> {
        // A host that went quiet for longer than the watchdog while disarmed (a busy or
        // descheduled process between the self-test and this arm, a report written to disk)
        // finds the watchdog latched on a vented device: its own doing, so the self-test runs
        // again (and clears it as its watchdog proof does) before the arm, instead of
        // refusing. The latch may also come after the last batch was read and be reported as
        // the refusal of the arm: then the same, once.
        for attempt in 0..2 {
            // Batches queued while the host was quiet are read first, so that the latest
            // shows the device as it is now.
            for _ in 0..CATCH_UP_TICKS {
                self.idle_tick()?;
            }
            if attempt == 0 && self.latest.as_ref().is_some_and(|(b, _)| quiet_latch(b.faults, b.status)) {
                self.recover_quiet_latch()?;
            }
            let permit = self.permit.clone().ok_or_else(|| Error::Invalid {
                what: "arm".into(),
                reason: "no self-test has run on this connection".into(),
            })?;
            self.supervisor
                .activate(&permit)
                .map_err(|r| Error::Invalid { what: "arm".into(), reason: r.to_string() })?;
            // Faults reported before this arm are the self-test's, already handled.
            self.replies.retain(|(m, _)| !matches!(m, Message::Fault { .. } | Message::Ack { kind: 0x03, .. }));
            self.send(Message::Arm { config_crc: self.device_config.crc() })?;
            for _ in 0..5 {
                self.idle_tick()?;
                if self.latest.as_ref().is_some_and(|(b, _)| b.status & status::ARMED != 0) {
                    return Ok(());
                }
            }
            self.supervisor.deactivate();
            // The device's ACK says why it refused; a FAULT says what latched meanwhile.
            let refusal = self.replies.iter().find_map(|(m, _)| match m {
                Message::Ack { kind: 0x03, result, detail, .. } if *result != refusal::DONE => {
                    Some((refusal_name(*result), *detail))
                }
                _ => None,
            });
            let latched = self.replies.iter().find_map(|(m, _)| match m {
                Message::Fault { code, detail } => Some((*code, *detail)),
                _ => None,
            });
            // A watchdog refusal of an arm that never took: the host was quiet (the device
            // vents on the latch). Once active, the supervisor latched what the stale link
            // showed; no pressure was applied, and the self-test run again checks sensors,
            // clamp and link before the one more attempt.
            let refused_by_watchdog = latched.is_some_and(|(code, _)| code == fault::WATCHDOG)
                || refusal.is_some_and(|(_, detail)| detail == fault::WATCHDOG);
            if attempt == 0 && refused_by_watchdog {
                self.supervisor.clear();
                self.recover_quiet_latch()?;
                continue;
            }
            let supervisor =
                self.supervisor.latched().map(|f| format!("; the supervisor latched {f:?}")).unwrap_or_default();
            let why = refusal
                .map(|(name, detail)| format!("the device refused: {name} (detail {detail}){supervisor}"))
                .or_else(|| {
                    latched.map(|(code, detail)| format!("device fault 0x{code:x} (detail {detail}){supervisor}"))
                });
            return Err(Error::Invalid {
                what: "arm".into(),
                reason: why.unwrap_or_else(|| "the device did not report armed".into()),
            });
        }
        unreachable!("the second attempt returns")
    }

    /// Clears a watchdog latch the host's own quietness caused and runs the self-test again.
    fn recover_quiet_latch(&mut self) -> Result<()> {
        self.clear_own_watchdog_fault().map_err(|reason| Error::Invalid { what: "arm".into(), reason })?;
        if !self.self_test()?.passed {
            return Err(Error::Invalid {
                what: "arm".into(),
                reason: "the watchdog latched while the host was quiet, and the self-test run again failed".into(),
            });
        }
        Ok(())
    }

    /// The supervisor's permit is still valid (no fault or clear since the self-test).
    pub fn permit_valid(&self) -> bool {
        self.permit.as_ref().is_some_and(|p| p.passed && p.epoch == self.supervisor.epoch())
    }

    /// Ramps down and disarms: ticks until the supervisor's command is 0, then DISARM.
    pub fn disarm(&mut self) -> Result<()> {
        self.supervisor.deactivate();
        for _ in 0..100 {
            if self.idle_tick()?.mpa() == 0.0 {
                break;
            }
        }
        self.send(Message::Disarm)?;
        self.idle_tick()?;
        Ok(())
    }

    /// Sends nothing for `seconds` while reading the device (an operator's pause, or a host
    /// busy elsewhere): past its watchdog time the device vents and latches its watchdog.
    pub fn pause(&mut self, seconds: f64) -> Result<()> {
        let until = self.transport.now() + seconds;
        self.feeding = false;
        let mut outcome = Ok(());
        while outcome.is_ok() && self.transport.now() < until {
            outcome = self.idle_tick().map(drop);
        }
        self.feeding = true;
        outcome
    }

    /// Keeps the link alive for `seconds` (commands at 50 Hz, no pressure unless active);
    /// stops at a lost link once the supervisor has seen it.
    pub fn idle(&mut self, seconds: f64) -> Result<()> {
        let until = self.transport.now() + seconds;
        while self.transport.now() < until {
            self.idle_tick()?;
            if self.link_lost.is_some() {
                break;
            }
        }
        Ok(())
    }

    /// Idles until the arm rests at `start` (rad): within [`POSTURE_TOLERANCE`] of it and
    /// slower than [`REST_SPEED`] for five ticks in a row. After `within` seconds (or a lost
    /// link) it gives up and answers where the arm is (rad, rad/s).
    pub fn await_rest_at(&mut self, start: f64, within: f64) -> Result<std::result::Result<(), (f64, f64)>> {
        let until = self.transport.now() + within;
        let mut settled = 0;
        loop {
            let s = self.device_tick(false).sample;
            let at_rest = (s.angle - start).abs() <= POSTURE_TOLERANCE && s.velocity.abs() <= REST_SPEED;
            settled = if at_rest { settled + 1 } else { 0 };
            if settled >= 5 {
                return Ok(Ok(()));
            }
            if self.transport.now() >= until || self.link_lost.is_some() {
                return Ok(Err((s.angle, s.velocity)));
            }
            self.idle_tick()?;
        }
    }

    /// The operator's clear: the device's latched faults and the supervisor's. A self-test is
    /// needed before the next arm.
    /// Refused while the device still reports a fault bit after its CLEAR_FAULT: its cause is
    /// present (a pressed e-stop, a joint outside the range), and nothing is cleared.
    pub fn clear(&mut self) -> Result<()> {
        self.send(Message::ClearFault { mask: u32::MAX })?;
        self.idle(0.1)?;
        let bits = self.device_tick(false).device_faults;
        if bits != 0 {
            return Err(Error::Invalid {
                what: "clear".into(),
                reason: format!("the device still reports {} (0x{bits:08x}): its cause is present", fault::names(bits)),
            });
        }
        self.supervisor.clear();
        self.permit = None;
        Ok(())
    }

    /// Ends the session: the device vents and forgets it, so the next host's HELLO is taken at
    /// once (without it the device waits out [`protocol::SESSION_HOLD_MS`]). Also on drop.
    pub fn close(&mut self) -> Result<()> {
        if self.session == 0 || self.link_lost.is_some() {
            return Ok(());
        }
        self.supervisor.deactivate();
        self.send(Message::Close)?;
        let closed = self.await_reply(0.2, |m| matches!(m, Message::Ack { kind: 0x0a, .. }));
        self.session = 0;
        self.rx.close();
        closed.map(drop)
    }

    /// Sends a session mark.
    pub fn mark(
        &mut self,
        kind: u8,
        trial: u32,
        steps: u16,
        load_kg: f64,
        amplitude_rad: f64,
        seed: u64,
    ) -> Result<()> {
        self.send(Message::Mark {
            kind,
            trial,
            steps,
            load_g: protocol::load_to_wire(load_kg),
            amplitude_urad: protocol::amplitude_to_wire(amplitude_rad),
            noise_seed: seed,
        })
    }

    /// The MVC calibration: 3 s of maximal biceps, then 3 s of maximal triceps contraction
    /// (the operator asks the wearer; the emulator's user does it), processed by the paper's
    /// chain: the MVC value of each channel.
    pub fn calibrate_mvc(&mut self, seed: u64) -> Result<[f64; 2]> {
        self.samples.clear();
        self.mark(mark::MVC, 0, 0, 0.0, 0.0, seed)?;
        let n = (3.0 * EMG_RATE_HZ) as usize;
        let mut recorded: Vec<[f64; 2]> = Vec::with_capacity(2 * n);
        let until = self.transport.now() + 6.5;
        while recorded.len() < 2 * n && self.transport.now() < until {
            self.idle_tick()?;
            recorded.extend(self.samples.drain(..).map(|s| s.emg));
            if let Some(why) = &self.link_lost {
                return Err(link_error("lost during the MVC calibration", why));
            }
        }
        if recorded.len() < 2 * n {
            return Err(link_error("MVC calibration", format!("{} of {} samples arrived", recorded.len(), 2 * n)));
        }
        let window = (crate::trial::CONTROL_PERIOD * EMG_RATE_HZ).round() as usize;
        let biceps: Vec<f64> = recorded[..n].iter().map(|s| s[0]).collect();
        let triceps: Vec<f64> = recorded[n..2 * n].iter().map(|s| s[1]).collect();
        Ok([mvc_from_recording(&biceps, EMG_RATE_HZ, window)?, mvc_from_recording(&triceps, EMG_RATE_HZ, window)?])
    }

    /// Drops the EMG samples received so far: the next exchange's samples are the first of
    /// what follows (call right after a trial's mark).
    pub fn align(&mut self) {
        self.samples.clear();
    }
}

impl Drop for Driver {
    /// A driver that goes out of scope ends its session (best effort: a link already gone
    /// leaves the device to its watchdog and the session hold).
    fn drop(&mut self) {
        if self.session != 0 && self.link_lost.is_none() {
            let _ = self.send(Message::Close);
        }
    }
}
