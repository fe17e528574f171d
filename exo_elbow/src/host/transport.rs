//! How the host's bytes reach a device: a serial port (a real device, or the emulator behind a
//! pseudo-terminal) or UDP on the loopback; the emulator in this process, deterministic and
//! instant, is `device::in_process`. CAN or EtherCAT adapters would implement the
//! same trait.

use std::collections::VecDeque;
use std::io::{self, ErrorKind};
use std::time::{Duration, Instant};

/// A byte link with its clock.
pub trait Transport: Send {
    /// Seconds on this link's clock (monotonic).
    fn now(&self) -> f64;
    /// Sends bytes.
    fn send(&mut self, bytes: &[u8]) -> io::Result<()>;
    /// Waits for bytes until `deadline` (s); `Ok(0)` when it passes with nothing received,
    /// `Err(UnexpectedEof)` when the other side is gone (never a spin on zero-byte reads).
    fn recv_until(&mut self, buf: &mut [u8], deadline: f64) -> io::Result<usize>;
    /// What this link is, for logs and errors.
    fn describe(&self) -> String;
    /// Opens the link again after the device went away (a serial port re-enumerated after an
    /// unplug, a new socket); an error while the device is still gone. What queued before is
    /// dropped: it belongs to the lost session.
    fn reopen(&mut self) -> io::Result<()>;
    /// Waits until `deadline` (s) without reading (between reconnection attempts).
    fn wait_until(&mut self, deadline: f64);
}

/// How often a UDP receive looks for a datagram while it waits (s).
const UDP_POLL: f64 = 250e-6;

/// Receives one datagram on a non-blocking `socket`, waiting until `deadline` (s on `clock`):
/// `None` when none came. A socket's receive timeout is rounded up to the kernel's tick (4 ms
/// here: a 20 ms loop woke up to 4 ms late and TIME_SYNC replies were stamped 4 ms off), so
/// this polls and sleeps in short steps instead.
pub fn recv_datagram(
    socket: &std::net::UdpSocket,
    buf: &mut [u8],
    clock: Instant,
    deadline: f64,
) -> io::Result<Option<(usize, std::net::SocketAddr)>> {
    loop {
        match socket.recv_from(buf) {
            Ok(got) => return Ok(Some(got)),
            Err(e) if e.kind() == ErrorKind::WouldBlock => {}
            Err(e) => return Err(e),
        }
        let left = deadline - clock.elapsed().as_secs_f64();
        if left <= 0.0 {
            return Ok(None);
        }
        std::thread::sleep(Duration::from_secs_f64(left.min(UDP_POLL)));
    }
}

/// Sleeps on the wall clock until `deadline` on a link whose clock is `now`.
fn sleep_until(now: f64, deadline: f64) {
    if deadline > now {
        std::thread::sleep(Duration::from_secs_f64(deadline - now));
    }
}

/// UDP to a device (or the emulator) at `peer`.
pub struct Udp {
    socket: std::net::UdpSocket,
    start: Instant,
    peer: std::net::SocketAddr,
    pending: VecDeque<u8>,
}

impl Udp {
    /// Binds an ephemeral loopback port and talks to `peer` (e.g. 127.0.0.1:7000).
    pub fn connect(peer: &str) -> io::Result<Self> {
        let peer: std::net::SocketAddr =
            peer.parse().map_err(|e| io::Error::new(ErrorKind::InvalidInput, format!("{peer}: {e}")))?;
        let socket = std::net::UdpSocket::bind("127.0.0.1:0")?;
        socket.connect(peer)?;
        socket.set_nonblocking(true)?;
        Ok(Self { socket, start: Instant::now(), peer, pending: VecDeque::new() })
    }
}

impl Transport for Udp {
    fn now(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }
    fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        match self.socket.send(bytes) {
            // A full send buffer drops the datagram, as a lossy link would: the device counts
            // the gap and its watchdog does the rest.
            Err(e) if e.kind() == ErrorKind::WouldBlock => Ok(()),
            other => other.map(drop),
        }
    }
    fn recv_until(&mut self, buf: &mut [u8], deadline: f64) -> io::Result<usize> {
        if self.pending.is_empty() {
            let mut datagram = [0u8; 65536];
            match recv_datagram(&self.socket, &mut datagram, self.start, deadline) {
                Ok(Some((n, _))) => self.pending.extend(&datagram[..n]),
                Ok(None) => return Ok(0),
                // Nobody listens on the peer's port (ICMP port unreachable).
                Err(e) if e.kind() == ErrorKind::ConnectionRefused => {
                    return Err(io::Error::new(ErrorKind::UnexpectedEof, format!("no device at {}", self.peer)));
                }
                Err(e) => return Err(e),
            }
        }
        let n = buf.len().min(self.pending.len());
        for (b, x) in buf.iter_mut().zip(self.pending.drain(..n)) {
            *b = x;
        }
        Ok(n)
    }
    fn describe(&self) -> String {
        format!("udp:{}", self.peer)
    }
    fn reopen(&mut self) -> io::Result<()> {
        let socket = std::net::UdpSocket::bind("127.0.0.1:0")?;
        socket.connect(self.peer)?;
        socket.set_nonblocking(true)?;
        self.socket = socket;
        self.pending.clear();
        Ok(())
    }
    fn wait_until(&mut self, deadline: f64) {
        sleep_until(self.now(), deadline);
    }
}

/// A serial port: the real device's USB-serial link, or the emulator's pseudo-terminal.
pub struct Serial {
    port: Box<dyn serialport::SerialPort>,
    path: String,
    start: Instant,
}

impl Serial {
    /// Opens `path` (1 Mbaud, 8N1; a pseudo-terminal ignores the rate).
    pub fn open(path: &str) -> io::Result<Self> {
        let port = serialport::new(path, 1_000_000)
            .timeout(Duration::from_millis(1))
            .open()
            .map_err(|e| io::Error::other(format!("{path}: {e}")))?;
        Ok(Self { port, path: path.into(), start: Instant::now() })
    }
}

impl Transport for Serial {
    fn now(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }
    fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        io::Write::write_all(&mut self.port, bytes)
    }
    fn recv_until(&mut self, buf: &mut [u8], deadline: f64) -> io::Result<usize> {
        let wait = deadline - self.now();
        if wait <= 0.0 {
            return Ok(0);
        }
        self.port.set_timeout(Duration::from_secs_f64(wait.max(1e-4))).map_err(io::Error::other)?;
        match io::Read::read(&mut self.port, buf) {
            // A serial read of zero bytes with time left is end of file: the device is gone.
            Ok(0) => Err(io::Error::new(ErrorKind::UnexpectedEof, format!("{}: end of file", self.path))),
            Ok(n) => Ok(n),
            Err(e) if e.kind() == ErrorKind::TimedOut || e.kind() == ErrorKind::WouldBlock => Ok(0),
            Err(e) => Err(e),
        }
    }
    fn describe(&self) -> String {
        self.path.clone()
    }
    fn reopen(&mut self) -> io::Result<()> {
        let start = self.start;
        *self = Self::open(&self.path)?;
        // One clock for the whole session, across reconnections.
        self.start = start;
        Ok(())
    }
    fn wait_until(&mut self, deadline: f64) {
        sleep_until(self.now(), deadline);
    }
}

/// Opens `device`: `udp:HOST:PORT` or a serial path.
pub fn open(device: &str) -> io::Result<Box<dyn Transport>> {
    match device.strip_prefix("udp:") {
        Some(peer) => Ok(Box::new(Udp::connect(peer)?)),
        None => Ok(Box::new(Serial::open(device)?)),
    }
}
