//! The simulated user: body, muscles and tracking controller (`physiology`, `params` with its
//! presets), the reference on the monitor, the user and arm stepped tick by tick (`sim`), and
//! the user's validation against targets fixed before any learning ran.

pub mod params;
pub mod physiology;
pub mod probes;
pub mod reference;
pub mod sim;
pub mod validation;
