//! The device room, safety-critical: everything between a policy's wish and the valve of the
//! real exoskeleton (or of its emulator). The muscle (`pam`), the host's side of a trial
//! (`host`), the wire protocol and its framing, the receivers' sequence gates, the host's
//! [`supervisor::SafetySupervisor`] (the only maker of a [`supervisor::ValveCommand`]), the
//! driver and the device as a `System`; and the emulator side: the firmware's rules, the
//! emulated user and muscle, the fault plan, the real-time server and the transports.

pub mod clock;
pub mod cobs;
pub mod crc32c;
pub mod driver;
pub mod emulator;
pub mod faults;
pub mod firmware;
pub mod gate;
pub mod host;
pub mod pam;
pub mod protocol;
pub mod serve;
pub mod supervisor;
pub mod system;
pub mod timing;
pub mod transport;
