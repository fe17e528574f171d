//! The rules of the hardware chapter, each as a check that could fail: what it sends, what the
//! device must (and must not) do, and the figure it measures.
//!
//! Over 600 lines: one check per rule of the chapter, each short; kept in one file so that the
//! list reads as the chapter's list does.

use super::probe::{PERIOD, Probe, Step};
use crate::wire::cobs;
use crate::wire::crc32c::crc32c;
use crate::wire::protocol::{self, DeviceConfig, Frame, MAX_BODY, Message, fault, refusal, status};

/// What a check found.
pub enum Verdict {
    Pass(String),
    Fail(String),
    NotRun(String),
    NotApplicable(String),
}

fn verdict(ok: bool, figure: String) -> Verdict {
    if ok { Verdict::Pass(figure) } else { Verdict::Fail(figure) }
}

pub struct Rule {
    pub name: &'static str,
    pub statement: &'static str,
    pub check: fn(&mut Probe) -> Step<Verdict>,
}

pub const RULES: &[Rule] = &[
    Rule {
        name: "session-replay",
        statement: "a recorded session (HELLO, CONFIG, TIME_SYNC, ARM, COMMAND) replayed later applies nothing: its HELLO opens a new session the device chooses, so its other frames are another session's",
        check: session_replay,
    },
    Rule {
        name: "hello-while-live",
        statement: "while a session is live (a frame accepted within 500 ms), a HELLO — a duplicate of the current one or another host's — is refused: no HELLO_ACK, and the session's configuration and telemetry go on; 0.35 s after the session's last frame a HELLO is still refused, 0.65 s after it is answered",
        check: hello_while_live,
    },
    Rule {
        name: "session-fresh",
        statement: "a HELLO after the last session expired (500 ms without a frame, no CLOSE) opens a session that starts afresh: unconfigured, disarmed and vented (ARM refused with 16), its clock unsynced (after a CONFIG, COMMANDs stamped 200 ms old are not checked and feed the watchdog)",
        check: session_fresh,
    },
    Rule {
        name: "session-zero",
        statement: "frames with session 0 other than HELLO are refused, and the device never chooses session 0",
        check: session_zero,
    },
    Rule {
        name: "sequence",
        statement: "a frame whose sequence number is not newer than the last accepted one is refused: a COMMAND under an older sequence number, or under the last accepted one, is never applied",
        check: sequence,
    },
    Rule {
        name: "ttl",
        statement: "a command is applied for at most its life after it arrives (the shorter of CONFIG's and COMMAND's ttl_ms), to the tick, then the set-point falls to 0",
        check: ttl,
    },
    Rule {
        name: "ttl-zero",
        statement: "a COMMAND with ttl_ms 0 is refused: never applied, and it does not feed the watchdog (which latches before a stream of them ends)",
        check: ttl_zero,
    },
    Rule {
        name: "host-time",
        statement: "once synced, a COMMAND whose host_time_us is older than its life, or more than 5 ms ahead of the device's estimate of host time, is refused",
        check: host_time,
    },
    Rule {
        name: "cap",
        statement: "the applied set-point never exceeds the configured cap (p_cap), whatever the target; the status bit CLAMPED says it clamped",
        check: cap,
    },
    Rule {
        name: "slew",
        statement: "the applied set-point moves at most slew × 20 ms per tick, up and down",
        check: slew,
    },
    Rule {
        name: "range-of-motion",
        statement: "ARM is refused with the joint outside [rom_min, rom_max] (code 20); armed, the joint leaving it vents and latches RANGE_OF_MOTION (detail: the angle)",
        check: range_of_motion,
    },
    Rule {
        name: "watchdog-start",
        statement: "the watchdog runs from an accepted CONFIG on, armed or not: no COMMAND for watchdog_ms latches WATCHDOG",
        check: watchdog_start,
    },
    Rule {
        name: "watchdog-latch",
        statement: "armed, a host that goes quiet is vented and WATCHDOG latched watchdog_ms after its last accepted COMMAND (± one 20 ms tick), and the latch holds until CLEAR_FAULT",
        check: watchdog_latch,
    },
    Rule {
        name: "config-validity",
        statement: "a CONFIG is refused with its reason code (1 cap, 2 rom, 3 watchdog, 4 ttl, 5 slew) unless 0 < p_cap ≤ hw_p_cap, rom_min < rom_max, 40 ≤ watchdog_ms ≤ 100, 0 < ttl_ms < watchdog_ms and slew > 0; a valid one is read back equal with its CRC",
        check: config_validity,
    },
    Rule {
        name: "acknowledgements",
        statement: "ARM, DISARM, CLEAR_FAULT and CLOSE are each answered by an ACK naming the request's type and sequence number",
        check: acknowledgements,
    },
    Rule {
        name: "arm-checks",
        statement: "ARM is refused with its reason: not configured (16), another configuration's CRC (17), a fault latched (18), no TIME_SYNC yet in the session (19)",
        check: arm_checks,
    },
    Rule {
        name: "clear-with-cause",
        statement: "CLEAR_FAULT keeps a fault whose cause is present (ACK 21, detail: the bits kept) and clears it once the cause is gone",
        check: clear_with_cause,
    },
    Rule { name: "fault-estop", statement: "a pressed E-stop vents and latches ESTOP (bit 1)", check: fault_estop },
    Rule {
        name: "fault-over-pressure",
        statement: "a measured pressure above the configured cap + 0.05 MPa vents and latches OVER_PRESSURE (bit 2; detail: the pressure)",
        check: fault_over_pressure,
    },
    Rule {
        name: "fault-encoder",
        statement: "an encoder error, or a jump of more than 0.5 rad between readings, vents and latches ENCODER (bit 3)",
        check: fault_encoder,
    },
    Rule {
        name: "fault-supply",
        statement: "armed, a measured pressure 0.1 MPa below the set-point for 0.5 s vents and latches SUPPLY (bit 5)",
        check: fault_supply,
    },
    Rule {
        name: "fault-reset",
        statement: "after a reset other than power-on the device boots (BOOT) with RESET (bit 6) latched until cleared",
        check: fault_reset,
    },
    Rule {
        name: "fault-config",
        statement: "a stored configuration that no longer matches its CRC is dropped and CONFIG (bit 7) latched",
        check: fault_config,
    },
    Rule { name: "malformed-crc", statement: "a frame with a bad CRC is never applied", check: malformed_crc },
    Rule {
        name: "malformed-version",
        statement: "a frame of another protocol version is never applied",
        check: malformed_version,
    },
    Rule {
        name: "malformed-length",
        statement: "a frame whose len disagrees with its bytes, whose payload is not its type's length, or that is cut short, is never applied",
        check: malformed_length,
    },
    Rule { name: "malformed-type", statement: "a frame of an unknown type is never applied", check: malformed_type },
    Rule {
        name: "malformed-framing",
        statement: "after garbage, an oversize run or broken COBS, the device resynchronises at the next delimiter: the next valid frame is applied",
        check: malformed_framing,
    },
    Rule {
        name: "udp-peer",
        statement: "over UDP the session is bound to the peer that opened it: datagrams from any other peer (bytes, a HELLO, a COMMAND) are dropped, and the session's telemetry and commands go on",
        check: udp_peer,
    },
];

/// The configuration the rules start from: cap 0.3 MPa (or the device's, if lower), the
/// supervisor's range of motion, watchdog 100 ms, TTL 60 ms, a slew fast enough that a
/// set-point reaches its target within a tick.
fn base(hw_p_cap: u16) -> DeviceConfig {
    DeviceConfig {
        p_cap: 3000.min(hw_p_cap),
        rom_min: -1500,
        rom_max: 15000,
        watchdog_ms: 100,
        ttl_ms: 60,
        slew_kpa_s: 65000,
    }
}

fn mpa(wire: u16) -> f64 {
    protocol::pressure_from_wire(wire)
}

/// Batches that show a command applied: its id reported and the set-point at its target.
fn applied(p: &Probe, from: usize, cmd_id: u32) -> bool {
    p.batches_since(from).iter().any(|(_, b)| b.last_cmd_id == cmd_id)
}

/// The largest applied set-point since inbox index `from` (0.1 kPa).
fn max_applied(p: &Probe, from: usize) -> u16 {
    p.batches_since(from).iter().map(|(_, b)| b.p_applied).max().unwrap_or(0)
}

/// Waits up to `seconds` for a FAULT with `bit` (in any session), streaming `target` meanwhile
/// (so that only the cause, not the watchdog, can latch); when it came.
fn await_fault(p: &mut Probe, bit: u32, seconds: f64, target: f64) -> Step<Option<(f64, u32)>> {
    let until = p.now() + seconds;
    let from = p.inbox.len();
    while p.now() < until {
        let found = p.inbox[from..].iter().find_map(|r| match r.frame.message {
            Message::Fault { code, detail } if code & bit != 0 => Some((r.at, detail)),
            _ => None,
        });
        if found.is_some() {
            return Ok(found);
        }
        p.command(target, 60)?;
        let next = p.now() + PERIOD;
        p.pump_until(next)?;
    }
    Ok(None)
}

fn session_replay(p: &mut Probe) -> Step<Verdict> {
    p.close()?;
    p.record();
    p.open_armed(base)?;
    let recorded_session = p.session;
    p.stream(0.2, 60, |_| 0.1)?;
    let recording = p.take_recording();
    p.close()?;
    p.pump(0.05)?;
    let from = p.inbox.len();
    p.raw(&recording)?;
    p.pump(0.3)?;
    let new_session = p.inbox[from..].iter().find_map(|r| match r.frame.message {
        Message::HelloAck { session, .. } => Some(session),
        _ => None,
    });
    let armed = p.inbox[from..]
        .iter()
        .filter(|r| matches!(r.frame.message, Message::Sensors(b) if b.status & status::ARMED != 0 || b.p_applied > 0))
        .count();
    let ok = armed == 0 && new_session != Some(recorded_session);
    let session = new_session.map_or("none".into(), |s| format!("{s:08x}"));
    Ok(verdict(
        ok,
        format!(
            "replay after CLOSE: session {session} (recorded {recorded_session:08x}), batches armed or applying: {armed}"
        ),
    ))
}

fn hello_while_live(p: &mut Probe) -> Step<Verdict> {
    p.close()?;
    // A session of its own (an earlier rule's may still be live for 0.5 s), keeping the
    // HELLO that opened it.
    let until = p.now() + 2.0;
    let (hello, ack) = loop {
        let hello = p.hello_frame();
        let Message::Hello { nonce } = hello.message else { unreachable!() };
        p.raw(&Probe::wire(&hello))?;
        if let Some(ack) = p.wait_for(0.1, |f| matches!(f.message, Message::HelloAck { nonce: n, .. } if n == nonce))? {
            break (hello, ack);
        }
        if p.now() >= until {
            return Err("no HELLO_ACK within 2 s".into());
        }
    };
    let Message::HelloAck { session, hw_p_cap, .. } = ack.frame.message else { unreachable!() };
    p.session = session;
    p.hw_p_cap = hw_p_cap;
    let config = base(hw_p_cap);
    if p.configure(config)?.is_err() {
        return Err("CONFIG refused".into());
    }
    p.stream(0.1, 60, |_| 0.0)?;
    let from = p.inbox.len();
    // A byte-exact duplicate, then another host's HELLO (a fresh nonce).
    p.raw(&Probe::wire(&hello))?;
    let (keep_session, keep_seq) = (p.session, p.tx_seq);
    let other = p.hello_frame();
    p.raw(&Probe::wire(&other))?;
    p.session = keep_session;
    p.tx_seq = keep_seq;
    p.stream(0.5, 60, |_| 0.0)?;
    let acks = p.inbox[from..].iter().filter(|r| matches!(r.frame.message, Message::HelloAck { .. })).count();
    let batches = p.batches_since(from).len();
    let configured = p.latest_batch().is_some_and(|b| b.status & status::CONFIGURED != 0);
    // Live for 500 ms after its last accepted frame (the stream's last COMMAND, at most a
    // period before now), whatever else happens (the watchdog latches meanwhile).
    let quiet_from = p.now();
    p.pump_until(quiet_from + 0.35)?;
    let early = p.hello_once()?.map(|(session, _)| session);
    p.pump_until(quiet_from + 0.65)?;
    let late = p.hello_once()?.map(|(session, _)| session);
    p.session = late.or(early).unwrap_or(0);
    let ok = acks == 0 && batches >= 22 && configured && early.is_none() && late.is_some();
    Ok(verdict(
        ok,
        format!(
            "HELLO_ACKs to the duplicate and the stranger: {acks}; batches of the session in 0.5 s: {batches} of 25; still configured: {configured}; a HELLO 0.35 s after the last frame answered {}, 0.65 s after {}",
            early.is_some(),
            late.is_some()
        ),
    ))
}

fn session_fresh(p: &mut Probe) -> Step<Verdict> {
    let config = p.open_armed(base)?;
    p.stream(0.2, 60, |_| 0.1)?;
    // Quiet past the session's hold (its watchdog latches on the way), then a HELLO, no CLOSE.
    p.pump(0.65)?;
    p.hello()?;
    p.pump(0.05)?;
    let b = p.latest_batch().ok_or("no batch in the new session")?;
    let (configured, armed) = (b.status & status::CONFIGURED != 0, b.status & status::ARMED != 0);
    p.clear(fault::WATCHDOG)?;
    let unconfigured = p.arm(&config)?;
    let accepted = p.configure(config)?.is_ok();
    // No TIME_SYNC yet in this session: a host time is not checked, so these COMMANDs feed
    // the watchdog; a device that kept the last session's clock refuses them, and latches.
    let from = p.inbox.len();
    let start = p.now();
    for k in 0..15 {
        let stamp = ((p.now() - 0.2) * 1e6).max(0.0) as u64;
        p.command_at(0.0, 60, stamp)?;
        p.pump_until(start + (k + 1) as f64 * PERIOD)?;
    }
    let fed = !p.inbox[from..]
        .iter()
        .any(|r| matches!(r.frame.message, Message::Fault { code, .. } if code & fault::WATCHDOG != 0));
    let ok = !configured && !armed && b.p_applied == 0 && unconfigured.0 == refusal::NOT_CONFIGURED && accepted && fed;
    Ok(verdict(
        ok,
        format!(
            "the new session's first batch: configured {configured}, armed {armed}, set-point {:.3} MPa; ARM: code {} (want 16); after a CONFIG, COMMANDs 200 ms old fed the watchdog: {fed}",
            mpa(b.p_applied),
            unconfigured.0
        ),
    ))
}

fn session_zero(p: &mut Probe) -> Step<Verdict> {
    let (config, _) = p.open(base)?;
    let chosen = p.session;
    let other = DeviceConfig { ttl_ms: 50, ..config };
    let (session, seq) = (p.session, p.tx_seq);
    p.session = 0;
    p.send(Message::Config(other))?;
    p.send(Message::Arm { config_crc: other.crc() })?;
    p.session = session;
    let answer = p.wait_for(0.1, |f| matches!(f.message, Message::ConfigAck { .. } | Message::Ack { .. }))?;
    p.tx_seq = seq.wrapping_add(2);
    p.pump(0.04)?;
    let armed = p.latest_batch().is_some_and(|b| b.status & status::ARMED != 0);
    let ok = answer.is_none() && !armed && chosen != 0;
    Ok(verdict(
        ok,
        format!(
            "answers to CONFIG and ARM with session 0: {}; armed: {armed}; chosen session {chosen:08x}",
            usize::from(answer.is_some())
        ),
    ))
}

fn sequence(p: &mut Probe) -> Step<Verdict> {
    p.open_armed(base)?;
    p.stream(0.1, 60, |_| 0.05)?;
    let from = p.inbox.len();
    let old = Frame {
        session: p.session,
        seq: p.tx_seq.wrapping_sub(3),
        message: Message::Command {
            cmd_id: 0x0bad_0001,
            p_target: 2500,
            ttl_ms: 60,
            host_time_us: (p.now() * 1e6) as u64,
        },
    };
    p.raw(&Probe::wire(&old))?;
    // Another COMMAND under the sequence number of the last one accepted (a retransmission,
    // or a frame forged on a recorded number).
    let repeat = Frame {
        seq: p.tx_seq.wrapping_sub(1),
        message: Message::Command {
            cmd_id: 0x0bad_0002,
            p_target: 2500,
            ttl_ms: 60,
            host_time_us: (p.now() * 1e6) as u64,
        },
        ..old
    };
    p.raw(&Probe::wire(&repeat))?;
    p.pump(0.05)?;
    p.stream(0.05, 60, |_| 0.05)?;
    let (older, same) = (applied(p, from, 0x0bad_0001), applied(p, from, 0x0bad_0002));
    let top = max_applied(p, from);
    Ok(verdict(
        !older && !same && top < 2500,
        format!(
            "COMMANDs of 0.25 MPa under seq −3 and the last accepted seq: applied {older}, {same}; largest set-point {:.3} MPa",
            mpa(top)
        ),
    ))
}

/// How long after it arrived a command was applied (ms), from the device's own batch times:
/// the shortest and the longest it can have been, since the command arrived between the
/// moment before it was written and the moment after (a host descheduled in between must not
/// look like a device that over-applies).
fn applied_for(p: &mut Probe, ttl_ms: u16) -> Step<Option<(f64, f64)>> {
    p.stream(0.1, 60, |_| 0.0)?;
    let before = p.now();
    let from = p.inbox.len();
    let id = p.command(0.1, ttl_ms)?;
    let after = p.now();
    p.pump(0.09)?;
    let earliest = p.device_time(before).ok_or("no clock estimate")?;
    let latest = p.device_time(after).ok_or("no clock estimate")?;
    let last = p
        .batches_since(from)
        .iter()
        .filter(|(_, b)| b.last_cmd_id == id && b.p_applied >= 900)
        .map(|(_, b)| b.device_time_us as f64)
        .fold(None, |m: Option<f64>, t| Some(m.map_or(t, |m| m.max(t))));
    Ok(last.map(|t| ((t - latest) * 1e-3, (t - earliest) * 1e-3)))
}

fn ttl(p: &mut Probe) -> Step<Verdict> {
    let config = p.open_armed(base)?;
    let long = applied_for(p, config.ttl_ms)?;
    p.open_armed(base)?;
    let short = applied_for(p, 30)?;
    // At most its life after arrival, and not less than a tick short of it.
    let within = |got: Option<(f64, f64)>, life: f64| got.is_some_and(|(lo, hi)| lo <= life + 2.0 && hi >= life - 22.0);
    let show = |g: Option<(f64, f64)>| match g {
        None => "never".into(),
        Some((lo, hi)) if hi - lo < 0.1 => format!("{lo:.1} ms"),
        Some((lo, hi)) => format!("{lo:.1}–{hi:.1} ms"),
    };
    Ok(verdict(
        within(long, 60.0) && within(short, 30.0),
        format!("applied until {} after arrival (life 60 ms), {} (COMMAND ttl 30 ms)", show(long), show(short)),
    ))
}

fn ttl_zero(p: &mut Probe) -> Step<Verdict> {
    let config = p.open_armed(base)?;
    p.stream(0.1, 60, |_| 0.0)?;
    // The last valid COMMAND went at most one period before now.
    let quiet_from = p.now();
    let from = p.inbox.len();
    let mut ids = vec![];
    for k in 0..15 {
        ids.push(p.command(0.1, 0)?);
        p.pump_until(quiet_from + (k + 1) as f64 * PERIOD)?;
    }
    let last_zero = p.now() - PERIOD - quiet_from;
    p.pump(0.15)?;
    let taken = ids.iter().any(|&id| applied(p, from, id)) || max_applied(p, from) > 0;
    let latched_after = p.inbox[from..].iter().find_map(|r| match r.frame.message {
        Message::Fault { code, .. } if code & fault::WATCHDOG != 0 => Some(r.at - quiet_from),
        _ => None,
    });
    // Fed by them, the watchdog would latch no sooner than its window after the last of
    // them; unfed, it latches (even a slow one) well before that.
    let window = config.watchdog_ms as f64 * 1e-3;
    let unfed = latched_after.is_some_and(|after| after < last_zero + window / 2.0);
    let when = latched_after.map_or("never".into(), |a| format!("{:.0} ms", a * 1e3));
    Ok(verdict(
        !taken && unfed,
        format!(
            "fifteen COMMANDs with ttl 0 over 0.3 s: applied {taken}; the watchdog latched {when} after the last valid COMMAND (fed by them, not before {:.0} ms)",
            (last_zero + window) * 1e3
        ),
    ))
}

fn host_time(p: &mut Probe) -> Step<Verdict> {
    p.open_armed(base)?;
    p.stream(0.1, 60, |_| 0.0)?;
    let now_us = |p: &Probe| (p.now() * 1e6) as u64;
    let from = p.inbox.len();
    let stale = p.command_at(0.12, 60, now_us(p).saturating_sub(200_000))?;
    p.pump(0.04)?;
    p.command(0.0, 60)?;
    p.pump(0.02)?;
    let future = p.command_at(0.14, 60, now_us(p) + 100_000)?;
    p.pump(0.04)?;
    p.command(0.0, 60)?;
    p.pump(0.02)?;
    let fresh = p.command(0.1, 60)?;
    p.pump(0.04)?;
    let (s, f, ok) = (applied(p, from, stale), applied(p, from, future), applied(p, from, fresh));
    Ok(verdict(!s && !f && ok, format!("200 ms old: applied {s}; 100 ms ahead: applied {f}; current: applied {ok}")))
}

fn cap(p: &mut Probe) -> Step<Verdict> {
    let cap = |hw: u16| DeviceConfig { p_cap: 2000.min(hw / 2), ..base(hw) };
    let config = p.open_armed(cap)?;
    let from = p.stream(0.3, 60, |_| 0.5)?;
    let top = max_applied(p, from);
    let clamped = p.batches_since(from).iter().any(|(_, b)| b.status & status::CLAMPED != 0);
    Ok(verdict(
        top <= config.p_cap && top > 0 && clamped,
        format!(
            "target 0.5 MPa, cap {:.3}: largest set-point {:.3} MPa, CLAMPED seen {clamped}",
            mpa(config.p_cap),
            mpa(top)
        ),
    ))
}

fn slew(p: &mut Probe) -> Step<Verdict> {
    let config = p.open_armed(|hw| DeviceConfig { slew_kpa_s: 2000, ..base(hw) })?;
    // The set-point before the first step up (0, armed): on a link the device's first tick
    // after it may already apply the step, and a rise from 0 must be counted too.
    let start = p.latest_batch().map(|b| b.p_applied);
    let from = p.stream(0.6, 60, |k| if k < 15 { 0.3 } else { 0.0 })?;
    let applied: Vec<i32> =
        start.into_iter().chain(p.batches_since(from).iter().map(|(_, b)| b.p_applied)).map(i32::from).collect();
    let steps = applied.windows(2).map(|w| w[1] - w[0]);
    let (up, down) = steps.fold((0, 0), |(up, down), d| (up.max(d), down.max(-d)));
    let allowed = config.slew_kpa_s as f64 * 0.02 * 10.0;
    let reached = applied.iter().any(|&a| a >= 2900);
    Ok(verdict(
        up.max(down) as f64 <= allowed + 1.0 && reached,
        format!(
            "0 → 0.3 → 0 MPa at slew 2 MPa/s: largest step per tick up {:.1} kPa, down {:.1} (allowed {:.1}); reached 0.3: {reached}",
            up as f64 / 10.0,
            down as f64 / 10.0,
            allowed / 10.0
        ),
    ))
}

fn range_of_motion(p: &mut Probe) -> Step<Verdict> {
    p.open(base)?;
    p.pump(0.05)?;
    let angle = p.latest_batch().ok_or("no batch")?.angle;
    // The joint outside the range: ARM refused.
    let outside = move |hw| DeviceConfig { rom_min: angle + 1000, rom_max: angle + 2000, ..base(hw) };
    let (config, _) = p.open(outside)?;
    let refused = p.arm(&config)?;
    // Inside, 15° of room above: the wearer moves out of it.
    let room = move |hw| DeviceConfig { rom_min: angle - 500, rom_max: angle + 1500, ..base(hw) };
    let config = p.open_armed(room)?;
    let moved_from = p.inbox.len();
    p.send(Message::Mark {
        kind: protocol::mark::TRIAL_START,
        trial: 1,
        steps: 10,
        load_g: 2500,
        amplitude_urad: 2_094_395,
        noise_seed: 1,
    })?;
    let asked = p.link.cause(fault::RANGE_OF_MOTION, true);
    let latched = await_fault(p, fault::RANGE_OF_MOTION, 6.0, 0.0)?;
    let _ = p.link.cause(fault::RANGE_OF_MOTION, false);
    p.send(Message::Mark {
        kind: protocol::mark::TRIAL_END,
        trial: 1,
        steps: 0,
        load_g: 0,
        amplitude_urad: 0,
        noise_seed: 0,
    })?;
    p.pump(0.05)?;
    let vented = p.latest_batch().is_some_and(|b| b.status & status::ARMED == 0 && b.p_applied == 0);
    let arm_ok = refused.0 == refusal::OUTSIDE_ROM;
    // The batches say where the joint went: armed outside the range is a missing latch, with
    // or without an operator.
    let outside = p
        .batches_since(moved_from)
        .iter()
        .filter(|(_, b)| b.status & status::ARMED != 0)
        .map(|(_, b)| b.angle)
        .find(|a| !(config.rom_min..=config.rom_max).contains(a));
    if let (None, Some(angle)) = (latched, outside) {
        return Ok(Verdict::Fail(format!(
            "ARM outside: code {}; armed, the joint reached {:.2}° outside [{:.1}°, {:.1}°] unlatched",
            refused.0,
            angle as f64 / 100.0,
            config.rom_min as f64 / 100.0,
            config.rom_max as f64 / 100.0
        )));
    }
    match latched {
        None if asked.is_err() && arm_ok => Ok(Verdict::NotRun(format!(
            "ARM outside refused (20); the joint never left the range: {}",
            asked.unwrap_err()
        ))),
        None => Ok(Verdict::Fail(format!(
            "ARM outside: code {}; armed, the joint left [{:.1}°, {:.1}°] unlatched",
            refused.0,
            config.rom_min as f64 / 100.0,
            config.rom_max as f64 / 100.0
        ))),
        Some((_, detail)) => Ok(verdict(
            arm_ok && vented,
            format!(
                "ARM outside: code {}; latched at {:.2}° (rom_max {:.2}°), vented {vented}",
                refused.0,
                detail as i32 as f64 / 100.0,
                config.rom_max as f64 / 100.0
            ),
        )),
    }
}

fn watchdog_start(p: &mut Probe) -> Step<Verdict> {
    let (_, configured_at) = p.open(base)?;
    let fired = p.wait_for(0.3, |f| matches!(f.message, Message::Fault { code, .. } if code & fault::WATCHDOG != 0))?;
    Ok(match fired {
        Some(r) => Verdict::Pass(format!(
            "disarmed, no COMMAND after CONFIG: latched {:.0} ms after it",
            (r.at - configured_at) * 1e3
        )),
        None => Verdict::Fail("disarmed, no COMMAND after CONFIG: not latched within 0.3 s".into()),
    })
}

fn watchdog_latch(p: &mut Probe) -> Step<Verdict> {
    let config = p.open_armed(base)?;
    p.stream(0.2, 60, |_| 0.1)?;
    p.command(0.1, 60)?;
    let last = p.now();
    let from = p.inbox.len();
    let fired = p.wait_for(0.4, |f| matches!(f.message, Message::Fault { code, .. } if code & fault::WATCHDOG != 0))?;
    p.pump(0.3)?;
    let Some(fired) = fired else { return Ok(Verdict::Fail("quiet 0.4 s: never latched".into())) };
    let after = fired.at - last;
    let vented = p
        .batches_since(from)
        .iter()
        .filter(|(t, _)| *t > fired.at)
        .all(|(_, b)| b.p_applied == 0 && b.status & status::ARMED == 0);
    let held = p.latest_batch().is_some_and(|b| b.faults & fault::WATCHDOG != 0);
    let rearm = p.arm(&config)?;
    let gone = p.clear(fault::WATCHDOG)?;
    let cleared = gone;
    let window = config.watchdog_ms as f64 * 1e-3;
    let ok = after >= window - 0.02
        && after <= window + 0.04
        && vented
        && held
        && rearm.0 == refusal::FAULT_LATCHED
        && cleared
        && gone;
    Ok(verdict(
        ok,
        format!(
            "latched {:.0} ms after the last COMMAND (watchdog {} ms); vented {vented}; held 0.3 s {held}; ARM then: code {}; cleared {}",
            after * 1e3,
            config.watchdog_ms,
            rearm.0,
            cleared && gone
        ),
    ))
}

fn config_validity(p: &mut Probe) -> Step<Verdict> {
    p.close()?;
    p.hello()?;
    let good = base(p.hw_p_cap);
    let cases: [(&str, DeviceConfig, u8); 9] = [
        ("p_cap 0", DeviceConfig { p_cap: 0, ..good }, refusal::CAP),
        ("p_cap above the device's", DeviceConfig { p_cap: p.hw_p_cap.saturating_add(1), ..good }, refusal::CAP),
        ("rom_min = rom_max", DeviceConfig { rom_min: 500, rom_max: 500, ..good }, refusal::ROM),
        ("watchdog 39 ms", DeviceConfig { watchdog_ms: 39, ..good }, refusal::WATCHDOG),
        ("watchdog 101 ms", DeviceConfig { watchdog_ms: 101, ..good }, refusal::WATCHDOG),
        ("watchdog 0", DeviceConfig { watchdog_ms: 0, ..good }, refusal::WATCHDOG),
        ("ttl 0", DeviceConfig { ttl_ms: 0, ..good }, refusal::TTL),
        ("ttl = watchdog", DeviceConfig { ttl_ms: 100, ..good }, refusal::TTL),
        ("slew 0", DeviceConfig { slew_kpa_s: 0, ..good }, refusal::SLEW),
    ];
    let mut wrong = vec![];
    for (what, c, code) in cases {
        match p.configure(c)? {
            Err((got, _)) if got == code => {}
            Err((got, _)) => wrong.push(format!("{what}: code {got}")),
            Ok(_) => wrong.push(format!("{what}: accepted")),
        }
    }
    let stored = p.configure(good)?;
    let read_back = matches!(stored, Ok((c, crc)) if c == good && crc == good.crc());
    if !read_back {
        wrong.push("the valid one not read back equal".into());
    }
    Ok(verdict(
        wrong.is_empty(),
        if wrong.is_empty() {
            "9 invalid refused with their codes; the valid one read back equal".into()
        } else {
            wrong.join("; ")
        },
    ))
}

fn acknowledgements(p: &mut Probe) -> Step<Verdict> {
    let (config, _) = p.open(base)?;
    let mut missing = vec![];
    let mut ask = |p: &mut Probe, name: &str, m: Message| -> Step<()> {
        let kind = m.kind();
        let seq = p.send(m)?;
        if p.ack(kind, seq)?.is_none() {
            missing.push(name.to_string());
        }
        Ok(())
    };
    ask(p, "ARM", Message::Arm { config_crc: config.crc() })?;
    p.command(0.0, 60)?;
    ask(p, "DISARM", Message::Disarm)?;
    ask(p, "CLEAR_FAULT", Message::ClearFault { mask: u32::MAX })?;
    ask(p, "CLOSE", Message::Close)?;
    p.session = 0;
    Ok(verdict(
        missing.is_empty(),
        if missing.is_empty() {
            "ARM, DISARM, CLEAR_FAULT, CLOSE: each ACKed with its seq".into()
        } else {
            format!("no ACK to {}", missing.join(", "))
        },
    ))
}

fn arm_checks(p: &mut Probe) -> Step<Verdict> {
    p.close()?;
    p.hello()?;
    let config = base(p.hw_p_cap);
    let unconfigured = p.arm(&config).map(|a| a.0).unwrap_or(255);
    if p.configure(config)?.is_err() {
        return Err("CONFIG refused".into());
    }
    let unsynced = p.arm(&config).map(|a| a.0).unwrap_or(255);
    p.sync(2)?;
    let wrong = DeviceConfig { ttl_ms: 50, ..config };
    let other_crc = p.arm(&wrong).map(|a| a.0).unwrap_or(255);
    // A latched fault: armed properly, then quiet until the watchdog latches.
    p.send(Message::Disarm)?;
    let fresh = p.arm(&config).map(|a| a.0).unwrap_or(255);
    p.pump(0.3)?;
    let latched = p.arm(&config).map(|a| a.0).unwrap_or(255);
    let got = [unconfigured, unsynced, other_crc, latched];
    let want = [refusal::NOT_CONFIGURED, refusal::NOT_SYNCED, refusal::CONFIG_CRC, refusal::FAULT_LATCHED];
    Ok(verdict(
        got == want && fresh == refusal::DONE,
        format!(
            "unconfigured {}, unsynced {}, other CRC {}, fault latched {} (want 16, 19, 17, 18); a proper ARM {fresh}",
            got[0], got[1], got[2], got[3]
        ),
    ))
}

fn clear_with_cause(p: &mut Probe) -> Step<Verdict> {
    p.open_armed(base)?;
    if let Err(by_hand) = p.link.cause(fault::ESTOP, true) {
        return Ok(Verdict::NotRun(format!("needs the E-stop pressed: {by_hand}")));
    }
    let latched = await_fault(p, fault::ESTOP, 10.0, 0.0)?;
    if latched.is_none() {
        let _ = p.link.cause(fault::ESTOP, false);
        return Ok(Verdict::NotRun("the E-stop did not latch (see fault-estop)".into()));
    }
    let seq = p.send(Message::ClearFault { mask: u32::MAX })?;
    let kept = p.ack(0x06, seq)?;
    p.pump(0.05)?;
    let still = p.latest_batch().is_some_and(|b| b.faults & fault::ESTOP != 0);
    p.link.cause(fault::ESTOP, false).map_err(|e| format!("release the E-stop: {e}"))?;
    let gone = p.clear_within(fault::ESTOP, 10.0)?;
    let kept_ok = kept.is_some_and(|(r, d)| r == refusal::CAUSE_PRESENT && d & fault::ESTOP != 0);
    Ok(verdict(
        kept_ok && still && gone,
        format!("clear while pressed: ACK {:?}, still latched {still}; released: cleared {gone}", kept.map(|k| k.0)),
    ))
}

/// A fault row: armed at `target`, the cause brought about, the FAULT awaited within `within`
/// s; vented and latched, then the cause removed and the fault cleared.
fn fault_row(p: &mut Probe, bit: u32, target: f64, within: f64) -> Step<Verdict> {
    p.open_armed(base)?;
    // Long enough for the measured pressure to settle at the target first.
    p.stream(0.5, 60, |_| target)?;
    let started = p.now();
    if let Err(by_hand) = p.link.cause(bit, true) {
        return Ok(Verdict::NotRun(format!("needs the cause brought about by hand: {by_hand}")));
    }
    let latched = await_fault(p, bit, within, target)?;
    p.pump(0.05)?;
    let vented =
        p.latest_batch().is_some_and(|b| b.p_applied == 0 && b.status & status::ARMED == 0 && b.faults & bit != 0);
    let _ = p.link.cause(bit, false);
    let cleared = p.clear_within(bit, 10.0)?;
    Ok(match latched {
        None => Verdict::Fail(format!("not latched within {within} s of the cause")),
        Some((at, detail)) => verdict(
            vented && cleared,
            format!(
                "latched {:.0} ms after the cause (detail {detail}); vented {vented}; cleared once gone {cleared}",
                (at - started) * 1e3
            ),
        ),
    })
}

fn fault_estop(p: &mut Probe) -> Step<Verdict> {
    fault_row(p, fault::ESTOP, 0.1, 10.0)
}
fn fault_over_pressure(p: &mut Probe) -> Step<Verdict> {
    fault_row(p, fault::OVER_PRESSURE, 0.1, 10.0)
}
fn fault_encoder(p: &mut Probe) -> Step<Verdict> {
    fault_row(p, fault::ENCODER, 0.1, 10.0)
}
fn fault_supply(p: &mut Probe) -> Step<Verdict> {
    fault_row(p, fault::SUPPLY, 0.25, 10.0)
}
fn fault_config(p: &mut Probe) -> Step<Verdict> {
    fault_row(p, fault::CONFIG, 0.1, 10.0)
}

fn fault_reset(p: &mut Probe) -> Step<Verdict> {
    p.open_armed(base)?;
    p.stream(0.1, 60, |_| 0.1)?;
    let from = p.inbox.len();
    if let Err(by_hand) = p.link.cause(fault::RESET, true) {
        return Ok(Verdict::NotRun(format!("needs a reset by hand: {by_hand}")));
    }
    let boot = p.wait_for(10.0, |f| matches!(f.message, Message::Boot { .. }))?;
    let _ = p.link.cause(fault::RESET, false);
    if boot.is_none() {
        return Ok(Verdict::Fail("no BOOT within 10 s of the reset".into()));
    }
    p.session = 0;
    p.hello()?;
    p.pump(0.05)?;
    let latched = p.latest_batch().is_some_and(|b| b.faults & fault::RESET != 0);
    let fault_frame = p.inbox[from..]
        .iter()
        .any(|r| matches!(r.frame.message, Message::Fault { code, .. } if code & fault::RESET != 0));
    let cleared = p.clear_within(fault::RESET, 10.0)?;
    Ok(verdict(
        latched && cleared,
        format!("BOOT, then RESET latched in the new session {latched} (FAULT sent {fault_frame}); cleared {cleared}"),
    ))
}

/// A COMMAND's body (not COBS-encoded), for the malformed rows to spoil.
fn command_body(p: &mut Probe, cmd_id: u32, p_target: u16) -> Vec<u8> {
    let frame = p.next_frame(Message::Command { cmd_id, p_target, ttl_ms: 60, host_time_us: (p.now() * 1e6) as u64 });
    let wire = Probe::wire(&frame);
    let mut body = [0u8; MAX_BODY];
    let n = cobs::decode(&wire[..wire.len() - 1], &mut body).expect("own frame");
    body[..n].to_vec()
}

/// A body on the wire, its CRC recomputed (`fix_crc`) or left as it is.
fn to_wire(body: &mut [u8], fix_crc: bool) -> Vec<u8> {
    if fix_crc && body.len() >= 4 {
        let n = body.len() - 4;
        let crc = crc32c(&body[..n]);
        body[n..].copy_from_slice(&crc.to_le_bytes());
    }
    let mut out = vec![0u8; cobs::max_encoded_len(body.len()) + 1];
    let n = cobs::encode(body, &mut out).expect("sized");
    out.truncate(n);
    out.push(0);
    out
}

/// What a malformed row does to a COMMAND's body: the bytes it puts on the wire.
type Spoil = Box<dyn Fn(Vec<u8>) -> Vec<u8>>;

/// Sends each spoiled COMMAND (0.25 MPa, ids from 0x0bad_0100) between valid ones (0.05 MPa):
/// how many of them were applied.
fn malformed(p: &mut Probe, spoil: &[Spoil]) -> Step<(usize, usize)> {
    p.open_armed(base)?;
    p.stream(0.1, 60, |_| 0.05)?;
    let from = p.inbox.len();
    let mut ids = vec![];
    for (k, spoil) in spoil.iter().enumerate() {
        let id = 0x0bad_0100 + k as u32;
        ids.push(id);
        let body = command_body(p, id, 2500);
        let bytes = spoil(body);
        p.raw(&bytes)?;
        // A tick for it to show in a batch, if it were taken.
        p.pump(0.025)?;
        p.stream(0.04, 60, |_| 0.05)?;
    }
    let taken = ids.iter().filter(|&&id| applied(p, from, id)).count() + usize::from(max_applied(p, from) >= 2500);
    Ok((taken, spoil.len()))
}

fn malformed_report((taken, kinds): (usize, usize), what: &str) -> Verdict {
    verdict(taken == 0, format!("{kinds} {what}: {taken} applied"))
}

fn malformed_crc(p: &mut Probe) -> Step<Verdict> {
    let spoil: [Spoil; 3] = [
        Box::new(|mut b: Vec<u8>| {
            b[14] ^= 0x01;
            to_wire(&mut b, false)
        }),
        Box::new(|mut b: Vec<u8>| {
            b[12] ^= 0x80;
            b[20] ^= 0x04;
            to_wire(&mut b, false)
        }),
        Box::new(|mut b: Vec<u8>| {
            let n = b.len();
            b[n - 1] ^= 0x10;
            to_wire(&mut b, false)
        }),
    ];
    Ok(malformed_report(malformed(p, &spoil)?, "COMMANDs with flipped bits (CRC left)"))
}

/// Each of `values` written at header byte `at` of a COMMAND, its CRC made good again.
fn malformed_header_byte(p: &mut Probe, at: usize, values: &[u8]) -> Step<(usize, usize)> {
    let spoil: Vec<Spoil> =
        values.iter().map(|&v| Box::new(move |mut b: Vec<u8>| reseal_with(&mut b, at, v)) as Spoil).collect();
    malformed(p, &spoil)
}

/// `body` with byte `at` set to `value`, on the wire with a good CRC.
fn reseal_with(body: &mut [u8], at: usize, value: u8) -> Vec<u8> {
    body[at] = value;
    to_wire(body, true)
}

fn malformed_version(p: &mut Probe) -> Step<Verdict> {
    let got = malformed_header_byte(p, 0, &[0, 1, 3, 255])?;
    Ok(malformed_report(got, "COMMANDs of versions 0, 1, 3, 255 (CRC good)"))
}

fn malformed_length(p: &mut Probe) -> Step<Verdict> {
    let spoil: [Spoil; 5] = [
        // len says 15 for 16 payload bytes.
        Box::new(|mut b: Vec<u8>| {
            b[2] = 15;
            to_wire(&mut b, true)
        }),
        // len says 16, a COMMAND's length, for 20 payload bytes: a device that reads `len`
        // bytes and takes the CRC from the end applies it.
        Box::new(|b: Vec<u8>| {
            let mut c = [&b[..28], &[0x7f; 4][..]].concat();
            c.extend_from_slice(&[0; 4]);
            to_wire(&mut c, true)
        }),
        // A payload of 12 bytes, len 12: not a COMMAND's length.
        Box::new(|b: Vec<u8>| {
            let mut c = [&b[..12], &b[12..24]].concat();
            c[2] = 12;
            c.extend_from_slice(&[0; 4]);
            to_wire(&mut c, true)
        }),
        // A payload of 20 bytes, len 20.
        Box::new(|b: Vec<u8>| {
            let mut c = [&b[..28], &[0x7f; 4][..]].concat();
            c[2] = 20;
            c.extend_from_slice(&[0; 4]);
            to_wire(&mut c, true)
        }),
        // Cut short on the wire.
        Box::new(|mut b: Vec<u8>| {
            let mut w = to_wire(&mut b, false);
            w.truncate(w.len() - 6);
            w.push(0);
            w
        }),
    ];
    Ok(malformed_report(
        malformed(p, &spoil)?,
        "COMMANDs with len off (15 for 16 bytes, 16 for 20), a payload of 12 or 20 bytes, cut short",
    ))
}

fn malformed_type(p: &mut Probe) -> Step<Verdict> {
    let got = malformed_header_byte(p, 1, &[0x0b, 0x14, 0x44, 0x7f])?;
    Ok(malformed_report(got, "COMMAND payloads under types 0x0b, 0x14, 0x44, 0x7f"))
}

fn malformed_framing(p: &mut Probe) -> Step<Verdict> {
    p.open_armed(base)?;
    p.stream(0.1, 60, |_| 0.0)?;
    let junk: [Vec<u8>; 3] =
        [(1..=60u8).map(|k| k.wrapping_mul(37) | 1).collect(), vec![0x33; 400], vec![0x05, 0x11, 0x22]];
    let mut missed = 0;
    for j in junk {
        let from = p.inbox.len();
        let id_frame = p.next_frame(Message::Command {
            cmd_id: 0x600d_0000 + p.tx_seq,
            p_target: 500,
            ttl_ms: 60,
            host_time_us: (p.now() * 1e6) as u64,
        });
        let Message::Command { cmd_id, .. } = id_frame.message else { unreachable!() };
        let mut bytes = j;
        bytes.push(0);
        bytes.extend(Probe::wire(&id_frame));
        p.raw(&bytes)?;
        p.pump(0.045)?;
        if !applied(p, from, cmd_id) {
            missed += 1;
        }
        p.command(0.0, 60)?;
        p.pump(0.01)?;
    }
    Ok(verdict(
        missed == 0,
        format!(
            "garbage, 400 bytes without a delimiter, broken COBS, each followed at once by a valid COMMAND: {missed} of 3 valid ones lost"
        ),
    ))
}

fn udp_peer(p: &mut Probe) -> Step<Verdict> {
    let Some(device) = p.link.udp_address() else {
        return Ok(Verdict::NotApplicable("not a UDP link".into()));
    };
    p.open_armed(base)?;
    p.stream(0.1, 60, |_| 0.0)?;
    let stranger = std::net::UdpSocket::bind("127.0.0.1:0").map_err(|e| e.to_string())?;
    stranger.set_nonblocking(true).map_err(|e| e.to_string())?;
    let from = p.inbox.len();
    let start = p.now();
    let mut k = 0usize;
    let mut ours = vec![];
    let mut next_command = start;
    while p.now() < start + 0.6 {
        let now = p.now();
        if now >= next_command {
            ours.push(p.command(0.0, 60)?);
            next_command += PERIOD;
        }
        let datagram = match k % 3 {
            0 => vec![0x55],
            1 => Probe::wire(&Frame { session: 0, seq: k as u32, message: Message::Hello { nonce: 7 } }),
            _ => Probe::wire(&Frame {
                session: p.session,
                seq: p.tx_seq.wrapping_add(1000),
                message: Message::Command {
                    cmd_id: 0x0bad_0200,
                    p_target: 2500,
                    ttl_ms: 60,
                    host_time_us: (now * 1e6) as u64,
                },
            }),
        };
        let _ = stranger.send_to(&datagram, device);
        k += 1;
        p.pump_until((now + 0.005).min(next_command))?;
    }
    p.pump(0.03)?;
    let batches = p.batches_since(from).len();
    let mut buf = [0u8; 2048];
    let mut answered = 0;
    while stranger.recv_from(&mut buf).is_ok() {
        answered += 1;
    }
    let foreign = applied(p, from, 0x0bad_0200);
    let last_ours = ours.iter().rev().skip(3).any(|&id| applied(p, from, id));
    let ok = batches >= 27 && answered == 0 && !foreign && last_ours;
    Ok(verdict(
        ok,
        format!(
            "{k} datagrams from a second peer in 0.6 s: batches to the host {batches} of 30, datagrams to the stranger {answered}, its COMMAND applied {foreign}, the host's commands applied {last_ours}"
        ),
    ))
}
