//! The host side of the wire: one trial's tick loop behind the supervisor (`trial_loop`), the
//! driver of a real or emulated device (`driver`), the byte links to it (`transport`), the
//! shared clock and the timing test (`clock`, `timing`), and the device as a learning
//! `System` (`system`), and the conformance suite any device is checked with (`conformance`).

pub mod clock;
pub mod conformance;
pub mod driver;
pub mod system;
pub mod timing;
pub mod transport;
pub mod trial_loop;
