//! # mtpilco-exo-elbow
//!
//! The elbow-exoskeleton plugin: a simulated user and a 1-DOF exoskeleton driven by a
//! pneumatic artificial muscle, the paper's EMG processing chain and cost, the η-scaled
//! assistive strategy, and the two scenarios of Hamaya et al. (ICRA 2017).

pub mod device;
pub mod emg;
pub mod pam;
pub mod params;
pub mod physiology;
pub mod plots;
pub mod reference;
pub mod sim;
pub mod validation;

pub use params::ExoParams;
pub use sim::{CONTROL_PERIOD, ExoSim, ExoTask, TrialLog};
pub mod experiment;
pub mod frontier;
pub mod host;
pub mod report;
pub mod scenario;
pub mod seeds;

pub use experiment::{Strategy, emg_cost, exo_layout};
pub use report::{Results, reproduce};
pub use scenario::{Method, ScenarioConfig};

/// The elbow-exoskeleton plugin.
pub struct ExoPlugin;

impl mtpilco_core::registry::Plugin for ExoPlugin {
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
        &scenario::BUNDLED
    }
}
