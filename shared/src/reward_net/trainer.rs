//! Training the ensemble: one Adam per member, bootstrap-resampled epochs, loss and held-out
//! accuracy.

use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use candle_core::{Device, Tensor};

use super::loss::{batch_loss, binary_kl, build_batch, sigmoid, validate_pairs};
use super::plain::{AdamWSettings, PlainMember, PlainStep};
use super::{LabelLoss, LabeledPair, RewardEnsemble, RewardNetError, RewardNetSpec};
use crate::config::TrainingEngine;

/// Adam's `beta1` (PyTorch default).
const BETA1: f64 = 0.9;
/// Adam's `beta2` (PyTorch default).
const BETA2: f64 = 0.999;
/// Adam's `eps`.
const ADAM_EPS: f64 = 1e-8;
/// Pairs per forward in [`EnsembleTrainer::loss`] and [`EnsembleTrainer::accuracy`].
const EVAL_CHUNK: usize = 256;

/// Trains a [`RewardEnsemble`] from labeled pairs: one Adam per member
/// (`candle_nn::AdamW`, weight decay 0, betas 0.9/0.999, eps 1e-8).
pub struct EnsembleTrainer {
    /// The ensemble; the optimizers hold the same `Var`s.
    ensemble: RewardEnsemble,
    /// One optimizer per member.
    optimizers: Vec<AdamW>,
    /// Label handling.
    loss: LabelLoss,
    /// [`LabelLoss::Robust`]: the share of the pairs the last epoch trained on.
    trusted_share: Option<f64>,
    /// How a step is computed.
    engine: TrainingEngine,
    /// [`TrainingEngine::Plain`]: each member's Adam moments (created at its first plain epoch).
    plain: Vec<Option<PlainMember>>,
    /// [`TrainingEngine::Plain`]: the step's buffers.
    plain_step: PlainStep,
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
        let plain = ensemble.members.iter().map(|_| None).collect();
        Ok(Self {
            ensemble,
            optimizers,
            loss,
            trusted_share: None,
            engine: TrainingEngine::Candle,
            plain,
            plain_step: PlainStep::default(),
        })
    }

    /// Replaces every parameter in place with `flat` (the order of
    /// [`RewardEnsemble::to_flat`], checked like [`RewardEnsemble::from_flat`]), keeping each
    /// member's optimizer moments: for a reparametrisation such as a refitted input
    /// normalisation, where the function stays the same.
    pub fn set_flat(&mut self, flat: &[f32]) -> Result<(), RewardNetError> {
        let next = RewardEnsemble::from_flat(self.ensemble.spec.clone(), flat)?;
        for (vars, new) in self.ensemble.members.iter().zip(&next.members) {
            for (v, n) in vars.iter().zip(new) {
                v.set(n.as_tensor())?;
            }
        }
        Ok(())
    }

    /// Every pair's weight under [`LabelLoss::Robust`] (`None` under the other losses): 1 when
    /// `KL((z, 1 - z) || (p, 1 - p)) <= bound` with `p` the members' mean `sigmoid(R_left -
    /// R_right)` now, else 0. An invalid pair is an error.
    pub fn trust(&self, pairs: &[&LabeledPair]) -> Result<Option<Vec<f32>>, RewardNetError> {
        let LabelLoss::Robust { bound } = self.loss else {
            return Ok(None);
        };
        validate_pairs(&self.ensemble.spec, pairs)?;
        let members = self.ensemble.members.len();
        let mut trust = Vec::with_capacity(pairs.len());
        let all: Vec<usize> = (0..pairs.len()).collect();
        if self.engine == TrainingEngine::Plain {
            for idx in all.chunks(EVAL_CHUNK) {
                let mut p_left = vec![0f64; idx.len()];
                for member in 0..members {
                    for (p, [l, r]) in p_left
                        .iter_mut()
                        .zip(self.plain_returns(member, pairs, idx)?)
                    {
                        *p += sigmoid(f64::from(l) - f64::from(r));
                    }
                }
                trust.extend(idx.iter().zip(&p_left).map(|(&i, &p)| {
                    let kl = binary_kl(f64::from(pairs[i].z), p / members as f64);
                    if kl <= bound { 1.0 } else { 0.0 }
                }));
            }
            return Ok(Some(trust));
        }
        for idx in all.chunks(EVAL_CHUNK) {
            let batch = build_batch(&self.ensemble.spec, pairs, idx, self.loss, None)?;
            let mut p_left = vec![0f64; batch.n_pairs];
            for member in 0..members {
                let returns = self
                    .ensemble
                    .member_returns(member, &batch, false)?
                    .to_vec2::<f32>()?;
                for (p, r) in p_left.iter_mut().zip(&returns) {
                    *p += sigmoid(f64::from(r[0]) - f64::from(r[1]));
                }
            }
            trust.extend(p_left.iter().zip(&batch.z).map(|(&p, &z)| {
                let kl = binary_kl(f64::from(z), p / members as f64);
                if kl <= bound { 1.0 } else { 0.0 }
            }));
        }
        Ok(Some(trust))
    }

    /// [`LabelLoss::Robust`]: the share of the pairs that the last [`Self::train_epoch`] trained
    /// on (`None` before one, and under the other losses).
    pub fn trusted_share(&self) -> Option<f64> {
        self.trusted_share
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
        // Robust: which answers the ensemble trusts, once, before this epoch's first step.
        let trust = self.trust(pairs)?;
        if let Some(t) = &trust {
            self.trusted_share = Some(t.iter().map(|&w| f64::from(w)).sum::<f64>() / n as f64);
        }
        if self.engine == TrainingEngine::Plain {
            return self.train_epoch_plain(pairs, batch_size, rng, trust.as_deref());
        }
        let mut total = 0f64;
        let mut count = 0usize;
        for member in 0..self.ensemble.members.len() {
            let order: Vec<usize> = (0..n).map(|_| rng.random_range(0..n)).collect();
            for idx in order.chunks(batch_size) {
                let batch =
                    build_batch(&self.ensemble.spec, pairs, idx, self.loss, trust.as_deref())?;
                if batch.weight_sum() == 0.0 {
                    // Every pair of the minibatch sits the epoch out: no step (Adam would still
                    // move on its momentum).
                    continue;
                }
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
        if count == 0 {
            return Ok(0.0);
        }
        Ok(total / count as f64)
    }

    /// [`Self::train_epoch`] on the plain engine: the same draws from `rng`, the same minibatches
    /// and steps; each member's parameters are read from its `Var`s before its minibatches and
    /// written back after them.
    fn train_epoch_plain(
        &mut self,
        pairs: &[&LabeledPair],
        batch_size: usize,
        rng: &mut ChaCha8Rng,
        trust: Option<&[f32]>,
    ) -> Result<f64, RewardNetError> {
        let n = pairs.len();
        let mut total = 0f64;
        let mut count = 0usize;
        for member in 0..self.ensemble.members.len() {
            let order: Vec<usize> = (0..n).map(|_| rng.random_range(0..n)).collect();
            let vars = &self.ensemble.members[member];
            let mut params: [Vec<f32>; 6] = Default::default();
            for (p, v) in params.iter_mut().zip(vars.iter()) {
                *p = v.as_tensor().flatten_all()?.to_vec1::<f32>()?;
            }
            let state = self.plain[member].get_or_insert_with(|| PlainMember::new(params.clone()));
            state.params = params;
            let o = self.optimizers[member].params();
            let settings = AdamWSettings {
                lr: o.lr,
                beta1: o.beta1,
                beta2: o.beta2,
                eps: o.eps,
                weight_decay: o.weight_decay,
            };
            for idx in order.chunks(batch_size) {
                let Some(value) = self.plain_step.loss_and_grads(
                    state,
                    &self.ensemble.spec,
                    pairs,
                    idx,
                    self.loss,
                    trust,
                ) else {
                    // Every pair of the minibatch sits the epoch out: no step.
                    continue;
                };
                if !value.is_finite() {
                    return Err(RewardNetError::NonFiniteResult {
                        what: "training loss",
                        value,
                    });
                }
                self.plain_step.adamw_step(state, settings);
                total += value * idx.len() as f64;
                count += idx.len();
            }
            for (v, p) in vars.iter().zip(&state.params) {
                v.set(&Tensor::from_slice(p, v.shape(), &Device::Cpu)?)?;
            }
        }
        if count == 0 {
            return Ok(0.0);
        }
        Ok(total / count as f64)
    }

    /// `[R_left, R_right]` of `pairs[idx]` under member `member`, by the plain forward (the
    /// plain engine's robust trust: the same returns as candle's within float rounding).
    fn plain_returns(
        &self,
        member: usize,
        pairs: &[&LabeledPair],
        idx: &[usize],
    ) -> Result<Vec<[f32; 2]>, RewardNetError> {
        let clips = || idx.iter().flat_map(|&i| [&pairs[i].left, &pairs[i].right]);
        let (mut obs, mut act) = (Vec::new(), Vec::new());
        for c in clips() {
            obs.extend_from_slice(&c.obs);
            act.extend_from_slice(&c.act);
        }
        let steps: usize = clips().map(|c| c.len).sum();
        let r = self
            .ensemble
            .one_member_step_rewards(member, &obs, &act, steps)?;
        let mut returns = Vec::with_capacity(idx.len());
        let mut at = 0;
        let mut sums = clips().map(|c| {
            let s: f32 = r[at..at + c.len].iter().sum();
            at += c.len;
            s
        });
        while let (Some(l), Some(r)) = (sums.next(), sums.next()) {
            returns.push([l, r]);
        }
        Ok(returns)
    }

    /// Sets how a step is computed (before the first epoch: the two engines keep their own Adam
    /// moments).
    pub fn set_engine(&mut self, engine: TrainingEngine) {
        self.engine = engine;
    }

    /// Mean per-pair loss over all members and pairs, without updating (under
    /// [`LabelLoss::Robust`], over the pairs trusted now).
    pub fn loss(&self, pairs: &[&LabeledPair]) -> Result<f64, RewardNetError> {
        if pairs.is_empty() {
            return Err(RewardNetError::NoPairs);
        }
        validate_pairs(&self.ensemble.spec, pairs)?;
        let trust = self.trust(pairs)?;
        let all: Vec<usize> = (0..pairs.len()).collect();
        let mut total = 0f64;
        let mut weight = 0f64;
        for idx in all.chunks(EVAL_CHUNK) {
            let batch = build_batch(&self.ensemble.spec, pairs, idx, self.loss, trust.as_deref())?;
            let w = f64::from(batch.weight_sum());
            if w == 0.0 {
                continue;
            }
            for member in 0..self.ensemble.members.len() {
                let returns = self.ensemble.member_returns(member, &batch, false)?;
                let loss = batch_loss(&returns, &batch)?.to_scalar::<f32>()?;
                total += f64::from(loss) * w;
            }
            weight += w;
        }
        let mean = if weight == 0.0 {
            0.0
        } else {
            total / (weight * self.ensemble.members.len() as f64)
        };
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
        if self.engine == TrainingEngine::Plain {
            for idx in decided.chunks(EVAL_CHUNK) {
                let mut p_left = vec![0f64; idx.len()];
                for member in 0..members {
                    let returns = self.plain_returns(member, pairs, idx)?;
                    for (p, [l, r]) in p_left.iter_mut().zip(returns) {
                        *p += sigmoid(f64::from(l) - f64::from(r));
                    }
                }
                correct += idx
                    .iter()
                    .zip(&p_left)
                    .filter(|&(&i, &p)| (p / members as f64 > 0.5) == (pairs[i].z > 0.5))
                    .count();
            }
            return Ok(correct as f64 / decided.len() as f64);
        }
        for idx in decided.chunks(EVAL_CHUNK) {
            let batch = build_batch(&self.ensemble.spec, pairs, idx, self.loss, None)?;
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

    /// Sets every member's decoupled weight decay (AdamW: each step first shrinks every
    /// parameter by `learning_rate * weight_decay` of itself); 0, the default, is plain Adam.
    /// Negative or non-finite values are an error.
    pub fn set_weight_decay(&mut self, weight_decay: f64) -> Result<(), RewardNetError> {
        if !(weight_decay >= 0.0 && weight_decay.is_finite()) {
            return Err(RewardNetError::InvalidSetting {
                what: "weight decay",
                value: weight_decay,
            });
        }
        for opt in &mut self.optimizers {
            let mut params = opt.params().clone();
            params.weight_decay = weight_decay;
            opt.set_params(params);
        }
        Ok(())
    }

    /// The decoupled weight decay of every member's Adam.
    pub fn weight_decay(&self) -> f64 {
        self.optimizers
            .first()
            .map_or(f64::NAN, |o| o.params().weight_decay)
    }

    /// The Adam learning rate.
    pub fn learning_rate(&self) -> f64 {
        self.optimizers
            .first()
            .map_or(f64::NAN, Optimizer::learning_rate)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reward_net::Clip;
    use crate::reward_net::test_util::{normal_vec, spec};
    use rand::SeedableRng;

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

    #[test]
    fn weight_decay_shrinks_the_parameters_and_bad_values_are_refused() {
        let s = spec(2, 1, 8, 2);
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let pairs: Vec<LabeledPair> = (0..16)
            .map(|i| {
                let l =
                    Clip::new(normal_vec(&mut rng, 10), normal_vec(&mut rng, 5), 5, 2, 1).unwrap();
                let r =
                    Clip::new(normal_vec(&mut rng, 10), normal_vec(&mut rng, 5), 5, 2, 1).unwrap();
                LabeledPair::new(l, r, if i % 2 == 0 { 1.0 } else { 0.0 }).unwrap()
            })
            .collect();
        let refs: Vec<&LabeledPair> = pairs.iter().collect();
        let norm = |decay: f64| {
            let mut t = EnsembleTrainer::new(s.clone(), 1, 1e-2, LabelLoss::Soft).unwrap();
            assert_eq!(t.weight_decay(), 0.0);
            t.set_weight_decay(decay).unwrap();
            assert_eq!(t.weight_decay(), decay);
            let mut rng = ChaCha8Rng::seed_from_u64(5);
            for _ in 0..30 {
                t.train_epoch(&refs, 8, &mut rng).unwrap();
            }
            t.to_flat().unwrap().iter().map(|w| w * w).sum::<f32>()
        };
        // Same data, seeds and steps: only the decay differs. 60 steps a member at lr 1e-2 and
        // decay 5 shrink every weight by (1 - 0.05)^60 = 0.046 before Adam's own moves.
        let (plain, decayed) = (norm(0.0), norm(5.0));
        assert!(decayed < 0.5 * plain, "{plain} -> {decayed}");
        let mut t = EnsembleTrainer::new(s, 1, 1e-2, LabelLoss::Soft).unwrap();
        for bad in [-0.1, f64::NAN, f64::INFINITY] {
            assert!(t.set_weight_decay(bad).is_err(), "{bad}");
        }
        assert_eq!(t.weight_decay(), 0.0);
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

    /// Held-out accuracy of a linear reward model (`activation = "identity"`) trained on hard
    /// answers of a teacher whose reward is `w . obs - 0.5 |a|^2` (Ant's control cost), with and
    /// without the actions' squares in its input. Each clip's actions have their own scale
    /// (0.2-1.5), so the control cost decides most pairs.
    fn control_cost_accuracy(action_squares: bool) -> f64 {
        let (od, ad, len) = (4, 3, 30);
        let s = RewardNetSpec {
            activation: crate::config::RewardActivation::Identity,
            action_squares,
            ..spec(od, ad, 16, 3)
        };
        let mut rng = ChaCha8Rng::seed_from_u64(31);
        let w = normal_vec(&mut rng, od);
        let make_clip = |rng: &mut ChaCha8Rng| {
            let scale: f32 = rng.random_range(0.2..1.5);
            let obs = normal_vec(rng, len * od);
            let act: Vec<f32> = normal_vec(rng, len * ad)
                .iter()
                .map(|v| v * scale)
                .collect();
            let ret: f64 = (0..len)
                .map(|t| {
                    let o = &obs[t * od..(t + 1) * od];
                    let a = &act[t * ad..(t + 1) * ad];
                    let forward: f32 = o.iter().zip(&w).map(|(x, w)| x * w).sum();
                    f64::from(forward - 0.5 * a.iter().map(|v| v * v).sum::<f32>())
                })
                .sum();
            (Clip::new(obs, act, len, od, ad).unwrap(), ret)
        };
        let pairs: Vec<LabeledPair> = (0..400)
            .map(|_| {
                let (l, rl) = make_clip(&mut rng);
                let (r, rr) = make_clip(&mut rng);
                LabeledPair::new(l, r, if rl > rr { 1.0 } else { 0.0 }).unwrap()
            })
            .collect();
        let refs: Vec<&LabeledPair> = pairs.iter().collect();
        let (train, held_out) = refs.split_at(300);
        let mut t = EnsembleTrainer::new(s, 5, 3e-3, LabelLoss::Soft).unwrap();
        for _ in 0..40 {
            t.train_epoch(train, 32, &mut rng).unwrap();
        }
        t.accuracy(held_out).unwrap()
    }

    #[test]
    fn a_linear_model_learns_a_control_cost_only_from_the_actions_squares() {
        let (with, without) = (control_cost_accuracy(true), control_cost_accuracy(false));
        eprintln!("held-out accuracy: with squares {with:.3}, without {without:.3}");
        assert!(with > 0.9, "with the actions' squares: {with}");
        assert!(without < 0.75, "without them: {without}");
    }

    #[test]
    fn learns_hidden_linear_reward_from_soft_labels() {
        let start = std::time::Instant::now();
        let accs = synthetic_run(LabelLoss::Soft, 0.0, |d| sigmoid(d / 5.0) as f32, 40);
        check_learning("soft", &accs);
        eprintln!("soft: {:.2?}", start.elapsed());
    }

    #[test]
    fn learns_hidden_linear_reward_from_margin_labels() {
        // The margin rule's answers, z = 0.5 + 0.5 clamp(d / 20, -1, 1), under the margin loss.
        let accs = synthetic_run(
            LabelLoss::Margin { scale: 1.0 },
            0.0,
            |d| (0.5 + 0.5 * (d / 20.0).clamp(-1.0, 1.0)) as f32,
            40,
        );
        check_learning("margin", &accs);
    }

    #[test]
    fn learns_hidden_linear_reward_from_robust_soft_labels() {
        // Soft answers, about one in ten flipped (by a fractional digit of d), under the robust
        // loss; the flipped held-out labels cap the accuracy near 0.9, so 8 epochs (deterministic:
        // 0.88 after them).
        fn flipped(d: f64) -> f32 {
            let z = sigmoid(d / 5.0);
            (if (d.abs() * 1000.0).fract() < 0.1 {
                1.0 - z
            } else {
                z
            }) as f32
        }
        let accs = synthetic_run(
            LabelLoss::Robust {
                bound: crate::config::DEFAULT_ROBUST_BOUND,
            },
            0.0,
            flipped,
            8,
        );
        check_learning("robust", &accs);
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
