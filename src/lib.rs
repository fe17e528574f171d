//! # mtpilco
//!
//! Data-efficient multi-task model-based reinforcement learning (the PILCO family).
//! This crate is the facade: it re-exports [`mtpilco_core`] and holds the runner of the
//! original implementation's golden vectors, used by the tests and the `bench` command.

pub use mtpilco_core as core;

pub mod golden;
