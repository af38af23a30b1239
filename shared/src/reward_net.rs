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
//! - [`RewardNetSpec`]: sizes of the ensemble (serde, goes into configs and
//!   checkpoints), and [`RewardNetSpec::param_count`].
//! - [`RewardEnsemble`]: the parameters, the flat round trip and batched
//!   per-step rewards (ensemble mean or per member).
//! - [`Clip`], [`LabeledPair`]: the training data. A clip holds observations and
//!   actions only, so training on environment rewards is impossible by type.
//! - [`LabelLoss`]: soft (cross-entropy against `(z, 1 - z)`) or rounded labels.
//! - [`EnsembleTrainer`]: one Adam per member, bootstrap-resampled epochs,
//!   loss and held-out accuracy.
//! - [`RewardNetError`]: every validation failure, plus wrapped candle errors.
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
//!    the input is `obs` followed by `act`);
//! 2. `fc1.bias`, `[hidden]`;
//! 3. `fc2.weight`, `[hidden, hidden]`, row-major;
//! 4. `fc2.bias`, `[hidden]`;
//! 5. `out.weight`, `[1, hidden]`;
//! 6. `out.bias`, `[1]`.
//!
//! # Preference model and loss
//! For member `m` and a pair, `R_left` and `R_right` are the sums of the
//! member's per-step rewards over each clip, and
//! `P[left > right] = exp(R_left) / (exp(R_left) + exp(R_right))`, computed as a
//! numerically stable log-softmax over `[R_left, R_right]`. `z` is the weight
//! on the left clip (1: left preferred, 0: right, 0.5: equal). With left target
//! `t` (see [`LabelLoss::left_target`]) the per-pair loss is
//! `-(t * log P[left > right] + (1 - t) * log P[right > left])`.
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

use candle_core::{D, DType, Device, Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Negative slope of the LeakyReLU activations.
pub const LEAKY_SLOPE: f32 = 0.01;

/// Adam's `beta1` (PyTorch default).
const BETA1: f64 = 0.9;
/// Adam's `beta2` (PyTorch default).
const BETA2: f64 = 0.999;
/// Adam's `eps`.
const ADAM_EPS: f64 = 1e-8;
/// Pairs per forward in [`EnsembleTrainer::loss`] and [`EnsembleTrainer::accuracy`].
const EVAL_CHUNK: usize = 256;

/// Errors of the reward net: validation failures and wrapped candle errors.
#[derive(Debug, thiserror::Error)]
pub enum RewardNetError {
    /// The spec has a zero size or so many parameters that counting overflows.
    #[error("invalid reward net spec {spec:?}: {reason}")]
    InvalidSpec {
        /// The offending spec.
        spec: RewardNetSpec,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// A flat parameter vector does not have the length its spec needs.
    #[error("flat reward net parameters: expected {expected} values for {spec:?}, got {got}")]
    FlatLength {
        /// The spec the vector was checked against.
        spec: RewardNetSpec,
        /// `spec.param_count()`.
        expected: usize,
        /// The vector's length.
        got: usize,
    },
    /// A flat parameter vector holds NaN or an infinity.
    #[error("flat reward net parameter {index} is not finite ({value})")]
    NonFiniteParam {
        /// Position in the flat vector.
        index: usize,
        /// The value found there.
        value: f32,
    },
    /// An input slice does not have the length its sizes imply.
    #[error("{what}: expected {expected} values, got {got}")]
    Length {
        /// Which input (for example `"obs (n_steps * obs_dim)"`).
        what: &'static str,
        /// The length the sizes imply.
        expected: usize,
        /// The slice's length.
        got: usize,
    },
    /// A product of sizes does not fit in `usize`.
    #[error("{what}: size overflows usize")]
    SizeOverflow {
        /// Which size.
        what: &'static str,
    },
    /// An input holds NaN or an infinity.
    #[error("{what}[{index}] is not finite ({value})")]
    NonFiniteInput {
        /// Which input.
        what: &'static str,
        /// Position in that input.
        index: usize,
        /// The value found there.
        value: f32,
    },
    /// A clip has no steps.
    #[error("a clip needs at least one step")]
    EmptyClip,
    /// A preference label is NaN or outside `[0, 1]`.
    #[error("preference z = {z} is not a finite value in [0, 1]")]
    InvalidZ {
        /// The label.
        z: f32,
    },
    /// One pair of a slice of pairs is invalid.
    #[error("pair {index}: {source}")]
    Pair {
        /// Position of the pair in the slice.
        index: usize,
        /// What is wrong with it.
        source: Box<RewardNetError>,
    },
    /// A training setting (batch size, learning rate) is out of range.
    #[error("invalid training setting {what} = {value}")]
    InvalidSetting {
        /// Which setting.
        what: &'static str,
        /// Its value.
        value: f64,
    },
    /// [`EnsembleTrainer::train_epoch`] or [`EnsembleTrainer::loss`] got no pairs.
    #[error("no labeled pairs to train on or evaluate")]
    NoPairs,
    /// A reward or a loss came out NaN or infinite (diverged training, or inputs
    /// far outside the training range).
    #[error("{what} is not finite ({value})")]
    NonFiniteResult {
        /// Which quantity.
        what: &'static str,
        /// The value.
        value: f64,
    },
    /// An error from candle.
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
}

/// Sizes of a reward ensemble: what the predictor and the agent must agree on.
#[derive(Clone, PartialEq, Eq, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RewardNetSpec {
    /// Observation size.
    pub obs_dim: usize,
    /// Action size (may be 0 for an observation-only reward).
    pub act_dim: usize,
    /// Width of both hidden layers (rl-teacher: 64).
    pub hidden: usize,
    /// Number of ensemble members (at least 1).
    pub members: usize,
}

impl RewardNetSpec {
    /// Input width of each member: `obs_dim + act_dim`.
    pub fn input_dim(&self) -> usize {
        self.obs_dim.saturating_add(self.act_dim)
    }

    /// Parameters of one member:
    /// `in * h + h + h * h + h + h + 1` with `in = obs_dim + act_dim`, `h = hidden`
    /// (saturating; [`Self::validate`] rejects specs where this overflows).
    pub fn member_param_count(&self) -> usize {
        self.checked_member_param_count().unwrap_or(usize::MAX)
    }

    /// Parameters of the whole ensemble: `members * member_param_count()`, the
    /// length of [`RewardEnsemble::to_flat`] (saturating, see
    /// [`Self::member_param_count`]).
    pub fn param_count(&self) -> usize {
        self.checked_param_count().unwrap_or(usize::MAX)
    }

    /// Checks that `obs_dim + act_dim`, `hidden` and `members` are at least 1
    /// and that the parameter count fits in `usize`.
    pub fn validate(&self) -> Result<(), RewardNetError> {
        let fail = |reason| {
            Err(RewardNetError::InvalidSpec {
                spec: self.clone(),
                reason,
            })
        };
        if self.obs_dim.checked_add(self.act_dim).is_none() {
            return fail("obs_dim + act_dim overflows usize");
        }
        if self.input_dim() == 0 {
            return fail("obs_dim + act_dim must be at least 1");
        }
        if self.hidden == 0 {
            return fail("hidden must be at least 1");
        }
        if self.members == 0 {
            return fail("members must be at least 1");
        }
        if self.checked_param_count().is_none() {
            return fail("parameter count overflows usize");
        }
        Ok(())
    }

    /// `member_param_count` with overflow checks.
    fn checked_member_param_count(&self) -> Option<usize> {
        self.member_shapes()?
            .iter()
            .try_fold(0usize, |acc, s| acc.checked_add(s.numel()?))
    }

    /// `param_count` with overflow checks.
    fn checked_param_count(&self) -> Option<usize> {
        self.checked_member_param_count()?.checked_mul(self.members)
    }

    /// Shapes of one member's six tensors in flat order.
    fn member_shapes(&self) -> Option<[ParamShape; 6]> {
        let input = self.obs_dim.checked_add(self.act_dim)?;
        let h = self.hidden;
        Some([
            ParamShape::matrix(h, input),
            ParamShape::vector(h, input),
            ParamShape::matrix(h, h),
            ParamShape::vector(h, h),
            ParamShape::matrix(1, h),
            ParamShape::vector(1, h),
        ])
    }
}

/// Shape and fan-in of one parameter tensor.
#[derive(Clone, Copy, Debug)]
struct ParamShape {
    /// Output features (rows).
    out: usize,
    /// Input features (columns), `None` for a bias.
    cols: Option<usize>,
    /// The layer's fan-in (for the init bound).
    fan_in: usize,
}

impl ParamShape {
    /// A weight `[out, fan_in]`.
    fn matrix(out: usize, fan_in: usize) -> Self {
        Self {
            out,
            cols: Some(fan_in),
            fan_in,
        }
    }

    /// A bias `[out]` of a layer with this fan-in.
    fn vector(out: usize, fan_in: usize) -> Self {
        Self {
            out,
            cols: None,
            fan_in,
        }
    }

    /// Number of elements.
    fn numel(&self) -> Option<usize> {
        match self.cols {
            Some(c) => self.out.checked_mul(c),
            None => Some(self.out),
        }
    }

    /// The shape as candle dims.
    fn dims(&self) -> Vec<usize> {
        match self.cols {
            Some(c) => vec![self.out, c],
            None => vec![self.out],
        }
    }
}

/// The reward ensemble's parameters (candle `Var`s on the CPU).
///
/// Cloning is deliberately not offered: a shallow clone would share storage
/// with a trainer's variables. Copy through [`Self::to_flat`] /
/// [`Self::from_flat`] instead.
pub struct RewardEnsemble {
    /// The sizes.
    spec: RewardNetSpec,
    /// Per member, the six tensors in flat order.
    members: Vec<[Var; 6]>,
}

impl std::fmt::Debug for RewardEnsemble {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RewardEnsemble")
            .field("spec", &self.spec)
            .field("param_count", &self.spec.param_count())
            .finish_non_exhaustive()
    }
}

impl RewardEnsemble {
    /// A freshly initialised ensemble: every weight and bias uniform in
    /// `±1/sqrt(fan_in)` (PyTorch `nn.Linear`), drawn in flat order from
    /// `ChaCha8Rng::seed_from_u64(seed)`.
    pub fn new(spec: RewardNetSpec, seed: u64) -> Result<Self, RewardNetError> {
        spec.validate()?;
        let shapes = member_shapes(&spec)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut flat = Vec::with_capacity(spec.param_count());
        for _ in 0..spec.members {
            for shape in &shapes {
                // fan_in >= 1 after validate, so the range is never empty.
                let bound = 1.0 / (shape.fan_in as f32).sqrt();
                let n = shape.numel().unwrap_or(0);
                flat.extend((0..n).map(|_| rng.random_range(-bound..bound)));
            }
        }
        Self::from_flat(spec, &flat)
    }

    /// Rebuilds an ensemble from [`Self::to_flat`]'s output (order in the
    /// module docs). Fails if `flat.len() != spec.param_count()` or a value is
    /// not finite.
    pub fn from_flat(spec: RewardNetSpec, flat: &[f32]) -> Result<Self, RewardNetError> {
        spec.validate()?;
        let expected = spec.param_count();
        if flat.len() != expected {
            return Err(RewardNetError::FlatLength {
                spec,
                expected,
                got: flat.len(),
            });
        }
        if let Some((index, &value)) = flat.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(RewardNetError::NonFiniteParam { index, value });
        }
        let shapes = member_shapes(&spec)?;
        let mut members = Vec::with_capacity(spec.members);
        let mut offset = 0;
        for _ in 0..spec.members {
            let mut vars = Vec::with_capacity(6);
            for shape in &shapes {
                let n = shape.numel().unwrap_or(0);
                let chunk = flat
                    .get(offset..offset + n)
                    .ok_or(RewardNetError::FlatLength {
                        spec: spec.clone(),
                        expected,
                        got: flat.len(),
                    })?;
                vars.push(Var::from_slice(chunk, shape.dims(), &Device::Cpu)?);
                offset += n;
            }
            let vars: [Var; 6] = vars.try_into().map_err(|_| RewardNetError::InvalidSpec {
                spec: spec.clone(),
                reason: "internal: a member must have six tensors",
            })?;
            members.push(vars);
        }
        Ok(Self { spec, members })
    }

    /// All parameters as one flat vector, in the order of the module docs;
    /// its length is `spec().param_count()`.
    ///
    /// Fallible only because candle's tensor read-back is; on the CPU with
    /// `f32` it does not fail.
    pub fn to_flat(&self) -> Result<Vec<f32>, RewardNetError> {
        let mut flat = Vec::with_capacity(self.spec.param_count());
        for member in &self.members {
            for var in member {
                flat.extend(var.as_tensor().flatten_all()?.to_vec1::<f32>()?);
            }
        }
        Ok(flat)
    }

    /// The sizes.
    pub fn spec(&self) -> &RewardNetSpec {
        &self.spec
    }

    /// Per-step reward, averaged over members, for `n_steps` steps.
    ///
    /// `obs` is `[n_steps, obs_dim]` and `act` is `[n_steps, act_dim]`, both
    /// row-major. One forward per member over all rows; the member mean is
    /// accumulated in member order, so the result is deterministic. Fails on
    /// wrong lengths, non-finite inputs, or a non-finite result.
    pub fn step_rewards(
        &self,
        obs: &[f32],
        act: &[f32],
        n_steps: usize,
    ) -> Result<Vec<f32>, RewardNetError> {
        let per_member = self.member_step_rewards(obs, act, n_steps)?;
        let mut mean = vec![0f32; n_steps];
        for rewards in &per_member {
            for (m, r) in mean.iter_mut().zip(rewards) {
                *m += r;
            }
        }
        let inv = 1.0 / self.members.len() as f32;
        for m in &mut mean {
            *m *= inv;
        }
        Ok(mean)
    }

    /// Per-step reward of every member: `result[m][t]` is member `m`'s reward
    /// for step `t`. Inputs and failures as in [`Self::step_rewards`].
    pub fn member_step_rewards(
        &self,
        obs: &[f32],
        act: &[f32],
        n_steps: usize,
    ) -> Result<Vec<Vec<f32>>, RewardNetError> {
        let spec = &self.spec;
        check_len("obs (n_steps * obs_dim)", obs.len(), n_steps, spec.obs_dim)?;
        check_len("act (n_steps * act_dim)", act.len(), n_steps, spec.act_dim)?;
        check_finite("obs", obs)?;
        check_finite("act", act)?;
        if n_steps == 0 {
            return Ok(vec![Vec::new(); self.members.len()]);
        }
        let input = spec.input_dim();
        let mut x = Vec::with_capacity(n_steps * input);
        for t in 0..n_steps {
            x.extend_from_slice(&obs[t * spec.obs_dim..(t + 1) * spec.obs_dim]);
            x.extend_from_slice(&act[t * spec.act_dim..(t + 1) * spec.act_dim]);
        }
        let x = Tensor::from_vec(x, (n_steps, input), &Device::Cpu)?;
        let mut out = Vec::with_capacity(self.members.len());
        for member in &self.members {
            let params = detached(member);
            let r = forward(&params, &x)?.flatten_all()?.to_vec1::<f32>()?;
            if let Some(&bad) = r.iter().find(|v| !v.is_finite()) {
                return Err(RewardNetError::NonFiniteResult {
                    what: "step reward",
                    value: f64::from(bad),
                });
            }
            out.push(r);
        }
        Ok(out)
    }

    /// Per member, `[n_pairs, 2]` summed returns `[R_left, R_right]` of a batch;
    /// `track` keeps the autograd graph (training), otherwise parameters are
    /// detached.
    fn member_returns(
        &self,
        member: usize,
        batch: &Batch,
        track: bool,
    ) -> Result<Tensor, RewardNetError> {
        let vars = self
            .members
            .get(member)
            .ok_or(RewardNetError::InvalidSetting {
                what: "member index",
                value: member as f64,
            })?;
        let params = if track {
            vars.clone().map(|v| v.as_tensor().clone())
        } else {
            detached(vars)
        };
        let r = forward(&params, &batch.x)?;
        let r = r.reshape((2 * batch.n_pairs, batch.max_len))?;
        let r = match &batch.mask {
            Some(mask) => r.mul(mask)?,
            None => r,
        };
        Ok(r.sum(1)?.reshape((batch.n_pairs, 2))?)
    }
}

/// The six tensors of a member, detached from autograd.
fn detached(vars: &[Var; 6]) -> [Tensor; 6] {
    vars.clone().map(|v| v.as_detached_tensor())
}

/// Shapes of a validated spec's member tensors.
fn member_shapes(spec: &RewardNetSpec) -> Result<[ParamShape; 6], RewardNetError> {
    spec.member_shapes()
        .ok_or_else(|| RewardNetError::InvalidSpec {
            spec: spec.clone(),
            reason: "obs_dim + act_dim overflows usize",
        })
}

/// One member's forward: `[rows, in] -> [rows, 1]`.
fn forward(p: &[Tensor; 6], x: &Tensor) -> candle_core::Result<Tensor> {
    let h = leaky_relu(&x.matmul(&p[0].t()?)?.broadcast_add(&p[1])?)?;
    let h = leaky_relu(&h.matmul(&p[2].t()?)?.broadcast_add(&p[3])?)?;
    h.matmul(&p[4].t()?)?.broadcast_add(&p[5])
}

/// `LeakyReLU(x) = x * s` with `s = 1` where `x >= 0` and [`LEAKY_SLOPE`]
/// elsewhere; `s` is computed from a detached `x`, so the backward pass is a
/// single multiply by `s`. NaN propagates.
fn leaky_relu(x: &Tensor) -> candle_core::Result<Tensor> {
    let slope = f64::from(LEAKY_SLOPE);
    let s = x
        .detach()
        .ge(0f32)?
        .to_dtype(DType::F32)?
        .affine(1.0 - slope, slope)?;
    x.mul(&s)
}

/// Checks `got == n * dim`.
fn check_len(what: &'static str, got: usize, n: usize, dim: usize) -> Result<(), RewardNetError> {
    let expected = n
        .checked_mul(dim)
        .ok_or(RewardNetError::SizeOverflow { what })?;
    if got != expected {
        return Err(RewardNetError::Length {
            what,
            expected,
            got,
        });
    }
    Ok(())
}

/// Checks that every value is finite.
fn check_finite(what: &'static str, values: &[f32]) -> Result<(), RewardNetError> {
    match values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        Some((index, &value)) => Err(RewardNetError::NonFiniteInput { what, index, value }),
        None => Ok(()),
    }
}

/// A trajectory clip: observations and actions only. There is deliberately no
/// reward field, so the reward model cannot be trained on environment rewards.
#[derive(Clone, PartialEq, Debug, Serialize, Deserialize)]
pub struct Clip {
    /// `[len, obs_dim]`, row-major.
    pub obs: Vec<f32>,
    /// `[len, act_dim]`, row-major.
    pub act: Vec<f32>,
    /// Number of steps (at least 1).
    pub len: usize,
}

impl Clip {
    /// A validated clip: `len >= 1`, `obs.len() == len * obs_dim`,
    /// `act.len() == len * act_dim`, every value finite.
    pub fn new(
        obs: Vec<f32>,
        act: Vec<f32>,
        len: usize,
        obs_dim: usize,
        act_dim: usize,
    ) -> Result<Self, RewardNetError> {
        let clip = Self { obs, act, len };
        clip.validate(obs_dim, act_dim)?;
        Ok(clip)
    }

    /// Re-checks the invariants of [`Self::new`] (the fields are public) for
    /// the given sizes.
    pub fn validate(&self, obs_dim: usize, act_dim: usize) -> Result<(), RewardNetError> {
        if self.len == 0 {
            return Err(RewardNetError::EmptyClip);
        }
        check_len(
            "clip obs (len * obs_dim)",
            self.obs.len(),
            self.len,
            obs_dim,
        )?;
        check_len(
            "clip act (len * act_dim)",
            self.act.len(),
            self.len,
            act_dim,
        )?;
        check_finite("clip obs", &self.obs)?;
        check_finite("clip act", &self.act)
    }
}

/// Two clips and a scaled preference between them.
#[derive(Clone, PartialEq, Debug, Serialize, Deserialize)]
pub struct LabeledPair {
    /// The left clip.
    pub left: Clip,
    /// The right clip.
    pub right: Clip,
    /// Weight on the LEFT clip, in `[0, 1]`: 1 = left preferred, 0 = right
    /// preferred, 0.5 = equally good.
    pub z: f32,
}

impl LabeledPair {
    /// A labeled pair; fails unless `z` is finite and in `[0, 1]`. The clips
    /// are checked against the net's sizes when the pair is used.
    pub fn new(left: Clip, right: Clip, z: f32) -> Result<Self, RewardNetError> {
        check_z(z)?;
        Ok(Self { left, right, z })
    }

    /// Checks `z` and both clips against the sizes of `spec`.
    pub fn validate(&self, spec: &RewardNetSpec) -> Result<(), RewardNetError> {
        check_z(self.z)?;
        self.left.validate(spec.obs_dim, spec.act_dim)?;
        self.right.validate(spec.obs_dim, spec.act_dim)
    }
}

/// Checks that `z` is finite and in `[0, 1]`.
fn check_z(z: f32) -> Result<(), RewardNetError> {
    if z.is_finite() && (0.0..=1.0).contains(&z) {
        Ok(())
    } else {
        Err(RewardNetError::InvalidZ { z })
    }
}

/// How a scaled label `z` becomes the cross-entropy target.
#[derive(Clone, Copy, PartialEq, Eq, Debug, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LabelLoss {
    /// Targets `(z, 1 - z)`: the weak-preference paper's scaled cross-entropy.
    Soft,
    /// Hard targets, as in the paper's released code, which takes the class
    /// index `round(1 - z)` (index 0 = left) with Python's round-half-to-even:
    /// `z > 0.5` gives left, `z == 0.5` gives left too (`round(0.5) == 0`), and
    /// `z < 0.5` gives right.
    Rounded,
}

impl LabelLoss {
    /// Target probability of the left clip for label `z`: `z` for
    /// [`Self::Soft`]; for [`Self::Rounded`] 1 if `z >= 0.5`, else 0.
    pub fn left_target(self, z: f32) -> f32 {
        match self {
            Self::Soft => z,
            Self::Rounded => {
                if z >= 0.5 {
                    1.0
                } else {
                    0.0
                }
            }
        }
    }
}

/// One minibatch laid out for the forward pass.
struct Batch {
    /// `[2 * n_pairs * max_len, in]`: clip `2i` is pair `i`'s left clip, clip
    /// `2i + 1` its right one; clip `k` occupies rows `k * max_len ..`, zero
    /// padded past its length.
    x: Tensor,
    /// Pairs in the batch.
    n_pairs: usize,
    /// Longest clip.
    max_len: usize,
    /// `[2 * n_pairs, max_len]` 1/0 step mask, `None` if all clips have `max_len` steps.
    mask: Option<Tensor>,
    /// `[n_pairs, 2]` targets `(t, 1 - t)`.
    targets: Tensor,
    /// The raw labels.
    z: Vec<f32>,
}

/// Lays out `pairs[idx]` (already validated against `spec`) as a [`Batch`].
fn build_batch(
    spec: &RewardNetSpec,
    pairs: &[&LabeledPair],
    idx: &[usize],
    loss: LabelLoss,
) -> Result<Batch, RewardNetError> {
    let chosen: Vec<&LabeledPair> = idx
        .iter()
        .map(|&i| {
            pairs.get(i).copied().ok_or(RewardNetError::InvalidSetting {
                what: "pair index",
                value: i as f64,
            })
        })
        .collect::<Result<_, _>>()?;
    let n_pairs = chosen.len();
    let clips = || chosen.iter().flat_map(|p| [&p.left, &p.right]);
    let max_len = clips().map(|c| c.len).max().unwrap_or(0);
    let equal = clips().all(|c| c.len == max_len);
    let input = spec.input_dim();
    let rows = 2 * n_pairs * max_len;
    let mut x = vec![0f32; rows * input];
    let mut mask = if equal {
        Vec::new()
    } else {
        vec![0f32; 2 * n_pairs * max_len]
    };
    for (k, clip) in clips().enumerate() {
        for t in 0..clip.len {
            let row = k * max_len + t;
            let dst = &mut x[row * input..(row + 1) * input];
            dst[..spec.obs_dim]
                .copy_from_slice(&clip.obs[t * spec.obs_dim..(t + 1) * spec.obs_dim]);
            dst[spec.obs_dim..]
                .copy_from_slice(&clip.act[t * spec.act_dim..(t + 1) * spec.act_dim]);
            if !equal {
                mask[row] = 1.0;
            }
        }
    }
    let x = Tensor::from_vec(x, (rows, input), &Device::Cpu)?;
    let mask = if equal {
        None
    } else {
        Some(Tensor::from_vec(
            mask,
            (2 * n_pairs, max_len),
            &Device::Cpu,
        )?)
    };
    let z: Vec<f32> = chosen.iter().map(|p| p.z).collect();
    let targets: Vec<f32> = z
        .iter()
        .flat_map(|&z| {
            let t = loss.left_target(z);
            [t, 1.0 - t]
        })
        .collect();
    let targets = Tensor::from_vec(targets, (n_pairs, 2), &Device::Cpu)?;
    Ok(Batch {
        x,
        n_pairs,
        max_len,
        mask,
        targets,
        z,
    })
}

/// Mean cross-entropy of `[n_pairs, 2]` returns against the batch targets.
fn batch_loss(returns: &Tensor, batch: &Batch) -> candle_core::Result<Tensor> {
    let logp = candle_nn::ops::log_softmax(returns, D::Minus1)?;
    logp.mul(&batch.targets)?
        .sum_all()?
        .affine(-1.0 / batch.n_pairs as f64, 0.0)
}

/// Validates every pair against `spec`, naming the first bad one.
fn validate_pairs(spec: &RewardNetSpec, pairs: &[&LabeledPair]) -> Result<(), RewardNetError> {
    for (index, pair) in pairs.iter().enumerate() {
        pair.validate(spec).map_err(|e| RewardNetError::Pair {
            index,
            source: Box::new(e),
        })?;
    }
    Ok(())
}

/// Trains a [`RewardEnsemble`] from labeled pairs: one Adam per member
/// (`candle_nn::AdamW`, weight decay 0, betas 0.9/0.999, eps 1e-8).
pub struct EnsembleTrainer {
    /// The ensemble; the optimizers hold the same `Var`s.
    ensemble: RewardEnsemble,
    /// One optimizer per member.
    optimizers: Vec<AdamW>,
    /// Label handling.
    loss: LabelLoss,
}

impl std::fmt::Debug for EnsembleTrainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EnsembleTrainer")
            .field("ensemble", &self.ensemble)
            .field("loss", &self.loss)
            .field("lr", &self.learning_rate())
            .finish_non_exhaustive()
    }
}

impl EnsembleTrainer {
    /// A trainer around `RewardEnsemble::new(spec, seed)`.
    pub fn new(
        spec: RewardNetSpec,
        seed: u64,
        lr: f64,
        loss: LabelLoss,
    ) -> Result<Self, RewardNetError> {
        Self::with_ensemble(RewardEnsemble::new(spec, seed)?, lr, loss)
    }

    /// A trainer around an existing ensemble (for example one restored with
    /// [`RewardEnsemble::from_flat`]); the Adam moments start at zero.
    pub fn with_ensemble(
        ensemble: RewardEnsemble,
        lr: f64,
        loss: LabelLoss,
    ) -> Result<Self, RewardNetError> {
        if !(lr.is_finite() && lr > 0.0) {
            return Err(RewardNetError::InvalidSetting {
                what: "learning rate",
                value: lr,
            });
        }
        let params = ParamsAdamW {
            lr,
            beta1: BETA1,
            beta2: BETA2,
            eps: ADAM_EPS,
            weight_decay: 0.0,
        };
        let optimizers = ensemble
            .members
            .iter()
            .map(|vars| AdamW::new(vars.to_vec(), params.clone()))
            .collect::<Result<_, _>>()?;
        Ok(Self {
            ensemble,
            optimizers,
            loss,
        })
    }

    /// One epoch. For each member in turn: draw `pairs.len()` indices uniformly
    /// with replacement from `rng` (a fresh bootstrap resample, see the module
    /// docs), and take one Adam step per minibatch of `batch_size` of them (the
    /// last one may be smaller). Returns the mean per-pair loss over all
    /// members' minibatches, measured before each step.
    ///
    /// All pairs are validated before any update; an invalid pair, an empty
    /// slice, `batch_size == 0` or a non-finite loss is an error.
    pub fn train_epoch(
        &mut self,
        pairs: &[&LabeledPair],
        batch_size: usize,
        rng: &mut ChaCha8Rng,
    ) -> Result<f64, RewardNetError> {
        if pairs.is_empty() {
            return Err(RewardNetError::NoPairs);
        }
        if batch_size == 0 {
            return Err(RewardNetError::InvalidSetting {
                what: "batch size",
                value: 0.0,
            });
        }
        validate_pairs(&self.ensemble.spec, pairs)?;
        let n = pairs.len();
        let mut total = 0f64;
        let mut count = 0usize;
        for member in 0..self.ensemble.members.len() {
            let order: Vec<usize> = (0..n).map(|_| rng.random_range(0..n)).collect();
            for idx in order.chunks(batch_size) {
                let batch = build_batch(&self.ensemble.spec, pairs, idx, self.loss)?;
                let returns = self.ensemble.member_returns(member, &batch, true)?;
                let loss = batch_loss(&returns, &batch)?;
                let value = f64::from(loss.to_scalar::<f32>()?);
                if !value.is_finite() {
                    return Err(RewardNetError::NonFiniteResult {
                        what: "training loss",
                        value,
                    });
                }
                let opt =
                    self.optimizers
                        .get_mut(member)
                        .ok_or(RewardNetError::InvalidSetting {
                            what: "member index",
                            value: member as f64,
                        })?;
                opt.backward_step(&loss)?;
                total += value * idx.len() as f64;
                count += idx.len();
            }
        }
        Ok(total / count as f64)
    }

    /// Mean per-pair loss over all members and pairs, without updating.
    pub fn loss(&self, pairs: &[&LabeledPair]) -> Result<f64, RewardNetError> {
        if pairs.is_empty() {
            return Err(RewardNetError::NoPairs);
        }
        validate_pairs(&self.ensemble.spec, pairs)?;
        let all: Vec<usize> = (0..pairs.len()).collect();
        let mut total = 0f64;
        for idx in all.chunks(EVAL_CHUNK) {
            let batch = build_batch(&self.ensemble.spec, pairs, idx, self.loss)?;
            for member in 0..self.ensemble.members.len() {
                let returns = self.ensemble.member_returns(member, &batch, false)?;
                let loss = batch_loss(&returns, &batch)?.to_scalar::<f32>()?;
                total += f64::from(loss) * idx.len() as f64;
            }
        }
        let mean = total / (pairs.len() * self.ensemble.members.len()) as f64;
        if !mean.is_finite() {
            return Err(RewardNetError::NonFiniteResult {
                what: "loss",
                value: mean,
            });
        }
        Ok(mean)
    }

    /// Fraction of the pairs with `z != 0.5` on which the ensemble agrees with
    /// the label: `mean_m P_m[left > right] > 0.5` equals `z > 0.5`. NaN if no
    /// pair has `z != 0.5`.
    pub fn accuracy(&self, pairs: &[&LabeledPair]) -> Result<f64, RewardNetError> {
        validate_pairs(&self.ensemble.spec, pairs)?;
        let decided: Vec<usize> = (0..pairs.len()).filter(|&i| pairs[i].z != 0.5).collect();
        if decided.is_empty() {
            return Ok(f64::NAN);
        }
        let members = self.ensemble.members.len();
        let mut correct = 0usize;
        for idx in decided.chunks(EVAL_CHUNK) {
            let batch = build_batch(&self.ensemble.spec, pairs, idx, self.loss)?;
            let mut p_left = vec![0f64; batch.n_pairs];
            for member in 0..members {
                let returns = self
                    .ensemble
                    .member_returns(member, &batch, false)?
                    .to_vec2::<f32>()?;
                for (p, r) in p_left.iter_mut().zip(&returns) {
                    let (left, right) = (f64::from(r[0]), f64::from(r[1]));
                    *p += sigmoid(left - right);
                }
            }
            correct += p_left
                .iter()
                .zip(&batch.z)
                .filter(|&(&p, &z)| (p / members as f64 > 0.5) == (z > 0.5))
                .count();
        }
        Ok(correct as f64 / decided.len() as f64)
    }

    /// The ensemble being trained.
    pub fn ensemble(&self) -> &RewardEnsemble {
        &self.ensemble
    }

    /// `self.ensemble().to_flat()`.
    pub fn to_flat(&self) -> Result<Vec<f32>, RewardNetError> {
        self.ensemble.to_flat()
    }

    /// The label handling.
    pub fn label_loss(&self) -> LabelLoss {
        self.loss
    }

    /// The Adam learning rate.
    pub fn learning_rate(&self) -> f64 {
        self.optimizers
            .first()
            .map_or(f64::NAN, Optimizer::learning_rate)
    }
}

/// `1 / (1 + exp(-x))`, stable for large `|x|`.
fn sigmoid(x: f64) -> f64 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_distr::StandardNormal;

    fn spec(obs_dim: usize, act_dim: usize, hidden: usize, members: usize) -> RewardNetSpec {
        RewardNetSpec {
            obs_dim,
            act_dim,
            hidden,
            members,
        }
    }

    fn normal_vec(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
        (0..n)
            .map(|_| rng.sample::<f32, _>(StandardNormal))
            .collect()
    }

    /// Plain-Rust f64 forward of member `m` straight from the flat vector, in
    /// the documented order.
    fn reference_reward(s: &RewardNetSpec, flat: &[f32], m: usize, x: &[f32]) -> f64 {
        let (i, h) = (s.input_dim(), s.hidden);
        let mut p = &flat[m * s.member_param_count()..];
        let mut take = |n: usize| {
            let (a, b) = p.split_at(n);
            p = b;
            a.iter().map(|&v| f64::from(v)).collect::<Vec<f64>>()
        };
        let (w1, b1, w2, b2, w3, b3) =
            (take(h * i), take(h), take(h * h), take(h), take(h), take(1));
        let leaky = |v: f64| if v >= 0.0 { v } else { 0.01 * v };
        let h1: Vec<f64> = (0..h)
            .map(|o| leaky(b1[o] + (0..i).map(|k| w1[o * i + k] * f64::from(x[k])).sum::<f64>()))
            .collect();
        let h2: Vec<f64> = (0..h)
            .map(|o| leaky(b2[o] + (0..h).map(|k| w2[o * h + k] * h1[k]).sum::<f64>()))
            .collect();
        b3[0] + (0..h).map(|k| w3[k] * h2[k]).sum::<f64>()
    }

    #[test]
    fn param_count_and_layout_match_reference_forward() {
        let s = spec(3, 2, 5, 2);
        assert_eq!(s.member_param_count(), 5 * 5 + 5 + 25 + 5 + 5 + 1);
        assert_eq!(s.param_count(), 2 * 66);
        let net = RewardEnsemble::new(s.clone(), 7).unwrap();
        let flat = net.to_flat().unwrap();
        assert_eq!(flat.len(), s.param_count());
        // Init bounds: fc1 uses 1/sqrt(5), fc2 and out 1/sqrt(5) too (hidden = 5).
        assert!(flat.iter().all(|v| v.abs() <= 1.0 / 5f32.sqrt()));
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let n = 4;
        let obs = normal_vec(&mut rng, n * 3);
        let act = normal_vec(&mut rng, n * 2);
        let per = net.member_step_rewards(&obs, &act, n).unwrap();
        let mean = net.step_rewards(&obs, &act, n).unwrap();
        for t in 0..n {
            let x: Vec<f32> = obs[t * 3..t * 3 + 3]
                .iter()
                .chain(&act[t * 2..t * 2 + 2])
                .copied()
                .collect();
            let r0 = reference_reward(&s, &flat, 0, &x);
            let r1 = reference_reward(&s, &flat, 1, &x);
            assert!((f64::from(per[0][t]) - r0).abs() < 1e-5);
            assert!((f64::from(per[1][t]) - r1).abs() < 1e-5);
            assert!((f64::from(mean[t]) - (r0 + r1) / 2.0).abs() < 1e-5);
        }
    }

    #[test]
    fn seeds_are_deterministic_and_distinct() {
        let s = spec(4, 2, 8, 3);
        let a = RewardEnsemble::new(s.clone(), 3)
            .unwrap()
            .to_flat()
            .unwrap();
        let b = RewardEnsemble::new(s.clone(), 3)
            .unwrap()
            .to_flat()
            .unwrap();
        let c = RewardEnsemble::new(s, 4).unwrap().to_flat().unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn flat_round_trip_gives_identical_rewards() {
        let s = spec(11, 3, 64, 3);
        let net = RewardEnsemble::new(s.clone(), 42).unwrap();
        let copy = RewardEnsemble::from_flat(s.clone(), &net.to_flat().unwrap()).unwrap();
        assert_eq!(copy.spec(), &s);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let obs = normal_vec(&mut rng, 100 * 11);
        let act = normal_vec(&mut rng, 100 * 3);
        let a = net.step_rewards(&obs, &act, 100).unwrap();
        let b = copy.step_rewards(&obs, &act, 100).unwrap();
        assert_eq!(a, b);
        assert_eq!(
            net.member_step_rewards(&obs, &act, 100).unwrap(),
            copy.member_step_rewards(&obs, &act, 100).unwrap()
        );
        assert!(net.step_rewards(&[], &[], 0).unwrap().is_empty());
    }

    #[test]
    fn from_flat_rejects_wrong_length_and_non_finite() {
        let s = spec(2, 1, 4, 2);
        let n = s.param_count();
        let err = RewardEnsemble::from_flat(s.clone(), &vec![0.0; n - 1]).unwrap_err();
        assert!(
            matches!(err, RewardNetError::FlatLength { expected, got, .. } if expected == n && got == n - 1)
        );
        let msg = err.to_string();
        assert!(
            msg.contains(&n.to_string()) && msg.contains(&(n - 1).to_string()),
            "{msg}"
        );
        assert!(RewardEnsemble::from_flat(s.clone(), &vec![0.0; n + 1]).is_err());
        let mut bad = vec![0.0; n];
        bad[3] = f32::NAN;
        assert!(matches!(
            RewardEnsemble::from_flat(s, &bad),
            Err(RewardNetError::NonFiniteParam { index: 3, .. })
        ));
        assert!(matches!(
            RewardEnsemble::new(spec(2, 1, 0, 2), 0),
            Err(RewardNetError::InvalidSpec { .. })
        ));
        assert!(RewardEnsemble::new(spec(2, 1, 4, 0), 0).is_err());
        assert!(RewardEnsemble::new(spec(0, 0, 4, 1), 0).is_err());
        assert!(spec(usize::MAX, 1, 4, 1).validate().is_err());
        assert!(spec(1, 1, usize::MAX, 1).validate().is_err());
    }

    #[test]
    fn step_rewards_validate_inputs() {
        let net = RewardEnsemble::new(spec(3, 2, 4, 2), 0).unwrap();
        assert!(matches!(
            net.step_rewards(&[0.0; 8], &[0.0; 6], 3),
            Err(RewardNetError::Length {
                expected: 9,
                got: 8,
                ..
            })
        ));
        assert!(net.step_rewards(&[0.0; 9], &[0.0; 5], 3).is_err());
        let mut obs = [0.0; 9];
        obs[4] = f32::INFINITY;
        assert!(matches!(
            net.step_rewards(&obs, &[0.0; 6], 3),
            Err(RewardNetError::NonFiniteInput { index: 4, .. })
        ));
        let mut act = [0.0; 6];
        act[0] = f32::NAN;
        assert!(net.member_step_rewards(&[0.0; 9], &act, 3).is_err());
        assert!(net.step_rewards(&[0.0; 9], &[0.0; 6], usize::MAX).is_err());
    }

    #[test]
    fn clip_and_pair_validation() {
        assert!(Clip::new(vec![0.0; 6], vec![0.0; 2], 2, 3, 1).is_ok());
        assert!(Clip::new(vec![0.0; 5], vec![0.0; 2], 2, 3, 1).is_err());
        assert!(Clip::new(vec![0.0; 6], vec![0.0; 3], 2, 3, 1).is_err());
        assert!(matches!(
            Clip::new(vec![], vec![], 0, 3, 1),
            Err(RewardNetError::EmptyClip)
        ));
        let mut obs = vec![0.0; 6];
        obs[2] = f32::NAN;
        assert!(matches!(
            Clip::new(obs, vec![0.0; 2], 2, 3, 1),
            Err(RewardNetError::NonFiniteInput { index: 2, .. })
        ));
        let c = Clip::new(vec![0.0; 6], vec![0.0; 2], 2, 3, 1).unwrap();
        for z in [0.0, 0.5, 1.0] {
            assert!(LabeledPair::new(c.clone(), c.clone(), z).is_ok());
        }
        for z in [1.2, -0.1, f32::NAN, f32::INFINITY] {
            assert!(matches!(
                LabeledPair::new(c.clone(), c.clone(), z),
                Err(RewardNetError::InvalidZ { .. })
            ));
        }
        // Public fields can be bypassed; the trainer re-validates against its spec.
        let mut trainer = EnsembleTrainer::new(spec(3, 1, 4, 1), 0, 1e-3, LabelLoss::Soft).unwrap();
        let wrong_dims = LabeledPair::new(
            c.clone(),
            Clip::new(vec![0.0; 4], vec![0.0; 4], 2, 2, 2).unwrap(),
            1.0,
        )
        .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let err = trainer
            .train_epoch(&[&wrong_dims], 4, &mut rng)
            .unwrap_err();
        assert!(
            matches!(err, RewardNetError::Pair { index: 0, .. }),
            "{err}"
        );
        let mut bad_z = LabeledPair::new(c.clone(), c.clone(), 1.0).unwrap();
        bad_z.z = 2.0;
        assert!(trainer.accuracy(&[&bad_z]).is_err());
        let ok = LabeledPair::new(c.clone(), c, 1.0).unwrap();
        assert!(trainer.train_epoch(&[], 4, &mut rng).is_err());
        assert!(trainer.train_epoch(&[&ok], 0, &mut rng).is_err());
        assert!(EnsembleTrainer::new(spec(3, 1, 4, 1), 0, 0.0, LabelLoss::Soft).is_err());
        assert!(EnsembleTrainer::new(spec(3, 1, 4, 1), 0, f64::NAN, LabelLoss::Soft).is_err());
    }

    /// One member, obs_dim 1, act_dim 1, hidden 1, with fc1 = [1, 0], every
    /// other weight 1 and every bias 0, so r(obs, act) = obs for obs >= 0.
    fn identity_trainer(loss: LabelLoss) -> EnsembleTrainer {
        let s = spec(1, 1, 1, 1);
        let flat = [1.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0];
        let net = RewardEnsemble::from_flat(s, &flat).unwrap();
        EnsembleTrainer::with_ensemble(net, 1e-3, loss).unwrap()
    }

    fn clip(obs: &[f32]) -> Clip {
        Clip::new(obs.to_vec(), vec![0.0; obs.len()], obs.len(), 1, 1).unwrap()
    }

    #[test]
    fn soft_loss_matches_hand_computation() {
        // R_left = 1.0 + 0.5 = 1.5, R_right = 0.25 + 0.25 = 0.5, difference 1.
        // P_left = sigmoid(1) = 0.7310586, log P_left = -0.3132617,
        // log P_right = log(0.2689414) = -1.3132617.
        // z = 0.8: loss = -(0.8 * -0.3132617 + 0.2 * -1.3132617)
        //               = 0.2506093 + 0.2626523 = 0.5132617.
        let t = identity_trainer(LabelLoss::Soft);
        let pair = LabeledPair::new(clip(&[1.0, 0.5]), clip(&[0.25, 0.25]), 0.8).unwrap();
        let loss = t.loss(&[&pair]).unwrap();
        assert!((loss - 0.513_261_7).abs() < 1e-5, "{loss}");
        // Swapping sides and z gives the same loss.
        let swapped = LabeledPair::new(clip(&[0.25, 0.25]), clip(&[1.0, 0.5]), 0.2).unwrap();
        assert!((t.loss(&[&swapped]).unwrap() - 0.513_261_7).abs() < 1e-5);
        // Unequal lengths: R_right = 0.5 from one step. Same numbers.
        let unequal = LabeledPair::new(clip(&[1.0, 0.5]), clip(&[0.5]), 0.8).unwrap();
        assert!((t.loss(&[&unequal]).unwrap() - 0.513_261_7).abs() < 1e-5);
        // Mixed with a second pair of another length, the mean is still exact:
        // the second pair has R_left = R_right = 3, loss = ln 2 = 0.6931472.
        let tie = LabeledPair::new(clip(&[1.0, 1.0, 1.0]), clip(&[3.0]), 0.5).unwrap();
        let both = t.loss(&[&unequal, &tie]).unwrap();
        assert!(
            (both - (0.513_261_7 + std::f64::consts::LN_2) / 2.0).abs() < 1e-5,
            "{both}"
        );
        assert!((t.accuracy(&[&unequal, &tie]).unwrap() - 1.0).abs() < 1e-12);
        assert!(t.accuracy(&[&tie]).unwrap().is_nan());
        // Large returns stay finite (stable log-softmax): difference 200.
        let far = LabeledPair::new(clip(&[100.0, 100.0]), clip(&[0.0, 0.0]), 0.0).unwrap();
        assert!((t.loss(&[&far]).unwrap() - 200.0).abs() < 1e-3);
    }

    #[test]
    fn rounded_labels_follow_python_round() {
        assert_eq!(LabelLoss::Rounded.left_target(0.5), 1.0);
        assert_eq!(LabelLoss::Rounded.left_target(0.3), 0.0);
        assert_eq!(LabelLoss::Rounded.left_target(0.7), 1.0);
        assert_eq!(LabelLoss::Rounded.left_target(0.499_999_97), 0.0);
        assert_eq!(LabelLoss::Soft.left_target(0.3), 0.3);
        // Same pair as the soft test: loss is -log P_left = 0.3132617 for z = 0.5
        // and -log P_right = 1.3132617 for z = 0.3.
        let t = identity_trainer(LabelLoss::Rounded);
        let half = LabeledPair::new(clip(&[1.0, 0.5]), clip(&[0.25, 0.25]), 0.5).unwrap();
        let low = LabeledPair::new(clip(&[1.0, 0.5]), clip(&[0.25, 0.25]), 0.3).unwrap();
        assert!((t.loss(&[&half]).unwrap() - 0.313_261_7).abs() < 1e-5);
        assert!((t.loss(&[&low]).unwrap() - 1.313_261_7).abs() < 1e-5);
        assert_eq!(serde_name(LabelLoss::Rounded), "rounded");
    }

    /// The serde name of a `LabelLoss`, through serde's derive (no JSON crate
    /// needed): deserialize from the lowercase string and compare.
    fn serde_name(l: LabelLoss) -> &'static str {
        use serde::de::IntoDeserializer;
        use serde::de::value::{Error, StrDeserializer};
        for name in ["soft", "rounded"] {
            let d: StrDeserializer<'_, Error> = name.into_deserializer();
            if LabelLoss::deserialize(d).ok() == Some(l) {
                return name;
            }
        }
        "?"
    }

    #[test]
    fn a_training_step_lowers_the_loss_and_moves_only_via_adam() {
        let s = spec(2, 1, 8, 2);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let pairs: Vec<LabeledPair> = (0..16)
            .map(|_| {
                let l =
                    Clip::new(normal_vec(&mut rng, 10), normal_vec(&mut rng, 5), 5, 2, 1).unwrap();
                let r =
                    Clip::new(normal_vec(&mut rng, 10), normal_vec(&mut rng, 5), 5, 2, 1).unwrap();
                let z = if l.obs.iter().sum::<f32>() > r.obs.iter().sum::<f32>() {
                    1.0
                } else {
                    0.0
                };
                LabeledPair::new(l, r, z).unwrap()
            })
            .collect();
        let refs: Vec<&LabeledPair> = pairs.iter().collect();
        let mut t = EnsembleTrainer::new(s, 1, 1e-2, LabelLoss::Soft).unwrap();
        let before = t.loss(&refs).unwrap();
        let flat0 = t.to_flat().unwrap();
        for _ in 0..20 {
            t.train_epoch(&refs, 8, &mut rng).unwrap();
        }
        let after = t.loss(&refs).unwrap();
        assert!(after < before, "{before} -> {after}");
        assert_ne!(flat0, t.to_flat().unwrap());
        // The ensemble view and the trainer agree.
        assert_eq!(t.ensemble().to_flat().unwrap(), t.to_flat().unwrap());
    }

    /// Synthetic task: 50-step clips, obs_dim 11, act_dim 3, i.i.d. N(0, 1)
    /// steps plus a per-clip offset of scale `shift`, and a hidden linear
    /// reward `w . (obs, act)`. `label` maps `R_left - R_right` to `z`. Trains
    /// on 240 pairs (3 members, minibatch 32) and returns the held-out (60
    /// pairs) accuracy before training and after each epoch, stopping early
    /// once it exceeds 0.9.
    fn synthetic_run(
        loss: LabelLoss,
        shift: f32,
        label: fn(f64) -> f32,
        max_epochs: usize,
    ) -> Vec<f64> {
        let (od, ad, len) = (11, 3, 50);
        let s = spec(od, ad, 64, 3);
        let mut rng = ChaCha8Rng::seed_from_u64(2024);
        let w = normal_vec(&mut rng, od + ad);
        let make_clip = |rng: &mut ChaCha8Rng| {
            let offset: Vec<f32> = normal_vec(rng, od + ad).iter().map(|v| v * shift).collect();
            let mut obs = normal_vec(rng, len * od);
            let mut act = normal_vec(rng, len * ad);
            let mut ret = 0f64;
            for t in 0..len {
                for k in 0..od {
                    obs[t * od + k] += offset[k];
                    ret += f64::from(w[k] * obs[t * od + k]);
                }
                for k in 0..ad {
                    act[t * ad + k] += offset[od + k];
                    ret += f64::from(w[od + k] * act[t * ad + k]);
                }
            }
            (Clip::new(obs, act, len, od, ad).unwrap(), ret)
        };
        let pairs: Vec<LabeledPair> = (0..300)
            .map(|_| {
                let (l, rl) = make_clip(&mut rng);
                let (r, rr) = make_clip(&mut rng);
                LabeledPair::new(l, r, label(rl - rr)).unwrap()
            })
            .collect();
        let refs: Vec<&LabeledPair> = pairs.iter().collect();
        let (train, held_out) = refs.split_at(240);
        let mut t = EnsembleTrainer::new(s.clone(), 11, 1e-3, loss).unwrap();
        let mut accs = vec![t.accuracy(held_out).unwrap()];
        for _ in 0..max_epochs {
            t.train_epoch(train, 32, &mut rng).unwrap();
            accs.push(t.accuracy(held_out).unwrap());
            if accs.last().is_some_and(|&a| a > 0.9) {
                break;
            }
        }
        // The agent's view (flat copy, mean step rewards summed per clip) ranks
        // held-out clips like the trainer's batched path.
        let agent = RewardEnsemble::from_flat(s, &t.to_flat().unwrap()).unwrap();
        let decided: Vec<&&LabeledPair> = held_out.iter().filter(|p| p.z != 0.5).collect();
        let ret = |c: &Clip| -> f32 {
            agent
                .step_rewards(&c.obs, &c.act, c.len)
                .unwrap()
                .iter()
                .sum()
        };
        let agree = decided
            .iter()
            .filter(|p| (ret(&p.left) > ret(&p.right)) == (p.z > 0.5))
            .count();
        let agent_acc = agree as f64 / decided.len() as f64;
        let last = accs.last().copied().unwrap_or(0.0);
        assert!(
            (agent_acc - last).abs() < 0.1,
            "agent {agent_acc} vs trainer {last}"
        );
        accs
    }

    fn check_learning(name: &str, accs: &[f64]) {
        let (first, last) = (accs[0], accs[accs.len() - 1]);
        eprintln!(
            "{name}: held-out accuracy {first:.3} -> {last:.3} in {} epochs: {accs:.2?}",
            accs.len() - 1
        );
        assert!(first < 0.75, "{name}: untrained accuracy {first}");
        assert!(
            last > 0.85,
            "{name}: accuracy {last} after {} epochs",
            accs.len() - 1
        );
    }

    #[test]
    fn learns_hidden_linear_reward_from_soft_labels() {
        let start = std::time::Instant::now();
        let accs = synthetic_run(LabelLoss::Soft, 0.0, |d| sigmoid(d / 5.0) as f32, 40);
        check_learning("soft", &accs);
        eprintln!("soft: {:.2?}", start.elapsed());
    }

    #[test]
    fn learns_hidden_linear_reward_from_rounded_hard_labels() {
        let start = std::time::Instant::now();
        // Hard labels, with exact-looking ties (|d| < 1) labeled 0.5.
        let hard = |d: f64| {
            if d.abs() < 1.0 {
                0.5
            } else if d > 0.0 {
                1.0
            } else {
                0.0
            }
        };
        let accs = synthetic_run(LabelLoss::Rounded, 0.0, hard, 40);
        check_learning("rounded", &accs);
        eprintln!("rounded: {:.2?}", start.elapsed());
    }
}
