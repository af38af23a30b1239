//! The learned reward: an ensemble of small MLPs `r(obs, act)` trained from
//! scaled preferences between pairs of trajectory clips.
//!
//! The predictor trains it ([`EnsembleTrainer`]) and ships its parameters as a
//! flat `f32` vector ([`RewardEnsemble::to_flat`]); the agent rebuilds the same
//! net ([`RewardEnsemble::from_flat`]) and computes rewards with
//! [`RewardEnsemble::step_rewards`]. Both sides run the same forward code, so
//! they evaluate the same function.
//!
//! # Layout
//! - `spec`: [`RewardNetSpec`], sizes of the ensemble (serde, goes into configs and
//!   checkpoints), and [`RewardNetSpec::param_count`]; [`RewardNetError`], every validation
//!   failure plus wrapped candle errors (with the spec, as the errors name it).
//! - `ensemble`: [`RewardEnsemble`], the parameters, the flat round trip and batched
//!   per-step rewards (ensemble mean or per member).
//! - `clip`: [`Clip`], [`LabeledPair`], the training data. A clip holds observations and
//!   actions only, so training on environment rewards is impossible by type.
//! - `loss`: [`LabelLoss`], soft (cross-entropy against `(z, 1 - z)`), rounded, margin (Llama 2)
//!   or robust (RIME-style), the minibatch layout and the cross-entropy; [`sigmoid`].
//! - `input_norm`: [`InputNorm`], the optional standardisation of the net's inputs, trained on
//!   and folded into the first layer for publishing (the agent's net is unchanged).
//! - `trainer`: [`EnsembleTrainer`], one Adam per member, bootstrap-resampled epochs,
//!   loss and held-out accuracy.
//! - [`saved`]: the ensemble on disk (`reward_ensemble.safetensors`, named tensors and their
//!   spec): the predictor's latest weights, an agent's frozen reward.
//!
//! Modules import downwards only: `spec` <- `clip` <- `loss` <- `ensemble` <- `trainer`;
//! `input_norm` uses `spec` and `clip` only.
//!
//! # The net
//! Each member is rl-teacher's `2 x 64` reward MLP without dropout:
//! `concat(obs, act) -> hidden -> LeakyReLU(0.01) -> hidden -> LeakyReLU(0.01) -> 1`.
//! Weights and biases are initialised like PyTorch's `nn.Linear`: uniform in
//! `±1/sqrt(fan_in)`, drawn from one `ChaCha8Rng::seed_from_u64(seed)` in the
//! flat order below (so a seed fixes the whole ensemble).
//!
//! # Flat parameter order
//! Member 0, then member 1, and so on; within a member:
//! 1. `fc1.weight`, shape `[hidden, obs_dim + act_dim]`, row-major (`[out, in]`,
//!    the input is `obs` followed by `act`; with `action_squares`, `[hidden, obs_dim + 2 act_dim]`,
//!    each action's square after the actions);
//! 2. `fc1.bias`, `[hidden]`;
//! 3. `fc2.weight`, `[hidden, hidden]`, row-major;
//! 4. `fc2.bias`, `[hidden]`;
//! 5. `out.weight`, `[1, hidden]`;
//! 6. `out.bias`, `[1]`.
//!
//! Saved (the predictor's `reward_ensemble.safetensors`), member `m`'s tensors are named
//! `member.<m>.fc1.weight` ... `member.<m>.out.bias` with these shapes
//! ([`RewardNetSpec::named_shapes`]); the wire carries the flat vector.
//!
//! # Preference model and loss
//! For member `m` and a pair, `R_left` and `R_right` are the sums of the
//! member's per-step rewards over each clip, and
//! `P[left > right] = exp(R_left) / (exp(R_left) + exp(R_right))`, computed as a
//! numerically stable log-softmax over `[R_left, R_right]`. `z` is the weight
//! on the left clip (1: left preferred, 0: right, 0.5: equal). With left target
//! `t` (see [`LabelLoss::left_target`]) the per-pair loss is
//! `-(t * log P[left > right] + (1 - t) * log P[right > left])`; the margin loss shifts `R_left -
//! R_right` by the answer's margin first and the robust loss weights the pairs (`loss.rs`).
//!
//! # Training
//! Every member is trained on its own bootstrap resample (bagging, as in
//! Christiano et al. 2017): each [`EnsembleTrainer::train_epoch`] draws, per
//! member, `pairs.len()` indices uniformly with replacement and walks them in
//! minibatches. Members also differ by initialisation. The resample is redrawn
//! every epoch because the label set grows between epochs; over many epochs a
//! member therefore sees every pair, and the ensemble's diversity comes from the
//! different inits and sample streams.
//!
//! All computation is `f32` on the CPU.

mod clip;
mod ensemble;
mod input_norm;
mod loss;
mod plain;
pub mod saved;
mod spec;
#[cfg(test)]
mod test_util;
mod trainer;

pub use clip::{Clip, LabeledPair};
pub use ensemble::{LEAKY_SLOPE, RewardEnsemble};
pub use input_norm::{InputNorm, STD_FLOOR};
pub use loss::{LabelLoss, binary_kl, sigmoid};
pub use spec::{MEMBER_TENSORS, RewardNetError, RewardNetSpec};
pub use trainer::EnsembleTrainer;
