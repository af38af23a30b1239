//! The preference model's loss: how a label becomes a target, minibatches laid out for the
//! forward pass, the cross-entropy, and the logistic function.
//!
//! Every loss is a cross-entropy of `P[left > right] = sigmoid(d - mu)`, `d = R_left - R_right`
//! the difference of the clips' predicted returns, against a left target `t`, weighted per pair:
//! `w * -(t log sigmoid(d - mu) + (1 - t) log sigmoid(mu - d))`, averaged over the batch (over the
//! weights' sum when there are weights). The kinds choose `t`, `mu` and `w`:
//!
//! | loss | `t` | `mu` | `w` |
//! |---|---|---|---|
//! | soft | `z` | 0 | 1 |
//! | rounded | 1 if `z >= 0.5`, else 0 | 0 | 1 |
//! | margin | 1, 0 or 0.5 (`z` above, below, at 0.5) | `sign(z - 0.5) * scale * 2 |z - 0.5|` | 1 |
//! | robust | `z` | 0 | 1 if `KL(z || P_ensemble) <= bound`, else 0 |
//!
//! So `margin` is Llama 2's reward-model loss (Touvron et al. 2023, eq. 2): for the winner `w`
//! and loser `l`, `-log sigmoid(R_w - R_l - m(z))` with `m(z) = scale * 2 |z - 0.5|`, and a tie
//! (`z = 0.5`, `mu = 0`, `t = 0.5`) is the soft loss. `robust` (after RIME, Cheng et al., ICML
//! 2024) keeps the soft loss on the answers the ensemble finds believable: at the start of each
//! epoch every pair's `KL((z, 1 - z) || (p, 1 - p))` is taken with `p` the members' mean
//! `sigmoid(d)`, and a pair above `bound` sits the epoch out (RIME's warm-up term and its
//! flipping of the least believable labels are left out: an untrained ensemble gives `p = 0.5`,
//! `KL <= ln 2`, so nothing is left out before the ensemble has learned something).

use candle_core::{D, Device, Tensor};
use serde::{Deserialize, Serialize};

use super::{LabeledPair, RewardNetError, RewardNetSpec};
use crate::config::{LabelLossKind, PredictorConfig};

/// How a scaled label `z` becomes the loss (module docs for the formulas).
#[derive(Clone, Copy, PartialEq, Debug, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LabelLoss {
    /// Targets `(z, 1 - z)`: the weak-preference paper's scaled cross-entropy.
    Soft,
    /// Hard targets, as in the paper's released code, which takes the class
    /// index `round(1 - z)` (index 0 = left) with Python's round-half-to-even:
    /// `z > 0.5` gives left, `z == 0.5` gives left too (`round(0.5) == 0`), and
    /// `z < 0.5` gives right.
    Rounded,
    /// Llama 2's margin loss: hard Bradley-Terry on the side `z` prefers with the margin
    /// `scale * 2 |z - 0.5|`; soft on ties.
    Margin {
        /// The margin of a full-strength answer (`z` = 0 or 1), >= 0.
        scale: f32,
    },
    /// The soft loss on the pairs whose `KL(z || P_ensemble)` is at most `bound`.
    Robust {
        /// Nats, > 0.
        bound: f64,
    },
}

impl LabelLoss {
    /// Target probability of the left clip for label `z`: `z` for [`Self::Soft`] and
    /// [`Self::Robust`]; for [`Self::Rounded`] 1 if `z >= 0.5`, else 0; for [`Self::Margin`] 1
    /// above 0.5, 0 below, 0.5 at 0.5.
    pub fn left_target(self, z: f32) -> f32 {
        match self {
            Self::Soft | Self::Robust { .. } => z,
            Self::Rounded => {
                if z >= 0.5 {
                    1.0
                } else {
                    0.0
                }
            }
            Self::Margin { .. } => {
                if z > 0.5 {
                    1.0
                } else if z < 0.5 {
                    0.0
                } else {
                    0.5
                }
            }
        }
    }

    /// The shift `mu` of `d` for label `z`: `sign(z - 0.5) * scale * 2 |z - 0.5|` for
    /// [`Self::Margin`] (the winner's margin, on its side), 0 otherwise.
    pub fn left_offset(self, z: f32) -> f32 {
        match self {
            Self::Margin { scale } => scale * 2.0 * (z - 0.5),
            _ => 0.0,
        }
    }
}

/// The run config's choice (`[predictor] loss`, `margin_scale`, `robust_bound`), the one place
/// it becomes a [`LabelLoss`].
impl From<&PredictorConfig> for LabelLoss {
    fn from(p: &PredictorConfig) -> Self {
        match p.loss {
            LabelLossKind::Soft => Self::Soft,
            LabelLossKind::Rounded => Self::Rounded,
            LabelLossKind::Margin => Self::Margin {
                scale: p.margin_scale as f32,
            },
            LabelLossKind::Robust => Self::Robust {
                bound: p.robust_bound,
            },
        }
    }
}

/// `KL((t, 1 - t) || (p, 1 - p))` in nats, `0 log 0 = 0`; `p` is kept inside `[1e-12, 1 -
/// 1e-12]` so that a confident ensemble gives a large, finite divergence.
pub fn binary_kl(t: f64, p: f64) -> f64 {
    let p = p.clamp(1e-12, 1.0 - 1e-12);
    let term = |a: f64, b: f64| if a > 0.0 { a * (a / b).ln() } else { 0.0 };
    term(t, p) + term(1.0 - t, 1.0 - p)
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
    pub(super) targets: Tensor,
    /// `[n_pairs, 2]` shifts `(mu, 0)` subtracted from the returns ([`LabelLoss::Margin`]).
    offsets: Option<Tensor>,
    /// `[n_pairs]` weights of the pairs ([`LabelLoss::Robust`]) and their sum.
    weights: Option<(Tensor, f32)>,
    /// The raw labels.
    pub(super) z: Vec<f32>,
}

impl Batch {
    /// The sum of the pairs' weights (their number without weights).
    pub(super) fn weight_sum(&self) -> f32 {
        self.weights
            .as_ref()
            .map_or(self.n_pairs as f32, |(_, sum)| *sum)
    }
}

/// Lays out `pairs[idx]` (already validated against `spec`) as a [`Batch`]; `trust`, when
/// given, holds every pair's weight (indexed like `pairs`).
pub(super) fn build_batch(
    spec: &RewardNetSpec,
    pairs: &[&LabeledPair],
    idx: &[usize],
    loss: LabelLoss,
    trust: Option<&[f32]>,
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
            spec.write_input(&clip.obs, &clip.act, t, dst);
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
    let offsets = match loss {
        LabelLoss::Margin { .. } => {
            let o: Vec<f32> = z.iter().flat_map(|&z| [loss.left_offset(z), 0.0]).collect();
            Some(Tensor::from_vec(o, (n_pairs, 2), &Device::Cpu)?)
        }
        _ => None,
    };
    let weights = match trust {
        Some(trust) => {
            let w: Vec<f32> = idx
                .iter()
                .map(|&i| trust.get(i).copied().unwrap_or(1.0))
                .collect();
            let sum = w.iter().sum();
            Some((Tensor::from_vec(w, n_pairs, &Device::Cpu)?, sum))
        }
        None => None,
    };
    Ok(Batch {
        x,
        n_pairs,
        max_len,
        mask,
        targets,
        offsets,
        weights,
        z,
    })
}

/// The batch's loss of `[n_pairs, 2]` returns (module docs): the mean cross-entropy against the
/// targets, of the returns shifted by the margins, weighted.
pub(super) fn batch_loss(returns: &Tensor, batch: &Batch) -> candle_core::Result<Tensor> {
    let shifted;
    let logits = match &batch.offsets {
        Some(o) => {
            shifted = returns.sub(o)?;
            &shifted
        }
        None => returns,
    };
    let logp = candle_nn::ops::log_softmax(logits, D::Minus1)?;
    match &batch.weights {
        // The soft and rounded losses as they always were, to the bit.
        None => logp
            .mul(&batch.targets)?
            .sum_all()?
            .affine(-1.0 / batch.n_pairs as f64, 0.0),
        Some((w, sum)) => logp
            .mul(&batch.targets)?
            .sum(D::Minus1)?
            .mul(w)?
            .sum_all()?
            .affine(-1.0 / f64::from(sum.max(1.0)), 0.0),
    }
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
        let config = |loss| PredictorConfig {
            loss,
            margin_scale: 2.5,
            robust_bound: 0.75,
            ..Default::default()
        };
        assert_eq!(
            LabelLoss::from(&config(LabelLossKind::Soft)),
            LabelLoss::Soft
        );
        assert_eq!(
            LabelLoss::from(&config(LabelLossKind::Rounded)),
            LabelLoss::Rounded
        );
        assert_eq!(
            LabelLoss::from(&config(LabelLossKind::Margin)),
            LabelLoss::Margin { scale: 2.5 }
        );
        assert_eq!(
            LabelLoss::from(&config(LabelLossKind::Robust)),
            LabelLoss::Robust { bound: 0.75 }
        );
    }

    #[test]
    fn margin_loss_matches_hand_computation() {
        // The pair of the soft test: R_left = 1.5, R_right = 0.5, d = 1. Scale 1.
        // z = 0.9: left wins, m = 2 * 0.4 = 0.8, loss = -log sigmoid(1 - 0.8) = ln(1 + e^-0.2)
        //   = 0.5981389.
        // z = 0.1: right wins, m = 0.8, loss = -log sigmoid(-1 - 0.8) = ln(1 + e^1.8) = 1.9529776.
        // z = 0.5: the soft loss, (ln(1 + e^-1) + ln(1 + e^1)) / 2 = 0.8132617.
        // z = 1 with scale 0: hard Bradley-Terry, -log sigmoid(1) = 0.3132617.
        let t = identity_trainer(LabelLoss::Margin { scale: 1.0 });
        let pair = |z| LabeledPair::new(clip(&[1.0, 0.5]), clip(&[0.25, 0.25]), z).unwrap();
        for (z, want) in [(0.9, 0.598_138_9), (0.1, 1.952_977_6), (0.5, 0.813_261_7)] {
            let got = t.loss(&[&pair(z)]).unwrap();
            assert!((got - want).abs() < 1e-5, "z {z}: {got} vs {want}");
        }
        let hard = identity_trainer(LabelLoss::Margin { scale: 0.0 });
        assert!((hard.loss(&[&pair(1.0)]).unwrap() - 0.313_261_7).abs() < 1e-5);
        // A stronger answer on the same side asks for more: z = 1 costs more than z = 0.6.
        assert!(t.loss(&[&pair(1.0)]).unwrap() > t.loss(&[&pair(0.6)]).unwrap());
        assert_eq!(LabelLoss::Margin { scale: 1.0 }.left_target(0.6), 1.0);
        assert_eq!(LabelLoss::Margin { scale: 1.0 }.left_target(0.5), 0.5);
        assert_eq!(LabelLoss::Margin { scale: 1.0 }.left_target(0.4), 0.0);
        assert!((LabelLoss::Margin { scale: 2.0 }.left_offset(0.2) + 1.2).abs() < 1e-6);
    }

    #[test]
    fn robust_loss_leaves_out_the_answers_the_ensemble_disbelieves() {
        // Kept: the soft test's pair, z = 0.8, P_left = sigmoid(1) = 0.7310586:
        //   KL = 0.8 ln(0.8 / 0.7310586) + 0.2 ln(0.2 / 0.2689414) = 0.0129... <= 2.3.
        // Left out: R_left - R_right = 200 answered z = 0: KL = -ln(1 - P_left) = 200 (p kept at
        //   1 - 1e-12: 27.6) > 2.3.
        let t = identity_trainer(LabelLoss::Robust { bound: 2.3 });
        let kept = LabeledPair::new(clip(&[1.0, 0.5]), clip(&[0.25, 0.25]), 0.8).unwrap();
        let flipped = LabeledPair::new(clip(&[100.0, 100.0]), clip(&[0.0, 0.0]), 0.0).unwrap();
        assert_eq!(t.trust(&[&kept, &flipped]).unwrap(), Some(vec![1.0, 0.0]));
        let loss = t.loss(&[&kept, &flipped]).unwrap();
        assert!((loss - 0.513_261_7).abs() < 1e-5, "{loss}");
        let kl = 0.8 * (0.8f64 / 0.731_058_6).ln() + 0.2 * (0.2f64 / 0.268_941_4).ln();
        assert!((binary_kl(0.8, sigmoid(1.0)) - kl).abs() < 1e-6);
        assert!((binary_kl(0.0, sigmoid(200.0)) - 1e-12f64.ln().abs()).abs() < 1e-3);
        assert!(binary_kl(1.0, 1.0).abs() < 1e-9);
        // The other losses trust every answer.
        assert_eq!(
            identity_trainer(LabelLoss::Soft).trust(&[&kept]).unwrap(),
            None
        );
        // A bound nothing passes: no pair trains, no step is taken.
        let mut none = identity_trainer(LabelLoss::Robust { bound: 1e-9 });
        let before = none.to_flat().unwrap();
        let mut rng = rand::SeedableRng::seed_from_u64(1);
        none.train_epoch(&[&kept, &flipped], 1, &mut rng).unwrap();
        assert_eq!(none.to_flat().unwrap(), before);
        assert_eq!(none.trusted_share(), Some(0.0));
        // With the kept pair in the set, an epoch trains on half of it.
        let mut half = identity_trainer(LabelLoss::Robust { bound: 2.3 });
        half.train_epoch(&[&kept, &flipped], 2, &mut rng).unwrap();
        assert_eq!(half.trusted_share(), Some(0.5));
        assert_ne!(half.to_flat().unwrap(), before);
    }

    /// f64 reference of the batch loss (module docs): `w * -(t log sigmoid(d - mu) + (1 - t) log
    /// sigmoid(mu - d))` over the batch, divided by the weights' sum (the count without weights).
    fn reference_loss(loss: LabelLoss, returns: &[[f64; 2]], z: &[f32], w: &[f64]) -> f64 {
        let log_sig = |x: f64| -(1.0 + (-x).exp()).ln();
        let mut total = 0.0;
        for ((r, &z), &w) in returns.iter().zip(z).zip(w) {
            let t = f64::from(loss.left_target(z));
            let mu = f64::from(loss.left_offset(z));
            let d = r[0] - r[1];
            total += w * -(t * log_sig(d - mu) + (1.0 - t) * log_sig(mu - d));
        }
        total / w.iter().sum::<f64>().max(1.0)
    }

    #[test]
    fn every_loss_value_and_gradient_matches_finite_differences() {
        let z = [0.0f32, 0.2, 0.5, 0.7, 1.0, 0.95];
        let pairs: Vec<LabeledPair> = z
            .iter()
            .map(|&z| LabeledPair::new(clip(&[0.0]), clip(&[0.0]), z).unwrap())
            .collect();
        let refs: Vec<&LabeledPair> = pairs.iter().collect();
        let idx: Vec<usize> = (0..z.len()).collect();
        let returns = [
            [0.3f32, -0.4],
            [1.2, 0.1],
            [-0.7, 0.2],
            [0.05, 0.9],
            [2.0, -1.0],
            [-0.5, 0.5],
        ];
        let trust = [1.0f32, 0.0, 1.0, 1.0, 0.0, 1.0];
        let s = spec(1, 1, 1, 1);
        for (loss, weights) in [
            (LabelLoss::Soft, None),
            (LabelLoss::Rounded, None),
            (LabelLoss::Margin { scale: 1.5 }, None),
            (LabelLoss::Robust { bound: 2.3 }, Some(&trust[..])),
        ] {
            let batch = build_batch(&s, &refs, &idx, loss, weights).unwrap();
            let flat: Vec<f32> = returns.iter().flatten().copied().collect();
            let var = candle_core::Var::from_vec(flat.clone(), (z.len(), 2), &Device::Cpu).unwrap();
            let value = batch_loss(var.as_tensor(), &batch).unwrap();
            let w: Vec<f64> = match weights {
                Some(t) => t.iter().map(|&x| f64::from(x)).collect(),
                None => vec![1.0; z.len()],
            };
            let r64: Vec<[f64; 2]> = returns
                .iter()
                .map(|r| [f64::from(r[0]), f64::from(r[1])])
                .collect();
            let want = reference_loss(loss, &r64, &z, &w);
            let got = f64::from(value.to_scalar::<f32>().unwrap());
            assert!((got - want).abs() < 1e-6, "{loss:?}: {got} vs {want}");
            let grads = value.backward().unwrap();
            let g: Vec<f32> = grads
                .get(var.as_tensor())
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1()
                .unwrap();
            // Central differences of the same candle loss, in f32, h = 1e-2.
            let h = 1e-2f32;
            let at = |k: usize, dx: f32| -> f64 {
                let mut x = flat.clone();
                x[k] += dx;
                let t = Tensor::from_vec(x, (z.len(), 2), &Device::Cpu).unwrap();
                f64::from(batch_loss(&t, &batch).unwrap().to_scalar::<f32>().unwrap())
            };
            for k in 0..flat.len() {
                let numeric = (at(k, h) - at(k, -h)) / (2.0 * f64::from(h));
                assert!(
                    (f64::from(g[k]) - numeric).abs() < 2e-4,
                    "{loss:?} d/dreturn[{k}]: autograd {} vs numeric {numeric}",
                    g[k]
                );
                // And against the f64 reference's central difference.
                let mut plus = r64.clone();
                let mut minus = r64.clone();
                plus[k / 2][k % 2] += 1e-6;
                minus[k / 2][k % 2] -= 1e-6;
                let exact = (reference_loss(loss, &plus, &z, &w)
                    - reference_loss(loss, &minus, &z, &w))
                    / 2e-6;
                assert!(
                    (f64::from(g[k]) - exact).abs() < 1e-5,
                    "{loss:?} d/dreturn[{k}]: autograd {} vs f64 {exact}",
                    g[k]
                );
                if weights.is_some_and(|t| t[k / 2] == 0.0) {
                    assert_eq!(g[k], 0.0, "a left-out pair has no gradient");
                }
            }
        }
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
