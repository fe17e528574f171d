//! # mtpilco-exo-elbow
//!
//! The elbow-exoskeleton plugin: a simulated user and a 1-DOF exoskeleton driven by a
//! pneumatic artificial muscle, the paper's EMG processing chain and cost, the η-scaled
//! assistive strategy, and the two scenarios of Hamaya et al. (ICRA 2017).

pub mod device;
pub mod display;
pub mod emg;
pub mod host;
pub mod reports;
pub mod safety;
pub mod scenarios;
pub mod trial;
pub mod user;
pub mod validation;
pub mod wire;

pub use scenarios::experiment::{Strategy, emg_cost, exo_layout};
pub use scenarios::reproduce::reproduce;
pub use scenarios::results::Results;
pub use scenarios::scenario::{Method, ScenarioConfig};
pub use trial::CONTROL_PERIOD;
pub use trial::task::ExoTask;
pub use user::params::ExoParams;
pub use user::plant::TrialLog;
pub use user::sim::ExoSim;

/// The elbow-exoskeleton plugin.
pub struct ExoPlugin;

impl mtpilco_core::plugin::registry::Plugin for ExoPlugin {
    fn name(&self) -> &'static str {
        "exo-elbow"
    }
    fn description(&self) -> &'static str {
        "1-DOF PAM elbow exoskeleton with a simulated user; EMG cost; the paper's scenarios (`mtpilco exo …`)"
    }
    fn problems(&self) -> &'static [&'static str] {
        &["exo-elbow"]
    }
    fn systems(&self) -> &'static [(&'static str, &'static str)] {
        &[("exo-sim", "simulated user + exoskeleton, x = [q, q̇, E_b, E_t] every 0.2 s, u = PAM pressure (MPa)")]
    }
    fn configs(&self) -> &'static [(&'static str, &'static str)] {
        &[]
    }
    fn scenarios(&self) -> &'static [(&'static str, &'static str)] {
        &[
            ("weights", "mtpilco exo reproduce --scenario weights"),
            ("trajectories", "mtpilco exo reproduce --scenario trajectories"),
        ]
    }
}
