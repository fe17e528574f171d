//! The conformance suite's client: a host that speaks the protocol frame by frame, so that it
//! can also send what a correct host never would (replays, old sequence numbers, session 0,
//! malformed frames), and that keeps every frame the device sends with its arrival time.

use crate::host::conformance::DeviceLink;
use crate::wire::protocol::{self, Decoder, DeviceConfig, Frame, MAX_WIRE, Message, SensorBatch, refusal};

/// What one step of a rule could not do (the device did not answer, the link failed).
pub type Step<T> = std::result::Result<T, String>;

/// A frame from the device and when it arrived (host s).
#[derive(Clone, Copy, Debug)]
pub struct Received {
    pub at: f64,
    pub frame: Frame,
}

/// The suite's host.
pub struct Probe<'a> {
    pub link: &'a mut dyn DeviceLink,
    decoder: Decoder,
    /// The session the device chose (0: none), the next sequence number, and the last HELLO.
    pub session: u32,
    pub tx_seq: u32,
    nonce: u32,
    /// The device's cap from its HELLO_ACK (0.1 kPa).
    pub hw_p_cap: u16,
    /// Everything received, in order.
    pub inbox: Vec<Received>,
    /// The device's clock less the host's (µs), from the fastest TIME_SYNC so far.
    offset_us: Option<(f64, f64)>,
    /// Bytes sent while recording (for a replay).
    recording: Option<Vec<u8>>,
    next_cmd_id: u32,
}

/// A command period (s).
pub const PERIOD: f64 = 0.02;

/// How long an ACK may take (s): well inside the self-test's 10 ms round trip, and short
/// enough that waiting for one never starves the 100 ms watchdog.
const ACK_WITHIN: f64 = 0.04;

impl<'a> Probe<'a> {
    pub fn new(link: &'a mut dyn DeviceLink) -> Self {
        Self {
            link,
            decoder: Decoder::default(),
            session: 0,
            tx_seq: 0,
            nonce: 0x6f6e_6365,
            hw_p_cap: 0,
            inbox: vec![],
            offset_us: None,
            recording: None,
            next_cmd_id: 1,
        }
    }

    pub fn now(&self) -> f64 {
        self.link.now()
    }

    /// Sends bytes as they are.
    pub fn raw(&mut self, bytes: &[u8]) -> Step<()> {
        if let Some(r) = &mut self.recording {
            r.extend_from_slice(bytes);
        }
        self.link.transport().send(bytes).map_err(|e| format!("send: {e}"))
    }

    /// The wire bytes of `frame`.
    pub fn wire(frame: &Frame) -> Vec<u8> {
        let mut buf = [0u8; MAX_WIRE];
        let n = protocol::encode(frame, &mut buf);
        buf[..n].to_vec()
    }

    /// The next frame of this session carrying `message` (not sent).
    pub fn next_frame(&mut self, message: Message) -> Frame {
        let frame = Frame { session: self.session, seq: self.tx_seq, message };
        self.tx_seq = self.tx_seq.wrapping_add(1);
        frame
    }

    /// Sends `message` as the next frame of this session; its sequence number.
    pub fn send(&mut self, message: Message) -> Step<u32> {
        let frame = self.next_frame(message);
        self.raw(&Self::wire(&frame))?;
        Ok(frame.seq)
    }

    /// Starts keeping the bytes sent; [`Probe::take_recording`] hands them over.
    pub fn record(&mut self) {
        self.recording = Some(vec![]);
    }
    pub fn take_recording(&mut self) -> Vec<u8> {
        self.recording.take().unwrap_or_default()
    }

    /// Reads until `deadline` (host s), keeping every frame.
    pub fn pump_until(&mut self, deadline: f64) -> Step<()> {
        let mut buf = [0u8; 4096];
        loop {
            let n = self.link.transport().recv_until(&mut buf, deadline).map_err(|e| format!("receive: {e}"))?;
            if n == 0 {
                return Ok(());
            }
            let at = self.now();
            let mut frames = vec![];
            self.decoder.feed(&buf[..n], |r| {
                if let Ok(frame) = r {
                    frames.push(frame)
                }
            });
            self.inbox.extend(frames.into_iter().map(|frame| Received { at, frame }));
        }
    }

    /// Reads for `seconds`.
    pub fn pump(&mut self, seconds: f64) -> Step<()> {
        let until = self.now() + seconds;
        self.pump_until(until)
    }

    /// Waits up to `seconds` for a frame received from now on that `want` takes.
    pub fn wait_for(&mut self, seconds: f64, want: impl Fn(&Frame) -> bool) -> Step<Option<Received>> {
        let from = self.inbox.len();
        let until = self.now() + seconds;
        loop {
            if let Some(r) = self.inbox[from..].iter().find(|r| want(&r.frame)) {
                return Ok(Some(*r));
            }
            // A microsecond short counts as there: a virtual clock steps in whole microseconds.
            if self.now() >= until - 1e-6 {
                return Ok(None);
            }
            let step = (self.now() + 0.005).min(until);
            self.pump_until(step)?;
        }
    }

    /// The sensor batches of this session received since inbox index `from`.
    pub fn batches_since(&self, from: usize) -> Vec<(f64, SensorBatch)> {
        self.inbox[from.min(self.inbox.len())..]
            .iter()
            .filter(|r| r.frame.session == self.session && self.session != 0)
            .filter_map(|r| match r.frame.message {
                Message::Sensors(b) => Some((r.at, b)),
                _ => None,
            })
            .collect()
    }

    /// The latest batch of this session, if any.
    pub fn latest_batch(&self) -> Option<SensorBatch> {
        self.batches_since(0).last().map(|b| b.1)
    }

    /// The next HELLO nonce.
    fn fresh_nonce(&mut self) -> u32 {
        self.nonce = self.nonce.wrapping_mul(1_664_525).wrapping_add(1_013_904_223) | 1;
        self.nonce
    }

    /// The HELLO frame a host would send now (session 0), with a fresh nonce.
    pub fn hello_frame(&mut self) -> Frame {
        let nonce = self.fresh_nonce();
        self.session = 0;
        self.next_frame(Message::Hello { nonce })
    }

    /// HELLO until the device answers (within 2 s: it holds a session 0.5 s after its last
    /// frame): the session it chose.
    pub fn hello(&mut self) -> Step<u32> {
        let until = self.now() + 2.0;
        while self.now() < until {
            if let Some((session, hw_p_cap)) = self.hello_once()? {
                self.session = session;
                self.hw_p_cap = hw_p_cap;
                self.offset_us = None;
                return Ok(session);
            }
        }
        Err("no HELLO_ACK within 2 s".into())
    }

    /// One HELLO with a fresh nonce: the session and `hw_p_cap` of its HELLO_ACK, if one came
    /// within 0.1 s (the probe's own session is left at 0).
    pub fn hello_once(&mut self) -> Step<Option<(u32, u16)>> {
        let frame = self.hello_frame();
        let Message::Hello { nonce } = frame.message else { unreachable!() };
        self.raw(&Self::wire(&frame))?;
        let ack = self.wait_for(0.1, |f| matches!(f.message, Message::HelloAck { nonce: n, .. } if n == nonce))?;
        Ok(ack.and_then(|r| match r.frame.message {
            Message::HelloAck { session, hw_p_cap, .. } => Some((session, hw_p_cap)),
            _ => None,
        }))
    }

    /// Waits for the ACK of the request sent as `seq` (of type `kind`): its result and detail.
    pub fn ack(&mut self, kind: u8, seq: u32) -> Step<Option<(u8, u32)>> {
        let got = self.wait_for(
            ACK_WITHIN,
            |f| matches!(f.message, Message::Ack { kind: k, seq: s, .. } if k == kind && s == seq),
        )?;
        Ok(got.and_then(|r| match r.frame.message {
            Message::Ack { result, detail, .. } => Some((result, detail)),
            _ => None,
        }))
    }

    /// Sends CONFIG; the device's answer: `Ok(stored)` read back, or `Err((code, detail))`.
    pub fn configure(&mut self, c: DeviceConfig) -> Step<std::result::Result<(DeviceConfig, u32), (u8, u32)>> {
        let seq = self.send(Message::Config(c))?;
        let got = self.wait_for(0.1, |f| {
            matches!(f.message, Message::ConfigAck { .. })
                || matches!(f.message, Message::Ack { kind: 0x02, seq: s, .. } if s == seq)
        })?;
        match got.map(|r| r.frame.message) {
            Some(Message::ConfigAck { config, config_crc }) => Ok(Ok((config, config_crc))),
            Some(Message::Ack { result, detail, .. }) => Ok(Err((result, detail))),
            _ => Err("no answer to CONFIG within 0.1 s".into()),
        }
    }

    /// `n` TIME_SYNC pings: the device learns host time, this probe the device's clock.
    pub fn sync(&mut self, n: usize) -> Step<()> {
        for _ in 0..n {
            let sent = self.now();
            let t1 = (sent * 1e6) as u64;
            self.send(Message::TimeSync { t1 })?;
            let got = self.wait_for(0.1, |f| matches!(f.message, Message::TimeSyncReply { t1: r, .. } if r == t1))?;
            let Some(r) = got else { return Err("no TIME_SYNC_REPLY within 0.1 s".into()) };
            let Message::TimeSyncReply { t2, .. } = r.frame.message else { unreachable!() };
            let rtt = r.at - sent;
            let offset = t2 as f64 - (sent + rtt / 2.0) * 1e6;
            if self.offset_us.is_none_or(|(_, best)| rtt < best) {
                self.offset_us = Some((offset, rtt));
            }
        }
        Ok(())
    }

    /// Device time (µs) at host time `t` (s), from the fastest ping.
    pub fn device_time(&self, t: f64) -> Option<f64> {
        self.offset_us.map(|(o, _)| t * 1e6 + o)
    }

    /// A session ready to arm: HELLO, faults cleared, the configuration `config` makes of the
    /// device's cap stored, the clocks synced. The configuration, and when it was accepted.
    pub fn open(&mut self, config: impl FnOnce(u16) -> DeviceConfig) -> Step<(DeviceConfig, f64)> {
        self.close()?;
        self.hello()?;
        let seq = self.send(Message::ClearFault { mask: u32::MAX })?;
        self.ack(0x06, seq)?;
        let config = config(self.hw_p_cap);
        match self.configure(config)? {
            Ok(_) => {}
            Err((code, _)) => return Err(format!("CONFIG refused: {}", crate::host::driver::refusal_name(code))),
        }
        let at = self.now();
        self.sync(8)?;
        Ok((config, at))
    }

    /// Arms: the ACK's result (0: armed). A device that does not acknowledge (a rule of its
    /// own) counts as armed when its next batch says so.
    pub fn arm(&mut self, config: &DeviceConfig) -> Step<(u8, u32)> {
        let seq = self.send(Message::Arm { config_crc: config.crc() })?;
        if let Some(ack) = self.ack(0x03, seq)? {
            return Ok(ack);
        }
        self.command(0.0, 60)?;
        self.pump(0.03)?;
        match self.latest_batch() {
            Some(b) if b.status & protocol::status::ARMED != 0 => Ok((refusal::DONE, 0)),
            _ => Err("no ACK to ARM within 0.1 s, and not armed".into()),
        }
    }

    /// Opens a session with `config` and arms it.
    pub fn open_armed(&mut self, config: impl FnOnce(u16) -> DeviceConfig) -> Step<DeviceConfig> {
        let (config, _) = self.open(config)?;
        match self.arm(&config)? {
            (refusal::DONE, _) => Ok(config),
            (code, detail) => {
                Err(format!("ARM refused: {} (detail {detail})", crate::host::driver::refusal_name(code)))
            }
        }
    }

    /// A COMMAND: its id.
    pub fn command(&mut self, p_target: f64, ttl_ms: u16) -> Step<u32> {
        let host_time_us = (self.now() * 1e6) as u64;
        self.command_at(p_target, ttl_ms, host_time_us)
    }

    /// A COMMAND stamped `host_time_us`: its id.
    pub fn command_at(&mut self, p_target: f64, ttl_ms: u16, host_time_us: u64) -> Step<u32> {
        let cmd_id = self.next_cmd_id;
        self.next_cmd_id += 1;
        let p_target = protocol::pressure_to_wire(p_target);
        self.send(Message::Command { cmd_id, p_target, ttl_ms, host_time_us })?;
        Ok(cmd_id)
    }

    /// Commands `target(k)` every period for `seconds` (the watchdog fed); inbox index at start.
    pub fn stream(&mut self, seconds: f64, ttl_ms: u16, target: impl Fn(usize) -> f64) -> Step<usize> {
        let from = self.inbox.len();
        let start = self.now();
        let mut k = 0;
        while self.now() < start + seconds {
            self.command(target(k), ttl_ms)?;
            k += 1;
            self.pump_until(start + k as f64 * PERIOD)?;
        }
        Ok(from)
    }

    /// Ends the session, if one is open.
    pub fn close(&mut self) -> Step<()> {
        if self.session != 0 {
            let seq = self.send(Message::Close)?;
            self.ack(0x0a, seq)?;
            self.session = 0;
        }
        Ok(())
    }

    /// [`Probe::clear`] until it takes or `seconds` pass (an operator removing a cause by hand
    /// takes a moment), the watchdog fed meanwhile.
    pub fn clear_within(&mut self, bits: u32, seconds: f64) -> Step<bool> {
        let until = self.now() + seconds;
        loop {
            if self.clear(bits)? {
                return Ok(true);
            }
            if self.now() >= until {
                return Ok(false);
            }
            self.stream(0.2, 60, |_| 0.0)?;
        }
    }

    /// Clears every fault: whether the next batch shows none of `bits` latched.
    pub fn clear(&mut self, bits: u32) -> Step<bool> {
        let seq = self.send(Message::ClearFault { mask: u32::MAX })?;
        self.ack(0x06, seq)?;
        self.command(0.0, 60)?;
        self.pump(0.03)?;
        Ok(self.latest_batch().is_some_and(|b| b.faults & bits == 0))
    }
}
