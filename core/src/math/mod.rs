//! The numerics every other module builds on: the scalar type of the forward code, small
//! linear algebra, the vectorized exponential and the choice of vector instructions, Gaussian moments of sines and of general maps,
//! and summaries over repeated runs.

pub mod linalg;
pub mod moments;
pub mod scalar;
pub mod simd;
pub mod stats;
pub mod trig;
pub mod vexp;
