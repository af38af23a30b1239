//! The RLHPS-rs agent: MuJoCo rollouts and PPO in candle.
//!
//! # Layout
//! - [`normalize`]: observation and reward normalisation (Gymnasium's wrappers).
//! - [`pipeline`]: segments out to the labeler, reward weights in from the predictor.
//! - [`explore`]: labelling-only segments from a second environment (PPO never trains on them).
//! - [`pace`]: waiting for the labels a person owes the schedule.
//! - [`policy`]: the actor-critic and its plain-Rust rollout copy.
//! - [`rollout`]: the rollout buffer and GAE.
//! - [`loss`]: PPO's policy and value losses (plain-slice terms, and as fused candle ops).
//! - [`minibatch`]: one PPO minibatch of both networks, forward and backward, in plain Rust.
//! - [`optim`]: Adam with global gradient-norm clipping.
//! - [`ppo`]: the PPO learner ([`ppo::Trainer`]; its update in `ppo/update.rs`).
//! - [`checkpoint`]: safetensors checkpoints that resume exactly.
//! - [`instant`]: the first and the last rollout's per-step true rewards, for the report.
//! - [`metrics`]: CSV and TensorBoard scalars.
//! - [`train`]: the `train` and `eval` commands: run folders, progress, signals.
//! - [`render`]: the `render` command: a video of a run's trained policy (animated WebP).

pub mod checkpoint;
pub mod explore;
pub mod instant;

pub mod loss;
pub mod metrics;
pub mod minibatch;
pub mod normalize;
pub mod optim;
pub mod pace;
pub mod pipeline;
pub mod policy;
pub mod ppo;
pub mod render;
pub mod rollout;
pub mod train;

/// Pins candle (and its gemm) to one thread unless the user chose otherwise: on a 2-core machine
/// the default pool makes PPO-sized ops 10-30x slower (docs/RESULTS.md). Call first thing in
/// `main`, before any other thread exists.
pub fn pin_candle_threads() {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        // SAFETY: called at the start of main, while the process is single-threaded.
        unsafe { std::env::set_var("RAYON_NUM_THREADS", "1") };
    }
}
