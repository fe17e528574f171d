//! The device emulator: the firmware's rules around the project's simulated user and muscle,
//! speaking the protocol's bytes. Time is given to it (virtual in tests, the wall clock behind
//! a pseudo-terminal or a UDP socket), so the same seed gives the same bytes.

use crate::device::faults::{FaultPlan, Faulty, Injector};
use crate::device::firmware::{Broken, Defects, Firmware, Mark, Plant};
use crate::trial::task::ExoTask;
use crate::trial::{TICK, TickSample};
use crate::user::pam::PamState;
use crate::user::params::ExoParams;
use crate::user::plant::TrialPlant;
use crate::user::sim::{ExoSim, isometric_emg};
use crate::wire::protocol::{self, mark};
use mtpilco_core::Result;
use mtpilco_core::error::Checked;
use rand::SeedableRng;
use rand::rngs::StdRng;
use std::collections::VecDeque;

/// Device tick (µs).
pub const TICK_US: u64 = 20_000;

/// Seconds the emulated wearer takes to bring the arm back to the start after a trial (the
/// simulator's trials all start there at rest; the time between them is not modelled).
pub const RETURN_S: f64 = 1.0;

/// The noise of the device's own sensors (the EMG's is the simulated user's), as standard
/// deviations per reading.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorNoise {
    /// Encoder angle (rad).
    pub angle: f64,
    /// Pressure transducer (MPa).
    pub pressure: f64,
}

impl Default for SensorNoise {
    /// Assumed, typical parts (no datasheet of the paper's device): a 14-bit absolute encoder
    /// jittering by a count (0.022°, σ = 0.01°) and a 1 MPa pressure transducer's 0.05 % of
    /// full scale (σ = 0.5 kPa, five of the wire's 0.1 kPa steps).
    fn default() -> Self {
        Self { angle: 0.01f64.to_radians(), pressure: 0.0005 }
    }
}

/// The simulated user and muscle as the firmware's plant.
pub struct EmulatedUser {
    sim: ExoSim,
    trial: Option<(TrialPlant, usize)>,
    mvc: VecDeque<[f64; 2]>,
    rest: PamState,
    /// The arm on its way back to the start after a trial: where it ended (rad) and the ticks
    /// since.
    returning: Option<(f64, usize)>,
    rng: StdRng,
    /// The device's sensors' own noise, from a stream of its own.
    pub noise: SensorNoise,
    noise_rng: StdRng,
    /// Messages about marks the plant could not follow (an emulator prints them).
    pub complaints: Vec<String>,
}

impl EmulatedUser {
    /// A user with `params`; the rest-time noise comes from `seed`.
    pub fn new(params: Checked<ExoParams>, seed: u64) -> Result<Self> {
        let task = ExoTask { load_kg: 0.0, amplitude_rad: 1.0 };
        let sim = ExoSim::new(params.clone(), task, seed)?;
        let delay = (params.pam.valve_delay / params.dt_sim).round() as usize;
        Ok(Self {
            sim,
            trial: None,
            mvc: VecDeque::new(),
            rest: PamState::vented(delay),
            returning: None,
            rng: StdRng::seed_from_u64(seed ^ 0x7265_7374),
            noise: SensorNoise::default(),
            noise_rng: StdRng::seed_from_u64(seed ^ 0x6e6f_6973),
            complaints: vec![],
        })
    }

    /// The simulated user (its memory of earlier trials included).
    pub fn sim(&self) -> &ExoSim {
        &self.sim
    }

    fn finish_trial(&mut self) {
        if let Some((plant, _)) = self.trial.take() {
            self.returning = Some((plant.at_rest().angle, 0));
            plant.finish(&mut self.sim, vec![], vec![]);
        }
    }

    /// The arm at rest between trials (rad, rad/s): after a trial the wearer brings it back to
    /// the start in [`RETURN_S`] along a minimum-jerk path (peak speed 1.9 × the distance per
    /// second), as an arm moves, not at once — an encoder check sees every tick of it.
    fn rest_motion(&mut self) -> (f64, f64) {
        let start = self.sim.params.reference.start_rad;
        let Some((from, ticks)) = &mut self.returning else { return (start, 0.0) };
        *ticks += 1;
        let tau = (*ticks as f64 * TICK / RETURN_S).min(1.0);
        let s = tau.powi(3) * (10.0 - 15.0 * tau + 6.0 * tau * tau);
        let ds = 30.0 * tau * tau * (1.0 - tau).powi(2) / RETURN_S;
        let motion = (*from + (start - *from) * s, (start - *from) * ds);
        if tau >= 1.0 {
            self.returning = None;
        }
        motion
    }

    fn rest_tick(&mut self, target: f64, vent: bool) -> TickSample {
        let (angle, velocity) = self.rest_motion();
        let p = &self.sim.params;
        let steps = (TICK / p.dt_sim).round() as usize;
        let stride = steps / 5;
        let mut out = TickSample::at(angle, velocity, 0.0);
        let calibration: Vec<[f64; 2]> = (0..5).filter_map(|_| self.mvc.pop_front()).collect();
        for k in 0..steps {
            self.rest.step(&p.pam, if vent { 0.0 } else { target.clamp(0.0, p.safety.pressure_limit) }, p.dt_sim);
            if k % stride == 0 {
                let n = k / stride;
                let raw = match calibration.get(n) {
                    Some(s) => *s,
                    None => {
                        let level = crate::user::physiology::emg_amplitude(&p.muscles, p.controller.cocontraction);
                        [0, 1].map(|_| {
                            level * mtpilco_core::system::standard_normal(&mut self.rng)
                                + p.emg.floor * mtpilco_core::system::standard_normal(&mut self.rng)
                        })
                    }
                };
                out.push_emg(raw, [angle, velocity]);
            }
        }
        out.pressure = self.rest.pressure;
        out
    }
}

impl EmulatedUser {
    /// What the sensors read of `s`: the angle and the pressure with their noise.
    fn read(&mut self, mut s: TickSample) -> TickSample {
        use mtpilco_core::system::standard_normal;
        s.angle += self.noise.angle * standard_normal(&mut self.noise_rng);
        s.pressure = (s.pressure + self.noise.pressure * standard_normal(&mut self.noise_rng)).max(0.0);
        s
    }

    fn physics_tick(&mut self, target: f64, vent: bool) -> TickSample {
        if let Some((plant, left)) = &mut self.trial {
            match plant.tick(target, vent) {
                Ok(s) => {
                    *left -= 1;
                    if *left == 0 {
                        self.finish_trial();
                    }
                    return s;
                }
                Err(e) => {
                    self.complaints.push(format!("trial stopped: {e}"));
                    self.finish_trial();
                }
            }
        }
        self.rest_tick(target, vent)
    }
}

impl Plant for EmulatedUser {
    fn tick(&mut self, target: f64, vent: bool) -> TickSample {
        let s = self.physics_tick(target, vent);
        self.read(s)
    }

    fn mark(&mut self, m: &Mark) {
        match m.kind {
            mark::TRIAL_START => {
                self.finish_trial();
                let task = ExoTask {
                    load_kg: protocol::load_from_wire(m.load_g),
                    amplitude_rad: protocol::amplitude_from_wire(m.amplitude_urad),
                };
                if let Err(e) = task.validate(&self.sim.params, "mark") {
                    self.complaints.push(format!("trial {}: {e}", m.trial));
                    return;
                }
                self.sim.task = task;
                match self.sim.begin_trial(m.steps as usize, m.noise_seed) {
                    Ok(plant) => {
                        self.returning = None;
                        let ticks = plant.pre_roll_ticks() + plant.trial_ticks();
                        self.trial = Some((plant, ticks));
                    }
                    Err(e) => self.complaints.push(format!("trial {}: {e}", m.trial)),
                }
            }
            mark::TRIAL_END => self.finish_trial(),
            mark::MVC => {
                // The simulator's calibration, sample for sample: 3 s of each muscle at full
                // excitation from one noise stream, biceps first.
                let mut rng = StdRng::seed_from_u64(m.noise_seed);
                let p = &self.sim.params;
                let biceps = isometric_emg(p, &|_| 1.0, 3.0, 0.0, &mut rng);
                let triceps = isometric_emg(p, &|_| 1.0, 3.0, 0.0, &mut rng);
                let mut rest = StdRng::seed_from_u64(m.noise_seed ^ 0x006d_7663);
                let level = crate::user::physiology::emg_amplitude(&p.muscles, p.controller.cocontraction);
                let mut quiet = || level * mtpilco_core::system::standard_normal(&mut rest);
                self.mvc.clear();
                self.mvc.extend(biceps.iter().map(|&b| [b, quiet()]));
                self.mvc.extend(triceps.iter().map(|&t| [quiet(), t]));
            }
            _ => self.complaints.push(format!("unknown mark kind {}", m.kind)),
        }
    }

    fn busy(&self) -> bool {
        self.trial.is_some() || !self.mvc.is_empty()
    }
}

/// The emulated device: firmware, plant and fault plan on a clock of device ticks.
pub struct Emulator {
    pub firmware: Firmware<Faulty<EmulatedUser>>,
    next_tick_us: u64,
    injector: Injector,
    to_host: Vec<u8>,
}

impl Emulator {
    /// A device that boots at time 0 with the user `params`, the fault plan `plan` (empty for
    /// none) and the seed of its noise.
    pub fn new(params: Checked<ExoParams>, plan: FaultPlan, seed: u64) -> Result<Self> {
        let cap = params.safety.pressure_limit;
        let user = EmulatedUser::new(params, seed)?;
        let mut firmware = Firmware::boot(Faulty::new(user), (seed as u32) | 1, 0x4558_4f31, cap);
        let to_host = firmware.take_output();
        Ok(Self { firmware, next_tick_us: TICK_US, injector: Injector::new(plan, seed), to_host })
    }

    /// This emulator with its sensors' noise set to `noise` (zero: readings are the physics,
    /// to the wire's resolution, as the simulator's are).
    pub fn with_sensor_noise(mut self, noise: SensorNoise) -> Self {
        self.firmware.plant.inner.noise = noise;
        self
    }

    /// Holds a defect from now on, whatever the fault plan says (`f` edits the held set).
    pub fn force(&mut self, f: impl Fn(&mut Defects)) {
        f(&mut self.injector.forced);
        f(&mut self.firmware.defects);
    }

    /// This emulator breaking one rule of the protocol (for the conformance suite's tests).
    pub fn with_broken(mut self, rule: Broken) -> Self {
        self.force(|d| d.broken = Some(rule));
        self
    }

    /// When the next tick ends (µs): the next moment the device sends anything by itself.
    pub fn next_event_us(&self) -> u64 {
        let watchdog = self.firmware.watchdog_deadline().unwrap_or(u64::MAX);
        self.next_tick_us.min(self.injector.next_event_us()).min(watchdog)
    }

    /// Bytes from the host arriving at `now_us`.
    pub fn receive(&mut self, bytes: &[u8], now_us: u64) {
        if let Some(bytes) = self.injector.to_device(bytes, now_us) {
            self.firmware.receive(&bytes, now_us);
        }
    }

    /// Bytes from the host that were waiting when this emulator woke late for an event due at
    /// `due_us`, read at `now_us`: the firmware's rules take them at `due_us` (a command the
    /// host sent in time fed the watchdog in time), but a TIME_SYNC is stamped `now_us`, when
    /// it was read — a host that answers the late batch at once sends its TIME_SYNC just then,
    /// and a stamp at `due_us` put the device's clock 8 ms behind on this machine's UDP.
    pub fn receive_late(&mut self, bytes: &[u8], due_us: u64, now_us: u64) {
        self.firmware.read_at_us = Some(now_us);
        self.receive(bytes, due_us);
        self.firmware.read_at_us = None;
    }

    /// One datagram from the host arriving at `now_us` (read at `late_now_us` if the emulator
    /// woke late): whole frames only.
    pub fn receive_datagram(&mut self, bytes: &[u8], now_us: u64, late_now_us: Option<u64>) {
        self.firmware.read_at_us = late_now_us;
        if let Some(bytes) = self.injector.to_device(bytes, now_us) {
            self.firmware.receive_datagram(&bytes, now_us);
        }
        self.firmware.read_at_us = None;
    }

    /// Runs every tick that ends at or before `now_us`.
    pub fn advance_to(&mut self, now_us: u64) {
        loop {
            // The watchdog fires at its deadline, between ticks.
            if let Some(w) = self.firmware.watchdog_deadline()
                && w <= now_us
                && w < self.next_tick_us
            {
                self.firmware.check_watchdog(w);
                let out = self.firmware.take_output();
                self.to_host.extend(self.injector.to_host(&out, w));
                continue;
            }
            if self.next_tick_us > now_us {
                break;
            }
            let t = self.next_tick_us;
            self.injector.before_tick(&mut self.firmware, t);
            self.firmware.tick(t);
            let out = self.firmware.take_output();
            self.to_host.extend(self.injector.to_host(&out, t));
            self.next_tick_us += TICK_US;
        }
        self.to_host.extend(self.injector.release(now_us));
    }

    /// What the device has sent (taken).
    pub fn take_output(&mut self) -> Vec<u8> {
        let direct = self.firmware.take_output();
        let now = self.next_tick_us.saturating_sub(TICK_US);
        let mangled = self.injector.to_host(&direct, now);
        self.to_host.extend(mangled);
        std::mem::take(&mut self.to_host)
    }

    /// Whether the link is unplugged now (the fault plan's `unplug`).
    pub fn unplugged(&self, now_us: u64) -> bool {
        self.injector.unplugged(now_us)
    }
}
