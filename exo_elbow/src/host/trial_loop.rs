//! The host's side of one trial, the same for the simulator and the real device: every 20 ms
//! the supervisor decides the valve command from the policy's latest wish and the latest
//! sensors, the device answers with a sensor batch, the EMG chain turns the samples into the
//! paper's envelopes, and every 0.2 s the policy is asked for the next pressure.

use crate::emg::{EMG_RATE_HZ, EmgPipeline};
use crate::safety::supervisor::{
    Fault, LinkHealth, PolicyTarget, SafetySupervisor, SensorReading, TickInput, ValveCommand,
};
use crate::trial::{CONTROL_PERIOD, TICK, TickSample};
use mtpilco_core::Result;
use mtpilco_core::system::{Controller, Trajectory};
use nalgebra::DVector;

/// What a device answered over one tick, as the host saw it.
#[derive(Clone, Debug)]
pub struct DeviceTick {
    pub sample: TickSample,
    /// When the batch arrived (s, host clock).
    pub received_at: f64,
    /// Fault bits the device latched (0: none).
    pub device_faults: u32,
    pub link: LinkHealth,
    /// The tick started after its deadline.
    pub late: bool,
}

/// What the host's trial loop adds to a tick's event (for whoever watches the session).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TickNote {
    /// Seconds from the reference's start (negative in the pre-roll).
    pub trial_time: f64,
    /// The policy's latest wish (MPa).
    pub commanded: Option<f64>,
    /// The filtered envelopes (% MVC).
    pub emg_pct: [f64; 2],
}

/// Something that takes a valve command per tick and answers with what it measured.
pub trait TickDevice {
    /// Host time now (s).
    fn now(&self) -> f64;
    /// Ticks of rest before a trial, while the EMG filters settle.
    fn pre_roll_ticks(&self) -> usize;
    /// The latest measurements before the next exchange (what the first decision sees).
    fn latest(&self) -> DeviceTick;
    /// The supervisor every command of this device comes from.
    fn supervisor(&mut self) -> &mut SafetySupervisor;
    /// Sends `command` for the next tick and waits for that tick's measurements.
    fn exchange(&mut self, command: ValveCommand) -> Result<DeviceTick>;
    /// The policy took `seconds` (wall clock) to answer at a period's first tick.
    fn policy_answered(&mut self, _seconds: f64) {}
    /// What the trial loop knows of the coming tick (for whoever watches the session).
    fn note(&mut self, _note: TickNote) {}
    /// Before the supervisor decides a tick: an operator's stop latches it (the fault, the tick
    /// it latches).
    fn heed_operator(&mut self) -> Option<Fault> {
        None
    }
}

/// A trial as the host recorded it.
#[derive(Clone, Debug)]
pub struct HostTrial {
    pub trajectory: Trajectory,
    /// The fault that stopped the trial, if one did (the trajectory then ends there).
    pub interrupted: Option<Fault>,
    /// Seconds into the trial when it stopped (the whole trial when it did not).
    pub stopped_at: f64,
    /// Periods at the trial's end whose EMG window had not come within the wait after the last
    /// tick (0: none); the trajectory ends before them.
    pub late_windows: usize,
    /// Filtered envelopes (fraction of MVC) at every EMG sample of the trial.
    pub biceps: Vec<f64>,
    pub triceps: Vec<f64>,
}

/// Runs one trial of `steps` control periods on `device` behind its supervisor (active), with
/// the MVC values `mvc`; `with_previous` appends the last applied pressure to the state.
pub fn host_trial(
    device: &mut dyn TickDevice,
    controller: &mut dyn Controller,
    steps: usize,
    mvc: [f64; 2],
    with_previous: bool,
) -> Result<HostTrial> {
    let per_period = (CONTROL_PERIOD / TICK).round() as usize;
    let window = (CONTROL_PERIOD * EMG_RATE_HZ).round() as usize;
    let pre = device.pre_roll_ticks();
    let mut pipe = EmgPipeline::new(EMG_RATE_HZ, window, mvc.to_vec())?;
    let state = |angle: f64, velocity: f64, emg: &[f64], previous: f64| {
        let mut x = vec![angle, velocity, emg[0], emg[1]];
        if with_previous {
            x.push(previous);
        }
        x
    };
    let mut out = HostTrial {
        trajectory: Trajectory {
            states: Vec::with_capacity(steps + 1),
            controls: Vec::with_capacity(steps),
            dt: CONTROL_PERIOD,
        },
        interrupted: None,
        stopped_at: steps as f64 * CONTROL_PERIOD,
        late_windows: 0,
        biceps: vec![],
        triceps: vec![],
    };
    let mut last: Option<DeviceTick> = Some(device.latest());
    let mut policy: Option<PolicyTarget> = None;
    let mut emg_state = vec![0.0, 0.0];
    let mut applied = 0.0;
    let motion = pre + steps * per_period;
    // A state is recorded when its EMG window is complete, which a batch that came late holds
    // back: the last one can still be on the wire when the last tick ends. The host waits for
    // it up to half a period, the supervisor still deciding (the policy's last wish is well
    // inside its timeout), and no longer.
    let grace = per_period / 2;
    for j in 0..motion + grace {
        if j >= motion && out.trajectory.states.len() > steps {
            break;
        }
        let now = device.now();
        let in_trial = j >= pre;
        let k = j.saturating_sub(pre);
        let period_start = in_trial && j < motion && k % per_period == 0;
        if period_start {
            let reading = last.as_ref().map(|t| t.sample);
            let (angle, velocity) = reading.map(|s| (s.angle, s.velocity)).unwrap_or((0.0, 0.0));
            if k == 0 {
                // The pre-roll's last window is the EMG of x_0.
                out.trajectory.states.push(state(angle, velocity, &emg_state, 0.0));
            }
            let x = DVector::from_column_slice(out.trajectory.states.last().expect("x_t was recorded"));
            let asked = std::time::Instant::now();
            // A policy that panics (or answers with no control) is garbage output: NaN, which
            // the supervisor soft-stops and latches, with the pressure ramping down — never
            // an unwinding that leaves the loop, and the valve, unattended.
            let answer = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                controller.control(k / per_period, &x).iter().next().copied()
            }));
            device.policy_answered(asked.elapsed().as_secs_f64());
            policy = Some(PolicyTarget { mpa: answer.ok().flatten().unwrap_or(f64::NAN), at: now });
        }
        let stopped = device.heed_operator();
        let input = TickInput {
            now,
            policy,
            sensors: last.as_ref().map(DeviceTick::reading),
            link: last.as_ref().map(|t| t.link.clone()).unwrap_or_default(),
            late: last.as_ref().is_some_and(|t| t.late),
        };
        let verdict = device.supervisor().tick(&input);
        if let Some(f) = verdict.fault.or(stopped) {
            out.interrupted = Some(f);
            out.stopped_at = k as f64 * TICK;
        }
        if period_start {
            // The trajectory records what the supervisor let through, not the request: a
            // model learns from pressures that happened.
            applied = verdict.target;
            out.trajectory.controls.push(vec![applied]);
        }
        if out.interrupted.is_some() {
            // Stop here; the trajectory keeps only the periods that ended. The supervisor is
            // ramping down or vented; the caller keeps ticking it until it is.
            out.trajectory.controls.truncate(out.trajectory.states.len().saturating_sub(1));
            return Ok(out);
        }
        let env = pipe.envelope();
        device.note(TickNote {
            trial_time: (j as f64 - pre as f64) * TICK,
            commanded: policy.filter(|_| in_trial).map(|p| p.mpa),
            emg_pct: [100.0 * env[0], 100.0 * env[1]],
        });
        let tick = device.exchange(verdict.command)?;
        let s = &tick.sample;
        if j == 0 {
            // Settle the filters on the first batch's rectified level: a host cannot know the
            // user's rest level (the simulator used to settle on its true value); the 1 s
            // pre-roll lets the 2 Hz filter forget the guess.
            let n = s.emg_samples().len().max(1) as f64;
            let level = [0, 1].map(|m| s.emg_samples().iter().map(|e| e[m].abs()).sum::<f64>() / n);
            pipe.settle(&level);
        }
        for (raw, &[angle, velocity]) in s.emg_samples().iter().zip(&s.emg_motion) {
            if let Some(e) = pipe.push(raw) {
                emg_state = e;
                if in_trial && out.trajectory.states.len() <= steps {
                    out.trajectory.states.push(state(angle, velocity, &emg_state, applied));
                }
            }
            if in_trial {
                let env = pipe.envelope();
                out.biceps.push(env[0]);
                out.triceps.push(env[1]);
            }
        }
        last = Some(tick);
    }
    let whole = out.trajectory.states.len().saturating_sub(1);
    if whole < steps {
        // The last windows never came: the trial keeps the periods whose end was measured.
        out.trajectory.controls.truncate(whole);
        out.late_windows = steps - whole;
    }
    Ok(out)
}

impl DeviceTick {
    /// What the supervisor reads of this tick.
    pub fn reading(&self) -> SensorReading {
        SensorReading {
            received_at: self.received_at,
            angle: self.sample.angle,
            velocity: self.sample.velocity,
            p_measured: self.sample.pressure,
            device_faults: self.device_faults,
            emg: self.sample.emg,
            emg_count: self.sample.emg_samples().len(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::safety::supervisor::ArmPermit;
    use crate::trial::task::ExoTask;
    use crate::user::params::ExoParams;
    use crate::user::sim::ExoSim;
    use crate::user::simulated_device::SimulatedDevice;

    /// The simulated plant, where one EMG sample of the 31st tick of the motion never comes
    /// (when `lossy`), and nothing comes after the motion.
    struct Lossy<'a> {
        inner: SimulatedDevice<'a>,
        ticks: usize,
        lossy: bool,
    }

    impl TickDevice for Lossy<'_> {
        fn now(&self) -> f64 {
            self.inner.now()
        }
        fn pre_roll_ticks(&self) -> usize {
            self.inner.pre_roll_ticks()
        }
        fn latest(&self) -> DeviceTick {
            self.inner.latest()
        }
        fn supervisor(&mut self) -> &mut SafetySupervisor {
            self.inner.supervisor()
        }
        fn exchange(&mut self, command: ValveCommand) -> Result<DeviceTick> {
            let pre = self.pre_roll_ticks();
            let mut tick = if self.ticks < pre + 100 {
                self.inner.exchange(command)?
            } else {
                self.inner.now += TICK;
                DeviceTick { sample: TickSample::at(0.1, 0.0, 0.0), ..self.inner.latest() }
            };
            if self.lossy && self.ticks == pre + 30 {
                tick.sample.emg_count -= 1;
            }
            self.ticks += 1;
            Ok(tick)
        }
    }

    /// A 2 s trial (ten periods, a hundred ticks) at 0.2 MPa.
    fn trial(lossy: bool) -> HostTrial {
        let params = ExoParams::preset("default").unwrap();
        let limits = params.supervisor_limits().unwrap();
        let mut sim = ExoSim::new(params, ExoTask { load_kg: 2.5, amplitude_rad: 2.0 }, 1).unwrap();
        let mut plant = sim.begin_trial(10, 7).unwrap();
        let mut supervisor = SafetySupervisor::new(limits, EMG_RATE_HZ);
        supervisor.configured(0);
        supervisor.activate(&ArmPermit { passed: true, config_crc: 0, epoch: supervisor.epoch() }).unwrap();
        let inner = SimulatedDevice { plant: &mut plant, supervisor, now: 0.0 };
        let mut device = Lossy { inner, ticks: 0, lossy };
        let mut ctrl = |_: usize, _: &DVector<f64>| DVector::from_element(1, 0.2);
        host_trial(&mut device, &mut ctrl, 10, [0.3, 0.3], false).unwrap()
    }

    #[test]
    fn a_window_that_never_comes_ends_the_trial_at_the_last_whole_period() {
        let whole = trial(false);
        assert_eq!((whole.trajectory.controls.len(), whole.trajectory.states.len(), whole.late_windows), (10, 11, 0));
        // A sample short in the fourth period and the device silent after the motion: the
        // last window never ends, and the trial keeps the nine periods that did.
        let short = trial(true);
        assert_eq!((short.trajectory.controls.len(), short.trajectory.states.len(), short.late_windows), (9, 10, 1));
        assert_eq!(short.trajectory.states[..4], whole.trajectory.states[..4], "before the loss");
        assert_eq!(short.trajectory.controls[..9], whole.trajectory.controls[..9]);
    }
}
