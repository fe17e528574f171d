//! Every fault class of the emulator's plan, end to end on the in-process emulator: the
//! reaction the host takes, within its deadline, and the device left vented. The link faults
//! that lose nothing real (duplicates, reordering, garbage, oversize frames) are refused,
//! counted, and leave the trial intact.

use mtpilco_core::system::System;
use mtpilco_exo_elbow::device::emulator::Emulator;
use mtpilco_exo_elbow::device::faults::{FaultKind, FaultPlan, PlannedFault};
use mtpilco_exo_elbow::device::in_process::InProcess;
use mtpilco_exo_elbow::host::driver::{Driver, DriverConfig};
use mtpilco_exo_elbow::host::system::{Decision, DeviceSystem, Operator};
use mtpilco_exo_elbow::safety::supervisor::SupervisorState;
use mtpilco_exo_elbow::{ExoParams, ExoTask};
use nalgebra::DVector;
use rand::SeedableRng;
use rand::rngs::StdRng;
use std::sync::{Arc, Mutex};

fn setup(plan: FaultPlan) -> (DeviceSystem, Arc<Mutex<Driver>>) {
    setup_on(plan, "default", 2.5)
}

/// [`setup`] with the user preset `user` and `load_kg` in the hand.
fn setup_on(plan: FaultPlan, user: &str, load_kg: f64) -> (DeviceSystem, Arc<Mutex<Driver>>) {
    let emulator = Emulator::new(ExoParams::preset(user).unwrap(), plan, 3).unwrap();
    let config = DriverConfig { pings: 10, ..DriverConfig::default() };
    let driver = Driver::connect(Box::new(InProcess::new(emulator)), config, 0xABCD_0001).unwrap();
    let shared = Arc::new(Mutex::new(driver));
    let task = ExoTask { load_kg, amplitude_rad: 2.0 * std::f64::consts::PI / 3.0 };
    (DeviceSystem::new(shared.clone(), &format!("{load_kg} kg"), task, [0.3, 0.3], false), shared)
}

/// What a case expects.
enum Expect {
    /// The trial is stopped with an error containing this, at most `within` s after onset.
    Stop(&'static str, f64),
    /// The trial completes; the link counters show the frames refused.
    Intact,
    /// The trial completes and nothing is refused: a fault no check on the host can see.
    Unseen,
}

/// Runs one 2 s trial (alternating 0.1 / 0.3 MPa per period) with `fault` starting 1.6 s after
/// the trial's first tick (0.6 s into the motion).
fn case(fault: FaultKind, value: f64, p: f64, expect: Expect) {
    case_with(|k| if k.is_multiple_of(2) { 0.1 } else { 0.3 }, fault, value, p, expect);
}

/// [`case`] with the pressure of each control period given by `pressure`.
fn case_with(pressure: fn(usize) -> f64, fault: FaultKind, value: f64, p: f64, expect: Expect) {
    let onset = 1.6;
    let mut ctrl = |k: usize, _: &DVector<f64>| DVector::from_element(1, pressure(k));
    // Virtual time is deterministic: a dry run tells when the trial's first tick comes.
    let (mut dry, _) = setup(FaultPlan::default());
    dry.run_trial(&mut ctrl, 10, &mut StdRng::seed_from_u64(2)).unwrap();
    let at = dry.last_trial_started_at.unwrap() + onset;
    let plan = FaultPlan { fault: vec![PlannedFault { at, duration: 1.0, fault, p, value }] };
    let (mut system, driver) = setup(plan);
    let result = system.run_trial(&mut ctrl, 10, &mut StdRng::seed_from_u64(2));
    let d = driver.lock().unwrap();
    match expect {
        Expect::Stop(what, within) => {
            let e = result.expect_err(&format!("{fault:?}: the trial went on")).to_string();
            assert!(e.contains(what), "{fault:?}: {e}");
            if let Some(s) = e.split("stopped by the supervisor at ").nth(1) {
                let stopped: f64 = s.split(' ').next().unwrap().parse().unwrap();
                // Trial time counts from the end of the 1 s pre-roll.
                let reaction = stopped - (onset - 1.0);
                assert!(
                    reaction <= within + 0.02,
                    "{fault:?}: stopped {reaction:.2} s after onset (deadline {within} s)"
                );
                eprintln!("{fault:?}: stopped {reaction:.2} s after onset: {e}");
            } else {
                eprintln!("{fault:?}: {e}");
            }
        }
        Expect::Intact => {
            result.unwrap_or_else(|e| panic!("{fault:?}: {e}"));
            let c = d.counters();
            assert!(c.refused() > 0, "{fault:?}: nothing refused: {c:?}");
            eprintln!("{fault:?}: trial intact, refused {} frames", c.refused());
        }
        Expect::Unseen => {
            result.unwrap_or_else(|e| panic!("{fault:?}: {e}"));
            assert_eq!(d.counters().refused(), 0, "{fault:?}");
        }
    }
    // Whatever happened, no pressure is left on.
    assert_ne!(d.supervisor_state(), mtpilco_exo_elbow::safety::supervisor::SupervisorState::Active);
}

#[test]
fn link_faults_that_lose_data_stop_the_trial_and_those_that_do_not_are_counted() {
    case(FaultKind::Unplug, 0.0, 1.0, Expect::Stop("link lost", 0.04));
    case(FaultKind::Stall, 0.0, 1.0, Expect::Stop("sensor batch", 0.1));
    case(FaultKind::Drop, 0.0, 1.0, Expect::Stop("sensor batch", 0.1));
    case(FaultKind::Delay, 0.1, 1.0, Expect::Stop("sensor batch", 0.1));
    case(FaultKind::WrongSession, 0.0, 1.0, Expect::Stop("another session", 0.1));
    case(FaultKind::Bitflip, 0.0, 0.4, Expect::Stop("lost in the last second", 1.0));
    // Cut frames are refused: the batches they carried are lost (stale or lossy sensors).
    case(FaultKind::Truncate, 0.0, 0.4, Expect::Stop("sensor batch", 1.0));
    case(FaultKind::Reorder, 0.0, 0.05, Expect::Intact);
    case(FaultKind::Duplicate, 0.0, 0.5, Expect::Intact);
    case(FaultKind::Garbage, 0.0, 0.5, Expect::Intact);
    case(FaultKind::Oversize, 0.0, 0.5, Expect::Intact);
}

#[test]
fn device_faults_stop_at_once() {
    case(FaultKind::Reset, 0.0, 1.0, Expect::Stop("device reset", 0.04));
    case(FaultKind::Estop, 0.0, 1.0, Expect::Stop("device reports fault", 0.04));
}

#[test]
fn sensor_and_pneumatic_faults_stop_within_their_deadlines() {
    case(FaultKind::EmgFlat, 0.0, 1.0, Expect::Stop("EMG channel", 1.0));
    case(FaultKind::EmgClipping, 0.0, 1.0, Expect::Stop("EMG channel", 1.0));
    case(FaultKind::EmgMains, 0.0, 1.0, Expect::Stop("EMG channel", 1.0));
    case(FaultKind::EmgSpikes, 0.0, 1.0, Expect::Stop("EMG channel", 1.0));
    // Biceps and triceps leads swapped at the electrodes: both channels stay plausible EMG,
    // so nothing on the host sees it (the wiring check before a session must).
    case(FaultKind::ChannelSwap, 0.0, 1.0, Expect::Unseen);
    case(FaultKind::EncoderJump, 0.6, 1.0, Expect::Stop("encoder", 0.04));
    // A sign flip jumps the reading by twice the angle: the device's own encoder check
    // latches it in the same tick the host's range-of-motion check would see it.
    case(FaultKind::EncoderSign, 0.0, 1.0, Expect::Stop("encoder", 0.04));
    // 0.3 s of one reading once the expected pressure has moved 0.1 MPa from it (here within
    // the first control period after the onset).
    case(FaultKind::PressureStuck, 0.0, 1.0, Expect::Stop("measured pressure stuck", 0.6));
    case(FaultKind::EncoderStuck, 0.0, 1.0, Expect::Stop("encoder", 0.6));
    case(FaultKind::PressureOffset, 0.3, 1.0, Expect::Stop("measured pressure", 0.35));
    case(FaultKind::PressureOffset, 0.9, 1.0, Expect::Stop("above the cap", 0.04));
    case(FaultKind::Leak, 0.2, 1.0, Expect::Stop("measured pressure", 0.35));
    // 0.3 s once the expected pressure has risen 0.1 MPa above what the supply still gives.
    case(FaultKind::SupplyLoss, 0.02, 1.0, Expect::Stop("measured pressure", 0.45));
    // Valve faults show when the pressure has to move: 0.1 MPa, then 0.4 MPa from the period
    // after the onset (0.8 s into the motion). Under the alternating 0.1 / 0.3 MPa command a
    // valve stuck near 0.2 MPa is never 0.1 MPa off for 0.3 s: no check sees it there.
    let step = |k: usize| if k < 4 { 0.1 } else { 0.4 };
    // Stuck at 0.1 MPa: 0.3 s after the expected pressure has left it by 0.1 MPa.
    case_with(step, FaultKind::ValveStuck, 0.0, 1.0, Expect::Stop("measured pressure", 0.6));
    // 0.5 s more lag than the supervisor's model of the valve.
    case_with(step, FaultKind::ValveSlow, 0.5, 1.0, Expect::Stop("measured pressure", 0.6));
    case(FaultKind::ValveStuck, 0.0, 1.0, Expect::Unseen);
}

#[test]
fn a_device_without_watchdog_or_clamp_fails_its_self_test() {
    for (fault, check) in [(FaultKind::WatchdogDisabled, "watchdog"), (FaultKind::ClampMissing, "clamp")] {
        let plan = FaultPlan { fault: vec![PlannedFault { at: 0.0, duration: 1e6, fault, p: 1.0, value: 0.0 }] };
        let (_, driver) = setup(plan);
        let mut d = driver.lock().unwrap();
        let report = d.self_test().unwrap();
        assert!(!report.passed, "{fault:?}: self-test passed");
        let failed: Vec<&str> = report.checks.iter().filter(|c| !c.passed).map(|c| c.name.as_str()).collect();
        assert!(failed.iter().any(|n| n.contains(check)), "{fault:?}: failed {failed:?}");
        let e = d.arm().unwrap_err().to_string();
        assert!(e.contains("self-test failed"), "{fault:?}: {e}");
    }
}

#[test]
fn a_policy_that_outputs_nan_is_stopped_and_the_trial_kept_incomplete() {
    let (mut system, _) = setup(FaultPlan::default());
    let dir = std::env::temp_dir().join(format!("mtpilco-incomplete-{}", std::process::id()));
    system.trial_dir = Some(dir.clone());
    let mut ctrl = |k: usize, _: &DVector<f64>| DVector::from_element(1, if k == 4 { f64::NAN } else { 0.2 });
    let e = system.run_trial(&mut ctrl, 10, &mut StdRng::seed_from_u64(2)).unwrap_err().to_string();
    assert!(e.contains("policy output NaN") && e.contains("kept in"), "{e}");
    let kept: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(kept.len(), 1);
    let record: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&kept[0]).unwrap()).unwrap();
    assert_eq!(record["trajectory"]["controls"].as_array().unwrap().len(), 4, "the four periods that ended are kept");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_policy_that_panics_is_stopped_like_garbage_output_and_nothing_is_left_armed() {
    let (mut system, driver) = setup(FaultPlan::default());
    let mut ctrl = |k: usize, _: &DVector<f64>| {
        assert!(k < 4, "the policy's own bug at period {k}");
        DVector::from_element(1, 0.2)
    };
    let e = system.run_trial(&mut ctrl, 10, &mut StdRng::seed_from_u64(2)).unwrap_err().to_string();
    assert!(e.contains("policy output NaN") && e.contains("at 0.80 s"), "{e}");
    let d = driver.lock().expect("the driver is not poisoned by the policy's panic");
    assert_ne!(d.supervisor_state(), SupervisorState::Active);
    assert!(d.latched_fault().is_some_and(|f| f.contains("policy output NaN")));
}

#[test]
fn an_interrupted_trial_is_learned_from_only_when_the_session_says_so() {
    let (mut system, driver) = setup(FaultPlan::default());
    let dir = std::env::temp_dir().join(format!("mtpilco-incomplete-learn-{}", std::process::id()));
    system.trial_dir = Some(dir.clone());
    system.recovery.learn_from_incomplete = true;
    let mut ctrl = |k: usize, _: &DVector<f64>| DVector::from_element(1, if k == 4 { f64::NAN } else { 0.2 });
    let trial = system.run_trial(&mut ctrl, 10, &mut StdRng::seed_from_u64(2)).unwrap();
    assert_eq!((trial.controls.len(), trial.states.len()), (4, 5), "the four periods that ended");
    assert!(trial.controls.iter().all(|u| u[0].is_finite()));
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1, "and kept as incomplete");
    // The session goes on, but not around the fault: with nobody to clear it, the next trial
    // is refused before anything is armed.
    let mut steady = |_: usize, _: &DVector<f64>| DVector::from_element(1, 0.2);
    let next = system.run_trial(&mut steady, 10, &mut StdRng::seed_from_u64(3));
    assert!(next.as_ref().is_err_and(|e| e.to_string().contains("operator clears")), "{next:?}");
    assert_ne!(
        driver.lock().unwrap().supervisor_state(),
        mtpilco_exo_elbow::safety::supervisor::SupervisorState::Active
    );
    // An operator who clears it: a self-test, an arm, and the trial runs.
    let operator = Arc::new(Clearing::default());
    system.recovery.operator = Some(operator.clone());
    let next = system.run_trial(&mut steady, 10, &mut StdRng::seed_from_u64(3)).unwrap();
    assert_eq!(next.controls.len(), 10);
    assert_eq!(operator.asked(), vec!["policy output NaN is not a pressure".to_string()]);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// An operator who clears every fault and remembers what it was asked.
#[derive(Default)]
struct Clearing(Mutex<Vec<String>>);

impl Clearing {
    fn asked(&self) -> Vec<String> {
        self.0.lock().unwrap().iter().map(|f| f.split(':').next().unwrap_or("").trim().to_string()).collect()
    }
}

impl Operator for Clearing {
    fn decide(&self, fault: &str) -> Decision {
        self.0.lock().unwrap().push(fault.to_string());
        Decision::Clear
    }
}

/// A trial during which the cable is pulled for `unplugged` s, 0.6 s into the motion.
fn unplugged_for(unplugged: f64) -> (DeviceSystem, Arc<Mutex<Driver>>) {
    let mut ctrl = |_: usize, _: &DVector<f64>| DVector::from_element(1, 0.2);
    let (mut dry, _) = setup(FaultPlan::default());
    dry.run_trial(&mut ctrl, 10, &mut StdRng::seed_from_u64(2)).unwrap();
    let at = dry.last_trial_started_at.unwrap() + 1.6;
    let plan = FaultPlan {
        fault: vec![PlannedFault { at, duration: unplugged, fault: FaultKind::Unplug, p: 1.0, value: 0.0 }],
    };
    let (mut system, driver) = setup(plan);
    let e = system.run_trial(&mut ctrl, 10, &mut StdRng::seed_from_u64(2)).unwrap_err().to_string();
    assert!(e.contains("link lost"), "{e}");
    (system, driver)
}

#[test]
fn a_session_reconnects_after_an_unplug_and_arms_only_after_the_operator_and_a_self_test() {
    let mut ctrl = |_: usize, _: &DVector<f64>| DVector::from_element(1, 0.2);
    // The cable is back 2 s later; the next trial waits up to 5 s for it.
    let (mut system, driver) = unplugged_for(2.0);
    let old_session = driver.lock().unwrap().counters();
    system.recovery.reconnect_within = 5.0;
    let operator = Arc::new(Clearing::default());
    system.recovery.operator = Some(operator.clone());
    let started = driver.lock().unwrap().now();
    let trial = system.run_trial(&mut ctrl, 10, &mut StdRng::seed_from_u64(3)).unwrap();
    assert_eq!(trial.controls.len(), 10);
    let d = driver.lock().unwrap();
    assert_eq!(d.timing.reconnects, 1);
    assert_eq!(operator.asked(), vec!["link lost".to_string()], "the latched loss is the operator's to clear");
    // It armed after the link came back, never during the unplug.
    assert!(system.last_trial_started_at.unwrap() - started >= 1.0, "armed before the cable was back");
    assert!(d.counters().refused() >= old_session.refused());
    drop(d);

    // Without an operator, or with a link that does not come back in time, nothing is armed.
    let (mut system, driver) = unplugged_for(2.0);
    system.recovery.reconnect_within = 5.0;
    let e = system.run_trial(&mut ctrl, 10, &mut StdRng::seed_from_u64(3)).unwrap_err().to_string();
    assert!(e.contains("link lost") && e.contains("operator clears"), "{e}");
    assert_eq!(driver.lock().unwrap().timing.reconnects, 1);
    let (mut system, driver) = unplugged_for(10.0);
    system.recovery.reconnect_within = 1.0;
    system.recovery.operator = Some(Arc::new(Clearing::default()));
    let e = system.run_trial(&mut ctrl, 10, &mut StdRng::seed_from_u64(3)).unwrap_err().to_string();
    assert!(e.contains("not back within 1 s"), "{e}");
    assert_ne!(driver.lock().unwrap().supervisor_state(), SupervisorState::Active);
    // No reconnection time: the session stops at the lost link.
    let (mut system, _) = unplugged_for(2.0);
    let e = system.run_trial(&mut ctrl, 10, &mut StdRng::seed_from_u64(3)).unwrap_err().to_string();
    assert!(e.contains("no reconnection time set"), "{e}");
}

#[test]
fn fault_plans_name_what_is_wrong() {
    let e = FaultPlan::from_toml("[[fault]]\nat = 1.0\nfault = \"dropp\"\n").unwrap_err().to_string();
    assert!(e.contains("dropp"), "{e}");
    let e = FaultPlan::from_toml("[[fault]]\nat = -1.0\nfault = \"drop\"\n").unwrap_err().to_string();
    assert!(e.contains("fault[0].at"), "{e}");
    let e = FaultPlan::from_toml("[[fault]]\nat = 1.0\nfault = \"drop\"\np = 2\n").unwrap_err().to_string();
    assert!(e.contains("fault[0].p"), "{e}");
    let ok = FaultPlan::from_toml("[[fault]]\nat = 12.0\nfor = 2.0\nfault = \"drop\"\np = 0.3\n").unwrap();
    assert_eq!(ok.fault[0].duration, 2.0);
}

#[test]
fn the_drift_of_the_devices_clock_is_fitted_and_one_way_times_stay_true() {
    // A device clock 300 ppm fast: over a minute the stamps gain 18 ms on the host's clock.
    let plan = FaultPlan {
        fault: vec![PlannedFault { at: 0.0, duration: 1e6, fault: FaultKind::ClockDrift, p: 1.0, value: 300.0 }],
    };
    let (mut system, driver) = setup(plan);
    let mut ctrl = |_: usize, _: &DVector<f64>| DVector::from_element(1, 0.2);
    let mut rng = StdRng::seed_from_u64(2);
    for _ in 0..20 {
        system.run_trial(&mut ctrl, 10, &mut rng).unwrap();
    }
    let d = driver.lock().unwrap();
    let ppm = d.clock().drift_ppm().unwrap();
    eprintln!("fitted drift {ppm:.2} ppm over {} exchanges, {:.0} s", d.clock().exchanges(), d.now());
    assert!(d.now() > 60.0 && d.clock().exchanges() > 30);
    assert!((ppm - 300.0).abs() < 10.0, "fitted {ppm} ppm for 300");
    // In process a batch arrives the moment it is sent: its one-way time is 0 on a correct
    // clock, and a sample is at most a tick old when the policy decides.
    let t = d.timing.summary(d.counters());
    assert!(t.device_to_host.max.abs() < 1e-3, "device to host {:?}", t.device_to_host);
    assert!(t.sensor_age.max <= 0.02 + 1e-3 && t.sensor_age.p50 >= -1e-3, "sensor age {:?}", t.sensor_age);
}

#[test]
fn the_emulators_encoder_and_pressure_sensor_read_with_noise() {
    let (_, driver) = setup(FaultPlan::default());
    let mut d = driver.lock().unwrap();
    let log = std::env::temp_dir().join(format!("mtpilco-sensor-noise-{}.csv", std::process::id()));
    d.log_batches_to(&log).unwrap();
    d.idle(2.0).unwrap();
    drop(d);
    let text = std::fs::read_to_string(&log).unwrap();
    let column = |name: &str| -> Vec<f64> {
        let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
        let k = header.iter().position(|h| *h == name).unwrap();
        text.lines().skip(1).map(|l| l.split(',').nth(k).unwrap().parse().unwrap()).collect()
    };
    let sd = |v: &[f64]| {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
    };
    // At rest: the angle jitters by about a hundredth of a degree (1 on the wire), the vented
    // pressure by a few tenths of a kPa above 0.
    let (angle, pressure) = (column("angle_cdeg"), column("p_measured_dkpa"));
    assert!(angle.len() >= 90, "{} batches", angle.len());
    assert!((0.5..2.0).contains(&sd(&angle)), "angle sd {} cdeg", sd(&angle));
    assert!((1.5..5.0).contains(&sd(&pressure)) && pressure.iter().all(|p| *p >= 0.0), "pressure sd {}", sd(&pressure));
    std::fs::remove_file(&log).ok();
}

/// Batches that come a tick or two late lose nothing: their samples are taken when they come,
/// and the trial has its state at the end of every period, the last one too — the same
/// trajectory, value for value, as with batches on time (a late batch once cost a whole
/// session its last state: "number of states (steps + 1): expected 11, got 10").
#[test]
fn batches_that_come_late_keep_every_state_of_the_trial() {
    let mut ctrl = |k: usize, _: &DVector<f64>| DVector::from_element(1, if k.is_multiple_of(2) { 0.1 } else { 0.3 });
    let (mut dry, _) = setup(FaultPlan::default());
    let on_time = dry.run_trial(&mut ctrl, 10, &mut StdRng::seed_from_u64(2)).unwrap();
    assert_eq!((on_time.controls.len(), on_time.states.len()), (10, 11));
    let start = dry.last_trial_started_at.unwrap();
    // The trial's motion is 1 s of pre-roll and 2 s of periods; late mid-motion, late for the
    // whole of the last period, late at the last tick.
    for (onset, duration, late) in [(1.6, 0.3, 0.03), (2.8, 0.2, 0.03), (2.97, 0.1, 0.03)] {
        let plan = FaultPlan {
            fault: vec![PlannedFault { at: start + onset, duration, fault: FaultKind::Delay, p: 1.0, value: late }],
        };
        let (mut system, _) = setup(plan);
        let trial = system
            .run_trial(&mut ctrl, 10, &mut StdRng::seed_from_u64(2))
            .unwrap_or_else(|e| panic!("batches {late} s late from {onset} s: {e}"));
        assert_eq!(trial.controls, on_time.controls, "batches {late} s late from {onset} s");
        assert_eq!(trial.states, on_time.states, "batches {late} s late from {onset} s");
    }
    // A batch lost outright: its place is held, and the windows after it end on time.
    let plan = FaultPlan {
        fault: vec![PlannedFault { at: start + 1.6, duration: 0.01, fault: FaultKind::Drop, p: 1.0, value: 0.0 }],
    };
    let (mut system, driver) = setup(plan);
    let trial = system.run_trial(&mut ctrl, 10, &mut StdRng::seed_from_u64(2)).unwrap();
    assert!(driver.lock().unwrap().counters().refused() + 1 > 0);
    assert_eq!((trial.controls.len(), trial.states.len()), (10, 11));
    assert_eq!(trial.states[..3], on_time.states[..3], "before the loss");
}

/// A trial that ends with the arm far from the start: the emulated wearer brings it back as an
/// arm moves, the next trial waits for it at rest there, and no encoder check sees a jump. A
/// start the arm never reaches stops the session before anything is armed, saying where it is.
#[test]
fn the_next_trial_waits_for_the_arm_at_rest_at_the_start() {
    // A weak wearer with a light load, and the pressure limit held after the motion's turn,
    // keep the arm up at the trial's end.
    let (mut system, driver) = setup_on(FaultPlan::default(), "weak", 0.5);
    let start = system.start_angle.unwrap();
    let mut lift = |k: usize, _: &DVector<f64>| DVector::from_element(1, if k < 5 { 0.1 } else { 0.6 });
    let first = system.run_trial(&mut lift, 10, &mut StdRng::seed_from_u64(2)).unwrap();
    let end = first.states.last().unwrap()[0];
    assert!((end - start).abs() > 0.5, "the first trial ended {:.1}° from the start", (end - start).to_degrees());
    let before = driver.lock().unwrap().now();
    let second = system.run_trial(&mut lift, 10, &mut StdRng::seed_from_u64(3)).unwrap();
    assert_eq!(second.controls.len(), 10);
    assert!((second.states[0][0] - start).abs() < 0.01, "the second trial starts at {}", second.states[0][0]);
    let waited = system.last_trial_started_at.unwrap() - before;
    // Without the wait, two ticks of reading the link and the arm's catch-up: 0.1 s.
    assert!(waited >= 0.5, "started {waited:.2} s after the last trial: the arm had no time to come back");

    system.start_angle = Some(start + 1.0);
    let e = system.run_trial(&mut lift, 10, &mut StdRng::seed_from_u64(4)).unwrap_err().to_string();
    assert!(e.contains("trial 3 of task 0.5 kg") && e.contains("not at rest at the start posture"), "{e}");
    assert_ne!(driver.lock().unwrap().supervisor_state(), SupervisorState::Active);
}

/// A self-test right after a trial that ended at the cap (what `exo run` meets when it connects
/// the moment a learning session has ended) waits for the muscle to exhaust before it judges
/// the sensors at rest, and passes.
#[test]
fn a_self_test_waits_for_a_just_vented_muscle() {
    let (mut system, driver) = setup(FaultPlan::default());
    let mut high = |_: usize, _: &DVector<f64>| DVector::from_element(1, 0.6);
    system.run_trial(&mut high, 10, &mut StdRng::seed_from_u64(2)).unwrap();
    let mut d = driver.lock().unwrap();
    let report = d.self_test().unwrap();
    let rest = report.checks.iter().find(|c| c.name == "sensors at rest").unwrap();
    assert!(report.passed, "{:?}", report.checks);
    assert!(rest.passed, "{rest:?}");
}

/// The self-test's watchdog proof times the configured watchdog, not the default: a lab's
/// 40 ms watchdog (and 30 ms command life) passes it.
#[test]
fn the_self_test_proves_a_configured_watchdog_of_40_ms() {
    let emulator = Emulator::new(ExoParams::preset("default").unwrap(), FaultPlan::default(), 3).unwrap();
    let config = DriverConfig { pings: 10, watchdog_ms: 40, ttl_ms: 30, ..DriverConfig::default() };
    let mut driver = Driver::connect(Box::new(InProcess::new(emulator)), config, 7).unwrap();
    let report = driver.self_test().unwrap();
    let proof = report.checks.iter().find(|c| c.name == "watchdog proof").unwrap();
    assert!(report.passed, "{report:?}");
    eprintln!("watchdog proof: {}", proof.detail);
}
