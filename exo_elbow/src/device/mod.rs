//! The device side of the wire: what a firmware author implements. The firmware's rules
//! (`firmware`, the executable specification of a real device), the emulated device built on
//! them with the simulated user and muscle (`emulator`), the faults a test plan injects into
//! it (`faults`), its real-time server on a serial line or UDP (`serve`) and its in-process
//! link for tests (`in_process`).

pub mod emulator;
pub mod faults;
pub mod firmware;
pub mod in_process;
pub mod serve;
