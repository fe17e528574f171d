//! The carriage on a rig: the tutorial's system run in real time against hardware. Learning
//! needs nothing else from it than the simulator's `System`; what hardware adds is here — a
//! real-time loop, a return to the start posture before every trial, a stop, and a supervisor
//! that is the only maker of the motor's command.

// ANCHOR: rig
use mtpilco::core::system::{Controller, System, Trajectory};
use mtpilco::core::{Error, Result};
use nalgebra::DVector;
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

/// What a rig's electronics offer the host. A driver for a real rig implements it over its
/// link (serial, UDP, a fieldbus); [`SimulatedRig`] stands in for one here.
pub trait Rig: Send {
    /// The latest measured state [x, ẋ] (m, m/s) and how old the measurement is.
    fn read(&mut self) -> Result<([f64; 2], Duration)>;
    /// Holds the motor's force (N) until the next command.
    fn command(&mut self, force: f64) -> Result<()>;
    /// Takes power from the motor (what the host does on any fault; the e-stop circuit does it
    /// in hardware without the host).
    fn release(&mut self);
    /// The e-stop is pressed (the stop circuit is open).
    fn stop_pressed(&mut self) -> bool;
}

/// `[problem.rig]`: the carriage on a rig instead of the simulator.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigSettings {
    /// The rail's usable travel (m): beyond it the trial stops and the motor is released.
    pub travel: [f64; 2],
    /// Largest speed (m/s) before the trial stops.
    pub speed_limit: f64,
    /// A measurement older than this (s) stops the trial: the host would act on a stale state.
    pub stale_after: f64,
    /// Back at x = 0 and at rest within (m, m/s) before a trial starts …
    pub home_tolerance: [f64; 2],
    /// … and within this many seconds, or the trial is refused.
    pub home_timeout: f64,
    /// Ask the operator to put the task's load on the carriage before each trial (Enter goes on).
    pub prompt: bool,
    /// Where a stopped trial's periods are kept (none: not kept).
    #[serde(default)]
    pub keep_incomplete_in: Option<std::path::PathBuf>,
}

/// The supervisor: every force the motor gets passes here, whatever the policy computed, and
/// every measurement is checked before the policy sees it.
#[derive(Clone, Debug)]
pub struct Supervisor {
    pub force_limit: f64,
    /// The moving mass (kg): with the force limit, how far the carriage needs to stop.
    pub mass: f64,
    /// How long a force is held before the next check (s).
    pub period: f64,
    pub settings: RigSettings,
}

impl Supervisor {
    /// The force the motor may get at `state` for a requested one: within the limits, 0 for a
    /// NaN, and full braking once the carriage, moving toward an end of the travel, could not
    /// stop before it (plus 2 cm) were it pushed outward for one more period; no push that
    /// could take the speed past 90 % of its limit within the period. Exploration and policy
    /// alike stay on the rail and within the speed limit.
    pub fn clamp(&self, requested: f64, state: [f64; 2]) -> f64 {
        let [x, v] = state;
        // Pushed outward at full force for one more period, then braked at full force.
        let (a, t) = (self.force_limit / self.mass, self.period);
        let stopping = v.abs() * t + a * t * t / 2.0 + (v.abs() + a * t).powi(2) / (2.0 * a) + 0.02;
        let [low, high] = self.settings.travel;
        if v > 0.0 && high - x <= stopping {
            return -self.force_limit;
        }
        if v < 0.0 && x - low <= stopping {
            return self.force_limit;
        }
        let force = if requested.is_finite() { requested.clamp(-self.force_limit, self.force_limit) } else { 0.0 };
        // No push that could take the speed past 90 % of its limit within the period.
        if force * v > 0.0 && v.abs() + force.abs() / self.mass * t >= 0.9 * self.settings.speed_limit {
            return 0.0;
        }
        force
    }

    /// Why the trial must stop at this measurement, if it must.
    pub fn fault(&self, state: [f64; 2], age: Duration) -> Option<String> {
        let s = &self.settings;
        if age.as_secs_f64() > s.stale_after {
            return Some(format!(
                "the measurement is {:.0} ms old (limit {:.0} ms)",
                age.as_secs_f64() * 1e3,
                s.stale_after * 1e3
            ));
        }
        if !(s.travel[0]..=s.travel[1]).contains(&state[0]) {
            return Some(format!("x = {:.3} m is outside the travel [{}, {}] m", state[0], s.travel[0], s.travel[1]));
        }
        if state[1].abs() > s.speed_limit {
            return Some(format!("ẋ = {:.2} m/s is beyond the speed limit {} m/s", state[1], s.speed_limit));
        }
        None
    }
}

/// The carriage of one task on a rig, as a `System`: the learning session runs it unchanged.
pub struct RigSystem {
    pub rig: Box<dyn Rig>,
    pub supervisor: Supervisor,
    pub task: String,
    pub dt: f64,
    pub trials: usize,
}

impl RigSystem {
    fn stop(&mut self, what: String) -> Error {
        self.rig.release();
        Error::Invalid { what: format!("trial {} of {} on the rig", self.trials, self.task), reason: what }
    }

    /// A fault of this measurement, or of the e-stop.
    fn check(&mut self, state: [f64; 2], age: Duration) -> Result<()> {
        if self.rig.stop_pressed() {
            return Err(self.stop("the e-stop is pressed".into()));
        }
        match self.supervisor.fault(state, age) {
            Some(why) => Err(self.stop(why)),
            None => Ok(()),
        }
    }

    /// Drives the carriage back to rest at x = 0 (a gentle PD controller at half the force
    /// limit): every trial starts where the model's start distribution says.
    fn home(&mut self) -> Result<()> {
        let s = self.supervisor.settings.clone();
        let started = Instant::now();
        let mut settled_since: Option<Instant> = None;
        loop {
            let (x, age) = self.rig.read()?;
            self.check(x, age)?;
            let at_rest = x[0].abs() <= s.home_tolerance[0] && x[1].abs() <= s.home_tolerance[1];
            settled_since = if at_rest { settled_since.or(Some(Instant::now())) } else { None };
            if settled_since.is_some_and(|t| t.elapsed() >= Duration::from_millis(300)) {
                return self.rig.command(0.0);
            }
            if started.elapsed().as_secs_f64() > s.home_timeout {
                return Err(self.stop(format!("not back at rest at 0 within {} s (x = {:.3} m)", s.home_timeout, x[0])));
            }
            let force = (-20.0 * x[0] - 12.0 * x[1])
                .clamp(-0.5 * self.supervisor.force_limit, 0.5 * self.supervisor.force_limit);
            self.rig.command(self.supervisor.clamp(force, x))?;
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl System for RigSystem {
    fn state_dim(&self) -> usize {
        2
    }
    fn control_dim(&self) -> usize {
        1
    }
    fn dt(&self) -> f64 {
        self.dt
    }
    /// Home, then one control period after another on the wall clock: read, check, ask the
    /// policy, clamp, command; home again. A period missed by more than half of itself, the
    /// e-stop, a supervisor's fault or a failed link stops the trial: the motor released, the
    /// periods that ended kept on disk (with `keep_incomplete_in`), the session told.
    fn run_trial(&mut self, controller: &mut dyn Controller, steps: usize, _rng: &mut StdRng) -> Result<Trajectory> {
        if self.supervisor.settings.prompt {
            eprintln!(
                "trial {} of {}: put {} on the carriage, clear the rail, then press Enter",
                self.trials, self.task, self.task
            );
            std::io::stdin().read_line(&mut String::new()).map_err(|e| self.stop(format!("no operator: {e}")))?;
        }
        let mut trial = Trajectory { states: vec![], controls: vec![], dt: self.dt };
        // Back to rest at the start after the periods too: a carriage left moving would coast
        // while the session fits its models.
        let ran = self.home().and_then(|()| self.periods(controller, steps, &mut trial)).and_then(|()| self.home());
        self.rig.release();
        self.trials += 1;
        match ran {
            Ok(()) => Ok(trial),
            Err(fault) if trial.states.is_empty() => Err(fault),
            Err(fault) => Err(self.keep_incomplete(&trial, fault)),
        }
    }
}

impl RigSystem {
    /// The trial's periods on wall-clock deadlines, into `trial` as they end.
    fn periods(&mut self, controller: &mut dyn Controller, steps: usize, trial: &mut Trajectory) -> Result<()> {
        let period = Duration::from_secs_f64(self.dt);
        let start = Instant::now();
        for k in 0..=steps {
            let deadline = start + period * k as u32;
            if let Some(wait) = deadline.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            } else if Instant::now() - deadline > period / 2 {
                return Err(self.stop(format!("control period {k} started {:?} late", Instant::now() - deadline)));
            }
            let (x, age) = self.rig.read()?;
            self.check(x, age)?;
            trial.states.push(x.to_vec());
            if k == steps {
                return Ok(());
            }
            let u = self.supervisor.clamp(controller.control(k, &DVector::from_column_slice(&x))[0], x);
            self.rig.command(u)?;
            trial.controls.push(vec![u]);
        }
        Ok(())
    }

    /// Writes the periods of a stopped trial, with why it stopped, to the first free
    /// `<keep_incomplete_in>/incomplete-<task>-NNN.json` (never over an earlier one, whatever
    /// session wrote it); returns the fault to report (with the file's failure added when it
    /// could not be written).
    fn keep_incomplete(&self, trial: &Trajectory, fault: Error) -> Error {
        let Some(dir) = &self.supervisor.settings.keep_incomplete_in else { return fault };
        let record = serde_json::json!({
            "task": self.task, "trial": self.trials - 1, "fault": fault.to_string(), "trajectory": trial,
        });
        let stem = mtpilco::core::learn::task::file_safe(&self.task);
        let name = |n: usize| dir.join(format!("incomplete-{stem}-{n:03}.json"));
        let path = (0..).map(name).find(|p| !p.exists()).expect("a free name");
        let written = std::fs::create_dir_all(dir)
            .map_err(|e| Error::Invalid { what: dir.display().to_string(), reason: e.to_string() })
            .and_then(|()| mtpilco::core::output::persist::write_durably(&path, record.to_string().as_bytes()));
        match written {
            Ok(()) => fault,
            Err(e) => Error::Invalid { what: fault.to_string(), reason: format!("and its periods were not kept: {e}") },
        }
    }
}
// ANCHOR_END: rig

// ANCHOR: simulated
/// A rig that is the carriage's physics advanced to the wall clock at every access, in 1 ms
/// steps with the force held: it lets the real-time code run on a desk.
pub struct SimulatedRig {
    pub mass: f64,
    pub friction: f64,
    pub sensor_sd: [f64; 2],
    pub state: [f64; 2],
    pub force: f64,
    pub last: Option<Instant>,
    pub noise: StdRng,
}

impl SimulatedRig {
    fn advance(&mut self) {
        let now = Instant::now();
        let last = *self.last.get_or_insert(now);
        let steps = ((now - last).as_secs_f64() / 1e-3) as u64;
        for _ in 0..steps {
            self.state[1] += 1e-3 * (self.force - self.friction * self.state[1]) / self.mass;
            self.state[0] += 1e-3 * self.state[1];
        }
        self.last = Some(last + Duration::from_millis(steps));
    }
}

impl Rig for SimulatedRig {
    fn read(&mut self) -> Result<([f64; 2], Duration)> {
        self.advance();
        let [sx, sv] = self.sensor_sd;
        let noise = |rng: &mut StdRng, sd: f64| sd * mtpilco::core::system::standard_normal(rng);
        let x = [self.state[0] + noise(&mut self.noise, sx), self.state[1] + noise(&mut self.noise, sv)];
        Ok((x, Duration::ZERO))
    }
    fn command(&mut self, force: f64) -> Result<()> {
        self.advance();
        self.force = force;
        Ok(())
    }
    fn release(&mut self) {
        self.advance();
        self.force = 0.0;
    }
    fn stop_pressed(&mut self) -> bool {
        false
    }
}
// ANCHOR_END: simulated

#[cfg(test)]
mod tests {
    use super::*;

    fn supervisor() -> Supervisor {
        let settings = RigSettings {
            travel: [-0.2, 0.8],
            speed_limit: 2.0,
            stale_after: 0.05,
            home_tolerance: [0.01, 0.05],
            home_timeout: 5.0,
            prompt: false,
            keep_incomplete_in: None,
        };
        Supervisor { force_limit: 5.0, mass: 1.0, period: 0.1, settings }
    }

    #[test]
    fn the_motor_gets_a_force_within_its_limits_whatever_is_asked() {
        let s = supervisor();
        let mid = [0.3, 0.0];
        assert_eq!(s.clamp(1e9, mid), 5.0);
        assert_eq!(s.clamp(-7.0, mid), -5.0);
        assert_eq!(s.clamp(f64::NAN, mid), 0.0);
        assert_eq!(s.clamp(2.5, mid), 2.5);
    }

    #[test]
    fn the_supervisor_brakes_before_an_end_of_the_rail() {
        let s = supervisor();
        // 1 m/s toward the far end, 5 m/s²: 0.125 m in one more period at full push, 0.225 m
        // to stop from 1.5 m/s, 2 cm more: braking starts 0.37 m before the end.
        assert_eq!(s.clamp(5.0, [0.44, 1.0]), -5.0);
        assert_eq!(s.clamp(5.0, [0.42, 1.0]), 5.0);
        assert_eq!(s.clamp(-5.0, [0.44, -1.0]), -5.0, "moving away from the end: as asked");
        assert_eq!(s.clamp(0.0, [0.0, -1.0]), 5.0);
    }

    #[test]
    fn no_push_takes_the_speed_toward_its_limit() {
        let s = supervisor();
        // 2 m/s limit: at 1.4 m/s a full push adds 0.5 m/s in a period, past 1.8 m/s.
        assert_eq!(s.clamp(5.0, [0.0, 1.4]), 0.0);
        assert_eq!(s.clamp(2.0, [0.0, 1.4]), 2.0, "1.6 m/s at most: allowed");
        assert_eq!(s.clamp(-5.0, [0.0, 1.4]), -5.0, "slowing down is always allowed");
    }

    /// A rig whose e-stop is pressed from its `after`-th read on; `force` is the force the
    /// motor holds, for the test to see.
    struct PressedAfter {
        rig: SimulatedRig,
        reads: usize,
        after: usize,
        force: std::sync::Arc<std::sync::Mutex<f64>>,
    }

    impl Rig for PressedAfter {
        fn read(&mut self) -> Result<([f64; 2], Duration)> {
            self.reads += 1;
            self.rig.read()
        }
        fn command(&mut self, force: f64) -> Result<()> {
            *self.force.lock().unwrap() = force;
            self.rig.command(force)
        }
        fn release(&mut self) {
            *self.force.lock().unwrap() = 0.0;
            self.rig.release()
        }
        fn stop_pressed(&mut self) -> bool {
            self.reads >= self.after
        }
    }

    #[test]
    fn a_stopped_trial_releases_the_motor_and_keeps_its_periods_beside_earlier_ones() {
        use rand::SeedableRng;
        let dir = std::env::temp_dir().join(format!("carriage-rig-incomplete-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("incomplete-1_kg-000.json"), "an earlier session's").unwrap();
        let mut supervisor = supervisor();
        supervisor.settings.keep_incomplete_in = Some(dir.clone());
        let simulated = SimulatedRig {
            mass: 1.0,
            friction: 1.0,
            sensor_sd: [0.0, 0.0],
            state: [0.0, 0.0],
            force: 0.0,
            last: None,
            noise: StdRng::seed_from_u64(1),
        };
        // Homing at rest takes 16 reads (300 ms at 20 ms); the e-stop comes 5 periods in.
        let force = std::sync::Arc::new(std::sync::Mutex::new(0.0));
        let rig = PressedAfter { rig: simulated, reads: 0, after: 16 + 5, force: force.clone() };
        let mut system = RigSystem { rig: Box::new(rig), supervisor, task: "1 kg".into(), dt: 0.02, trials: 0 };
        let mut push = |_: usize, _: &DVector<f64>| DVector::from_element(1, 1.0);
        let err = system.run_trial(&mut push, 30, &mut StdRng::seed_from_u64(0)).unwrap_err().to_string();
        assert!(err.contains("e-stop"), "{err}");
        assert_eq!(*force.lock().unwrap(), 0.0, "the motor released");
        let earlier = std::fs::read_to_string(dir.join("incomplete-1_kg-000.json")).unwrap();
        assert_eq!(earlier, "an earlier session's");
        let text = std::fs::read_to_string(dir.join("incomplete-1_kg-001.json")).unwrap();
        let record: serde_json::Value = serde_json::from_str(&text).unwrap();
        let states = record["trajectory"]["states"].as_array().unwrap().len();
        assert!((1..31).contains(&states), "{states} states kept");
        assert!(record["fault"].as_str().unwrap().contains("e-stop"));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn leaving_the_travel_going_too_fast_or_a_stale_reading_stop_the_trial() {
        let s = supervisor();
        assert!(s.fault([0.3, 0.5], Duration::ZERO).is_none());
        assert!(s.fault([0.9, 0.0], Duration::ZERO).unwrap().contains("travel"));
        assert!(s.fault([0.0, -2.5], Duration::ZERO).unwrap().contains("speed"));
        assert!(s.fault([0.0, 0.0], Duration::from_millis(80)).unwrap().contains("old"));
    }
}
