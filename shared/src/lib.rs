//! What more than one RLHPS-rs process must agree on.
//!
//! # Layout
//! - [`config`]: the run config (TOML) all processes read.
//! - [`fast_tanh`]: a vectorised f32 tanh for candle on CPU (autograd included).
//! - [`envs`]: Hopper, Walker2d, HalfCheetah, Swimmer and Ant on mujoco-rs, Gymnasium-v5-exact.
#![deny(missing_docs)]

pub mod config;
pub mod envs;
pub mod fast_tanh;
