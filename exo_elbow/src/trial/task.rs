//! What a trial asks of the user, as a device's trial mark carries it.

use serde::{Deserialize, Serialize};

/// What a trial asks of the user: the load in the hand and the amplitude of the reference.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExoTask {
    pub load_kg: f64,
    pub amplitude_rad: f64,
}

impl ExoTask {
    /// The task as a trial's mark carries it to a device (1 g, 1 µrad): what the simulated
    /// user does, on the simulator as on the emulated device.
    pub fn as_marked(&self) -> Self {
        use crate::wire::protocol::{amplitude_from_wire, amplitude_to_wire, load_from_wire, load_to_wire};
        Self {
            load_kg: load_from_wire(load_to_wire(self.load_kg)),
            amplitude_rad: amplitude_from_wire(amplitude_to_wire(self.amplitude_rad)),
        }
    }
}
