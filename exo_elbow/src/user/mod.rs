//! The simulated user and the exoskeleton it wears: body, muscles and tracking controller
//! (`physiology`, `params` with its presets), the pneumatic muscle's physics (`pam`), the user
//! and arm stepped tick by tick (`sim`), and that plant as a device the host loop drives
//! (`simulated_device`).

pub mod pam;
pub mod params;
pub mod physiology;
pub mod plant;
pub mod sim;
pub mod simulated_device;
