//! `[predictor]`: the reward ensemble, its loss and its training.

use serde::{Deserialize, Serialize};

/// The loss the reward ensemble is trained with (`[predictor] loss`; the formulas are in
/// `rlhps_shared::reward_net::LabelLoss`). `d = R_hat_left - R_hat_right`, the difference of the
/// clips' predicted returns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LabelLossKind {
    /// Soft-label cross-entropy with targets (z, 1 - z) (the paper).
    Soft,
    /// z rounded to a hard label first, as the paper's released code does.
    Rounded,
    /// Llama 2's margin loss: hard Bradley-Terry on the side z prefers, with a margin that grows
    /// with the strength of the answer, `-log sigmoid(d_w - margin_scale * 2 |z - 0.5|)`
    /// (`d_w` the winner's predicted return less the loser's); a tie (z = 0.5) is the soft loss.
    Margin,
    /// The soft loss on the answers the ensemble trusts (in the style of RIME, Cheng et al.
    /// 2024): each epoch, a pair whose KL(z || P_ensemble) exceeds `robust_bound` is left out.
    Robust,
}

/// How the predictor computes a training step (`[predictor] engine`): the same maths either way
/// (the tests of `rlhps_shared::reward_net`'s plain module compare them), at different speeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TrainingEngine {
    /// candle's autograd graph and `AdamW` (every run before the plain step existed).
    #[default]
    Candle,
    /// The forward, the loss's gradient, the backward and AdamW in plain Rust on the agent's
    /// kernels. A round takes a fraction of candle's time, so the predictor trains more rounds
    /// in the same wall time: a change of learning that a grid measures before it is a default.
    Plain,
}

/// `[predictor] activation`: what follows each of a member's two hidden layers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RewardActivation {
    /// LeakyReLU with negative slope 0.01 (rl-teacher's reward net): a member is a 64-64 MLP.
    #[default]
    LeakyRelu,
    /// None (the identity): a member is a linear function of (obs, act), fitted as a product of
    /// the same three layers (a deep linear network; same tensors, same wire format). A linear
    /// reward extrapolates along the directions its labels ranked, where an MLP fitted to the
    /// same labels can rank unseen behaviour arbitrarily (docs/RESULTS.md, issue 16).
    Identity,
}

impl RewardActivation {
    /// The activation's slope below zero: 0.01 for LeakyReLU, 1 for the identity.
    pub fn negative_slope(self) -> f32 {
        match self {
            RewardActivation::LeakyRelu => 0.01,
            RewardActivation::Identity => 1.0,
        }
    }
}

impl LabelLossKind {
    /// Every loss.
    pub const ALL: [LabelLossKind; 4] = [
        LabelLossKind::Soft,
        LabelLossKind::Rounded,
        LabelLossKind::Margin,
        LabelLossKind::Robust,
    ];

    /// The name in the config.
    pub const fn name(self) -> &'static str {
        match self {
            LabelLossKind::Soft => "soft",
            LabelLossKind::Rounded => "rounded",
            LabelLossKind::Margin => "margin",
            LabelLossKind::Robust => "robust",
        }
    }
}

/// The default `[predictor] margin_scale`: a full-strength answer (z = 0 or 1) asks the winner's
/// predicted return to exceed the loser's by 1 before the loss flattens (P >= 0.73), the size of
/// Llama 2's small margins (1/3 to 1 on its four-point scale).
pub const DEFAULT_MARGIN_SCALE: f64 = 1.0;

/// The default `[predictor] robust_bound`: KL(z || P) above ln 10 (for a hard answer: the
/// ensemble gives the answered side less than 10 %) leaves the pair out of the epoch.
pub const DEFAULT_ROBUST_BOUND: f64 = std::f64::consts::LN_10;

/// `[predictor]`: the reward ensemble and its training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PredictorConfig {
    /// Ensemble members.
    pub members: usize,
    /// Hidden units of each member's two hidden layers.
    pub hidden: usize,
    /// What follows each hidden layer: leaky-relu (the default) or identity (a linear reward).
    pub activation: RewardActivation,
    /// The reward net's input carries each action's square after the actions, so a control cost
    /// (`-c |a|^2`, which Gymnasium's rewards subtract: Ant 0.5, HalfCheetah 0.1) is a linear
    /// function of the input; false (the default, rl-teacher's): obs and act only.
    pub action_squares: bool,
    /// Adam step size.
    pub learning_rate: f64,
    /// Loss: soft, rounded, margin or robust.
    pub loss: LabelLossKind,
    /// `loss = "margin"`: the margin of a full-strength answer (z = 0 or 1), >= 0; z's margin is
    /// margin_scale * 2 |z - 0.5|.
    pub margin_scale: f64,
    /// `loss = "robust"`: a pair whose KL(z || P_ensemble) exceeds this (nats, > 0) is left out of
    /// the epoch.
    pub robust_bound: f64,
    /// Preference pairs per minibatch.
    pub batch_size: usize,
    /// Epochs over all labels per training round.
    pub epochs_per_round: usize,
    /// Share of labels held out for validation accuracy.
    pub val_fraction: f64,
    /// Labels needed before the first weights are published.
    pub min_labels: u64,
    /// Epochs of a fresh ensemble's first round, when more than `epochs_per_round`: that round
    /// waits for the label schedule's up-front labels (`labeler.total_labels *
    /// labeler.initial_fraction`, or `min_labels` if more) and trains this long on them before any
    /// weights go out, so that the agent's first updates follow a fitted reward rather than a
    /// nearly untrained one (rl-teacher trains its predictor 10,000 minibatch steps on its
    /// pretraining labels before the agent starts). A restart goes on from its saved weights.
    /// 0: the first round is like every other.
    pub pretrain_epochs: usize,
    /// Decoupled weight decay of every member's Adam (AdamW: each step also shrinks every
    /// parameter by `learning_rate * weight_decay` of itself), >= 0; 0 is plain Adam.
    pub weight_decay: f64,
    /// How a training step is computed: candle (the default) or plain.
    pub engine: TrainingEngine,
    /// Train on standardised inputs (each obs and act dimension's mean and std over the training
    /// clips, refitted every round, std floored at 0.1), published folded into the first layer.
    pub normalize_inputs: bool,
    /// The least time in seconds from the start of one training round to the start of the next
    /// (labels arriving in between wait for it); 0: a round as soon as new labels came.
    pub round_interval_secs: f64,
    /// The largest share of wall time the predictor may spend training, in (0, 1]: after a round
    /// of `d` seconds the next starts no sooner than `d / round_duty` after that one started (and
    /// no sooner than `round_interval_secs`). 1: back to back as labels come (the default). With
    /// `engine = "plain"`, whose round costs a fraction of candle's, a duty of that fraction keeps
    /// about candle's cadence of rounds on that fraction of its CPU.
    pub round_duty: f64,
    /// A round waits until at least this many labels came since the last one began (the first
    /// round waits for `min_labels`; a stop trains on whatever is left); 0 or 1: a round as soon
    /// as any new label came (the default). Unlike the back-to-back default, whose number of
    /// rounds follows how long a round takes on the machine at hand, this cadence is the same on
    /// an idle machine and a loaded one.
    pub round_every_labels: u64,
    /// Tell glibc's allocator to keep the memory candle frees (mmap threshold 32 MiB, trim
    /// threshold 1 GiB) instead of handing it back to the kernel after each step: the same maths,
    /// a candle round about 2.6x faster, so back-to-back rounds come more often (a change of
    /// learning: docs/RESULTS.md, `lever-predictor-malloc`). `RLHPS_PREDICTOR_MALLOC=keep` in the
    /// predictor's environment does the same for a run whose config leaves this false.
    pub keep_freed_memory: bool,
    /// The reward model sees each step's action beside its observation (rl-teacher's
    /// `r(obs, act)`). false: observations only: the predictor trains on clips whose actions are
    /// zeroed and publishes members whose first-layer action weights are zero, so the agent, the
    /// labeler and the estimator all compute `r(obs)`.
    pub reward_actions: bool,
}

impl Default for PredictorConfig {
    fn default() -> Self {
        Self {
            members: 3,
            hidden: 64,
            activation: RewardActivation::LeakyRelu,
            action_squares: false,
            learning_rate: 3e-4,
            loss: LabelLossKind::Soft,
            margin_scale: DEFAULT_MARGIN_SCALE,
            robust_bound: DEFAULT_ROBUST_BOUND,
            batch_size: 64,
            epochs_per_round: 4,
            val_fraction: 0.2,
            min_labels: 16,
            pretrain_epochs: 0,
            weight_decay: 0.0,
            engine: TrainingEngine::Candle,
            normalize_inputs: false,
            round_interval_secs: 0.0,
            round_duty: 1.0,
            round_every_labels: 0,
            keep_freed_memory: false,
            reward_actions: true,
        }
    }
}
