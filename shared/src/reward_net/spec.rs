//! The ensemble's sizes ([`RewardNetSpec`], the shapes of a member's tensors) and the errors of
//! the reward net, which name the sizes an input was checked against (one module, so that the
//! two need not import each other), with the length and finiteness checks every input passes.

use serde::{Deserialize, Serialize};

pub use rlhps_run::config::RewardActivation;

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
    /// [`EnsembleTrainer::train_epoch`](super::EnsembleTrainer::train_epoch) or
    /// [`EnsembleTrainer::loss`](super::EnsembleTrainer::loss) got no pairs.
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
    /// What follows each hidden layer (`[predictor] activation`); absent in older specs:
    /// LeakyReLU.
    #[serde(default)]
    pub activation: RewardActivation,
    /// The input carries each action's square after the actions (`[predictor] action_squares`),
    /// so a control cost `-c |a|^2` is a linear function of the input; absent in older specs:
    /// false.
    #[serde(default)]
    pub action_squares: bool,
}

impl RewardNetSpec {
    /// The run's reward net: its robot's observation and action sizes and the `[predictor]`
    /// settings (width, members, activation). Every process that reads a run's weights builds
    /// its spec here, so they all agree.
    pub fn of_run(config: &rlhps_run::config::RunConfig) -> Self {
        let (_, act_dim, _) = config.dims();
        let p = &config.predictor;
        RewardNetSpec {
            obs_dim: config.reward_obs_dim(),
            act_dim,
            hidden: p.hidden,
            members: p.members,
            activation: p.activation,
            action_squares: p.action_squares,
        }
    }

    /// Appends step `t`'s input row to `x`: its observation (of `obs`, `[.., obs_dim]`), its
    /// action (of `act`, `[.., act_dim]`) and, with `action_squares`, each action's square. Every
    /// forward, the trainer's and the agent's, builds its rows here.
    pub fn push_input(&self, obs: &[f32], act: &[f32], t: usize, x: &mut Vec<f32>) {
        let start = x.len();
        x.resize(start + self.input_dim(), 0.0);
        self.write_input(obs, act, t, &mut x[start..]);
    }

    /// [`Self::push_input`] into `dst`, a row of [`Self::input_dim`] values.
    pub fn write_input(&self, obs: &[f32], act: &[f32], t: usize, dst: &mut [f32]) {
        let (o, k) = (self.obs_dim, self.act_dim);
        let a = &act[t * k..(t + 1) * k];
        dst[..o].copy_from_slice(&obs[t * o..(t + 1) * o]);
        dst[o..o + k].copy_from_slice(a);
        if self.action_squares {
            for (d, v) in dst[o + k..].iter_mut().zip(a) {
                *d = v * v;
            }
        }
    }

    /// Input width of each member: `obs_dim + act_dim`, plus `act_dim` with `action_squares`
    /// (saturating; [`Self::validate`] rejects specs where this overflows).
    pub fn input_dim(&self) -> usize {
        self.checked_input_dim().unwrap_or(usize::MAX)
    }

    /// `input_dim` with overflow checks.
    fn checked_input_dim(&self) -> Option<usize> {
        let squares = if self.action_squares { self.act_dim } else { 0 };
        self.obs_dim.checked_add(self.act_dim)?.checked_add(squares)
    }

    /// Parameters of one member:
    /// `in * h + h + h * h + h + h + 1` with `in` the [input width](Self::input_dim), `h = hidden`
    /// (saturating; [`Self::validate`] rejects specs where this overflows).
    pub fn member_param_count(&self) -> usize {
        self.checked_member_param_count().unwrap_or(usize::MAX)
    }

    /// Sets every member's first-layer weights on the action inputs to zero in the flat
    /// parameters `flat` (of length [`Self::param_count`]; anything else is left as it is): the
    /// net then computes `r(obs)` alone, whatever actions it is given (their squares' weights,
    /// with `action_squares`, are zeroed too).
    pub fn zero_action_weights(&self, flat: &mut [f32]) {
        let (input, per_member) = (self.input_dim(), self.member_param_count());
        if flat.len() != self.param_count() || per_member == 0 {
            return;
        }
        for member in flat.chunks_mut(per_member) {
            for row in member[..self.hidden * input].chunks_mut(input) {
                row[self.obs_dim..].fill(0.0);
            }
        }
    }

    /// Parameters of the whole ensemble: `members * member_param_count()`, the
    /// length of [`RewardEnsemble::to_flat`](super::RewardEnsemble::to_flat) (saturating, see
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
        if self.checked_input_dim().is_none() {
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
        let input = self.checked_input_dim()?;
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
pub(super) struct ParamShape {
    /// Output features (rows).
    out: usize,
    /// Input features (columns), `None` for a bias.
    cols: Option<usize>,
    /// The layer's fan-in (for the init bound).
    pub(super) fan_in: usize,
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
    pub(super) fn numel(&self) -> Option<usize> {
        match self.cols {
            Some(c) => self.out.checked_mul(c),
            None => Some(self.out),
        }
    }

    /// The shape as candle dims.
    pub(super) fn dims(&self) -> Vec<usize> {
        match self.cols {
            Some(c) => vec![self.out, c],
            None => vec![self.out],
        }
    }
}

/// Names of a member's six tensors, in flat order. In a saved ensemble member `m`'s tensor `name`
/// is `member.<m>.<name>` (`member.0.fc1.weight`), as candle's `VarBuilder` paths name them.
pub const MEMBER_TENSORS: [&str; 6] = [
    "fc1.weight",
    "fc1.bias",
    "fc2.weight",
    "fc2.bias",
    "out.weight",
    "out.bias",
];

impl RewardNetSpec {
    /// Every tensor of the ensemble in flat order, with its name (`member.<m>.<tensor>`, see
    /// [`MEMBER_TENSORS`]) and shape: consecutive slices of
    /// [`RewardEnsemble::to_flat`](super::RewardEnsemble::to_flat) of these shapes are these
    /// tensors. Fails as [`Self::validate`] does.
    pub fn named_shapes(&self) -> Result<Vec<(String, Vec<usize>)>, RewardNetError> {
        self.validate()?;
        let shapes = member_shapes(self)?;
        Ok((0..self.members)
            .flat_map(|m| {
                MEMBER_TENSORS
                    .iter()
                    .zip(&shapes)
                    .map(move |(name, shape)| (format!("member.{m}.{name}"), shape.dims()))
            })
            .collect())
    }
}

/// Shapes of a validated spec's member tensors.
pub(super) fn member_shapes(spec: &RewardNetSpec) -> Result<[ParamShape; 6], RewardNetError> {
    spec.member_shapes()
        .ok_or_else(|| RewardNetError::InvalidSpec {
            spec: spec.clone(),
            reason: "obs_dim + act_dim overflows usize",
        })
}

/// Checks `got == n * dim`.
pub(super) fn check_len(
    what: &'static str,
    got: usize,
    n: usize,
    dim: usize,
) -> Result<(), RewardNetError> {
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
pub(super) fn check_finite(what: &'static str, values: &[f32]) -> Result<(), RewardNetError> {
    match values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        Some((index, &value)) => Err(RewardNetError::NonFiniteInput { what, index, value }),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use crate::reward_net::test_util::spec;

    #[test]
    fn named_shapes_cover_the_flat_order() {
        let s = spec(3, 2, 5, 2);
        let named = s.named_shapes().unwrap();
        let names: Vec<&str> = named.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(
            names,
            [
                "member.0.fc1.weight",
                "member.0.fc1.bias",
                "member.0.fc2.weight",
                "member.0.fc2.bias",
                "member.0.out.weight",
                "member.0.out.bias",
                "member.1.fc1.weight",
                "member.1.fc1.bias",
                "member.1.fc2.weight",
                "member.1.fc2.bias",
                "member.1.out.weight",
                "member.1.out.bias",
            ]
        );
        assert_eq!(named[0].1, [5, 5]);
        assert_eq!(named[4].1, [1, 5]);
        assert_eq!(named[5].1, [1]);
        let total: usize = named.iter().map(|(_, d)| d.iter().product::<usize>()).sum();
        assert_eq!(total, s.param_count());
        assert!(spec(2, 1, 0, 2).named_shapes().is_err());
    }
}
