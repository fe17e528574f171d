//! # mtpilco
//!
//! Data-efficient multi-task model-based reinforcement learning (the PILCO family).
//! This crate is the facade: it re-exports [`mtpilco_core`] and holds the runner of the
//! original implementation's golden vectors, used by the tests and the `bench` command.

pub use mtpilco_core as core;

pub mod golden;

/// The plugins bundled with this build.
pub fn registry() -> core::registry::Registry {
    let mut r = core::registry::Registry::new();
    r.register(&mtpilco_classic::ClassicPlugin).expect("distinct plugin names");
    r.register(&mtpilco_exo_elbow::ExoPlugin).expect("distinct plugin names");
    r
}
