//! The device firmware's rules (layer L1), as the emulator runs them and as a real firmware
//! must: it boots vented; only a `Command` of the current session, newer than the last, with a
//! good CRC feeds its communication watchdog (no valid command for `watchdog_ms` → vent and
//! latch); a command lives `ttl_ms` after arrival and then the target falls to 0; its own clamp
//! at the configured cap; faults stay latched until a `ClearFault` whose cause is gone.
//!
//! The firmware is a deterministic function of the frames it receives, the time, and its
//! plant: the emulator feeds it from a transport, a test from a vector.

use crate::safety::gate::SequenceGate;
use crate::trial::TickSample;
use crate::wire::protocol::{
    self, BATCH_SAMPLES, Decoder, DeviceConfig, Frame, MAX_WIRE, Message, SensorBatch, WATCHDOG_MAX_MS,
    WATCHDOG_MIN_MS, fault, selftest, status,
};

/// The firmware version the emulator reports.
pub const FW_VERSION: u16 = 1;
/// What a firmware drives: the muscle, the arm and the sensors, one 20 ms tick at a time.
pub trait Plant {
    /// One tick with the valve driven toward `target` (MPa), or vented.
    fn tick(&mut self, target: f64, vent: bool) -> TickSample;
    /// A session mark from the host (a trial starts or ends, an MVC recording).
    fn mark(&mut self, mark: &Mark);
    /// Whether a trial or a recording is running.
    fn busy(&self) -> bool;
}

/// Faults a device can be made to have (by the emulator's fault plan).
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
    session: u32,
    tx_seq: u32,
    config: Option<DeviceConfig>,
    armed: bool,
    faults: u32,
    /// Device time (µs) of the last valid command, and the command.
    last_command_at: Option<u64>,
    target: u16,
    ttl_ms: u16,
    last_cmd_id: u32,
    clamped: bool,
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
    crate::wire::crc32c::crc32c(b"mtpilco device emulator, firmware rules v1")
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
            tx_seq: 0,
            config: None,
            armed: false,
            faults: 0,
            last_command_at: None,
            target: 0,
            ttl_ms: 0,
            last_cmd_id: 0,
            clamped: false,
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

    /// Whether the device would pressurise now.
    pub fn armed(&self) -> bool {
        self.armed
    }

    /// Latched fault bits.
    pub fn faults(&self) -> u32 {
        self.faults
    }

    fn send(&mut self, message: Message) {
        let mut buf = [0u8; MAX_WIRE];
        let n = protocol::encode_next(self.session, &mut self.tx_seq, message, &mut buf);
        self.out.extend_from_slice(&buf[..n]);
    }

    fn latch(&mut self, bits: u32, detail: u32) {
        if self.faults & bits != bits {
            self.send(Message::Fault { code: bits, detail });
            let p = protocol::pressure_from_wire(self.target);
            self.events.push(format!("fault 0x{bits:02x} latched (detail {detail}); vented, target was {p:.4} MPa"));
        }
        self.faults |= bits;
        self.armed = false;
        self.target = 0;
    }

    /// Bytes from the host, received at device time `now_us`.
    pub fn receive(&mut self, bytes: &[u8], now_us: u64) {
        let mut frames = Vec::new();
        let mut errors = Vec::new();
        self.decoder.feed(bytes, |r| match r {
            Ok(f) => frames.push(f),
            Err(e) => errors.push(e),
        });
        for e in errors {
            self.gate.counters.count_error(e);
        }
        for frame in frames {
            self.handle(frame, now_us);
        }
    }

    fn handle(&mut self, frame: Frame, now_us: u64) {
        if let Message::Hello { nonce } = frame.message {
            // A new session: everything about the old one is forgotten, and the device is
            // vented until configured and armed again.
            self.session = frame.session;
            self.gate.open(frame.session);
            let _ = self.gate.admit(&frame);
            self.config = None;
            self.armed = false;
            self.target = 0;
            self.last_command_at = None;
            self.events.push(format!("session {:08x}", frame.session));
            self.send(Message::HelloAck {
                nonce,
                fw_version: FW_VERSION,
                device_id: self.device_id,
                hw_p_cap: self.hw_p_cap,
                boot_id: self.boot_id,
                fw_hash: emulator_fw_hash(),
            });
            return;
        }
        if self.gate.admit(&frame).is_err() {
            return;
        }
        match frame.message {
            Message::Config(c) => {
                let valid = c.p_cap <= self.hw_p_cap
                    && c.rom_min < c.rom_max
                    && (c.watchdog_ms == 0 || (WATCHDOG_MIN_MS..=WATCHDOG_MAX_MS).contains(&c.watchdog_ms))
                    && c.ttl_ms > 0
                    && (c.watchdog_ms == 0 || c.ttl_ms < c.watchdog_ms);
                if valid {
                    self.config = Some(c);
                    self.armed = false;
                    self.last_command_at = Some(now_us);
                    self.send(Message::ConfigAck { config: c, config_crc: c.crc() });
                } else {
                    self.send(Message::Fault { code: fault::CONFIG, detail: c.p_cap as u32 });
                }
            }
            Message::Arm { config_crc } => {
                let ok = self.config.is_some_and(|c| c.crc() == config_crc && c.watchdog_ms > 0)
                    && self.faults == 0
                    && !self.defects.estop;
                if ok {
                    self.armed = true;
                    self.target = 0;
                    self.events.push("armed".into());
                } else {
                    self.send(Message::Fault { code: fault::CONFIG, detail: config_crc });
                }
            }
            Message::Command { cmd_id, p_target, ttl_ms, .. } => {
                self.last_command_at = Some(now_us);
                if self.armed
                    && let Some(c) = self.config
                {
                    self.clamped = p_target > c.p_cap;
                    self.target = if self.defects.clamp_missing { p_target } else { p_target.min(c.p_cap) };
                    self.ttl_ms = ttl_ms.min(c.ttl_ms);
                    self.last_cmd_id = cmd_id;
                }
            }
            Message::Disarm => {
                self.armed = false;
                self.target = 0;
                self.events.push("disarmed".into());
            }
            Message::ClearFault { mask } => {
                let mut clear = mask;
                if self.defects.estop {
                    clear &= !fault::ESTOP;
                }
                if clear & self.faults & fault::WATCHDOG != 0 {
                    // The watchdog's window starts again now, or it would fire again at once.
                    self.last_command_at = Some(now_us);
                }
                self.faults &= !clear;
                self.events.push(format!("faults cleared (0x{clear:02x})"));
            }
            Message::SelfTest { kind } => self.self_test(kind),
            Message::TimeSync { t1 } => {
                let stamp = self.clock.read(self.read_at_us.unwrap_or(now_us).max(now_us), self.defects.clock_ppm);
                self.send(Message::TimeSyncReply { t1, t2: stamp, t3: stamp })
            }
            Message::Mark { kind, trial, steps, load_g, amplitude_urad, noise_seed } => {
                self.plant.mark(&Mark { kind, trial, steps, load_g, amplitude_urad, noise_seed });
            }
            // Device-to-host messages sent to a device are ignored.
            _ => {}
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
                self.send(Message::SelfTestResult { kind, pass: true, values });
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

    /// When the watchdog will fire if no valid command comes first (µs), while it is armed
    /// and not yet fired. A firmware checks it at its control rate, not only per batch.
    pub fn watchdog_deadline(&self) -> Option<u64> {
        let c = self.config?;
        if c.watchdog_ms == 0 || self.defects.watchdog_disabled || self.faults & fault::WATCHDOG != 0 {
            return None;
        }
        self.last_command_at.map(|at| at + c.watchdog_ms as u64 * 1000)
    }

    /// Fires the watchdog if its deadline has passed at `now_us`: vent and latch.
    pub fn check_watchdog(&mut self, now_us: u64) {
        if let (Some(deadline), Some(at)) = (self.watchdog_deadline(), self.last_command_at)
            && now_us >= deadline
        {
            self.latch(fault::WATCHDOG, (now_us.saturating_sub(at) / 1000) as u32);
        }
    }

    /// One 20 ms tick ending at device time `now_us`: the watchdog, the TTL, the plant, and
    /// the sensor batch.
    pub fn tick(&mut self, now_us: u64) {
        self.check_watchdog(now_us);
        if self.defects.estop {
            self.latch(fault::ESTOP, 0);
        }
        let live = self.armed
            && self.last_command_at.is_some_and(|at| now_us.saturating_sub(at) <= self.ttl_ms as u64 * 1000 + 20_000);
        let vent = self.faults != 0 || self.config.is_none();
        let target = if live && !vent { protocol::pressure_from_wire(self.target) } else { 0.0 };
        let sample = self.plant.tick(target, vent);
        self.pressure = sample.pressure;
        self.angle = sample.angle;
        let hw_cap = protocol::pressure_from_wire(self.hw_p_cap);
        if sample.pressure > hw_cap + 0.05 {
            self.latch(fault::OVER_PRESSURE, protocol::pressure_to_wire(sample.pressure) as u32);
        }
        let n = sample.emg_count.min(BATCH_SAMPLES);
        let mut batch = SensorBatch {
            sample_counter: self.sample_counter,
            device_time_us: self.clock.read(now_us, self.defects.clock_ppm),
            angle: protocol::angle_to_wire(sample.angle),
            velocity: protocol::angle_to_wire(sample.velocity),
            p_measured: protocol::pressure_to_wire(sample.pressure),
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

    /// The device resets (power glitch, brown-out): vented, unconfigured, a new `Boot`.
    pub fn reset(&mut self, boot_id: u32) {
        self.boot_id = boot_id;
        self.session = 0;
        self.tx_seq = 0;
        self.gate.close();
        self.config = None;
        self.armed = false;
        self.target = 0;
        self.faults = 0;
        self.last_command_at = None;
        self.events.push(format!("reset: boot {boot_id:08x}, vented"));
        self.send(Message::Boot { boot_id, fw_hash: emulator_fw_hash() });
    }

    pub fn boot_id(&self) -> u32 {
        self.boot_id
    }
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
