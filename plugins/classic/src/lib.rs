//! # mtpilco-classic
//!
//! Classic-control plugins that show the framework is generic: the pendulum and cart-pole
//! swing-up tasks with the original PILCO's physical parameters, simulated with a fixed-step
//! fourth-order Runge–Kutta integrator under a zero-order hold of the control.

mod cartpole;
mod integrate;
mod pendulum;
mod pendulum_swingup;
mod scenario;
mod targets;

pub use cartpole::{CartPole, CartPoleParams};
pub use integrate::{Ode, TrialSpec, rk4_hold, simulate};
pub use pendulum::{Pendulum, PendulumParams};
pub use pendulum_swingup::{PendulumSwingUp, pendulum_cost, pendulum_layout, pendulum_up};
pub use scenario::{
    BASIS_FUNCTIONS, CartPoleScenario, CartPoleSwingUp, Centers, centers_on_trials, drawn_swingup_policy,
    initial_rbf_policy, swingup_layout, swingup_policy, swung_up, tip_cost,
};
pub use targets::{
    CartPoleTargets, ComparisonBudget, TargetAs, TargetResult, TargetsComparison, compare_targets, target_name,
    test_target, trial_cost,
};

/// The classic-control plugin.
pub struct ClassicPlugin;

impl mtpilco_core::plugin::registry::Plugin for ClassicPlugin {
    fn name(&self) -> &'static str {
        "classic"
    }
    fn description(&self) -> &'static str {
        "pendulum and cart-pole with the original PILCO's parameters (RK4, zero-order hold)"
    }
    fn problems(&self) -> &'static [&'static str] {
        &["pendulum-swingup", "cartpole-swingup", "cartpole-targets"]
    }
    fn systems(&self) -> &'static [(&'static str, &'static str)] {
        &[
            ("pendulum", "pendulum [θ, θ̇], torque-limited, dt 0.1 s"),
            ("cartpole", "cart-pole [x, ẋ, θ̇, θ], |u| ≤ 10 N, dt 0.1 s"),
        ]
    }
    fn configs(&self) -> &'static [(&'static str, &'static str)] {
        &[
            ("pendulum", include_str!("../experiments/pendulum.toml")),
            ("cartpole", include_str!("../experiments/cartpole.toml")),
            ("cartpole-targets", include_str!("../experiments/cartpole-targets.toml")),
        ]
    }
}
