//! The preference model's loss: how a label becomes a target, minibatches laid out for the
//! forward pass, the cross-entropy, and the logistic function.

use candle_core::{D, Device, Tensor};
use serde::{Deserialize, Serialize};

use super::{LabeledPair, RewardNetError, RewardNetSpec};
use crate::config::LabelLossKind;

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

/// The run config's choice (`[predictor] loss`), the one place it becomes a [`LabelLoss`].
impl From<LabelLossKind> for LabelLoss {
    fn from(kind: LabelLossKind) -> Self {
        match kind {
            LabelLossKind::Soft => Self::Soft,
            LabelLossKind::Rounded => Self::Rounded,
        }
    }
}

/// One minibatch laid out for the forward pass.
pub(super) struct Batch {
    /// `[2 * n_pairs * max_len, in]`: clip `2i` is pair `i`'s left clip, clip
    /// `2i + 1` its right one; clip `k` occupies rows `k * max_len ..`, zero
    /// padded past its length.
    pub(super) x: Tensor,
    /// Pairs in the batch.
    pub(super) n_pairs: usize,
    /// Longest clip.
    pub(super) max_len: usize,
    /// `[2 * n_pairs, max_len]` 1/0 step mask, `None` if all clips have `max_len` steps.
    pub(super) mask: Option<Tensor>,
    /// `[n_pairs, 2]` targets `(t, 1 - t)`.
    targets: Tensor,
    /// The raw labels.
    pub(super) z: Vec<f32>,
}

/// Lays out `pairs[idx]` (already validated against `spec`) as a [`Batch`].
pub(super) fn build_batch(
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
pub(super) fn batch_loss(returns: &Tensor, batch: &Batch) -> candle_core::Result<Tensor> {
    let logp = candle_nn::ops::log_softmax(returns, D::Minus1)?;
    logp.mul(&batch.targets)?
        .sum_all()?
        .affine(-1.0 / batch.n_pairs as f64, 0.0)
}

/// Validates every pair against `spec`, naming the first bad one.
pub(super) fn validate_pairs(
    spec: &RewardNetSpec,
    pairs: &[&LabeledPair],
) -> Result<(), RewardNetError> {
    for (index, pair) in pairs.iter().enumerate() {
        pair.validate(spec).map_err(|e| RewardNetError::Pair {
            index,
            source: Box::new(e),
        })?;
    }
    Ok(())
}

/// The logistic function `1 / (1 + exp(-x))`, stable for large `|x|`.
pub fn sigmoid(x: f64) -> f64 {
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
    use crate::reward_net::test_util::spec;
    use crate::reward_net::{Clip, EnsembleTrainer, RewardEnsemble};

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
        assert_eq!(LabelLoss::from(LabelLossKind::Soft), LabelLoss::Soft);
        assert_eq!(LabelLoss::from(LabelLossKind::Rounded), LabelLoss::Rounded);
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
}
