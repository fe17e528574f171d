//! The host side of the wire: one trial's tick loop behind the supervisor (`trial_loop`), the
//! driver of a real or emulated device (`driver`), the byte links to it (`transport`), the
//! shared clock and the timing test (`clock`, `timing`), and the device as a learning
//! `System` (`system`), the conformance suite any device is checked with (`conformance`), what
//! a session shows as it runs (`telemetry`) and the operator's actions on it (`console`).

pub mod clock;
pub mod conformance;
pub mod console;
pub mod driver;
pub mod system;
pub mod telemetry;
pub mod timing;
pub mod transport;
pub mod trial_loop;
