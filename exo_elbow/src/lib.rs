//! # mtpilco-exo-elbow
//!
//! The elbow-exoskeleton plugin: a simulated user and a 1-DOF exoskeleton driven by a
//! pneumatic artificial muscle, the paper's EMG processing chain and cost, the η-scaled
//! assistive strategy, and the two scenarios of Hamaya et al. (ICRA 2017).

pub mod emg;
pub mod pam;
pub mod params;
pub mod physiology;
pub mod plots;
pub mod reference;
pub mod safety;
pub mod sim;

pub use params::ExoParams;
pub use sim::{CONTROL_PERIOD, ExoSim, ExoTask, TrialLog};
pub mod experiment;
pub mod report;
pub mod scenario;

pub use experiment::{Strategy, emg_cost, exo_layout};
pub use report::{Results, reproduce};
pub use scenario::{Method, ScenarioConfig};
