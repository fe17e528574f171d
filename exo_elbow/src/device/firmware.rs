//! The device firmware's rules (layer L1), as the emulator runs them and as a real firmware
//! must (the book's hardware chapter states each with its numbers): it boots vented; it
//! chooses every session itself and takes no HELLO while one is live; only a `Command` of the
//! current session, newer than the last, with a good CRC, a TTL and (once synced) a fresh host
//! time feeds its communication watchdog, which runs from CONFIG on; a command is applied for at
//! most its TTL, to the tick; the set-point is clamped at the configured cap and moves at most
//! `slew`; armed outside the range of motion it vents; every fault bit has a cause it checks,
//! and stays latched until a `ClearFault` whose cause is gone.
//!
//! Over 600 lines: the rules interlock (a HELLO resets what the watchdog, the TTL and the
//! ARM checks read), and a firmware author reads them best in one place.
//!
//! The firmware is a deterministic function of the frames it receives, the time, and its
//! plant: the emulator feeds it from a transport, a test from a vector.

use crate::safety::gate::SequenceGate;
use crate::trial::TickSample;
use crate::wire::protocol::{
    self, BATCH_SAMPLES, Decoder, DeviceConfig, Frame, MAX_WIRE, Message, SensorBatch, WATCHDOG_MAX_MS,
    WATCHDOG_MIN_MS, fault, refusal, selftest, status,
};

/// The firmware version the emulator reports.
pub const FW_VERSION: u16 = 2;
/// What a firmware drives: the muscle, the arm and the sensors, one 20 ms tick at a time.
pub trait Plant {
    /// One tick with the valve driven toward `target` (MPa), or vented.
    fn tick(&mut self, target: f64, vent: bool) -> TickSample;
    /// A session mark from the host (a trial starts or ends, an MVC recording).
    fn mark(&mut self, mark: &Mark);
    /// Whether a trial or a recording is running.
    fn busy(&self) -> bool;
}

/// Faults a device can be made to have (by the emulator's fault plan, or a conformance test
/// that provokes each fault's cause).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Defects {
    /// The watchdog never fires (the self-test must catch it).
    pub watchdog_disabled: bool,
    /// Targets above the cap are not clamped (the host must still catch over-pressure).
    pub clamp_missing: bool,
    /// The E-stop is pressed.
    pub estop: bool,
    /// How much faster than true time the device's clock runs (ppm; a crystal's tolerance).
    pub clock_ppm: f64,
    /// The encoder reports an error (a magnet lost, a parity failure).
    pub encoder_error: bool,
    /// The muscle's pressure reads this (MPa) whatever the valve does: a failed regulator
    /// (above the cap) or a lost supply (0).
    pub measured_pressure: Option<f64>,
    /// One rule of the hardware chapter this device breaks (a conformance suite's check must
    /// then fail; `None` on every real use).
    pub broken: Option<Broken>,
}

/// A rule of the protocol a device can be built to break, one at a time: the conformance
/// suite runs against each to show that its check of that rule can fail.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Broken {
    /// A HELLO is taken while a session is live (a duplicate or a replay takes over).
    HelloWhileLive,
    /// The session id follows from the HELLO alone, so a replayed HELLO reopens the recorded
    /// session and its recorded frames are accepted.
    HostChoosesSession,
    /// Frames with session 0 are taken as the current session's.
    SessionZero,
    /// A new session keeps the last one's configuration, arming and clock estimate.
    SessionNotForgotten,
    /// Sequence numbers are not checked: duplicates and old frames are applied.
    Sequence,
    /// A command is applied one tick longer than its TTL.
    TtlOneTick,
    /// A COMMAND with ttl 0 is applied (for the configured TTL).
    TtlZero,
    /// `host_time_us` is never checked.
    HostTime,
    /// Targets are clamped at the hardware cap, not the configured one.
    Cap,
    /// The set-point jumps to the target whatever the slew.
    Slew,
    /// The range of motion is not enforced.
    RangeOfMotion,
    /// The watchdog runs only while armed.
    WatchdogOnlyArmed,
    /// The watchdog fires at twice its time.
    WatchdogLate,
    /// Every CONFIG is accepted.
    ConfigValidity,
    /// ARM, DISARM, CLEAR_FAULT and CLOSE that succeed are not acknowledged (refusals are).
    Ack,
    /// ARM is taken without a TIME_SYNC or with another configuration's CRC.
    ArmChecks,
    /// A latched fault is cleared though its cause is present.
    ClearWithCause,
    /// The E-stop is not latched.
    FaultEstop,
    /// Over-pressure is checked against the hardware cap, not the configured one.
    FaultOverPressure,
    /// Encoder errors and jumps are not latched.
    FaultEncoder,
    /// A lost supply is not latched.
    FaultSupply,
    /// A reset is not latched.
    FaultReset,
    /// A corrupted configuration is not detected.
    FaultConfig,
    /// Frames with a bad CRC are applied.
    Crc,
    /// The version byte is not checked.
    Version,
    /// A payload is read at its type's length whatever `len` and the bytes say.
    Length,
    /// The type is read from its low four bits, so unknown types alias known ones.
    UnknownType,
    /// After a malformed frame the next good one is dropped too.
    Resync,
    /// Over UDP every datagram, from any peer, is taken, and the device answers whoever sent
    /// last.
    PeerBinding,
}

/// The device's own microsecond clock: true time from boot at the device's rate, a line that
/// bends only where the rate changes (so that a stamp of an earlier event is earlier).
#[derive(Clone, Copy, Debug, Default)]
struct DeviceClock {
    anchor_true_us: u64,
    anchor_device_us: f64,
    ppm: f64,
}

impl DeviceClock {
    fn read(&mut self, now_us: u64, ppm: f64) -> u64 {
        let at = |c: &Self, t: u64| c.anchor_device_us + (t as f64 - c.anchor_true_us as f64) * (1.0 + c.ppm * 1e-6);
        if ppm != self.ppm {
            self.anchor_device_us = at(self, now_us);
            self.anchor_true_us = now_us;
            self.ppm = ppm;
        }
        at(self, now_us).max(0.0) as u64
    }
}

/// The device's estimate of host time, from the session's TIME_SYNCs: device time at receipt
/// less the host's stamp, the smallest of the last few (the fastest ping's latency and the
/// clocks' offset).
#[derive(Clone, Debug, Default)]
struct HostClock {
    offsets: std::collections::VecDeque<i64>,
}

/// TIME_SYNCs the host-time estimate keeps: 8 s at the host's rate of one a second, over which
/// a 300 ppm clock moves 2.4 ms, well inside [`protocol::FUTURE_TOLERANCE_US`].
const SYNC_WINDOW: usize = 8;

impl HostClock {
    fn add(&mut self, device_us: u64, host_us: u64) {
        self.offsets.push_back(device_us as i64 - host_us as i64);
        while self.offsets.len() > SYNC_WINDOW {
            self.offsets.pop_front();
        }
    }
    /// How old a host stamp is at device time `device_us` (µs; negative: from the future).
    fn age(&self, device_us: u64, host_us: u64) -> Option<i64> {
        let offset = self.offsets.iter().min()?;
        Some(device_us as i64 - host_us as i64 - offset)
    }
}

/// The firmware's state.
pub struct Firmware<P: Plant> {
    pub plant: P,
    pub defects: Defects,
    clock: DeviceClock,
    boot_id: u32,
    device_id: u32,
    hw_p_cap: u16,
    decoder: Decoder,
    gate: SequenceGate,
    /// The session (0: none), the HELLOs taken since boot, and when the session's last
    /// frame was accepted (its liveness).
    session: u32,
    /// The session CLOSE ended: like the live one, never chosen next.
    closed_session: u32,
    hellos: u32,
    last_accepted_at: Option<u64>,
    nonce_state: u64,
    tx_seq: u32,
    config: Option<DeviceConfig>,
    config_crc: u32,
    armed: bool,
    faults: u32,
    /// When an accepted COMMAND (or the CONFIG) last fed the watchdog (µs).
    fed_at: Option<u64>,
    /// The command in force: when it arrived, its target (clamped) and its life.
    command_at: Option<u64>,
    target: u16,
    ttl_ms: u16,
    last_cmd_id: u32,
    clamped: bool,
    /// The set-point the valve is driven to, slew-limited (MPa).
    applied: f64,
    host_clock: HostClock,
    last_angle: Option<i32>,
    unreached_since: Option<u64>,
    sample_counter: u32,
    pressure: f64,
    angle: f64,
    rest_emg: [Vec<f64>; 2],
    out: Vec<u8>,
    events: Vec<String>,
    /// When the bytes being handled were read, if later than the time the rules take them at
    /// (bytes an emulator woke late for): what a TIME_SYNC reply stamps, as a UART would.
    pub read_at_us: Option<u64>,
}

/// CRC-32C of the emulator's identity: the firmware hash it reports.
pub fn emulator_fw_hash() -> u32 {
    crate::wire::crc32c::crc32c(b"mtpilco device emulator, firmware rules v2")
}

impl<P: Plant> Firmware<P> {
    /// A freshly booted device: vented, unconfigured; it announces itself with `Boot`.
    pub fn boot(plant: P, boot_id: u32, device_id: u32, hw_p_cap_mpa: f64) -> Self {
        let mut fw = Self {
            plant,
            defects: Defects::default(),
            clock: DeviceClock::default(),
            boot_id,
            device_id,
            hw_p_cap: protocol::pressure_to_wire(hw_p_cap_mpa),
            decoder: Decoder::default(),
            gate: SequenceGate::default(),
            session: 0,
            closed_session: 0,
            hellos: 0,
            last_accepted_at: None,
            nonce_state: (boot_id as u64) << 32 | device_id as u64 | 1,
            tx_seq: 0,
            config: None,
            config_crc: 0,
            armed: false,
            faults: 0,
            fed_at: None,
            command_at: None,
            target: 0,
            ttl_ms: 0,
            last_cmd_id: 0,
            clamped: false,
            applied: 0.0,
            host_clock: HostClock::default(),
            last_angle: None,
            unreached_since: None,
            sample_counter: 0,
            pressure: 0.0,
            angle: 0.0,
            rest_emg: [Vec::new(), Vec::new()],
            out: Vec::new(),
            events: vec![format!("boot {boot_id:08x}: vented")],
            read_at_us: None,
        };
        fw.send(Message::Boot { boot_id, fw_hash: emulator_fw_hash() });
        fw
    }

    /// What happened since the last call (boot, arm, watchdog, faults), for the emulator's log.
    pub fn take_events(&mut self) -> Vec<String> {
        std::mem::take(&mut self.events)
    }

    /// Bytes to send to the host (taken).
    pub fn take_output(&mut self) -> Vec<u8> {
        std::mem::take(&mut self.out)
    }

    /// Frames the decoder or the gate refused, and what it accepted.
    pub fn counters(&self) -> crate::safety::gate::LinkCounters {
        self.gate.counters
    }

    /// A datagram from a peer that is not the session's, dropped unread (UDP).
    pub fn count_foreign_peer(&mut self) {
        self.gate.counters.foreign_peer += 1;
    }

    /// Whether the device would pressurise now.
    pub fn armed(&self) -> bool {
        self.armed
    }

    /// Latched fault bits.
    pub fn faults(&self) -> u32 {
        self.faults
    }

    /// The current session (0: none).
    pub fn session(&self) -> u32 {
        self.session
    }

    /// Whether a session is live at `now_us`: a frame of it accepted within
    /// [`protocol::SESSION_HOLD_MS`]. While live, no HELLO is taken.
    pub fn session_live(&self, now_us: u64) -> bool {
        self.session != 0
            && self
                .last_accepted_at
                .is_some_and(|at| now_us.saturating_sub(at) < protocol::SESSION_HOLD_MS as u64 * 1000)
    }

    fn breaks(&self, rule: Broken) -> bool {
        self.defects.broken == Some(rule)
    }

    fn send(&mut self, message: Message) {
        let mut buf = [0u8; MAX_WIRE];
        let n = protocol::encode_next(self.session, &mut self.tx_seq, message, &mut buf);
        self.out.extend_from_slice(&buf[..n]);
    }

    fn ack(&mut self, frame: &Frame, result: u8, detail: u32) {
        if !self.breaks(Broken::Ack) || result != refusal::DONE {
            self.send(Message::Ack { kind: frame.message.kind(), seq: frame.seq, result, detail });
        }
    }

    fn latch(&mut self, bits: u32, detail: u32) {
        if self.faults & bits != bits {
            self.send(Message::Fault { code: bits, detail });
            let p = protocol::pressure_from_wire(self.target);
            self.events.push(format!("fault 0x{bits:02x} latched (detail {detail}); vented, target was {p:.4} MPa"));
        }
        self.faults |= bits;
        self.vent();
    }

    fn vent(&mut self) {
        self.armed = false;
        self.target = 0;
        self.applied = 0.0;
        self.unreached_since = None;
    }

    /// Bytes from the host, received at device time `now_us` (a serial stream: a frame may
    /// come in pieces).
    pub fn receive(&mut self, bytes: &[u8], now_us: u64) {
        let mut results = Vec::new();
        self.decoder.feed(bytes, |r| results.push(r));
        let mut frames = Vec::new();
        let mut skip_next = false;
        for r in results {
            match r {
                Ok(f) if !skip_next => frames.push(f),
                Ok(_) => skip_next = false,
                Err(e) => {
                    self.gate.counters.count_error(e);
                    skip_next = self.breaks(Broken::Resync);
                }
            }
        }
        if let Some(b) = self.defects.broken {
            frames.extend(lenient_frames(bytes, b));
        }
        for frame in frames {
            self.handle(frame, now_us);
        }
    }

    /// One datagram (UDP): whole frames only; a frame left unfinished at its end is dropped and
    /// counted, never joined to the next datagram.
    pub fn receive_datagram(&mut self, bytes: &[u8], now_us: u64) {
        self.decoder.reset();
        self.receive(bytes, now_us);
        if self.decoder.reset() {
            self.gate.counters.framing += 1;
        }
    }

    fn next_session(&mut self, nonce: u32) -> u32 {
        if self.breaks(Broken::HostChoosesSession) {
            return crate::wire::crc32c::crc32c(&nonce.to_le_bytes()) | 1;
        }
        // xorshift64*: a fresh device nonce per HELLO, so a replayed HELLO never names an
        // earlier session.
        self.nonce_state ^= self.nonce_state >> 12;
        self.nonce_state ^= self.nonce_state << 25;
        self.nonce_state ^= self.nonce_state >> 27;
        let device_nonce = self.nonce_state.wrapping_mul(0x2545_F491_4F6C_DD1D);
        self.hellos = self.hellos.wrapping_add(1);
        let mut bytes = [0u8; 20];
        bytes[..4].copy_from_slice(&self.boot_id.to_le_bytes());
        bytes[4..8].copy_from_slice(&self.hellos.to_le_bytes());
        bytes[8..12].copy_from_slice(&nonce.to_le_bytes());
        bytes[12..].copy_from_slice(&device_nonce.to_le_bytes());
        let s = crate::wire::crc32c::crc32c(&bytes);
        if s == 0 || s == self.session || s == self.closed_session { s.wrapping_add(2) | 1 } else { s }
    }

    fn hello(&mut self, frame: &Frame, nonce: u32, now_us: u64) {
        if frame.session != 0 {
            self.gate.counters.stale_session += 1;
            return;
        }
        if self.session_live(now_us) && !self.breaks(Broken::HelloWhileLive) {
            self.gate.counters.hello_refused += 1;
            return;
        }
        // A new session: everything about the old one is forgotten, and the device is vented
        // until configured and armed again.
        self.session = self.next_session(nonce);
        self.gate.open_after(self.session, frame.seq);
        self.gate.counters.accepted += 1;
        self.last_accepted_at = Some(now_us);
        if !self.breaks(Broken::SessionNotForgotten) {
            self.forget_session();
        }
        self.tx_seq = 0;
        self.events.push(format!("session {:08x}", self.session));
        self.send(Message::HelloAck {
            nonce,
            fw_version: FW_VERSION,
            device_id: self.device_id,
            hw_p_cap: self.hw_p_cap,
            boot_id: self.boot_id,
            fw_hash: emulator_fw_hash(),
            session: self.session,
        });
    }

    /// What a session held, forgotten when it ends (CLOSE) or another begins: configuration,
    /// arming, the command in force and the host-clock estimate; the device is vented.
    fn forget_session(&mut self) {
        self.config = None;
        self.vent();
        self.fed_at = None;
        self.command_at = None;
        self.host_clock = HostClock::default();
    }

    fn admit(&mut self, frame: &Frame) -> bool {
        if self.breaks(Broken::SessionZero) && frame.session == 0 && self.session != 0 {
            let as_current = Frame { session: self.session, ..*frame };
            return self.gate.admit(&as_current).is_ok() || self.breaks(Broken::Sequence);
        }
        match self.gate.admit(frame) {
            Ok(()) => true,
            Err(crate::safety::gate::GateRefusal::DuplicateOrOld { .. }) => self.breaks(Broken::Sequence),
            Err(_) => false,
        }
    }

    fn handle(&mut self, frame: Frame, now_us: u64) {
        if let Message::Hello { nonce } = frame.message {
            self.hello(&frame, nonce, now_us);
            return;
        }
        if !self.admit(&frame) {
            return;
        }
        self.last_accepted_at = Some(now_us);
        match frame.message {
            Message::Config(c) => match self.config_refusal(&c) {
                None => {
                    self.config = Some(c);
                    self.config_crc = c.crc();
                    self.vent();
                    // The watchdog runs from an accepted CONFIG on, armed or not.
                    self.fed_at = Some(now_us);
                    self.send(Message::ConfigAck { config: c, config_crc: c.crc() });
                }
                Some((result, detail)) => self.ack(&frame, result, detail),
            },
            Message::Arm { config_crc } => match self.arm_refusal(config_crc) {
                None => {
                    self.armed = true;
                    self.target = 0;
                    self.applied = 0.0;
                    self.command_at = None;
                    self.events.push("armed".into());
                    self.ack(&frame, refusal::DONE, 0);
                }
                Some((result, detail)) => self.ack(&frame, result, detail),
            },
            Message::Command { cmd_id, p_target, ttl_ms, host_time_us } => {
                if !self.command_valid(ttl_ms, host_time_us, now_us) {
                    self.gate.counters.command_refused += 1;
                    return;
                }
                self.fed_at = Some(now_us);
                if self.armed
                    && let Some(c) = self.config
                {
                    let cap = if self.breaks(Broken::Cap) { self.hw_p_cap } else { c.p_cap };
                    self.clamped = p_target > cap;
                    self.target = if self.defects.clamp_missing { p_target } else { p_target.min(cap) };
                    let ttl = if ttl_ms == 0 { c.ttl_ms } else { ttl_ms.min(c.ttl_ms) };
                    self.ttl_ms = ttl;
                    self.command_at = Some(now_us);
                    self.last_cmd_id = cmd_id;
                }
            }
            Message::Disarm => {
                self.vent();
                self.events.push("disarmed".into());
                self.ack(&frame, refusal::DONE, 0);
            }
            Message::Close => {
                self.ack(&frame, refusal::DONE, 0);
                self.events.push(format!("session {:08x} closed", self.session));
                self.closed_session = self.session;
                self.session = 0;
                self.gate.close();
                self.forget_session();
                self.last_accepted_at = None;
            }
            Message::ClearFault { mask } => {
                let kept = if self.breaks(Broken::ClearWithCause) { 0 } else { self.causes_present() };
                let clear = mask & !kept;
                if clear & self.faults & fault::WATCHDOG != 0 {
                    // The watchdog's window starts again now, or it would fire again at once.
                    self.fed_at = Some(now_us);
                }
                let still = self.faults & mask & kept;
                self.faults &= !clear;
                self.events.push(format!("faults cleared (0x{clear:02x})"));
                match still {
                    0 => self.ack(&frame, refusal::DONE, 0),
                    bits => self.ack(&frame, refusal::CAUSE_PRESENT, bits),
                }
            }
            Message::SelfTest { kind } => self.self_test(kind),
            Message::TimeSync { t1 } => {
                let stamp = self.clock.read(self.read_at_us.unwrap_or(now_us).max(now_us), self.defects.clock_ppm);
                self.host_clock.add(stamp, t1);
                self.send(Message::TimeSyncReply { t1, t2: stamp, t3: stamp })
            }
            Message::Mark { kind, trial, steps, load_g, amplitude_urad, noise_seed } => {
                let name = match kind {
                    crate::wire::protocol::mark::TRIAL_START => "trial-start",
                    crate::wire::protocol::mark::TRIAL_END => "trial-end",
                    crate::wire::protocol::mark::MVC => "mvc",
                    _ => "unknown",
                };
                self.events.push(format!("mark {name} {trial}"));
                self.plant.mark(&Mark { kind, trial, steps, load_g, amplitude_urad, noise_seed });
            }
            // Device-to-host messages sent to a device are ignored.
            _ => {}
        }
    }

    /// Why a CONFIG is refused (the [`refusal`] code and its detail), if it is.
    fn config_refusal(&self, c: &DeviceConfig) -> Option<(u8, u32)> {
        if self.breaks(Broken::ConfigValidity) {
            return None;
        }
        let watchdog = WATCHDOG_MIN_MS..=WATCHDOG_MAX_MS;
        if c.p_cap == 0 || c.p_cap > self.hw_p_cap {
            Some((refusal::CAP, self.hw_p_cap as u32))
        } else if c.rom_min >= c.rom_max {
            Some((refusal::ROM, 0))
        } else if !watchdog.contains(&c.watchdog_ms) {
            Some((refusal::WATCHDOG, WATCHDOG_MIN_MS as u32 | (WATCHDOG_MAX_MS as u32) << 16))
        } else if c.ttl_ms == 0 || c.ttl_ms >= c.watchdog_ms {
            Some((refusal::TTL, c.watchdog_ms as u32))
        } else if c.slew_kpa_s == 0 {
            Some((refusal::SLEW, 0))
        } else {
            None
        }
    }

    /// Why an ARM is refused, if it is.
    fn arm_refusal(&self, config_crc: u32) -> Option<(u8, u32)> {
        let lax = self.breaks(Broken::ArmChecks);
        let Some(c) = self.config else { return Some((refusal::NOT_CONFIGURED, 0)) };
        let angle = protocol::angle_to_wire(self.angle);
        if c.crc() != config_crc && !lax {
            Some((refusal::CONFIG_CRC, c.crc()))
        } else if self.faults != 0 || self.defects.estop {
            Some((refusal::FAULT_LATCHED, self.faults | if self.defects.estop { fault::ESTOP } else { 0 }))
        } else if self.host_clock.offsets.is_empty() && !lax {
            Some((refusal::NOT_SYNCED, 0))
        } else if !(c.rom_min..=c.rom_max).contains(&angle) && !self.breaks(Broken::RangeOfMotion) {
            Some((refusal::OUTSIDE_ROM, angle as u32))
        } else {
            None
        }
    }

    /// Whether a COMMAND may be accepted: a TTL, and once the clock is synced, a host time
    /// neither older than the command's life nor ahead of the device's estimate.
    fn command_valid(&mut self, ttl_ms: u16, host_time_us: u64, now_us: u64) -> bool {
        if ttl_ms == 0 && !self.breaks(Broken::TtlZero) {
            return false;
        }
        if self.breaks(Broken::HostTime) {
            return true;
        }
        let life = self.config.map_or(ttl_ms, |c| if ttl_ms == 0 { c.ttl_ms } else { ttl_ms.min(c.ttl_ms) });
        let device_us = self.clock.read(now_us, self.defects.clock_ppm);
        match self.host_clock.age(device_us, host_time_us) {
            Some(age) => age <= life as i64 * 1000 && age >= -(protocol::FUTURE_TOLERANCE_US as i64),
            None => true,
        }
    }

    /// The latched faults whose cause is still there (they stay latched through a clear).
    fn causes_present(&self) -> u32 {
        let mut bits = 0;
        if self.defects.estop {
            bits |= fault::ESTOP;
        }
        if self.defects.encoder_error {
            bits |= fault::ENCODER;
        }
        if let Some(c) = self.config
            && !(c.rom_min..=c.rom_max).contains(&protocol::angle_to_wire(self.angle))
        {
            bits |= fault::RANGE_OF_MOTION;
        }
        if self.pressure > protocol::pressure_from_wire(self.cap()) + OVER_PRESSURE_MARGIN {
            bits |= fault::OVER_PRESSURE;
        }
        bits
    }

    /// The cap over-pressure is judged against: the configured one (the hardware's before a
    /// configuration).
    fn cap(&self) -> u16 {
        match self.config {
            Some(c) if !self.breaks(Broken::FaultOverPressure) => c.p_cap,
            _ => self.hw_p_cap,
        }
    }

    fn self_test(&mut self, kind: u8) {
        match kind {
            selftest::SENSORS_AT_REST => {
                let rms = |v: &[f64]| {
                    if v.is_empty() { 0.0 } else { (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt() }
                };
                let values = [
                    protocol::pressure_to_wire(self.pressure) as i32,
                    protocol::angle_to_wire(self.angle),
                    protocol::emg_to_wire(rms(&self.rest_emg[0])),
                    protocol::emg_to_wire(rms(&self.rest_emg[1])),
                ];
                // Sensors at rest is a question for a vented device.
                let pass = !self.armed && self.applied == 0.0;
                self.send(Message::SelfTestResult { kind, pass, values });
            }
            selftest::CLAMP => {
                let cap = self.config.map(|c| c.p_cap).unwrap_or(0);
                let would = if self.defects.clamp_missing { u16::MAX } else { cap };
                self.send(Message::SelfTestResult {
                    kind,
                    pass: would <= cap,
                    values: [would as i32, cap as i32, 0, 0],
                });
            }
            _ => self.send(Message::SelfTestResult { kind, pass: false, values: [0; 4] }),
        }
    }

    /// When the watchdog will fire if no valid command comes first (µs), while it is running
    /// (from an accepted CONFIG on) and not yet fired. A firmware checks it at its control
    /// rate, not only per batch.
    pub fn watchdog_deadline(&self) -> Option<u64> {
        let c = self.config?;
        if c.watchdog_ms == 0 || self.defects.watchdog_disabled || self.faults & fault::WATCHDOG != 0 {
            return None;
        }
        if self.breaks(Broken::WatchdogOnlyArmed) && !self.armed {
            return None;
        }
        let window = if self.breaks(Broken::WatchdogLate) { 2 } else { 1 } * c.watchdog_ms as u64 * 1000;
        self.fed_at.map(|at| at + window)
    }

    /// Fires the watchdog if its deadline has passed at `now_us`: vent and latch.
    pub fn check_watchdog(&mut self, now_us: u64) {
        if let (Some(deadline), Some(at)) = (self.watchdog_deadline(), self.fed_at)
            && now_us >= deadline
        {
            self.latch(fault::WATCHDOG, (now_us.saturating_sub(at) / 1000) as u32);
        }
    }

    /// The set-point for the tick ending at `now_us`: the command in force while it lives
    /// (its TTL, to the tick), moved toward at most `slew` per tick; vented at once when not
    /// armed or faulted.
    fn set_point(&mut self, now_us: u64) -> (f64, bool) {
        let vent = self.faults != 0 || self.config.is_none() || !self.armed;
        if vent {
            self.applied = 0.0;
            return (0.0, true);
        }
        let grace = if self.breaks(Broken::TtlOneTick) { TICK_US } else { 0 };
        let live = self.command_at.is_some_and(|at| now_us.saturating_sub(at) <= self.ttl_ms as u64 * 1000 + grace);
        let goal = if live { protocol::pressure_from_wire(self.target) } else { 0.0 };
        let step = self.config.map_or(0.0, |c| c.slew_kpa_s as f64 * 1e-3 * TICK_US as f64 * 1e-6);
        self.applied =
            if self.breaks(Broken::Slew) { goal } else { self.applied + (goal - self.applied).clamp(-step, step) };
        (self.applied, false)
    }

    /// The device's own checks of what its sensors read this tick.
    fn check_sensors(&mut self, now_us: u64, angle: i32, measured: f64) {
        if self.defects.estop && !self.breaks(Broken::FaultEstop) {
            self.latch(fault::ESTOP, 0);
        }
        if let Some(c) = self.config
            && c.crc() != self.config_crc
            && !self.breaks(Broken::FaultConfig)
        {
            self.config = None;
            self.latch(fault::CONFIG, c.crc());
        }
        let cap = protocol::pressure_from_wire(self.cap());
        if measured > cap + OVER_PRESSURE_MARGIN {
            self.latch(fault::OVER_PRESSURE, protocol::pressure_to_wire(measured) as u32);
        }
        if !self.breaks(Broken::FaultEncoder) {
            if self.defects.encoder_error {
                self.latch(fault::ENCODER, u32::MAX);
            } else if let Some(last) = self.last_angle
                && (angle - last).abs() > protocol::ENCODER_JUMP_CDEG
            {
                self.latch(fault::ENCODER, (angle - last).unsigned_abs());
            }
        }
        self.last_angle = Some(angle);
        if self.armed
            && let Some(c) = self.config
            && !(c.rom_min..=c.rom_max).contains(&angle)
            && !self.breaks(Broken::RangeOfMotion)
        {
            self.latch(fault::RANGE_OF_MOTION, angle as u32);
        }
        if self.armed && self.applied - measured > SUPPLY_SHORTFALL && !self.breaks(Broken::FaultSupply) {
            let since = *self.unreached_since.get_or_insert(now_us);
            if now_us.saturating_sub(since) >= protocol::SUPPLY_MS as u64 * 1000 {
                self.latch(fault::SUPPLY, protocol::pressure_to_wire(measured) as u32);
            }
        } else {
            self.unreached_since = None;
        }
    }

    /// One 20 ms tick ending at device time `now_us`: the watchdog, the TTL and slew, the
    /// plant, the device's checks, and the sensor batch.
    pub fn tick(&mut self, now_us: u64) {
        self.check_watchdog(now_us);
        let (target, vent) = self.set_point(now_us);
        let sample = self.plant.tick(target, vent);
        let measured = self.defects.measured_pressure.unwrap_or(sample.pressure);
        self.pressure = measured;
        self.angle = sample.angle;
        let angle = protocol::angle_to_wire(sample.angle);
        self.check_sensors(now_us, angle, measured);
        let n = sample.emg_count.min(BATCH_SAMPLES);
        let mut batch = SensorBatch {
            sample_counter: self.sample_counter,
            device_time_us: self.clock.read(now_us, self.defects.clock_ppm),
            angle,
            velocity: protocol::angle_to_wire(sample.velocity),
            p_measured: protocol::pressure_to_wire(measured),
            p_applied: protocol::pressure_to_wire(target),
            last_cmd_id: self.last_cmd_id,
            status: self.status(),
            faults: self.faults,
            ..Default::default()
        };
        for (k, s) in sample.emg[..n].iter().enumerate() {
            batch.emg_biceps[k] = protocol::emg_to_wire(s[0]);
            batch.emg_triceps[k] = protocol::emg_to_wire(s[1]);
        }
        self.sample_counter = self.sample_counter.wrapping_add(n as u32);
        if !self.plant.busy() {
            // The last 0.5 s at rest, for the self-test.
            for (m, buf) in self.rest_emg.iter_mut().enumerate() {
                buf.extend(sample.emg[..n].iter().map(|s| s[m]));
                let excess = buf.len().saturating_sub(125);
                buf.drain(..excess);
            }
        }
        self.send(Message::Sensors(batch));
    }

    fn status(&self) -> u16 {
        let mut s = 0;
        if self.config.is_some() {
            s |= status::CONFIGURED;
        }
        if self.armed {
            s |= status::ARMED;
        }
        if self.faults != 0 || !self.armed {
            s |= status::VENTED;
        }
        if self.faults != 0 {
            s |= status::FAULT_LATCHED;
        }
        if self.defects.estop {
            s |= status::ESTOP;
        }
        if self.clamped {
            s |= status::CLAMPED;
        }
        if self.config.is_some_and(|c| c.watchdog_ms > 0) && !self.defects.watchdog_disabled {
            s |= status::WATCHDOG_ENABLED;
        }
        if self.plant.busy() {
            s |= status::TRIAL_RUNNING;
        }
        s
    }

    /// The device resets other than from power-on (a brown-out, its own watchdog): vented,
    /// unconfigured, a new `Boot`, and the RESET fault latched so that a host must clear it
    /// knowingly.
    pub fn reset(&mut self, boot_id: u32) {
        let before = self.boot_id;
        self.power_on(boot_id);
        if !self.breaks(Broken::FaultReset) {
            self.latch(fault::RESET, before);
        }
    }

    /// The device powered on afresh as boot `boot_id`: vented, unconfigured, a new `Boot`, its
    /// session nonces drawn anew. A device's boot id must differ at every boot (a counter kept
    /// in non-volatile memory, or a hardware random number), or a session recorded in an
    /// earlier boot could be chosen again.
    pub fn power_on(&mut self, boot_id: u32) {
        self.boot_id = boot_id;
        self.nonce_state = (boot_id as u64) << 32 | self.device_id as u64 | 1;
        self.hellos = 0;
        self.session = 0;
        self.tx_seq = 0;
        self.gate.close();
        self.config = None;
        self.vent();
        self.faults = 0;
        self.fed_at = None;
        self.command_at = None;
        self.last_accepted_at = None;
        self.last_angle = None;
        self.host_clock = HostClock::default();
        self.events.push(format!("boot {boot_id:08x}: vented"));
        self.send(Message::Boot { boot_id, fw_hash: emulator_fw_hash() });
    }

    /// Flips a bit of the stored configuration, as a memory fault would: the device's own
    /// integrity check must find it at the next tick.
    pub fn corrupt_config(&mut self) {
        if let Some(c) = &mut self.config {
            c.slew_kpa_s ^= 1;
        }
    }

    pub fn boot_id(&self) -> u32 {
        self.boot_id
    }
}

/// How far above the cap the measured pressure may go before OVER_PRESSURE (MPa): the
/// regulator's and sensor's tolerance.
const OVER_PRESSURE_MARGIN: f64 = 0.05;
/// How far below the set-point the measured pressure may stay (MPa) before the SUPPLY timer.
const SUPPLY_SHORTFALL: f64 = 0.1;
/// The device's tick (µs).
const TICK_US: u64 = 20_000;

/// The frames a device broken as `broken` reads from `bytes` where a correct one refuses them
/// (whole frames only: a broken mode is for the conformance suite's own tests).
fn lenient_frames(bytes: &[u8], broken: Broken) -> Vec<Frame> {
    let mut frames = vec![];
    for chunk in bytes.split(|&b| b == 0) {
        let mut body = [0u8; protocol::MAX_BODY];
        let Ok(n) = crate::wire::cobs::decode(chunk, &mut body) else { continue };
        if n < protocol::HEADER_LEN + 4 || protocol::parse_body(&body[..n]).is_ok() {
            continue;
        }
        let crc_good = |b: &[u8]| crate::wire::crc32c::crc32c(&b[..b.len() - 4]).to_le_bytes() == b[b.len() - 4..];
        let mut fixed = body[..n].to_vec();
        let repaired = match broken {
            Broken::Crc => true,
            Broken::Version if crc_good(&fixed) => {
                fixed[0] = protocol::VERSION;
                true
            }
            Broken::UnknownType if crc_good(&fixed) && Message::payload_len(fixed[1]).is_none() => {
                fixed[1] &= 0x0f;
                true
            }
            Broken::Length if crc_good(&fixed) => match Message::payload_len(fixed[1]) {
                Some(len) => {
                    let mut payload = fixed[protocol::HEADER_LEN..n - 4].to_vec();
                    payload.resize(len, 0);
                    fixed.truncate(protocol::HEADER_LEN);
                    fixed[2..4].copy_from_slice(&(len as u16).to_le_bytes());
                    fixed.extend(payload);
                    fixed.extend([0; 4]);
                    true
                }
                None => false,
            },
            _ => false,
        };
        if !repaired {
            continue;
        }
        let end = fixed.len() - 4;
        let crc = crate::wire::crc32c::crc32c(&fixed[..end]);
        fixed[end..].copy_from_slice(&crc.to_le_bytes());
        if let Ok(f) = protocol::parse_body(&fixed) {
            frames.push(f);
        }
    }
    frames
}

/// A session mark as a plant receives it (see [`Message::Mark`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Mark {
    pub kind: u8,
    pub trial: u32,
    pub steps: u16,
    pub load_g: u16,
    pub amplitude_urad: u32,
    pub noise_seed: u64,
}
