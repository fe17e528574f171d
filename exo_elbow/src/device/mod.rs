//! The device room, safety-critical: everything between a policy's wish and the valve of the
//! real exoskeleton (or of its emulator). The wire protocol and its framing, the receivers'
//! sequence gates, the host's [`supervisor::SafetySupervisor`] (the only maker of a
//! [`supervisor::ValveCommand`]) and its EMG monitor.

pub mod cobs;
pub mod crc32c;
pub mod driver;
pub mod emg_monitor;
pub mod emulator;
pub mod faults;
pub mod firmware;
pub mod gate;
pub mod protocol;
pub mod serve;
pub mod supervisor;
pub mod system;
pub mod timing;
pub mod transport;
