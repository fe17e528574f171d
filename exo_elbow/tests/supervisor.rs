//! The host safety supervisor: no policy output leaves the cap or the slew limit, garbage and
//! stalls stop the muscle, a fault holds until clear + self-test + arm, and every fault class
//! gets its reaction within its deadline.

use mtpilco_exo_elbow::safety::supervisor::{
    ArmPermit, Fault, LinkHealth, PolicyTarget, Refusal, SafetySupervisor, SensorReading, SupervisorState, TickInput,
    Verdict,
};
use mtpilco_exo_elbow::trial::TICK_EMG_CAPACITY;
use mtpilco_exo_elbow::trial::limits::SafetyLimits;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

const DT: f64 = 0.02;
const CONFIG_CRC: u32 = 0xABCD_0123;

/// A supervisor in front of a first-order valve (τ 0.1 s), ticked at 50 Hz with healthy
/// sensors unless a test spoils them.
struct Bench {
    sup: SafetySupervisor,
    now: f64,
    pressure: f64,
    angle: f64,
    policy: Option<PolicyTarget>,
}

impl Bench {
    fn armed() -> Self {
        let mut sup = SafetySupervisor::new(SafetyLimits::default().lowered(0.8).unwrap(), 250.0);
        sup.configured(CONFIG_CRC);
        let mut b = Bench { sup, now: 0.0, pressure: 0.0, angle: 1.0, policy: None };
        b.arm();
        b
    }

    fn permit(&self) -> ArmPermit {
        ArmPermit { passed: true, config_crc: CONFIG_CRC, epoch: self.sup.epoch() }
    }

    fn arm(&mut self) {
        let permit = self.permit();
        self.sup.activate(&permit).unwrap();
    }

    fn healthy(&self, tick: u64) -> SensorReading {
        // EMG that looks like a muscle: a deterministic pseudo-random sequence.
        let mut emg = [[0.0; 2]; TICK_EMG_CAPACITY];
        for (k, s) in emg.iter_mut().take(5).enumerate() {
            let x = ((tick * 5 + k as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 11) as f64 / (1u64 << 53) as f64;
            *s = [0.2 * (x - 0.5), 0.1 * (0.5 - x)];
        }
        SensorReading {
            received_at: self.now - 0.004,
            // A held arm still trembles by a few hundredths of a degree.
            angle: self.angle + 0.0005 * (tick as f64).sin(),
            velocity: 0.0,
            p_measured: self.pressure,
            device_faults: 0,
            emg,
            emg_count: 5,
        }
    }

    /// One tick with the policy asking for `wish` (None: no new action), after `spoil` has
    /// changed the input.
    fn tick_with(&mut self, wish: Option<f64>, spoil: impl FnOnce(&mut TickInput)) -> Verdict {
        self.now += DT;
        if let Some(w) = wish {
            self.policy = Some(PolicyTarget { mpa: w, at: self.now });
        }
        let tick = (self.now / DT).round() as u64;
        let mut input = TickInput {
            now: self.now,
            policy: self.policy,
            sensors: Some(self.healthy(tick)),
            link: LinkHealth::default(),
            late: false,
        };
        spoil(&mut input);
        let v = self.sup.tick(&input);
        let target = v.command.mpa();
        self.pressure = target + (self.pressure - target) * (-DT / 0.1f64).exp();
        v
    }

    fn tick(&mut self, wish: Option<f64>) -> Verdict {
        self.tick_with(wish, |_| {})
    }

    /// Ticks until the supervisor latches, returning the ticks it took; asserts the pressure
    /// never rises on the way.
    fn until_latched(&mut self, max_ticks: usize, spoil: impl Fn(&mut TickInput)) -> usize {
        let mut last = f64::INFINITY;
        for k in 1..=max_ticks {
            let v = self.tick_with(None, &spoil);
            assert!(v.command.mpa() <= last + 1e-12, "pressure rose while stopping");
            last = v.command.mpa();
            if v.state == SupervisorState::FaultLatched {
                assert_eq!(v.command.mpa(), 0.0);
                assert!(v.command.vent());
                return k;
            }
        }
        panic!("not latched within {max_ticks} ticks");
    }

    /// Raises the pressure to `p` and holds it long enough for the valve to follow.
    fn pressurise(&mut self, p: f64) {
        for _ in 0..50 {
            let v = self.tick(Some(p));
            assert_eq!(v.state, SupervisorState::Active, "{:?}", v.fault);
        }
    }
}

#[test]
fn no_policy_output_leaves_the_cap_or_the_slew_limit_and_garbage_latches_until_rearmed() {
    let mut rng = StdRng::seed_from_u64(17);
    let mut b = Bench::armed();
    let limits = *b.sup.limits();
    let (cap, step) = (limits.pressure_cap, limits.slew * DT);
    let mut last = 0.0;
    let (mut faults, mut rearms, mut clamped) = (0, 0, 0);
    for _ in 0..100_000 {
        let wish = match rng.random_range(0..100) {
            0 | 1 => f64::NAN,
            2 => f64::INFINITY,
            3 => f64::NEG_INFINITY,
            4 | 5 => rng.random_range(-1e12..1e12),
            6..=15 => -rng.random::<f64>(),
            16..=30 => cap + rng.random::<f64>(),
            _ => rng.random_range(0.0..cap),
        };
        let garbage = !wish.is_finite() || wish.abs() > 10.0 * cap;
        let was_active = b.sup.state() == SupervisorState::Active;
        let v = b.tick(Some(wish));
        let p = v.command.mpa();
        assert!((0.0..=cap).contains(&p), "{wish} → {p}");
        assert!(p - last <= step + 1e-9, "rose {} in one tick", p - last);
        clamped += v.clamped as u32;
        if garbage && was_active {
            assert!(matches!(v.fault, Some(Fault::PolicyOutput { .. })), "{wish}: {:?}", v.fault);
            faults += 1;
            // Down at the stop rate, latched, and no pressure until clear + self-test + arm.
            b.until_latched(100, |_| {});
            let stale = ArmPermit { passed: true, config_crc: CONFIG_CRC, epoch: b.sup.epoch() - 1 };
            assert_eq!(b.sup.activate(&b.permit()), Err(Refusal::FaultLatched));
            for _ in 0..5 {
                assert_eq!(b.tick(Some(0.5)).command.mpa(), 0.0);
            }
            assert!(b.sup.clear());
            assert_eq!(b.sup.activate(&stale), Err(Refusal::SelfTestStale));
            assert_eq!(b.tick(Some(0.5)).command.mpa(), 0.0, "pressure after clear without arming");
            b.arm();
            rearms += 1;
            let first = b.tick(Some(0.8)).command.mpa();
            assert!(first <= step + 1e-9, "first target after re-arm {first} is not within the ramp from 0");
            last = first;
            continue;
        }
        last = p;
    }
    eprintln!(
        "100000 policy outputs: {faults} garbage faults (each latched and re-armed: {rearms}), {clamped} clamped"
    );
    assert!(faults > 1000 && clamped > 10_000, "the draw exercised garbage and clamping");
}

#[test]
fn a_policy_stall_ramps_to_zero_within_one_second_monotonically() {
    for start in [0.8, 0.5, 0.1] {
        let mut b = Bench::armed();
        b.pressurise(start);
        let last_action = b.now;
        let mut prev = b.sup.tick(&TickInput {
            now: b.now,
            policy: b.policy,
            sensors: Some(b.healthy(0)),
            link: LinkHealth::default(),
            late: false,
        });
        let mut at_zero = None;
        while b.now - last_action < 2.0 {
            let v = b.tick(None);
            assert!(v.command.mpa() <= prev.command.mpa() + 1e-12, "not monotone");
            if let Some(f) = &v.fault {
                assert!(matches!(f, Fault::PolicyStall { .. }), "{f}");
            }
            if v.command.mpa() == 0.0 && at_zero.is_none() {
                at_zero = Some(b.now - last_action);
            }
            prev = v;
        }
        let t = at_zero.expect("never reached 0");
        assert!(t <= 1.0 + 1e-9, "from {start} MPa: 0 after {t:.2} s");
        assert_eq!(b.sup.state(), SupervisorState::FaultLatched);
    }
}

#[test]
fn activation_is_refused_without_config_or_a_passed_current_self_test() {
    let mut sup = SafetySupervisor::new(SafetyLimits::default(), 250.0);
    let permit = ArmPermit { passed: true, config_crc: CONFIG_CRC, epoch: 0 };
    assert_eq!(sup.activate(&permit), Err(Refusal::NotConfigured));
    sup.configured(CONFIG_CRC);
    assert_eq!(sup.activate(&ArmPermit { passed: false, ..permit.clone() }), Err(Refusal::SelfTestFailed));
    assert_eq!(sup.activate(&ArmPermit { config_crc: 1, ..permit.clone() }), Err(Refusal::ConfigChanged));
    assert_eq!(sup.activate(&ArmPermit { epoch: 3, ..permit.clone() }), Err(Refusal::SelfTestStale));
    assert_eq!(sup.activate(&permit), Ok(()));
}

#[test]
fn limits_may_be_lowered_never_raised() {
    let over = SafetyLimits { pressure_cap: 0.81, ..SafetyLimits::default() };
    let e = over.lowered(0.8).unwrap_err();
    assert_eq!(e.field, "pressure_cap");
    assert!(e.to_string().contains("never raised"), "{e}");
    for (field, limits) in [
        ("slew", SafetyLimits { slew: 9.0, ..SafetyLimits::default() }),
        ("policy_timeout", SafetyLimits { policy_timeout: 0.6, ..SafetyLimits::default() }),
        ("sensor_max_age", SafetyLimits { sensor_max_age: 0.1, ..SafetyLimits::default() }),
        ("stop_rate", SafetyLimits { stop_rate: 0.5, ..SafetyLimits::default() }),
        ("rom_max", SafetyLimits { rom_max: 3.0, ..SafetyLimits::default() }),
        ("max_velocity", SafetyLimits { max_velocity: f64::NAN, ..SafetyLimits::default() }),
        ("late_ticks", SafetyLimits { late_ticks: 4, ..SafetyLimits::default() }),
    ] {
        assert_eq!(limits.lowered(0.8).unwrap_err().field, field);
    }
    // The muscle's rating and a lower configured cap both bind.
    assert_eq!(SafetyLimits::default().lowered(0.6).unwrap().pressure_cap, 0.6);
    let low = SafetyLimits { pressure_cap: 0.4, ..SafetyLimits::default() };
    assert_eq!(low.lowered(0.6).unwrap().pressure_cap, 0.4);
}

/// A soft fault: detected within `detect` ticks, then a monotone ramp to a latched vent.
fn soft(spoil: impl Fn(&mut TickInput) + Copy, detect: usize, what: fn(&Fault) -> bool) {
    let mut b = Bench::armed();
    b.pressurise(0.5);
    let mut detected = None;
    for k in 1..=detect {
        let v = b.tick_with(Some(0.5), spoil);
        if let Some(f) = v.fault {
            assert!(what(&f), "unexpected fault {f}");
            assert_eq!(v.state, SupervisorState::Stopping, "{f} is a soft fault");
            detected = Some(k);
            break;
        }
    }
    let k = detected.unwrap_or_else(|| panic!("not detected within {detect} ticks"));
    let ramp = b.until_latched(40, spoil);
    assert!(ramp <= 13, "0.5 MPa vented after {ramp} ticks at 2 MPa/s");
    eprintln!("soft fault detected at tick {k}, vented {ramp} ticks later");
}

/// A hard fault: vented and latched at the tick that sees it.
fn hard(spoil: impl Fn(&mut TickInput) + Copy, what: fn(&Fault) -> bool) {
    let mut b = Bench::armed();
    b.pressurise(0.5);
    let v = b.tick_with(Some(0.5), spoil);
    let f = v.fault.expect("detected at once");
    assert!(what(&f), "unexpected fault {f}");
    assert_eq!(v.state, SupervisorState::FaultLatched);
    assert!(v.command.vent() && v.command.mpa() == 0.0);
}

#[test]
fn every_fault_class_gets_its_reaction_within_its_deadline() {
    // Stale sensors: a batch 61 ms old at a decision (deadline: that tick).
    soft(|i| i.sensors.as_mut().unwrap().received_at = i.now - 0.061, 1, |f| matches!(f, Fault::StaleSensors { .. }));
    // No sensors at all.
    soft(|i| i.sensors = None, 1, |f| matches!(f, Fault::StaleSensors { .. }));
    // Lossy: 6 batches lost over the last second.
    soft(|i| i.link.lost_last_second = 6, 1, |f| matches!(f, Fault::LossySensors { lost: 6 }));
    // Excess velocity while pressurised.
    soft(|i| i.sensors.as_mut().unwrap().velocity = 15.5, 1, |f| matches!(f, Fault::Velocity { .. }));
    // Three late ticks in a row (deadline: the third).
    soft(|i| i.late = true, 3, |f| matches!(f, Fault::LateTicks { count: 3 }));
    // Leak: the measured pressure stays 0.2 MPa under the expected one for > 0.3 s.
    soft(
        |i| {
            let s = i.sensors.as_mut().unwrap();
            s.p_measured = (s.p_measured - 0.2).max(0.0);
        },
        17,
        |f| matches!(f, Fault::PressureMismatch { .. }),
    );
    // Encoder stuck while the pressure moves (0.5 s), spotted by a valve that follows.
    soft(
        |i| {
            let s = i.sensors.as_mut().unwrap();
            s.angle = 1.0;
            s.p_measured = 0.5 + 0.3 * ((i.now * 5.0).sin());
        },
        40,
        |f| matches!(f, Fault::Encoder { .. } | Fault::PressureMismatch { .. }),
    );
    // EMG flat line for 0.5 s.
    soft(
        |i| {
            let s = i.sensors.as_mut().unwrap();
            s.emg.iter_mut().for_each(|e| e[0] = 0.0);
        },
        26,
        |f| matches!(f, Fault::Emg { channel: 0, .. }),
    );
    // Garbage policy output.
    soft(|i| i.policy.as_mut().unwrap().mpa = f64::NAN, 1, |f| matches!(f, Fault::PolicyOutput { .. }));

    hard(|i| i.link.lost = Some("EOF on /dev/ttyACM0".into()), |f| matches!(f, Fault::LinkLost { .. }));
    hard(|i| i.sensors.as_mut().unwrap().angle = 2.7, |f| matches!(f, Fault::RangeOfMotion { .. }));
    hard(|i| i.sensors.as_mut().unwrap().angle = -0.3, |f| matches!(f, Fault::RangeOfMotion { .. }));
    hard(|i| i.sensors.as_mut().unwrap().p_measured = 0.86, |f| matches!(f, Fault::RegulatorFailure { .. }));
    hard(|i| i.sensors.as_mut().unwrap().device_faults = 1, |f| matches!(f, Fault::Device { bits: 1 }));
}

#[test]
fn an_encoder_jump_stops_and_the_range_of_motion_tapers_the_pressure() {
    let mut b = Bench::armed();
    b.pressurise(0.5);
    b.angle = 1.6;
    let v = b.tick(Some(0.5));
    assert!(matches!(v.fault, Some(Fault::Encoder { .. })), "{:?}", v.fault);

    let mut b = Bench::armed();
    let limits = *b.sup.limits();
    b.angle = limits.rom_max - limits.rom_taper / 4.0;
    for _ in 0..50 {
        b.tick(Some(0.8));
    }
    let p = b.tick(Some(0.8)).command.mpa();
    assert!((p - 0.2).abs() < 0.01, "a quarter of the taper left: {p}");
}

#[test]
fn a_stuck_pressure_reading_stops_once_the_expected_pressure_moves() {
    let mut b = Bench::armed();
    b.pressurise(0.5);
    let frozen = |i: &mut TickInput| i.sensors.as_mut().unwrap().p_measured = 0.5;
    // A held pressure reads the same tick after tick: nothing wrong with that.
    for _ in 0..50 {
        let v = b.tick_with(Some(0.5), frozen);
        assert!(v.fault.is_none(), "{:?}", v.fault);
    }
    // The wish drops to 0.3: once the expected pressure has left the reading by 0.1 MPa, a
    // reading that has not moved for 0.3 s is a stuck sensor.
    let detected = (1..=40).find_map(|k| b.tick_with(Some(0.3), frozen).fault.map(|f| (k, f)));
    let (k, f) = detected.expect("a stuck pressure reading is seen");
    assert!(matches!(f, Fault::PressureSensor { .. }), "{f}");
    assert!(k <= 10, "seen at tick {k}");
    eprintln!("stuck pressure reading: {f}, at tick {k}");
    assert!(b.until_latched(40, frozen) <= 13);
}
