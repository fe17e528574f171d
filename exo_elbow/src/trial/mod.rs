//! The shared vocabulary of a trial at the device's tick resolution, used by the simulator
//! and by both sides of the wire and using neither: the control period and the tick, a
//! tick's measurements, the task a trial asks for (`task`), the reference on the monitor
//! (`reference`) and the types of the safety limits (`limits`).

pub mod limits;
pub mod reference;
pub mod task;

/// Steps of every trial of the paper (2 s).
pub const STEPS: usize = 10;
/// Control period of the assistive strategy (s).
pub const CONTROL_PERIOD: f64 = 0.2;
/// Rest before each trial, so that the EMG filters start settled (s).
pub const PRE_ROLL: f64 = 1.0;
/// The device's tick: one sensor batch and one valve command (s).
pub const TICK: f64 = 0.02;

/// Ticks of rest before every trial.
pub fn pre_roll_ticks() -> usize {
    (PRE_ROLL / TICK).round() as usize
}

/// EMG samples one tick can carry: its own five, and as many again that came late with it (a
/// backlog from a late batch is then taken up at the next tick, not carried to the trial's end).
pub const TICK_EMG_CAPACITY: usize = 10;

/// What the device measures over one tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TickSample {
    /// Raw EMG (mV), biceps and triceps, at 250 Hz: the first `emg_count` (at most
    /// [`TICK_EMG_CAPACITY`]).
    pub emg: [[f64; 2]; TICK_EMG_CAPACITY],
    /// Joint angle (rad) and filtered velocity (rad/s) measured with each EMG sample: a state
    /// recorded at a sample takes these, in whichever tick its batch came.
    pub emg_motion: [[f64; 2]; TICK_EMG_CAPACITY],
    pub emg_count: usize,
    /// Joint angle (rad) and the device's filtered velocity (rad/s): the newest measured.
    pub angle: f64,
    pub velocity: f64,
    /// Pressure in the muscle at the end of the tick (MPa).
    pub pressure: f64,
}

impl TickSample {
    /// No EMG yet; the arm at `angle` (rad) moving at `velocity` (rad/s), the muscle at
    /// `pressure` (MPa).
    pub fn at(angle: f64, velocity: f64, pressure: f64) -> Self {
        let none = [[0.0; 2]; TICK_EMG_CAPACITY];
        Self { emg: none, emg_motion: none, emg_count: 0, angle, velocity, pressure }
    }

    /// Appends an EMG sample and the angle and velocity measured with it (beyond the capacity
    /// it is counted, not kept).
    pub fn push_emg(&mut self, raw: [f64; 2], motion: [f64; 2]) {
        if self.emg_count < TICK_EMG_CAPACITY {
            self.emg[self.emg_count] = raw;
            self.emg_motion[self.emg_count] = motion;
        }
        self.emg_count += 1;
    }

    /// The EMG samples the tick carried, in order.
    pub fn emg_samples(&self) -> &[[f64; 2]] {
        emg_prefix(&self.emg, self.emg_count)
    }
}

/// The first `count` of a tick's EMG slots (all of them beyond the capacity).
pub fn emg_prefix(emg: &[[f64; 2]; TICK_EMG_CAPACITY], count: usize) -> &[[f64; 2]] {
    &emg[..count.min(TICK_EMG_CAPACITY)]
}
