//! # mtpilco
//!
//! Data-efficient multi-task model-based reinforcement learning (the PILCO family).
//! This crate is the facade: it re-exports [`mtpilco_core`] and links the bundled plugins.
//! (The runner of the original implementation's golden vectors is its own crate,
//! `mtpilco-golden`, used by the tests and the `bench` commands.)

pub use mtpilco_core as core;

/// The plugins bundled with this build.
pub fn registry() -> core::plugin::registry::Registry {
    let mut r = core::plugin::registry::Registry::new();
    r.register(&mtpilco_classic::ClassicPlugin).expect("distinct plugin names");
    r.register(&mtpilco_exo_elbow::ExoPlugin).expect("distinct plugin names");
    r
}

pub mod cli;
