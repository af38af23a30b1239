//! What more than one RLHPS-rs process must agree on.
//!
//! # Layout
//! - [`config`], [`teacher`], [`dir`]: the run config, its teacher section and the run folder's
//!   files, from the light crate `rlhps_run` (re-exported here under the same paths).
//! - [`wire`]: the messages between the processes (headers, layouts, validation).
//! - [`services`]: one builder per iceoryx2 service and one constructor per port, the run's domain.
//! - [`reward_net`]: the reward-model ensemble both the agent and the predictor evaluate, one
//!   module per job: `spec` (sizes and errors), `ensemble` (parameters, forward), `clip` (training
//!   data), `loss` (label targets, minibatches, cross-entropy) and `trainer` (Adam, epochs).
//! - [`files`]: atomic JSON status files, clock; `logging`: the one log set-up (from `rlhps_run`).
//! - [`mujoco_log`]: MuJoCo's warnings into the log.
//! - [`fast_tanh`]: a vectorised f32 tanh for candle on CPU (autograd included).
//! - [`kernels`]: the matrix product and elementwise loops of the small MLPs in plain Rust
//!   (CPU-dispatched): the agent's PPO update and rollout, every process's reward forward.
//! - [`envs`]: Hopper, Walker2d, HalfCheetah, Swimmer and Ant on mujoco-rs, Gymnasium-v5-exact.
#![deny(missing_docs)]

pub mod envs;
pub mod fast_tanh;
pub mod files;
pub mod kernels;
pub mod mujoco_log;
pub mod reward_net;
pub mod services;
pub mod wire;

pub use rlhps_run::{
    agreement, config, dir, env_options, logging, metrics, objective, schedule, status, teacher,
};
