//! Input normalisation of the reward net, folded into its first layer.
//!
//! With `[predictor] normalize_inputs`, the predictor trains every member on standardised inputs
//! `x' = (x - mean) / s` (per input dimension, obs then act, over every step of the training
//! clips; `s = max(std, STD_FLOOR)`), as imitation's reward nets do with their `RunningNorm`
//! input layer. The agent's net is not changed: what is published is the same function on raw
//! inputs, with the normalisation folded into `fc1`:
//! `W = W' / s` (column-wise) and `b = b' - W' (mean / s)`, so `W x + b = W' x' + b'`.
//!
//! When the statistics are refitted (every round, as the labels grow) the parameters are
//! re-expressed in the new coordinates first ([`InputNorm::reexpress`]), so a refit never changes
//! the function the net computes; only training does.

use super::{Clip, LabeledPair, RewardNetError, RewardNetSpec};

/// The smallest scale a dimension is divided by: a dimension that barely varies in the labelled
/// clips (Ant's contact forces are mostly zero) is magnified at most 1 / `STD_FLOOR` times, so a
/// state the labels never showed cannot move the reward by more than that.
pub const STD_FLOOR: f32 = 0.1;

/// Per-dimension mean and scale of the reward net's input (`obs_dim + act_dim` entries).
#[derive(Debug, Clone, PartialEq)]
pub struct InputNorm {
    /// Mean of each input dimension.
    pub mean: Vec<f32>,
    /// Divisor of each input dimension (`max(std, STD_FLOOR)`; 1 for the identity).
    pub scale: Vec<f32>,
}

impl InputNorm {
    /// The identity (mean 0, scale 1): raw inputs.
    pub fn identity(spec: &RewardNetSpec) -> Self {
        let n = spec.obs_dim + spec.act_dim;
        Self {
            mean: vec![0.0; n],
            scale: vec![1.0; n],
        }
    }

    /// The statistics of every step of both clips of every pair (the identity without pairs).
    pub fn fit(spec: &RewardNetSpec, pairs: &[LabeledPair]) -> Self {
        let (o, a) = (spec.obs_dim, spec.act_dim);
        let n = o + a;
        let mut sum = vec![0f64; n];
        let mut sum_sq = vec![0f64; n];
        let mut rows = 0usize;
        let mut add = |clip: &Clip| {
            for t in 0..clip.len {
                let row = clip.obs[t * o..(t + 1) * o]
                    .iter()
                    .chain(&clip.act[t * a..(t + 1) * a]);
                for (j, &x) in row.enumerate() {
                    sum[j] += f64::from(x);
                    sum_sq[j] += f64::from(x) * f64::from(x);
                }
            }
            rows += clip.len;
        };
        for p in pairs {
            add(&p.left);
            add(&p.right);
        }
        if rows == 0 {
            return Self::identity(spec);
        }
        let k = rows as f64;
        let mean: Vec<f64> = sum.iter().map(|s| s / k).collect();
        let scale = sum_sq
            .iter()
            .zip(&mean)
            .map(|(sq, m)| ((sq / k - m * m).max(0.0).sqrt() as f32).max(STD_FLOOR))
            .collect();
        Self {
            mean: mean.iter().map(|&m| m as f32).collect(),
            scale,
        }
    }

    /// A clip's standardised copy.
    pub fn clip(&self, spec: &RewardNetSpec, clip: &Clip) -> Clip {
        let (o, a) = (spec.obs_dim, spec.act_dim);
        let norm = |x: &[f32], offset: usize, width: usize| -> Vec<f32> {
            x.iter()
                .enumerate()
                .map(|(i, &v)| {
                    let j = offset + i % width;
                    (v - self.mean[j]) / self.scale[j]
                })
                .collect()
        };
        Clip {
            obs: norm(&clip.obs, 0, o),
            act: norm(&clip.act, o, a),
            len: clip.len,
        }
    }

    /// A pair's standardised copy (same answer).
    pub fn pair(&self, spec: &RewardNetSpec, pair: &LabeledPair) -> LabeledPair {
        LabeledPair {
            left: self.clip(spec, &pair.left),
            right: self.clip(spec, &pair.right),
            z: pair.z,
        }
    }

    /// Parameters trained on standardised inputs as the same function of raw inputs (what the
    /// agent gets): `W = W' / s`, `b = b' - W' (mean / s)` in every member's first layer.
    pub fn fold(&self, spec: &RewardNetSpec, flat: &[f32]) -> Result<Vec<f32>, RewardNetError> {
        self.map_first_layer(spec, flat, |w, s, m| (w / s, -w * m / s))
    }

    /// The inverse of [`Self::fold`]: parameters of raw inputs as the same function of
    /// standardised ones (`W' = W s`, `b' = b + W mean`).
    pub fn unfold(&self, spec: &RewardNetSpec, flat: &[f32]) -> Result<Vec<f32>, RewardNetError> {
        self.map_first_layer(spec, flat, |w, s, m| (w * s, w * m))
    }

    /// Parameters on `self`'s standardised inputs re-expressed on `next`'s: the same function.
    pub fn reexpress(
        &self,
        next: &InputNorm,
        spec: &RewardNetSpec,
        flat: &[f32],
    ) -> Result<Vec<f32>, RewardNetError> {
        next.unfold(spec, &self.fold(spec, flat)?)
    }

    /// Applies `f(w, scale, mean) -> (new w, bias change)` to every first-layer weight.
    fn map_first_layer(
        &self,
        spec: &RewardNetSpec,
        flat: &[f32],
        f: impl Fn(f32, f32, f32) -> (f32, f32),
    ) -> Result<Vec<f32>, RewardNetError> {
        let expected = spec.param_count();
        if flat.len() != expected {
            return Err(RewardNetError::FlatLength {
                spec: spec.clone(),
                expected,
                got: flat.len(),
            });
        }
        let input = spec.obs_dim + spec.act_dim;
        let per_member = expected / spec.members.max(1);
        let mut out = flat.to_vec();
        for member in out.chunks_mut(per_member) {
            let (weights, rest) = member.split_at_mut(spec.hidden * input);
            let biases = &mut rest[..spec.hidden];
            for (row, bias) in weights.chunks_mut(input).zip(biases.iter_mut()) {
                let mut shift = 0f64;
                for (j, w) in row.iter_mut().enumerate() {
                    let (nw, db) = f(*w, self.scale[j], self.mean[j]);
                    *w = nw;
                    shift += f64::from(db);
                }
                *bias += shift as f32;
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reward_net::RewardEnsemble;

    fn spec() -> RewardNetSpec {
        RewardNetSpec {
            obs_dim: 3,
            act_dim: 2,
            hidden: 8,
            members: 2,
            activation: Default::default(),
            action_squares: false,
        }
    }

    fn clip(seed: u32, len: usize) -> Clip {
        // Dimensions of very different scales and offsets; the last action dimension is constant.
        let mut obs = Vec::new();
        let mut act = Vec::new();
        for t in 0..len {
            let x = (seed * 31 + t as u32) as f32;
            obs.extend([
                5.0 + 0.01 * (x * 0.7).sin(),
                20.0 * (x * 1.3).cos(),
                x * 0.1,
            ]);
            act.extend([(x * 0.9).sin(), 0.25]);
        }
        Clip { obs, act, len }
    }

    fn pairs() -> Vec<LabeledPair> {
        (0..6)
            .map(|i| LabeledPair {
                left: clip(2 * i, 7),
                right: clip(2 * i + 1, 7),
                z: 0.5,
            })
            .collect()
    }

    #[test]
    fn fitted_statistics_standardise_every_dimension_with_the_floor_on_flat_ones() {
        let (s, ps) = (spec(), pairs());
        let norm = InputNorm::fit(&s, &ps);
        let normed: Vec<LabeledPair> = ps.iter().map(|p| norm.pair(&s, p)).collect();
        let refit = InputNorm::fit(&s, &normed);
        for j in 0..5 {
            assert!(refit.mean[j].abs() < 1e-4, "dim {j}: {refit:?}");
        }
        // Dimensions 1, 2 and 3 vary by more than the floor: unit variance after.
        for j in [1, 2, 3] {
            assert!((refit.scale[j] - 1.0).abs() < 1e-3, "dim {j}: {refit:?}");
        }
        // Dimension 0 varies by 0.01 and dimension 4 not at all: divided by the floor only.
        assert_eq!((norm.scale[0], norm.scale[4]), (STD_FLOOR, STD_FLOOR));
        assert!((norm.mean[0] - 5.0).abs() < 0.01 && (norm.mean[4] - 0.25).abs() < 1e-6);
        assert_eq!(InputNorm::fit(&s, &[]), InputNorm::identity(&s));
    }

    #[test]
    fn the_folded_net_on_raw_inputs_equals_the_trained_net_on_standardised_ones() {
        let (s, ps) = (spec(), pairs());
        let norm = InputNorm::fit(&s, &ps);
        let trained = RewardEnsemble::new(s.clone(), 7).expect("ensemble");
        let folded = RewardEnsemble::from_flat(
            s.clone(),
            &norm
                .fold(&s, &trained.to_flat().expect("flat"))
                .expect("fold"),
        )
        .expect("folded");
        let raw = &ps[3].left;
        let normed = norm.clip(&s, raw);
        let want = trained
            .step_rewards(&normed.obs, &normed.act, raw.len)
            .expect("rewards");
        let got = folded
            .step_rewards(&raw.obs, &raw.act, raw.len)
            .expect("rewards");
        for (w, g) in want.iter().zip(&got) {
            assert!((w - g).abs() < 1e-4 * (1.0 + w.abs()), "{w} vs {g}");
        }
        // Unfold inverts fold, and re-expressing on new statistics keeps the raw function.
        let flat = trained.to_flat().expect("flat");
        let back = norm
            .unfold(&s, &norm.fold(&s, &flat).expect("fold"))
            .expect("unfold");
        for (a, b) in flat.iter().zip(&back) {
            assert!((a - b).abs() < 1e-4 * (1.0 + a.abs()), "{a} vs {b}");
        }
        let next = InputNorm::fit(&s, &ps[..2]);
        assert_ne!(next, norm);
        let moved = norm.reexpress(&next, &s, &flat).expect("reexpress");
        let a = norm.fold(&s, &flat).expect("fold");
        let b = next.fold(&s, &moved).expect("fold");
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-3 * (1.0 + x.abs()), "{x} vs {y}");
        }
        let err = norm.fold(&s, &flat[1..]).expect_err("short vector");
        assert!(matches!(err, RewardNetError::FlatLength { .. }), "{err}");
    }
}
