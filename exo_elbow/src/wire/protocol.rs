//! The device protocol, version 2: fixed little-endian payloads in a versioned, checked frame,
//! so that a firmware can be written from the tables in the book's hardware chapter alone.
//!
//! Wire frame = COBS(body) · 0x00. Body = `ver` u8 · `type` u8 · `len` u16 · `session` u32 ·
//! `seq` u32 · payload (`len` bytes, fixed per type) · CRC-32C of everything before it (u32).
//! Units on the wire: pressure in 0.1 kPa (u16), angle in 0.01° (i32), angular velocity in
//! 0.01°/s (i32), EMG in nV (i32), times in µs (u64).
//!
//! Over 600 lines: the whole wire format, every message's layout and every unit, kept in one
//! file so that an independent implementation reads one specification.

use crate::wire::cobs;
use crate::wire::crc32c::crc32c;

/// The largest watchdog a configuration may set (ms), and the smallest: twice the command
/// period, so one late command never trips it.
pub const WATCHDOG_MAX_MS: u16 = 100;
pub const WATCHDOG_MIN_MS: u16 = 40;

/// The protocol version this host and the emulator speak. Version 2: the device chooses the
/// session (a recorded HELLO yields a new one), HELLO_ACK names it, ACK answers every
/// state-changing request, CLOSE ends a session.
pub const VERSION: u8 = 2;

/// How long a session stays live after its last accepted frame (ms): while live, a HELLO from
/// anyone is refused, so neither a duplicate nor a replay nor a second host can take over.
pub const SESSION_HOLD_MS: u16 = 500;

/// How far ahead of the device's estimate of host time a COMMAND's `host_time_us` may be (µs)
/// once the clock is synced: the estimate's own error (drift over the sync window, jitter of
/// the fastest ping) stays well below it.
pub const FUTURE_TOLERANCE_US: u64 = 5_000;
/// Header bytes before the payload.
pub const HEADER_LEN: usize = 12;
/// The largest payload a frame may carry.
pub const MAX_PAYLOAD: usize = 240;
/// The largest body (header + payload + CRC).
pub const MAX_BODY: usize = HEADER_LEN + MAX_PAYLOAD + 4;
/// The largest frame on the wire, delimiter included.
pub const MAX_WIRE: usize = cobs::max_encoded_len(MAX_BODY) + 1;
/// EMG samples per channel in one sensor batch (20 ms at 250 Hz).
pub const BATCH_SAMPLES: usize = 5;

/// Pressure (MPa) to wire units (0.1 kPa), rounded and saturated at the u16 range.
pub fn pressure_to_wire(mpa: f64) -> u16 {
    if mpa.is_nan() { 0 } else { (mpa * 1e4).round().clamp(0.0, u16::MAX as f64) as u16 }
}
/// Wire pressure (0.1 kPa) to MPa.
pub fn pressure_from_wire(w: u16) -> f64 {
    w as f64 * 1e-4
}
/// Angle (rad) to wire units (0.01°); also angular velocity (rad/s → 0.01°/s).
pub fn angle_to_wire(rad: f64) -> i32 {
    if rad.is_nan() { 0 } else { (rad.to_degrees() * 100.0).round().clamp(i32::MIN as f64, i32::MAX as f64) as i32 }
}
/// Wire angle (0.01°) to rad.
pub fn angle_from_wire(w: i32) -> f64 {
    (w as f64 / 100.0).to_radians()
}
/// EMG (mV) to wire units (nV).
pub fn emg_to_wire(mv: f64) -> i32 {
    if mv.is_nan() { 0 } else { (mv * 1e6).round().clamp(i32::MIN as f64, i32::MAX as f64) as i32 }
}
/// Wire EMG (nV) to mV.
pub fn emg_from_wire(w: i32) -> f64 {
    w as f64 * 1e-6
}

/// A trial mark's load (kg) in wire units (g), rounded and saturated at the u16 range.
pub fn load_to_wire(kg: f64) -> u16 {
    if kg.is_nan() { 0 } else { (kg * 1000.0).round().clamp(0.0, u16::MAX as f64) as u16 }
}
/// Wire load (g) to kg.
pub fn load_from_wire(w: u16) -> f64 {
    w as f64 / 1000.0
}
/// A trial mark's amplitude (rad) in wire units (µrad), rounded and saturated at the u32 range.
pub fn amplitude_to_wire(rad: f64) -> u32 {
    if rad.is_nan() { 0 } else { (rad * 1e6).round().clamp(0.0, u32::MAX as f64) as u32 }
}
/// Wire amplitude (µrad) to rad.
pub fn amplitude_from_wire(w: u32) -> f64 {
    w as f64 * 1e-6
}

/// What the host asks the device to hold to (echoed back in `ConfigAck`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct DeviceConfig {
    /// Pressure cap (0.1 kPa); the device clamps every target to it.
    pub p_cap: u16,
    /// Range of motion (0.01°).
    pub rom_min: i32,
    pub rom_max: i32,
    /// Communication watchdog: no valid command for this long → vent and latch (ms).
    pub watchdog_ms: u16,
    /// The longest a command is applied after its arrival (ms); a COMMAND's own `ttl_ms`
    /// may shorten it.
    pub ttl_ms: u16,
    /// Largest change of the applied set-point, up or down (kPa/s); venting is immediate.
    pub slew_kpa_s: u16,
}

impl DeviceConfig {
    /// The CRC that `Arm` must quote: the payload bytes of this config.
    pub fn crc(&self) -> u32 {
        let mut b = [0u8; 16];
        let mut w = Writer::new(&mut b);
        self.write(&mut w);
        crc32c(&b)
    }
    fn write(&self, w: &mut Writer) {
        w.u16(self.p_cap);
        w.i32(self.rom_min);
        w.i32(self.rom_max);
        w.u16(self.watchdog_ms);
        w.u16(self.ttl_ms);
        w.u16(self.slew_kpa_s);
    }
    fn read(r: &mut Reader) -> Self {
        Self {
            p_cap: r.u16(),
            rom_min: r.i32(),
            rom_max: r.i32(),
            watchdog_ms: r.u16(),
            ttl_ms: r.u16(),
            slew_kpa_s: r.u16(),
        }
    }
}

/// One 20 ms batch of the device's sensors.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct SensorBatch {
    /// Index of the first EMG sample of this batch since boot (250 Hz).
    pub sample_counter: u32,
    /// Device clock at the last sample (µs since boot).
    pub device_time_us: u64,
    pub emg_biceps: [i32; BATCH_SAMPLES],
    pub emg_triceps: [i32; BATCH_SAMPLES],
    /// Joint angle and the device's filtered velocity at the last sample.
    pub angle: i32,
    pub velocity: i32,
    /// Measured pressure in the muscle and the target the valve is driven to.
    pub p_measured: u16,
    pub p_applied: u16,
    /// The last command applied (0: none yet).
    pub last_cmd_id: u32,
    /// [`status`] bits.
    pub status: u16,
    /// Latched [`fault`] bits.
    pub faults: u32,
}

/// Status bits of a sensor batch.
pub mod status {
    pub const CONFIGURED: u16 = 1 << 0;
    pub const ARMED: u16 = 1 << 1;
    pub const VENTED: u16 = 1 << 2;
    pub const FAULT_LATCHED: u16 = 1 << 3;
    pub const ESTOP: u16 = 1 << 4;
    pub const CLAMPED: u16 = 1 << 5;
    pub const WATCHDOG_ENABLED: u16 = 1 << 6;
    pub const TRIAL_RUNNING: u16 = 1 << 7;
}

/// Fault bits, latched on the device until a `ClearFault` whose cause is gone; each latch
/// vents at once and sends one FAULT whose `detail` is given here.
pub mod fault {
    /// No accepted COMMAND for `watchdog_ms` since CONFIG (detail: ms since the last one).
    pub const WATCHDOG: u32 = 1 << 0;
    /// The E-stop is pressed (detail: 0); its cause is present while it stays pressed.
    pub const ESTOP: u32 = 1 << 1;
    /// Measured pressure above the configured cap + 0.05 MPa (detail: measured, 0.1 kPa).
    pub const OVER_PRESSURE: u32 = 1 << 2;
    /// The encoder reports an error, or two readings 20 ms apart differ by more than
    /// [`super::ENCODER_JUMP_CDEG`] (detail: the jump in 0.01°, u32::MAX for an error).
    pub const ENCODER: u32 = 1 << 3;
    /// Armed with the joint outside [`rom_min`, `rom_max`] (detail: the angle, 0.01°, i32).
    pub const RANGE_OF_MOTION: u32 = 1 << 4;
    /// Armed, the measured pressure more than 0.1 MPa below the applied set-point for
    /// [`super::SUPPLY_MS`] (detail: measured, 0.1 kPa).
    pub const SUPPLY: u32 = 1 << 5;
    /// The device restarted other than from power-on (brown-out, its own watchdog); latched
    /// from the boot (detail: the boot id before).
    pub const RESET: u32 = 1 << 6;
    /// The stored configuration no longer matches its CRC (detail: the CRC recomputed); the
    /// configuration is dropped.
    pub const CONFIG: u32 = 1 << 7;

    /// The chapter's names of the bits set in `bits`, comma-separated.
    pub fn names(bits: u32) -> String {
        const NAMES: [&str; 8] =
            ["watchdog", "E-stop", "over-pressure", "encoder", "range of motion", "supply", "reset", "configuration"];
        let mut out: Vec<String> =
            NAMES.iter().enumerate().filter(|(i, _)| bits & (1 << i) != 0).map(|(_, n)| n.to_string()).collect();
        if bits >> 8 != 0 {
            out.push(format!("unknown 0x{:x}", bits & !0xff));
        }
        out.join(", ")
    }
}

/// An encoder jump the device calls a fault (0.01°; 0.5 rad): no arm moves that far in 20 ms.
pub const ENCODER_JUMP_CDEG: i32 = 2865;
/// How long the set-point may stay unreached before SUPPLY latches (ms): longer than the
/// valve's step response and the host's own check (0.3 s), so the host sees it first.
pub const SUPPLY_MS: u16 = 500;

/// Self-test kinds.
pub mod selftest {
    /// Sensors at rest: pressure offset, encoder, EMG levels (values: offset 0.1 kPa, angle
    /// 0.01°, biceps and triceps RMS nV).
    pub const SENSORS_AT_REST: u8 = 1;
    /// Clamp: the device is asked for more than its cap and reports what it would apply.
    pub const CLAMP: u8 = 2;
}

/// What an ACK's `result` (and a refused request) says: 0 done, else why not.
pub mod refusal {
    pub const DONE: u8 = 0;
    /// CONFIG: `p_cap` is 0 or above the device's `hw_p_cap` (detail: the device's cap).
    pub const CAP: u8 = 1;
    /// CONFIG: `rom_min` ≥ `rom_max` (detail: 0).
    pub const ROM: u8 = 2;
    /// CONFIG: `watchdog_ms` outside [40, 100] (detail: the bounds, min · max << 16).
    pub const WATCHDOG: u8 = 3;
    /// CONFIG: `ttl_ms` 0 or not below `watchdog_ms` (detail: `watchdog_ms`).
    pub const TTL: u8 = 4;
    /// CONFIG: `slew` 0 (detail: 0).
    pub const SLEW: u8 = 5;
    /// ARM: no configuration accepted in this session.
    pub const NOT_CONFIGURED: u8 = 16;
    /// ARM: `config_crc` is not the stored configuration's (detail: the stored CRC).
    pub const CONFIG_CRC: u8 = 17;
    /// ARM: a fault is latched (detail: the fault bits).
    pub const FAULT_LATCHED: u8 = 18;
    /// ARM: no TIME_SYNC yet in this session, so command times cannot be checked.
    pub const NOT_SYNCED: u8 = 19;
    /// ARM: the joint is outside the configured range of motion (detail: angle, 0.01°, as i32).
    pub const OUTSIDE_ROM: u8 = 20;
    /// CLEAR_FAULT: some requested bits stay latched, their cause present (detail: those bits).
    pub const CAUSE_PRESENT: u8 = 21;
}

/// Marks in a session (the emulator's simulated user reads them; a firmware echoes them).
pub mod mark {
    pub const TRIAL_START: u8 = 1;
    pub const TRIAL_END: u8 = 2;
    /// 3 s of maximal biceps contraction, then 3 s of maximal triceps contraction.
    pub const MVC: u8 = 3;
}

/// Every message of protocol v2.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Message {
    // Host → device.
    Hello {
        nonce: u32,
    },
    Config(DeviceConfig),
    Arm {
        config_crc: u32,
    },
    Command {
        cmd_id: u32,
        p_target: u16,
        ttl_ms: u16,
        host_time_us: u64,
    },
    Disarm,
    /// Ends the session: the device vents, forgets the configuration and the session, and a
    /// HELLO is taken at once.
    Close,
    ClearFault {
        mask: u32,
    },
    SelfTest {
        kind: u8,
    },
    TimeSync {
        t1: u64,
    },
    /// A trial starts or ends, or an MVC recording starts: the trial's number, its control
    /// periods, load (g), amplitude (µrad) and, for an emulator, the seed of the simulated
    /// user's noise.
    Mark {
        kind: u8,
        trial: u32,
        steps: u16,
        load_g: u16,
        amplitude_urad: u32,
        noise_seed: u64,
    },
    // Device → host.
    Boot {
        boot_id: u32,
        fw_hash: u32,
    },
    /// The device's identity (also after a BOOT the host missed) and the session it chose.
    HelloAck {
        nonce: u32,
        fw_version: u16,
        device_id: u32,
        hw_p_cap: u16,
        boot_id: u32,
        fw_hash: u32,
        session: u32,
    },
    /// The answer to CONFIG (when refused), ARM, DISARM, CLEAR_FAULT and CLOSE: the request's
    /// type and sequence number, [`refusal`] code and detail.
    Ack {
        kind: u8,
        seq: u32,
        result: u8,
        detail: u32,
    },
    ConfigAck {
        config: DeviceConfig,
        config_crc: u32,
    },
    Sensors(SensorBatch),
    Fault {
        code: u32,
        detail: u32,
    },
    SelfTestResult {
        kind: u8,
        pass: bool,
        values: [i32; 4],
    },
    TimeSyncReply {
        t1: u64,
        t2: u64,
        t3: u64,
    },
}

impl Message {
    /// The type byte.
    pub fn kind(&self) -> u8 {
        match self {
            Message::Hello { .. } => 0x01,
            Message::Config(_) => 0x02,
            Message::Arm { .. } => 0x03,
            Message::Command { .. } => 0x04,
            Message::Disarm => 0x05,
            Message::Close => 0x0a,
            Message::ClearFault { .. } => 0x06,
            Message::SelfTest { .. } => 0x07,
            Message::TimeSync { .. } => 0x08,
            Message::Mark { .. } => 0x09,
            Message::Boot { .. } => 0x81,
            Message::HelloAck { .. } => 0x82,
            Message::ConfigAck { .. } => 0x83,
            Message::Sensors(_) => 0x84,
            Message::Fault { .. } => 0x85,
            Message::SelfTestResult { .. } => 0x86,
            Message::TimeSyncReply { .. } => 0x87,
            Message::Ack { .. } => 0x88,
        }
    }

    /// The fixed payload length of a type byte, `None` for an unknown type.
    pub fn payload_len(kind: u8) -> Option<usize> {
        Some(match kind {
            0x01 => 4,
            0x02 => 16,
            0x03 => 4,
            0x04 => 16,
            0x05 => 0,
            0x06 => 4,
            0x07 => 1,
            0x08 => 8,
            0x09 => 21,
            0x0a => 0,
            0x81 => 8,
            0x82 => 24,
            0x83 => 20,
            0x84 => 4 + 8 + 40 + 8 + 4 + 4 + 2 + 4,
            0x85 => 8,
            0x86 => 18,
            0x87 => 24,
            0x88 => 10,
            _ => return None,
        })
    }

    fn write(&self, w: &mut Writer) {
        match *self {
            Message::Hello { nonce } => w.u32(nonce),
            Message::Config(c) => c.write(w),
            Message::Arm { config_crc } => w.u32(config_crc),
            Message::Command { cmd_id, p_target, ttl_ms, host_time_us } => {
                w.u32(cmd_id);
                w.u16(p_target);
                w.u16(ttl_ms);
                w.u64(host_time_us);
            }
            Message::Disarm | Message::Close => {}
            Message::ClearFault { mask } => w.u32(mask),
            Message::SelfTest { kind } => w.u8(kind),
            Message::TimeSync { t1 } => w.u64(t1),
            Message::Mark { kind, trial, steps, load_g, amplitude_urad, noise_seed } => {
                w.u8(kind);
                w.u32(trial);
                w.u16(steps);
                w.u16(load_g);
                w.u32(amplitude_urad);
                w.u64(noise_seed);
            }
            Message::Boot { boot_id, fw_hash } => {
                w.u32(boot_id);
                w.u32(fw_hash);
            }
            Message::HelloAck { nonce, fw_version, device_id, hw_p_cap, boot_id, fw_hash, session } => {
                w.u32(nonce);
                w.u16(fw_version);
                w.u32(device_id);
                w.u16(hw_p_cap);
                w.u32(boot_id);
                w.u32(fw_hash);
                w.u32(session);
            }
            Message::Ack { kind, seq, result, detail } => {
                w.u8(kind);
                w.u32(seq);
                w.u8(result);
                w.u32(detail);
            }
            Message::ConfigAck { config, config_crc } => {
                config.write(w);
                w.u32(config_crc);
            }
            Message::Sensors(s) => {
                w.u32(s.sample_counter);
                w.u64(s.device_time_us);
                s.emg_biceps.iter().chain(&s.emg_triceps).for_each(|&v| w.i32(v));
                w.i32(s.angle);
                w.i32(s.velocity);
                w.u16(s.p_measured);
                w.u16(s.p_applied);
                w.u32(s.last_cmd_id);
                w.u16(s.status);
                w.u32(s.faults);
            }
            Message::Fault { code, detail } => {
                w.u32(code);
                w.u32(detail);
            }
            Message::SelfTestResult { kind, pass, values } => {
                w.u8(kind);
                w.u8(pass as u8);
                values.iter().for_each(|&v| w.i32(v));
            }
            Message::TimeSyncReply { t1, t2, t3 } => {
                w.u64(t1);
                w.u64(t2);
                w.u64(t3);
            }
        }
    }

    /// Parses a payload whose length has been checked against [`Message::payload_len`].
    fn read(kind: u8, r: &mut Reader) -> Option<Message> {
        Some(match kind {
            0x01 => Message::Hello { nonce: r.u32() },
            0x02 => Message::Config(DeviceConfig::read(r)),
            0x03 => Message::Arm { config_crc: r.u32() },
            0x04 => Message::Command { cmd_id: r.u32(), p_target: r.u16(), ttl_ms: r.u16(), host_time_us: r.u64() },
            0x05 => Message::Disarm,
            0x0a => Message::Close,
            0x06 => Message::ClearFault { mask: r.u32() },
            0x07 => Message::SelfTest { kind: r.u8() },
            0x08 => Message::TimeSync { t1: r.u64() },
            0x09 => Message::Mark {
                kind: r.u8(),
                trial: r.u32(),
                steps: r.u16(),
                load_g: r.u16(),
                amplitude_urad: r.u32(),
                noise_seed: r.u64(),
            },
            0x81 => Message::Boot { boot_id: r.u32(), fw_hash: r.u32() },
            0x82 => Message::HelloAck {
                nonce: r.u32(),
                fw_version: r.u16(),
                device_id: r.u32(),
                hw_p_cap: r.u16(),
                boot_id: r.u32(),
                fw_hash: r.u32(),
                session: r.u32(),
            },
            0x83 => Message::ConfigAck { config: DeviceConfig::read(r), config_crc: r.u32() },
            0x84 => {
                let sample_counter = r.u32();
                let device_time_us = r.u64();
                let mut emg_biceps = [0; BATCH_SAMPLES];
                let mut emg_triceps = [0; BATCH_SAMPLES];
                emg_biceps.iter_mut().chain(emg_triceps.iter_mut()).for_each(|v| *v = r.i32());
                Message::Sensors(SensorBatch {
                    sample_counter,
                    device_time_us,
                    emg_biceps,
                    emg_triceps,
                    angle: r.i32(),
                    velocity: r.i32(),
                    p_measured: r.u16(),
                    p_applied: r.u16(),
                    last_cmd_id: r.u32(),
                    status: r.u16(),
                    faults: r.u32(),
                })
            }
            0x85 => Message::Fault { code: r.u32(), detail: r.u32() },
            0x86 => {
                let kind = r.u8();
                let pass = match r.u8() {
                    0 => false,
                    1 => true,
                    _ => return None,
                };
                let mut values = [0; 4];
                values.iter_mut().for_each(|v| *v = r.i32());
                Message::SelfTestResult { kind, pass, values }
            }
            0x87 => Message::TimeSyncReply { t1: r.u64(), t2: r.u64(), t3: r.u64() },
            0x88 => Message::Ack { kind: r.u8(), seq: r.u32(), result: r.u8(), detail: r.u32() },
            _ => return None,
        })
    }
}

/// A message with its session and sequence number.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Frame {
    pub session: u32,
    pub seq: u32,
    pub message: Message,
}

/// Why bytes between two delimiters are not a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameError {
    /// More bytes than the largest frame before a delimiter.
    Oversize,
    /// Not valid COBS.
    Framing,
    /// Shorter than a header and a CRC, or `len` disagrees with the bytes received.
    Length,
    /// The CRC does not match.
    Crc,
    /// A protocol version this side does not speak.
    Version(u8),
    /// An unknown type, or a payload whose length or values the type does not allow.
    Payload(u8),
}

impl std::fmt::Display for FrameError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FrameError::Oversize => write!(f, "frame longer than {MAX_WIRE} bytes"),
            FrameError::Framing => write!(f, "malformed COBS"),
            FrameError::Length => write!(f, "frame length does not match its header"),
            FrameError::Crc => write!(f, "CRC-32C mismatch"),
            FrameError::Version(v) => write!(f, "protocol version {v} (this side speaks {VERSION})"),
            FrameError::Payload(t) => write!(f, "bad payload for message type 0x{t:02x}"),
        }
    }
}

/// Writes `frame` as wire bytes (COBS body and the 0x00 delimiter) into `out`; returns the
/// length. Never allocates.
pub fn encode(frame: &Frame, out: &mut [u8; MAX_WIRE]) -> usize {
    let mut body = [0u8; MAX_BODY];
    let kind = frame.message.kind();
    let len = Message::payload_len(kind).expect("every message has a payload length");
    let mut w = Writer::new(&mut body);
    w.u8(VERSION);
    w.u8(kind);
    w.u16(len as u16);
    w.u32(frame.session);
    w.u32(frame.seq);
    frame.message.write(&mut w);
    let end = w.at;
    debug_assert_eq!(end, HEADER_LEN + len);
    let crc = crc32c(&body[..end]);
    body[end..end + 4].copy_from_slice(&crc.to_le_bytes());
    let n = cobs::encode(&body[..end + 4], &mut out[..]).expect("MAX_WIRE holds the largest body");
    out[n] = 0;
    n + 1
}

/// Encodes `message` as the next frame of a stream: `session`, the sequence number `*seq`
/// (then advanced, wrapping). Both sides of the link send through it.
pub fn encode_next(session: u32, seq: &mut u32, message: Message, out: &mut [u8; MAX_WIRE]) -> usize {
    let n = encode(&Frame { session, seq: *seq, message }, out);
    *seq = seq.wrapping_add(1);
    n
}

/// Parses one body (COBS already removed).
pub fn parse_body(body: &[u8]) -> Result<Frame, FrameError> {
    if body.len() < HEADER_LEN + 4 {
        return Err(FrameError::Length);
    }
    let (data, crc) = body.split_at(body.len() - 4);
    if crc32c(data) != u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]) {
        return Err(FrameError::Crc);
    }
    let mut r = Reader { bytes: data, at: 0 };
    let version = r.u8();
    if version != VERSION {
        return Err(FrameError::Version(version));
    }
    let kind = r.u8();
    let len = r.u16() as usize;
    let session = r.u32();
    let seq = r.u32();
    if HEADER_LEN + len != data.len() {
        return Err(FrameError::Length);
    }
    if Message::payload_len(kind) != Some(len) {
        return Err(FrameError::Payload(kind));
    }
    let message = Message::read(kind, &mut r).ok_or(FrameError::Payload(kind))?;
    Ok(Frame { session, seq, message })
}

/// A streaming frame decoder: bytes in any chunking, frames out. A fixed buffer, no
/// allocation, no panic on any input; after garbage or an oversize frame it resynchronises at
/// the next delimiter.
pub struct Decoder {
    /// The bytes of the frame so far (a frame holds at most `MAX_WIRE − 1` before its delimiter).
    buf: [u8; MAX_WIRE - 1],
    len: usize,
    overflow: bool,
}

impl Default for Decoder {
    fn default() -> Self {
        Self { buf: [0; MAX_WIRE - 1], len: 0, overflow: false }
    }
}

impl Decoder {
    /// Feeds one byte; a delimiter yields the frame it ends (empty frames, e.g. two delimiters
    /// in a row, yield nothing).
    pub fn push(&mut self, byte: u8) -> Option<Result<Frame, FrameError>> {
        if byte != 0 {
            if self.len < self.buf.len() {
                self.buf[self.len] = byte;
                self.len += 1;
            } else {
                self.overflow = true;
            }
            return None;
        }
        let (len, overflow) = (self.len, self.overflow);
        self.len = 0;
        self.overflow = false;
        if overflow {
            return Some(Err(FrameError::Oversize));
        }
        if len == 0 {
            return None;
        }
        let mut body = [0u8; MAX_BODY];
        Some(match cobs::decode(&self.buf[..len], &mut body) {
            Ok(n) => parse_body(&body[..n]),
            Err(cobs::CobsError::TooLong) => Err(FrameError::Oversize),
            Err(cobs::CobsError::Malformed) => Err(FrameError::Framing),
        })
    }

    /// Drops a frame begun but not ended (a datagram's end: frames never span datagrams);
    /// whether there was one.
    pub fn reset(&mut self) -> bool {
        let partial = self.len > 0 || self.overflow;
        self.len = 0;
        self.overflow = false;
        partial
    }

    /// Feeds a chunk, handing every completed frame (or its error) to `out`.
    pub fn feed(&mut self, bytes: &[u8], mut out: impl FnMut(Result<Frame, FrameError>)) {
        for &b in bytes {
            if let Some(r) = self.push(b) {
                out(r);
            }
        }
    }
}

struct Writer<'a> {
    bytes: &'a mut [u8],
    at: usize,
}

impl<'a> Writer<'a> {
    fn new(bytes: &'a mut [u8]) -> Self {
        Self { bytes, at: 0 }
    }
    fn put(&mut self, b: &[u8]) {
        self.bytes[self.at..self.at + b.len()].copy_from_slice(b);
        self.at += b.len();
    }
    fn u8(&mut self, v: u8) {
        self.put(&[v]);
    }
    fn u16(&mut self, v: u16) {
        self.put(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.put(&v.to_le_bytes());
    }
    fn i32(&mut self, v: i32) {
        self.put(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.put(&v.to_le_bytes());
    }
}

/// Reads a payload whose length was checked first (so no read runs past it).
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut b = [0u8; N];
        if let Some(s) = self.bytes.get(self.at..self.at + N) {
            b.copy_from_slice(s);
        }
        self.at += N;
        b
    }
    fn u8(&mut self) -> u8 {
        self.take::<1>()[0]
    }
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.take())
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn i32(&mut self) -> i32 {
        i32::from_le_bytes(self.take())
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
}
