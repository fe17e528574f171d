//! The pendulum swing-up learns from a few trials, as PILCO does: the bundled experiment with
//! three learning iterations ends with a real trial that swings up and stays up.

use mtpilco::core::learn::experiment::{Experiment, run_durable};
use mtpilco::core::learn::observer::Silent;
use mtpilco::core::system::Trajectory;
use mtpilco_classic::pendulum_up;

#[test]
fn the_bundled_pendulum_swings_up_within_three_iterations() {
    let root = std::env::temp_dir().join(format!("mtpilco-pendulum-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let text = mtpilco::registry().config("pendulum").expect("the classic plugin ships pendulum").1;
    let exp = Experiment::from_toml(&text.replace("iterations = 6", "iterations = 3"), "pendulum").unwrap();
    run_durable(&exp, &root, &mut Silent).unwrap();
    let trial = |i: usize| -> Trajectory {
        let path = root.join("trials").join(format!("pendulum-{i:04}.json"));
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
    };
    assert!(!pendulum_up(&trial(0)), "the random trial does not swing up");
    assert!(pendulum_up(&trial(3)), "the trial after three iterations swings up and stays");
    std::fs::remove_dir_all(&root).ok();
}
