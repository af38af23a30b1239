//! One member's training step in plain Rust (`[predictor] engine = "plain"`): the forward of a
//! minibatch's clips, the loss of [`super::loss`] and its gradient through the member's three
//! layers, and AdamW, on the kernels the agent's PPO update uses ([`crate::kernels`]). The same
//! function as candle's graph step (`EnsembleTrainer::train_epoch` with the candle engine: the
//! sums differ by float rounding only; the tests below compare losses, gradients and parameters
//! after several steps), without candle's per-op dispatch and allocation, which made a round of
//! the predictor cost several times its arithmetic.
//!
//! Clips are laid out back to back (no padding): clip `k` of a minibatch is rows
//! `start[k]..start[k] + len[k]` of the input, the left clip of pair `i` is `2 i`, its right
//! `2 i + 1`.

use super::ensemble::dense_leaky;
use super::{LabelLoss, LabeledPair, RewardNetSpec};
use crate::kernels::{self, AdamStep, Gemm};

/// A member's six parameters in PyTorch's layout (`fc1.weight` `[hidden, in]`, `fc1.bias`,
/// `fc2.weight` `[hidden, hidden]`, `fc2.bias`, `fc3.weight` `[1, hidden]`, `fc3.bias`) with
/// its Adam moments and step count.
pub(super) struct PlainMember {
    /// The parameters.
    pub(super) params: [Vec<f32>; 6],
    m: [Vec<f32>; 6],
    v: [Vec<f32>; 6],
    t: i32,
}

impl PlainMember {
    /// `params` with zero moments (a fresh Adam, as candle's).
    pub(super) fn new(params: [Vec<f32>; 6]) -> Self {
        let zeros = || params.clone().map(|p| vec![0f32; p.len()]);
        Self {
            m: zeros(),
            v: zeros(),
            params,
            t: 0,
        }
    }
}

/// AdamW's settings (candle's `ParamsAdamW`).
#[derive(Clone, Copy, Debug)]
pub(super) struct AdamWSettings {
    pub(super) lr: f64,
    pub(super) beta1: f64,
    pub(super) beta2: f64,
    pub(super) eps: f64,
    pub(super) weight_decay: f64,
}

/// The buffers of a step, allocated once and reused.
#[derive(Default)]
pub(super) struct PlainStep {
    x: Vec<f32>,
    starts: Vec<usize>,
    lens: Vec<usize>,
    w1t: Vec<f32>,
    w2t: Vec<f32>,
    h1: Vec<f32>,
    h2: Vec<f32>,
    r: Vec<f32>,
    d_r: Vec<f32>,
    d_h2: Vec<f32>,
    d_h1: Vec<f32>,
    d_w1t: Vec<f32>,
    /// The last step's gradients, in the parameters' layout.
    pub(super) grads: [Vec<f32>; 6],
}

impl PlainStep {
    /// The loss of `pairs[idx]` under `loss` (weighted by `trust` where given, as
    /// `loss::batch_loss`) and its gradient into [`Self::grads`]; `None` when every pair's weight
    /// is 0 (no step). The pairs must be valid for `spec`.
    pub(super) fn loss_and_grads(
        &mut self,
        member: &PlainMember,
        spec: &RewardNetSpec,
        pairs: &[&LabeledPair],
        idx: &[usize],
        loss: LabelLoss,
        trust: Option<&[f32]>,
    ) -> Option<f64> {
        let (input, hidden) = (spec.input_dim(), spec.hidden);
        let n_pairs = idx.len();
        let weights: Option<Vec<f32>> = trust.map(|t| {
            idx.iter()
                .map(|&i| t.get(i).copied().unwrap_or(1.0))
                .collect()
        });
        let scale = match &weights {
            None => 1.0 / n_pairs as f64,
            Some(w) => {
                let sum: f32 = w.iter().sum();
                if sum == 0.0 {
                    return None;
                }
                1.0 / f64::from(sum.max(1.0))
            }
        };
        // The clips' rows, back to back.
        self.x.clear();
        self.starts.clear();
        self.lens.clear();
        let mut rows = 0;
        for &i in idx {
            for clip in [&pairs[i].left, &pairs[i].right] {
                self.starts.push(rows);
                self.lens.push(clip.len);
                for t in 0..clip.len {
                    spec.push_input(&clip.obs, &clip.act, t, &mut self.x);
                }
                rows += clip.len;
            }
        }
        // Forward.
        let p = &member.params;
        self.w1t.resize(input * hidden, 0.0);
        kernels::transpose(&p[0], hidden, input, &mut self.w1t);
        self.w2t.resize(hidden * hidden, 0.0);
        kernels::transpose(&p[2], hidden, hidden, &mut self.w2t);
        let neg = spec.activation.negative_slope();
        dense_leaky(
            &mut self.h1,
            &p[1],
            &self.x,
            &self.w1t,
            (rows, input, hidden),
            neg,
        );
        dense_leaky(
            &mut self.h2,
            &p[3],
            &self.h1,
            &self.w2t,
            (rows, hidden, hidden),
            neg,
        );
        let b3 = p[5].first().copied().unwrap_or(0.0);
        self.r.clear();
        self.r.extend(
            self.h2
                .chunks_exact(hidden)
                .map(|h| b3 + kernels::dot(h, &p[4])),
        );
        // The loss and its gradient with respect to each clip's return.
        let clip_return = |k: usize| -> f32 {
            self.r[self.starts[k]..self.starts[k] + self.lens[k]]
                .iter()
                .sum()
        };
        let mut total = 0f64;
        let mut d_return = vec![0f32; 2 * n_pairs];
        for (j, &i) in idx.iter().enumerate() {
            let z = pairs[i].z;
            let (t, mu) = (
                f64::from(loss.left_target(z)),
                f64::from(loss.left_offset(z)),
            );
            let w = weights.as_ref().map_or(1.0, |w| f64::from(w[j]));
            let (a, b) = (
                f64::from(clip_return(2 * j)) - mu,
                f64::from(clip_return(2 * j + 1)),
            );
            let top = a.max(b);
            let lse = top + ((a - top).exp() + (b - top).exp()).ln();
            total += w * -(t * (a - lse) + (1.0 - t) * (b - lse));
            let g = (scale * w * ((a - lse).exp() - t)) as f32;
            d_return[2 * j] = g;
            d_return[2 * j + 1] = -g;
        }
        // Backward: every step of a clip gets its return's gradient.
        self.d_r.clear();
        self.d_r.resize(rows, 0.0);
        for (k, &g) in d_return.iter().enumerate() {
            self.d_r[self.starts[k]..self.starts[k] + self.lens[k]].fill(g);
        }
        let g = &mut self.grads;
        for (gj, pj) in g.iter_mut().zip(p.iter()) {
            gj.resize(pj.len(), 0.0);
        }
        // Head: dW3 = d_r^T h2, db3 = sum d_r, d_h2 = d_r w3 through the LeakyReLU.
        Gemm::transposed(1, rows, hidden).run(&mut g[4], &self.d_r, &self.h2);
        g[5][0] = self.d_r.iter().sum();
        self.d_h2.clear();
        for (&d, h) in self.d_r.iter().zip(self.h2.chunks_exact(hidden)) {
            self.d_h2
                .extend(p[4].iter().zip(h).map(|(&w, &h)| d * w * slope(h, neg)));
        }
        // Second layer: dW2 = d_a2^T h1, db2, d_h1 = d_a2 W2 through the LeakyReLU.
        Gemm::transposed(hidden, rows, hidden).run(&mut g[2], &self.d_h2, &self.h1);
        kernels::column_sums(&self.d_h2, hidden, &mut g[3]);
        self.d_h1.resize(rows * hidden, 0.0);
        Gemm::rows(rows, hidden, hidden).run(&mut self.d_h1, &self.d_h2, &p[2]);
        for (d, &h) in self.d_h1.iter_mut().zip(&self.h1) {
            *d *= slope(h, neg);
        }
        // First layer: dW1^T = x^T d_a1 (64 columns wide), then into PyTorch's layout.
        self.d_w1t.resize(input * hidden, 0.0);
        Gemm::transposed(input, rows, hidden).run(&mut self.d_w1t, &self.x, &self.d_h1);
        kernels::transpose(&self.d_w1t, input, hidden, &mut g[0]);
        kernels::column_sums(&self.d_h1, hidden, &mut g[1]);
        Some(total * scale)
    }

    /// One AdamW step of `member` with [`Self::grads`] (candle's `AdamW::step`: decay, then
    /// Adam with bias corrections).
    pub(super) fn adamw_step(&self, member: &mut PlainMember, s: AdamWSettings) {
        member.t += 1;
        let c = AdamStep {
            clip: 1.0,
            b1: s.beta1 as f32,
            b2: s.beta2 as f32,
            step_size: (s.lr / (1.0 - s.beta1.powi(member.t))) as f32,
            bc2_sqrt: (1.0 - s.beta2.powi(member.t)).sqrt() as f32,
            eps: s.eps as f32,
        };
        let decay = (1.0 - s.lr * s.weight_decay) as f32;
        let PlainMember { params, m, v, .. } = member;
        for j in 0..6 {
            if s.weight_decay != 0.0 {
                for x in params[j].iter_mut() {
                    *x *= decay;
                }
            }
            kernels::adam_update(&mut params[j], &self.grads[j], &mut m[j], &mut v[j], c);
        }
    }
}

/// The activation's derivative from its output (the same sign as its input): 1 at or above 0,
/// the negative slope `neg` below (1 for the identity).
fn slope(h: f32, neg: f32) -> f32 {
    if h >= 0.0 { 1.0 } else { neg }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::config::RewardActivation;
    use crate::config::TrainingEngine;
    use crate::reward_net::loss::{batch_loss, build_batch};
    use crate::reward_net::test_util::{normal_vec, spec};
    use crate::reward_net::{Clip, EnsembleTrainer};

    /// `count` pairs of Hopper-sized clips (some shorter than `len`, so that the clips of a
    /// minibatch differ in length) with answers of every kind: hard, scaled and ties.
    fn mixed_pairs(
        rng: &mut ChaCha8Rng,
        s: &RewardNetSpec,
        count: usize,
        len: usize,
    ) -> Vec<LabeledPair> {
        let clip = |rng: &mut ChaCha8Rng, n: usize| {
            Clip::new(
                normal_vec(rng, n * s.obs_dim),
                normal_vec(rng, n * s.act_dim),
                n,
                s.obs_dim,
                s.act_dim,
            )
            .unwrap()
        };
        (0..count)
            .map(|i| {
                let (ln, rn) = if i % 5 == 0 {
                    (len / 2, len)
                } else {
                    (len, len)
                };
                let z = [1.0, 0.0, 0.8, 0.5, 0.1][i % 5];
                let (l, r) = (clip(rng, ln), clip(rng, rn));
                LabeledPair::new(l, r, z).unwrap()
            })
            .collect()
    }

    fn every_loss() -> [LabelLoss; 4] {
        [
            LabelLoss::Soft,
            LabelLoss::Rounded,
            LabelLoss::Margin { scale: 1.0 },
            LabelLoss::Robust { bound: 0.3 },
        ]
    }

    #[test]
    fn plain_loss_and_gradients_equal_the_candle_graph_for_every_loss() {
        for activation in [RewardActivation::LeakyRelu, RewardActivation::Identity] {
            for action_squares in [false, true] {
                let s = RewardNetSpec {
                    activation,
                    action_squares,
                    ..spec(11, 3, 64, 2)
                };
                plain_loss_and_gradients_equal_the_candle_graph(&s);
            }
        }
    }

    fn plain_loss_and_gradients_equal_the_candle_graph(s: &RewardNetSpec) {
        let s = s.clone();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let pairs = mixed_pairs(&mut rng, &s, 40, 50);
        let refs: Vec<&LabeledPair> = pairs.iter().collect();
        let idx: Vec<usize> = (0..refs.len()).rev().collect();
        for loss in every_loss() {
            let mut t = EnsembleTrainer::new(s.clone(), 3, 1e-3, loss).unwrap();
            // A few candle steps first, so that the robust loss trusts some pairs and not others.
            for _ in 0..3 {
                t.train_epoch(&refs, 16, &mut rng).unwrap();
            }
            let trust = t.trust(&refs).unwrap();
            for member in 0..2 {
                let batch = build_batch(&s, &refs, &idx, loss, trust.as_deref()).unwrap();
                let returns = t.ensemble().member_returns(member, &batch, true).unwrap();
                let candle_loss = batch_loss(&returns, &batch).unwrap();
                let grads = candle_loss.backward().unwrap();
                let params = t.ensemble().members[member].clone().map(|v| {
                    v.as_tensor()
                        .flatten_all()
                        .unwrap()
                        .to_vec1::<f32>()
                        .unwrap()
                });
                let state = PlainMember::new(params);
                let mut step = PlainStep::default();
                let plain_loss = step
                    .loss_and_grads(&state, &s, &refs, &idx, loss, trust.as_deref())
                    .unwrap();
                let c = f64::from(candle_loss.to_scalar::<f32>().unwrap());
                assert!(
                    (plain_loss - c).abs() <= 1e-6 + 1e-5 * c.abs(),
                    "{:?} {loss:?} member {member}: loss {plain_loss} against candle's {c}",
                    s.activation
                );
                for (j, var) in t.ensemble().members[member].iter().enumerate() {
                    let g = grads
                        .get(var.as_tensor())
                        .unwrap()
                        .flatten_all()
                        .unwrap()
                        .to_vec1::<f32>()
                        .unwrap();
                    let worst = g
                        .iter()
                        .zip(&step.grads[j])
                        .map(|(a, b)| (a - b).abs() / (1e-6 + 1e-4 * a.abs()))
                        .fold(0f32, f32::max);
                    assert!(
                        worst <= 1.0,
                        "{:?} {loss:?} member {member} tensor {j}: gradient off by {worst} tolerances",
                        s.activation
                    );
                }
            }
        }
    }

    #[test]
    fn plain_epochs_train_like_candle_epochs_with_and_without_weight_decay() {
        let s = spec(11, 3, 64, 3);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let pairs = mixed_pairs(&mut rng, &s, 60, 50);
        let refs: Vec<&LabeledPair> = pairs.iter().collect();
        for loss in every_loss() {
            for wd in [0.0, 0.5] {
                let mut candle = EnsembleTrainer::new(s.clone(), 8, 1e-3, loss).unwrap();
                let mut plain = EnsembleTrainer::new(s.clone(), 8, 1e-3, loss).unwrap();
                candle.set_weight_decay(wd).unwrap();
                plain.set_weight_decay(wd).unwrap();
                plain.set_engine(TrainingEngine::Plain);
                let (mut r1, mut r2) =
                    (ChaCha8Rng::seed_from_u64(11), ChaCha8Rng::seed_from_u64(11));
                for epoch in 0..4 {
                    let a = candle.train_epoch(&refs, 16, &mut r1).unwrap();
                    let b = plain.train_epoch(&refs, 16, &mut r2).unwrap();
                    assert!(
                        (a - b).abs() <= 1e-5 + 1e-4 * a.abs(),
                        "{loss:?} wd {wd} epoch {epoch}: loss {b} against candle's {a}"
                    );
                }
                let (fa, fb) = (candle.to_flat().unwrap(), plain.to_flat().unwrap());
                let moved = fa
                    .iter()
                    .zip(
                        &EnsembleTrainer::new(s.clone(), 8, 1e-3, loss)
                            .unwrap()
                            .to_flat()
                            .unwrap(),
                    )
                    .filter(|(a, b)| a != b)
                    .count();
                assert!(
                    moved > fa.len() / 2,
                    "{loss:?}: training moved only {moved} parameters"
                );
                // Adam divides each gradient by its own running size, so where a gradient is
                // near zero float rounding of the two engines' sums can move a parameter by up
                // to a step (lr = 1e-3) differently; nearly all parameters agree far closer.
                // The output bias is left out: a preference sees only return differences, so its
                // gradient is exactly zero wherever the two clips of every weighted pair are
                // equally long, and Adam turns both engines' rounding noise around that zero
                // into full steps of either sign.
                let per_member = fa.len() / s.members;
                let mut diffs: Vec<f32> = fa
                    .iter()
                    .zip(&fb)
                    .enumerate()
                    .filter(|(i, _)| (i + 1) % per_member != 0)
                    .map(|(_, (a, b))| (a - b).abs())
                    .collect();
                diffs.sort_by(f32::total_cmp);
                let (median, worst) = (diffs[diffs.len() / 2], diffs[diffs.len() - 1]);
                let p99 = diffs[diffs.len() * 99 / 100];
                eprintln!(
                    "{loss:?} wd {wd}: |plain - candle| median {median:e}, p99 {p99:e}, max {worst:e}"
                );
                assert!(
                    median <= 1e-6 && p99 <= 1e-4 && worst <= 1e-3,
                    "{loss:?} wd {wd}: parameters differ by median {median}, p99 {p99}, max {worst} after 4 epochs"
                );
                assert_eq!(
                    candle.trusted_share(),
                    plain.trusted_share(),
                    "{loss:?}: the same pairs trusted"
                );
                // Validation by the plain forward: the same accuracy on the trained ensemble.
                let acc = plain.accuracy(&refs).unwrap();
                plain.set_engine(TrainingEngine::Candle);
                assert_eq!(acc, plain.accuracy(&refs).unwrap(), "{loss:?}: accuracy");
            }
        }
    }
}
