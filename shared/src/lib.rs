//! What more than one RLHPS-rs process must agree on.
//!
//! # Layout
//! - [`envs`]: Hopper, Walker2d, HalfCheetah, Swimmer and Ant on mujoco-rs, Gymnasium-v5-exact.
#![deny(missing_docs)]

pub mod envs;
