//! The driver against the device emulator in process (virtual clock): the lifecycle and the
//! self-test, and the same code path as the simulator: the same trials within the wire's
//! quantisation, the same learned strategy.

use mtpilco_core::error::Checked;
use mtpilco_core::learn::observer::Silent;
use mtpilco_core::system::{System, Trajectory};
use mtpilco_exo_elbow::device::emulator::Emulator;
use mtpilco_exo_elbow::device::faults::FaultPlan;
use mtpilco_exo_elbow::device::in_process::InProcess;
use mtpilco_exo_elbow::host::driver::{Driver, DriverConfig};
use mtpilco_exo_elbow::host::system::DeviceSystem;
use mtpilco_exo_elbow::safety::supervisor::SupervisorState;
use mtpilco_exo_elbow::scenarios::experiment::{
    DeviceBinding, InitialPressures, learn_session, learn_session_on, test_on_task,
};
use mtpilco_exo_elbow::{ExoParams, ExoSim, ExoTask, Method, ScenarioConfig};
use nalgebra::DVector;
use rand::SeedableRng;
use rand::rngs::StdRng;
use std::sync::{Arc, Mutex};

fn emulated(params: &Checked<ExoParams>, plan: FaultPlan) -> Driver {
    // The simulator's readings have no sensor noise: the comparison is of the same physics.
    let noise = mtpilco_exo_elbow::device::emulator::SensorNoise { angle: 0.0, pressure: 0.0 };
    let emulator = Emulator::new(params.clone(), plan, 11).unwrap().with_sensor_noise(noise);
    let config = DriverConfig { pings: 20, ..DriverConfig::default() };
    Driver::connect(Box::new(InProcess::new(emulator)), config, 0x1234_5678).unwrap()
}

#[test]
fn a_connected_device_is_inactive_and_a_passed_self_test_arms_it() {
    let mut d = emulated(&ExoParams::preset("default").unwrap(), FaultPlan::default());
    assert_eq!(d.supervisor_state(), SupervisorState::Inactive);
    let e = d.arm().unwrap_err().to_string();
    assert!(e.contains("no self-test"), "{e}");
    let report = d.self_test().unwrap();
    for c in &report.checks {
        eprintln!("{:<26} {} {}", c.name, if c.passed { "pass" } else { "FAIL" }, c.detail);
    }
    assert!(report.passed);
    d.arm().unwrap();
    assert_eq!(d.supervisor_state(), SupervisorState::Active);
    d.disarm().unwrap();
    assert_eq!(d.supervisor_state(), SupervisorState::Inactive);
    // A host quiet for longer than the watchdog (busy between trials) finds the watchdog
    // latched on the vented device: the arm runs the self-test again instead of refusing.
    d.pause(0.3).unwrap();
    assert_eq!(d.device_faults(), mtpilco_exo_elbow::wire::protocol::fault::WATCHDOG);
    d.arm().unwrap();
    assert_eq!(d.supervisor_state(), SupervisorState::Active);
    d.disarm().unwrap();
    // The same before a self-test (a busy host between connecting and the self-test): its
    // watchdog proof times the latch it causes, not the one already there.
    d.pause(0.3).unwrap();
    assert_eq!(d.device_faults(), mtpilco_exo_elbow::wire::protocol::fault::WATCHDOG);
    let report = d.self_test().unwrap();
    let proof = report.checks.iter().find(|c| c.name == "watchdog proof").unwrap();
    assert!(report.passed, "{}: {}", proof.name, proof.detail);
}

/// Largest difference of each state entry and of the controls between two trials.
fn differences(a: &Trajectory, b: &Trajectory) -> ([f64; 5], f64) {
    assert_eq!(a.states.len(), b.states.len());
    assert_eq!(a.controls.len(), b.controls.len());
    let mut d = [0.0f64; 5];
    for (x, y) in a.states.iter().zip(&b.states) {
        for k in 0..x.len() {
            d[k] = d[k].max((x[k] - y[k]).abs());
        }
    }
    let u = a.controls.iter().zip(&b.controls).map(|(x, y)| (x[0] - y[0]).abs()).fold(0.0, f64::max);
    (d, u)
}

/// The wire's resolution: 0.01° for angle and velocity, 0.1 kPa for pressure (the valve's set
/// point has it on both paths). What differs is the sensors' rounding as the policy reads it:
/// measured, the angle within 0.005°, the velocity within 0.011°/s (a rounded state moves a
/// feedback policy's command by a 0.1 kPa step now and then). The user's adaptation carries
/// such differences into the next trial: since its rate follows a memory of consistency (a
/// steeper function of the trial-to-trial change), trial 3's velocity differs by 0.038°/s
/// with pressures still within 1e-5 MPa, so velocity is held to 0.05°/s (five quanta).
const ANGLE: f64 = 0.01 * std::f64::consts::PI / 180.0;
const VELOCITY: f64 = 0.05 * std::f64::consts::PI / 180.0;
const PRESSURE: f64 = 1e-4;
/// EMG on the wire has 1 nV of resolution (about 1e-6 of an MVC); measured at most 1e-5,
/// held to 1e-4 (0.01 %MVC).
const EMG: f64 = 1e-4;

fn assert_within_quantisation(a: &Trajectory, b: &Trajectory, what: &str) {
    let (d, u) = differences(a, b);
    assert!(d[0] <= ANGLE, "{what}: angle differs by {:.4}°", d[0].to_degrees());
    assert!(d[1] <= VELOCITY, "{what}: velocity differs by {:.4}°/s", d[1].to_degrees());
    assert!(d[2] <= EMG && d[3] <= EMG, "{what}: EMG differs by {:.2e} / {:.2e} MVC", d[2], d[3]);
    assert!(d[4] <= PRESSURE, "{what}: the previous pressure differs by {:.2e} MPa", d[4]);
    assert!(u <= PRESSURE, "{what}: the applied pressure differs by {u:.2e} MPa");
}

#[test]
fn trials_on_the_emulator_equal_the_simulators_within_the_wire_quantisation() {
    let params = ExoParams::preset("default").unwrap();
    let task = ExoTask { load_kg: 2.5, amplitude_rad: 2.0 * std::f64::consts::PI / 3.0 };
    let seed = 5;
    let mut sim = ExoSim::new(params.clone(), task, seed).unwrap();
    sim.previous_control_in_state = true;
    let mut driver = emulated(&params, FaultPlan::default());
    let mvc = driver.calibrate_mvc(seed).unwrap();
    for (k, (device, simulated)) in mvc.iter().zip(&sim.mvc).enumerate() {
        let rel = (device - simulated).abs() / simulated;
        assert!(rel < 1e-5, "MVC of channel {k}: {device} on the device, {simulated} in the simulator");
    }
    let shared = Arc::new(Mutex::new(driver));
    let mut device = DeviceSystem::new(shared.clone(), "2.5 kg", task, mvc, true);
    let (mut rng_sim, mut rng_dev) = (StdRng::seed_from_u64(3), StdRng::seed_from_u64(3));
    for trial in 0..4 {
        // Exploration first, then a controller that reads the state.
        let explore = |seed| InitialPressures {
            amplitude: 0.3,
            sd: 0.2,
            correlation: 0.0,
            rng: StdRng::seed_from_u64(seed),
            noise: 0.0,
        };
        let (a, b) = if trial < 2 {
            (
                sim.run_trial(&mut explore(trial), 10, &mut rng_sim).unwrap(),
                device.run_trial(&mut explore(trial), 10, &mut rng_dev).unwrap(),
            )
        } else {
            let mut feedback = |_: usize, x: &DVector<f64>| DVector::from_element(1, 0.05 + 0.1 * x[0] + 0.5 * x[2]);
            let a = sim.run_trial(&mut feedback, 10, &mut rng_sim).unwrap();
            let mut feedback = |_: usize, x: &DVector<f64>| DVector::from_element(1, 0.05 + 0.1 * x[0] + 0.5 * x[2]);
            (a, device.run_trial(&mut feedback, 10, &mut rng_dev).unwrap())
        };
        let (d, u) = differences(&a, &b);
        eprintln!(
            "trial {trial}: angle {:.5}°, velocity {:.5}°/s, EMG {:.1e}/{:.1e}, pressure {:.1e} MPa",
            d[0].to_degrees(),
            d[1].to_degrees(),
            d[2],
            d[3],
            u
        );
        assert_within_quantisation(&a, &b, &format!("trial {trial}"));
    }
    let d = shared.lock().unwrap();
    let t = d.timing.summary(d.counters());
    eprintln!("{t}");
    assert_eq!(t.link.refused(), 0);
}

/// One short session on the simulator and the same on the emulator.
struct SessionPair {
    trials_sim: Vec<Trajectory>,
    trials_dev: Vec<Trajectory>,
    /// The learned strategies' mean biceps and triceps %MVC on the training task.
    pct_sim: (f64, f64),
    pct_dev: (f64, f64),
}

/// The same short learning session (two exploration trials, two learned) with seed `seed` on
/// the simulator and on the in-process emulator.
fn session_pair(seed: u64) -> SessionPair {
    let config = ScenarioConfig::bundled("weights")
        .unwrap()
        .change(|c| {
            c.initial_trials = 2;
            c.learning_trials = 2;
            c.basis_functions = 20;
            c.sessions = 1;
            c.familiarization_trials = 2;
            c.test_repetitions = 2;
            c.seed = seed;
        })
        .unwrap();
    let method = Method::SingleTask(0);
    let root = std::env::temp_dir().join(format!("mtpilco-device-session-{}-{seed}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let (dir_sim, dir_dev) = (root.join("sim"), root.join("device"));
    let on_sim = learn_session(&config, &method, 0, Some(&dir_sim), &mut Silent).unwrap();

    let mut driver = emulated(&config.user_params().unwrap(), FaultPlan::default());
    let mvc = driver.calibrate_mvc(config.seed).unwrap();
    let binding = DeviceBinding {
        driver: Arc::new(Mutex::new(driver)),
        mvc,
        trial_dir: Some(dir_dev.clone()),
        recovery: Default::default(),
        countdown: 0.0,
    };
    let on_device = learn_session_on(&config, &method, 0, Some(&dir_dev), &mut Silent, Some(binding))
        .unwrap_or_else(|e| panic!("seed {seed}: the session on the emulator: {e}"));

    let trials = |dir: &std::path::Path| -> Vec<Trajectory> {
        let mut files: Vec<_> = std::fs::read_dir(dir.join("trials"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "json"))
            .collect();
        files.sort();
        files.iter().map(|p| serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()).collect()
    };
    let (a, b) = (trials(&dir_sim), trials(&dir_dev));
    // The learned strategies meet the same simulated user on the training task.
    let spec = &config.train[0];
    let pct = |policy: &dyn mtpilco_core::policy::LearnablePolicy| {
        let strategy = mtpilco_exo_elbow::Strategy::fixed("single-task", Some(policy.boxed_clone()));
        let t = test_on_task(&config, spec, 0, &mut strategy.controller(1.0)).unwrap();
        let n = t.biceps_pct.len() as f64;
        (t.biceps_pct.iter().sum::<f64>() / n, t.triceps_pct.iter().sum::<f64>() / n)
    };
    let (s, d) = (pct(on_sim.policy.as_ref()), pct(on_device.policy.as_ref()));
    std::fs::remove_dir_all(&root).unwrap();
    SessionPair { trials_sim: a, trials_dev: b, pct_sim: s, pct_dev: d }
}

/// The session code is the simulator's on a device, and the simulator reads its sensors at the
/// wire's resolution and does the task as a trial's mark carries it (1 g, 1 µrad): a learning
/// session on the emulator is then the simulator's, every trial value for value and the
/// learned strategy the same, on every seed. (Before the task went through the mark's
/// resolution, one EMG sample in a trial fell on the other side of a nanovolt, and policy
/// optimization made the learned trials of seeds 2–8 differ by 0.6–5.9°.)
#[test]
fn a_learning_session_on_the_emulator_is_the_simulators_value_for_value() {
    for seed in 1..=8 {
        let SessionPair { trials_sim: a, trials_dev: b, pct_sim: s, pct_dev: d } = session_pair(seed);
        assert_eq!(a.len(), 4);
        assert_eq!(a.len(), b.len());
        for (k, (x, y)) in a.iter().zip(&b).enumerate() {
            assert_eq!(x, y, "seed {seed}, session trial {k}: differences {:?}", differences(x, y));
        }
        assert!((s.0 - d.0).abs() <= 0.1 && (s.1 - d.1).abs() <= 0.1, "seed {seed}: {s:?} against {d:?}");
    }
}

/// A device that reports a cap below the host's (its muscle's rating) lowers the host's own
/// supervisor to it: the host never commands what the device would clamp, and a 0.8 MPa
/// request reaches the valve at the device's cap.
#[test]
fn the_host_holds_the_cap_the_device_reports() {
    use mtpilco_core::error::Validate;
    use mtpilco_exo_elbow::host::trial_loop::TickDevice;
    let mut p = (*ExoParams::preset("default").unwrap()).clone();
    p.safety.pressure_limit = 0.5;
    let mut d = emulated(&p.checked().unwrap(), FaultPlan::default());
    assert_eq!(d.supervisor().limits().pressure_cap, 0.5);
    let task = ExoTask { load_kg: 2.5, amplitude_rad: 2.0 * std::f64::consts::PI / 3.0 };
    let mvc = d.calibrate_mvc(1).unwrap();
    let mut device = DeviceSystem::new(Arc::new(Mutex::new(d)), "2.5 kg", task, mvc, false);
    let mut max = |_: usize, _: &DVector<f64>| DVector::from_element(1, 0.8);
    let t = device.run_trial(&mut max, 10, &mut StdRng::seed_from_u64(1)).unwrap();
    assert!(t.controls.iter().all(|u| u[0] <= 0.5 + 1e-12), "{:?}", t.controls);
    assert!(t.controls.iter().any(|u| u[0] > 0.49), "{:?}", t.controls);
}
