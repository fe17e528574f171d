//! The self-test before arming: handshake, configuration read back, sensors at rest, a
//! watchdog proof, a clamp test and the link's round trip; its report and permit.

use super::*;

/// The most a vented muscle may read (MPa): the self-test's check of the sensors at rest.
pub(super) const VENTED_PRESSURE: f64 = 0.02;

/// One check of the self-test.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Check {
    pub name: String,
    pub passed: bool,
    pub detail: String,
}

/// The self-test's report, logged with every session.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SelfTestReport {
    pub passed: bool,
    pub checks: Vec<Check>,
    pub device: Option<DeviceInfo>,
    pub config_crc: u32,
    pub software: String,
    /// Host time when it finished (s).
    pub at: f64,
    pub permit: ArmPermit,
}

impl Driver {
    /// The self-test before arming: handshake, configuration read back, sensors at rest, a
    /// watchdog proof, a clamp test and the link's round trip. Its permit arms the supervisor.
    pub fn self_test(&mut self) -> Result<SelfTestReport> {
        let mut checks = vec![];
        let mut check =
            |name: &str, passed: bool, detail: String| checks.push(Check { name: name.into(), passed, detail });
        // Handshake and identity.
        let info = self.device.clone();
        match &info {
            Some(i) => {
                let known = self.config.firmware_hashes.is_empty() || self.config.firmware_hashes.contains(&i.fw_hash);
                check(
                    "handshake",
                    i.fw_version == protocol::VERSION as u16 && known,
                    format!(
                        "firmware v{} hash {:08x}{}, device {:08x}, boot {:08x}, hardware cap {:.3} MPa",
                        i.fw_version,
                        i.fw_hash,
                        if self.config.firmware_hashes.is_empty() {
                            " (no list of accepted hashes configured)"
                        } else {
                            ""
                        },
                        i.device_id,
                        i.boot_id,
                        i.hw_p_cap
                    ),
                );
            }
            None => check("handshake", false, "no HELLO_ACK".into()),
        }
        // The configuration read back again.
        let config = match self.configure() {
            Ok(()) => {
                check("configuration read back", true, format!("{:?}", self.device_config));
                true
            }
            Err(e) => {
                check("configuration read back", false, e.to_string());
                false
            }
        };
        let watchdog_on = self.latest.as_ref().is_some_and(|(b, _)| b.status & status::WATCHDOG_ENABLED != 0);
        check("device watchdog enabled", watchdog_on, format!("{} ms", self.device_config.watchdog_ms));
        // Sensors at rest. A muscle vented a moment before (a session that just ended) is still
        // exhausting, for about half a second from the cap: wait for it, up to 2 s, before
        // asking (a muscle that does not vent still fails the check).
        let until = self.transport.now() + 2.0;
        while self.transport.now() < until
            && self.link_lost.is_none()
            && self.latest.as_ref().is_some_and(|(b, _)| protocol::pressure_from_wire(b.p_measured) > VENTED_PRESSURE)
        {
            self.idle_tick()?;
        }
        self.send(Message::SelfTest { kind: selftest::SENSORS_AT_REST })?;
        match self.await_reply(0.5, |m| matches!(m, Message::SelfTestResult { kind: selftest::SENSORS_AT_REST, .. })) {
            Ok(Message::SelfTestResult { values, .. }) => {
                let p = protocol::pressure_from_wire(values[0].clamp(0, u16::MAX as i32) as u16);
                let q = protocol::angle_from_wire(values[1]);
                let (b, t) = (protocol::emg_from_wire(values[2]), protocol::emg_from_wire(values[3]));
                let l = self.supervisor.limits();
                let ok = p <= VENTED_PRESSURE
                    && q >= l.rom_min
                    && q <= l.rom_max
                    && [b, t].iter().all(|r| (0.001..0.5).contains(r));
                check(
                    "sensors at rest",
                    ok,
                    format!("vented pressure {p:.4} MPa, angle {:.2}°, EMG RMS {:.4} / {:.4} mV", q.to_degrees(), b, t),
                );
            }
            Ok(_) => unreachable!(),
            Err(e) => check("sensors at rest", false, e.to_string()),
        }
        // Watchdog proof: stop feeding it; the device must latch it within 100 ± 20 ms (one
        // 20 ms batch of granularity more) and vent.
        let proof = self.watchdog_proof();
        check("watchdog proof", proof.is_ok(), proof.unwrap_or_else(|e| e));
        // Clamp test.
        self.send(Message::SelfTest { kind: selftest::CLAMP })?;
        match self.await_reply(0.5, |m| matches!(m, Message::SelfTestResult { kind: selftest::CLAMP, .. })) {
            Ok(Message::SelfTestResult { values, pass, .. }) => {
                let cap = self.device_config.p_cap as i32;
                check(
                    "clamp",
                    pass && values[0] <= cap,
                    format!("asked {} (0.1 kPa), the device would apply {}; cap {cap}", u16::MAX, values[0]),
                );
            }
            Ok(_) => unreachable!(),
            Err(e) => check("clamp", false, e.to_string()),
        }
        // Link round trip.
        let mut rtt = vec![];
        let mut last_t1 = 0;
        for _ in 0..self.config.pings {
            // The host's time, as the device's estimate of it reads every t1; made distinct.
            let t1 = ((self.transport.now() * 1e6) as u64).max(last_t1 + 1);
            last_t1 = t1;
            let sent = self.transport.now();
            self.send_time_sync(t1, true)?;
            if let Ok((_, at)) =
                self.await_reply_at(0.2, |m| matches!(m, Message::TimeSyncReply { t1: r, .. } if *r == t1))
            {
                rtt.push(at - sent);
            }
        }
        self.timing.round_trip.extend(&rtt);
        let p99 = crate::host::timing::percentile(&rtt, 0.99);
        let all = rtt.len() == self.config.pings;
        check(
            "link round trip",
            all && p99 <= self.config.max_round_trip,
            format!(
                "{} of {} pings answered, p99 {:.3} ms (limit {:.1} ms)",
                rtt.len(),
                self.config.pings,
                p99 * 1e3,
                self.config.max_round_trip * 1e3
            ),
        );
        let faults = self.latest.as_ref().map(|(b, _)| b.faults).unwrap_or(u32::MAX);
        checks.push(Check {
            name: "no latched device faults".into(),
            passed: faults == 0,
            detail: format!("fault bits 0x{faults:08x}"),
        });
        let passed = config && checks.iter().all(|c| c.passed);
        let permit = ArmPermit { passed, config_crc: self.device_config.crc(), epoch: self.supervisor.epoch() };
        self.permit = Some(permit.clone());
        Ok(SelfTestReport {
            passed,
            checks,
            device: self.device.clone(),
            config_crc: self.device_config.crc(),
            software: format!("mtpilco {}", env!("CARGO_PKG_VERSION")),
            at: self.transport.now(),
            permit,
        })
    }

    /// Clears a watchdog fault the host caused itself (by starving the device on purpose, or
    /// by going quiet while disarmed) and waits until the device reports it clear.
    pub(super) fn clear_own_watchdog_fault(&mut self) -> std::result::Result<(), String> {
        self.send(Message::ClearFault { mask: fault::WATCHDOG }).map_err(|e| e.to_string())?;
        let mut cleared = false;
        for _ in 0..10 {
            self.idle_tick().map_err(|e| e.to_string())?;
            if self.latest.as_ref().is_some_and(|(b, _)| b.faults & fault::WATCHDOG == 0) {
                cleared = true;
                break;
            }
        }
        self.replies.retain(|(m, _)| !matches!(m, Message::Fault { code: fault::WATCHDOG, .. }));
        if cleared { Ok(()) } else { Err("the device did not clear its watchdog fault within 200 ms".into()) }
    }

    pub(super) fn watchdog_proof(&mut self) -> std::result::Result<String, String> {
        // Feed it, reading the batches queued meanwhile. A watchdog already latched on the
        // vented, disarmed device is the host's own doing (descheduled for longer than the
        // watchdog before the proof, on a busy machine): cleared, so that the proof times the
        // latch it causes, not that one. Then starve it.
        for _ in 0..CATCH_UP_TICKS {
            self.idle_tick().map_err(|e| e.to_string())?;
        }
        if self.latest.as_ref().is_some_and(|(b, _)| quiet_latch(b.faults, b.status)) {
            self.clear_own_watchdog_fault()?;
        }
        let last_command = self.sent_at.back().map(|s| s.1).unwrap_or(self.transport.now());
        self.feeding = false;
        let mut seen = None;
        let until = last_command + 0.3;
        while self.transport.now() < until {
            if let Err(e) = self.idle_tick() {
                self.feeding = true;
                return Err(e.to_string());
            }
            let tripped = self.latest.as_ref().is_some_and(|(b, _)| b.faults & fault::WATCHDOG != 0);
            if tripped {
                seen = Some(self.latest.as_ref().map(|l| l.1).unwrap_or(0.0) - last_command);
                break;
            }
        }
        self.feeding = true;
        let vented = self.latest.as_ref().is_some_and(|(b, _)| b.status & status::VENTED != 0 && b.p_applied == 0);
        // The watchdog fault is ours: clear it.
        self.clear_own_watchdog_fault()?;
        // The configured watchdog ± 20 ms, plus one 20 ms batch to see it (80–140 ms at 100).
        let w = self.device_config.watchdog_ms as f64 * 1e-3;
        match seen {
            Some(dt) if (w - 0.020..=w + 0.040).contains(&dt) && vented => {
                Ok(format!("latched {:.0} ms after the last command, vented", dt * 1e3))
            }
            Some(dt) => Err(format!(
                "latched {:.0} ms after the last command (expected {:.0} ± 20 ms + one batch), vented: {vented}",
                dt * 1e3,
                w * 1e3
            )),
            None => Err("the device did not latch its watchdog within 300 ms without commands".into()),
        }
    }
}
