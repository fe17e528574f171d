//! # mtpilco-classic
//!
//! Classic-control plugins that show the framework is generic: the pendulum and cart-pole
//! swing-up tasks with the original PILCO's physical parameters, simulated with a fixed-step
//! fourth-order Runge–Kutta integrator under a zero-order hold of the control.

mod cartpole;
mod integrate;
mod pendulum;
mod scenario;

pub use cartpole::{CartPole, CartPoleParams};
pub use integrate::{Ode, TrialSpec, rk4_hold, simulate};
pub use pendulum::{Pendulum, PendulumParams};
pub use scenario::{BASIS_FUNCTIONS, CartPoleScenario};
