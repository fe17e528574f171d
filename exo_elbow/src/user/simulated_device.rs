//! The simulated plant as a device the host loop drives: no wire and no latency, but the
//! wire's resolution, so that a session on the simulator is the same session on an emulated
//! device.

use crate::host::trial_loop::{DeviceTick, TickDevice};
use crate::safety::supervisor::{LinkHealth, SafetySupervisor, ValveCommand};
use crate::trial::{TICK, TickSample};
use crate::user::plant::TrialPlant;
use mtpilco_core::Result;

/// The simulated plant as a device: no wire, no latency.
pub struct SimulatedDevice<'a> {
    pub plant: &'a mut TrialPlant,
    pub supervisor: SafetySupervisor,
    pub now: f64,
}

/// What a device reports of a tick's measurements, as the host decodes them: angle and
/// velocity in 0.01° (/s), pressure in 0.1 kPa, each EMG sample in nV, and one angle and
/// velocity per batch (the newest), which every EMG sample of the batch carries.
pub fn as_reported(s: &TickSample) -> TickSample {
    use crate::wire::protocol::{
        angle_from_wire, angle_to_wire, emg_from_wire, emg_to_wire, pressure_from_wire, pressure_to_wire,
    };
    let angle = angle_from_wire(angle_to_wire(s.angle));
    let velocity = angle_from_wire(angle_to_wire(s.velocity));
    let mut out = TickSample::at(angle, velocity, pressure_from_wire(pressure_to_wire(s.pressure)));
    for raw in s.emg_samples() {
        out.push_emg(raw.map(|x| emg_from_wire(emg_to_wire(x))), [angle, velocity]);
    }
    out.emg_count = s.emg_count;
    out
}

impl TickDevice for SimulatedDevice<'_> {
    fn now(&self) -> f64 {
        self.now
    }
    fn pre_roll_ticks(&self) -> usize {
        self.plant.pre_roll_ticks()
    }
    fn supervisor(&mut self) -> &mut SafetySupervisor {
        &mut self.supervisor
    }
    fn latest(&self) -> DeviceTick {
        let sample = as_reported(&self.plant.at_rest());
        DeviceTick { sample, received_at: self.now, device_faults: 0, link: LinkHealth::default(), late: false }
    }
    fn exchange(&mut self, command: ValveCommand) -> Result<DeviceTick> {
        // The valve's set point and the sensors have the wire's resolution here too, so that
        // a session on the simulator is the same session on an emulated device, bit for bit.
        let set_point =
            crate::wire::protocol::pressure_from_wire(crate::wire::protocol::pressure_to_wire(command.mpa()));
        let sample = as_reported(&self.plant.tick(set_point, command.vent())?);
        self.now += TICK;
        Ok(DeviceTick { sample, received_at: self.now, device_faults: 0, link: LinkHealth::default(), late: false })
    }
}
