//! The emulator as a device on a real link, in real time: a pseudo-terminal (the serial code
//! path) or UDP on the loopback. Its events (boot, armed, watchdog, faults) go to standard
//! error with their time, so a test can see how fast it vented.

use crate::device::emulator::Emulator;
use std::io::{self, ErrorKind, Read, Write};
use std::time::{Duration, Instant};

/// Where the emulator listens.
pub enum ServeLink {
    /// A pseudo-terminal pair: the emulator keeps the master, a host opens the slave's path.
    Pty { master: serialport::TTYPort, path: String },
    /// A UDP socket, bound to the peer whose HELLO opened the session: while that session
    /// is live, datagrams from any other peer are dropped and counted; the device answers
    /// only its peer.
    Udp { socket: std::net::UdpSocket, peer: Option<std::net::SocketAddr>, clock: Instant },
}

impl ServeLink {
    /// A new pseudo-terminal pair.
    pub fn pty() -> io::Result<Self> {
        use serialport::SerialPort;
        let (master, slave) = serialport::TTYPort::pair().map_err(io::Error::other)?;
        let path = slave.name().ok_or_else(|| io::Error::other("the pseudo-terminal has no name"))?;
        // The slave is the host's to open (and lock); while no host has it open the master
        // reads fail with EIO, which is a host gone, not an emulator error.
        drop(slave);
        Ok(Self::Pty { master, path })
    }

    /// A UDP socket bound to `addr` (e.g. 127.0.0.1:7000).
    pub fn udp(addr: &str) -> io::Result<Self> {
        let socket = std::net::UdpSocket::bind(addr)?;
        socket.set_nonblocking(true)?;
        Ok(Self::Udp { socket, peer: None, clock: Instant::now() })
    }

    /// What a host passes as `--device`.
    pub fn device(&self) -> String {
        match self {
            Self::Pty { path, .. } => path.clone(),
            Self::Udp { socket, .. } => {
                format!("udp:{}", socket.local_addr().map(|a| a.to_string()).unwrap_or_default())
            }
        }
    }

    /// Reads what arrives within `timeout`: its length, and over UDP the datagram's sender.
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<(usize, Option<std::net::SocketAddr>)> {
        match self {
            Self::Pty { master, .. } => {
                use serialport::SerialPort;
                let timeout = timeout.max(Duration::from_micros(100));
                master.set_timeout(timeout).map_err(io::Error::other)?;
                match master.read(buf) {
                    Ok(n) => Ok((n, None)),
                    Err(e) if matches!(e.kind(), ErrorKind::TimedOut | ErrorKind::WouldBlock) => Ok((0, None)),
                    // No host on the other end (EIO): wait as a device would.
                    Err(e) if host_gone(&e) => {
                        std::thread::sleep(timeout);
                        Ok((0, None))
                    }
                    Err(e) => Err(e),
                }
            }
            Self::Udp { socket, clock, .. } => {
                let deadline = clock.elapsed().as_secs_f64() + timeout.as_secs_f64();
                Ok(crate::host::transport::recv_datagram(socket, buf, *clock, deadline)?
                    .map_or((0, None), |(n, from)| (n, Some(from))))
            }
        }
    }

    fn write(&mut self, bytes: &[u8]) -> io::Result<()> {
        if bytes.is_empty() {
            return Ok(());
        }
        match self {
            Self::Pty { master, .. } => match master.write_all(bytes) {
                // No host on the other end (EIO, EPIPE): a device keeps sending into the void.
                Err(e) if host_gone(&e) => Ok(()),
                other => other,
            },
            Self::Udp { socket, peer, .. } => match peer {
                // Datagrams of at most a few frames, as a device would send them.
                // A full send buffer drops the datagram (the host counts the gap).
                Some(p) => bytes.chunks(1024).try_for_each(|c| match socket.send_to(c, *p) {
                    Err(e) if e.kind() == ErrorKind::WouldBlock => Ok(()),
                    other => other.map(drop),
                }),
                None => Ok(()),
            },
        }
    }
}

/// Hands what arrived from `from` to the emulator at `at_us` (`late_now_us`: the time it was
/// read, if the emulator woke late): over UDP only from the live session's peer, and the peer
/// of an accepted HELLO becomes the session's.
fn deliver(
    emulator: &mut Emulator,
    link: &mut ServeLink,
    bytes: &[u8],
    from: Option<std::net::SocketAddr>,
    at_us: u64,
    late_now_us: Option<u64>,
) {
    if let (ServeLink::Udp { peer, .. }, Some(from)) = (&mut *link, from) {
        let bound = emulator.firmware.defects.broken != Some(crate::device::firmware::Broken::PeerBinding);
        if !bound {
            *peer = Some(from);
        }
        if bound && peer.is_some_and(|p| p != from) && emulator.firmware.session_live(at_us) {
            emulator.firmware.count_foreign_peer();
            return;
        }
        let before = emulator.firmware.session();
        emulator.receive_datagram(bytes, at_us, late_now_us);
        let after = emulator.firmware.session();
        if after != 0 && after != before {
            *peer = Some(from);
        }
        return;
    }
    match late_now_us {
        Some(now) => emulator.receive_late(bytes, at_us, now),
        None => emulator.receive(bytes, at_us),
    }
}

/// Whether an I/O error on the pseudo-terminal's master only says no host has the slave open
/// (EIO, or a broken pipe).
fn host_gone(e: &io::Error) -> bool {
    matches!(e.raw_os_error(), Some(5) | Some(32)) || e.kind() == ErrorKind::BrokenPipe
}

/// Serves `emulator` on `link` until `seconds` pass (forever with `None`), logging its events.
/// At the end (after `seconds`) it logs and returns what the device's receiver counted.
pub fn serve(
    mut emulator: Emulator,
    mut link: ServeLink,
    seconds: Option<f64>,
) -> io::Result<crate::safety::gate::LinkCounters> {
    let start = Instant::now();
    let mut buf = [0u8; 4096];
    let mut log = io::stderr();
    let mut received_at = 0u64;
    loop {
        let now = start.elapsed();
        if seconds.is_some_and(|s| now.as_secs_f64() >= s) {
            let counters = emulator.firmware.counters();
            writeln!(log, "t={:.4} device counters {counters:?}", now.as_secs_f64())?;
            return Ok(counters);
        }
        let next = Duration::from_micros(emulator.next_event_us());
        if now >= next {
            // Woken late (this process was not scheduled in time): bytes already waiting came
            // before the event that is due, as a device's UART would have taken them, so they
            // are taken at its time before it runs; else a late wake-up latches the watchdog
            // on a host that fed it (seen as rare arm refusals in tests/device_kill.rs).
            let (n, from) = link.read(&mut buf, Duration::ZERO)?;
            if n > 0 {
                received_at = received_at.max(next.as_micros() as u64);
                deliver(&mut emulator, &mut link, &buf[..n], from, received_at, Some(now.as_micros() as u64));
            }
            emulator.advance_to(now.as_micros() as u64);
            let out = emulator.take_output();
            if !emulator.unplugged(now.as_micros() as u64) {
                link.write(&out)?;
            }
            for e in emulator.firmware.take_events() {
                writeln!(log, "t={:.4} {e}", now.as_secs_f64())?;
            }
            continue;
        }
        let (n, from) = link.read(&mut buf, next - now)?;
        if n > 0 {
            let at = start.elapsed().as_micros() as u64;
            received_at = at;
            deliver(&mut emulator, &mut link, &buf[..n], from, at, None);
            let out = emulator.take_output();
            link.write(&out)?;
            for e in emulator.firmware.take_events() {
                writeln!(log, "t={:.4} {e}", at as f64 * 1e-6)?;
            }
        }
    }
}
