//! The emulated device as a link in this process, for tests and the simulator's equality
//! check: no sockets, a virtual clock.

use crate::device::emulator::Emulator;
use crate::host::transport::Transport;
use std::collections::VecDeque;
use std::io::{self, ErrorKind};

/// The emulator in this process, on a virtual clock that jumps to the next event.
pub struct InProcess {
    pub emulator: Emulator,
    now_us: u64,
    inbox: VecDeque<u8>,
}

impl InProcess {
    pub fn new(emulator: Emulator) -> Self {
        let mut link = Self { emulator, now_us: 0, inbox: VecDeque::new() };
        let boot = link.emulator.take_output();
        link.inbox.extend(boot);
        link
    }
}

impl Transport for InProcess {
    fn now(&self) -> f64 {
        self.now_us as f64 * 1e-6
    }
    fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        if self.emulator.unplugged(self.now_us) {
            return Err(io::Error::new(ErrorKind::BrokenPipe, "emulated device unplugged"));
        }
        self.emulator.receive(bytes, self.now_us);
        let out = self.emulator.take_output();
        self.inbox.extend(out);
        Ok(())
    }
    fn recv_until(&mut self, buf: &mut [u8], deadline: f64) -> io::Result<usize> {
        let deadline_us = (deadline * 1e6).round().max(0.0) as u64;
        loop {
            if !self.inbox.is_empty() {
                let n = buf.len().min(self.inbox.len());
                for (b, x) in buf.iter_mut().zip(self.inbox.drain(..n)) {
                    *b = x;
                }
                return Ok(n);
            }
            if self.emulator.unplugged(self.now_us) {
                return Err(io::Error::new(ErrorKind::UnexpectedEof, "emulated device unplugged"));
            }
            let next = self.emulator.next_event_us();
            if next > deadline_us {
                self.now_us = self.now_us.max(deadline_us);
                return Ok(0);
            }
            self.now_us = self.now_us.max(next);
            self.emulator.advance_to(self.now_us);
            let out = self.emulator.take_output();
            self.inbox.extend(out);
        }
    }
    fn describe(&self) -> String {
        "in-process emulator (virtual clock)".into()
    }
    fn reopen(&mut self) -> io::Result<()> {
        if self.emulator.unplugged(self.now_us) {
            return Err(io::Error::new(ErrorKind::NotConnected, "emulated device still unplugged"));
        }
        self.inbox.clear();
        Ok(())
    }
    fn wait_until(&mut self, deadline: f64) {
        // The device runs on meanwhile (its watchdog, its ticks); what it sends is lost.
        let deadline_us = (deadline * 1e6).round().max(0.0) as u64;
        while self.now_us < deadline_us {
            self.now_us = self.emulator.next_event_us().clamp(self.now_us + 1, deadline_us);
            self.emulator.advance_to(self.now_us);
            self.emulator.take_output();
        }
    }
}

/// The pressure (MPa) the in-process device reads for an over-pressure: 0.1 MPa above the
/// conformance suite's configured cap (0.3 MPa) and still below the emulator's hardware cap
/// (0.6 MPa) + 0.05, so a device that judges against the hardware cap misses it.
const OVER_PRESSURE_READING: f64 = 0.4;

impl crate::host::conformance::DeviceLink for InProcess {
    fn transport(&mut self) -> &mut dyn Transport {
        self
    }
    fn now(&self) -> f64 {
        Transport::now(self)
    }

    /// Every cause the suite asks for, injected into the emulator.
    fn cause(&mut self, bit: u32, present: bool) -> Result<(), String> {
        use crate::wire::protocol::fault;
        match bit {
            fault::ESTOP => self.emulator.force(|d| d.estop = present),
            fault::ENCODER => self.emulator.force(|d| d.encoder_error = present),
            fault::OVER_PRESSURE => {
                self.emulator.force(|d| d.measured_pressure = present.then_some(OVER_PRESSURE_READING))
            }
            fault::SUPPLY => self.emulator.force(|d| d.measured_pressure = present.then_some(0.0)),
            fault::RESET if present => {
                let id = self.emulator.firmware.boot_id().wrapping_add(1);
                self.emulator.firmware.reset(id);
            }
            fault::CONFIG if present => self.emulator.firmware.corrupt_config(),
            // The emulated wearer follows the trial mark out of the range; gone by themselves.
            fault::RANGE_OF_MOTION | fault::RESET | fault::CONFIG => {}
            other => return Err(format!("no cause for fault bit 0x{other:x}")),
        }
        Ok(())
    }
}
