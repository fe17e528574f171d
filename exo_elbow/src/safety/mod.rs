//! The safety layer on the host: the supervisor, the only maker of a valve command, with the
//! faults it latches (`supervisor`), and the receivers' sequence gates (`gate`) that keep a
//! duplicate or stale frame from being applied.

pub mod gate;
pub mod supervisor;
