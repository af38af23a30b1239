//! Observation and reward normalisation, as Gymnasium 0.29.1's `NormalizeObservation` +
//! `TransformObservation(clip)` and `NormalizeReward` + `TransformReward(clip)` that CleanRL's
//! PPO wraps its MuJoCo envs in.

use serde::{Deserialize, Serialize};

/// Running mean and variance (Chan et al.'s parallel update), Gymnasium's `RunningMeanStd`:
/// count starts at 1e-4, mean at 0, var at 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunningMeanStd {
    /// Per-coordinate mean.
    pub mean: Vec<f64>,
    /// Per-coordinate (population) variance.
    pub var: Vec<f64>,
    /// Number of samples seen (plus the 1e-4 prior).
    pub count: f64,
}

impl RunningMeanStd {
    /// A fresh estimate of `dim` coordinates.
    pub fn new(dim: usize) -> Self {
        Self {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: 1e-4,
        }
    }

    /// Folds one sample in (a batch of one: batch var 0).
    pub fn update(&mut self, x: &[f64]) {
        let batch_count = 1.0;
        let tot = self.count + batch_count;
        for ((m, v), &xi) in self.mean.iter_mut().zip(self.var.iter_mut()).zip(x) {
            let delta = xi - *m;
            let new_mean = *m + delta * batch_count / tot;
            let m_a = *v * self.count;
            let m2 = m_a + delta * delta * self.count * batch_count / tot;
            *m = new_mean;
            *v = m2 / tot;
        }
        self.count = tot;
    }
}

/// `NormalizeObservation` then clip: `clip((obs - mean) / sqrt(var + 1e-8), -clip, clip)`,
/// updating the statistics with every observation first.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObsNormalizer {
    /// The running statistics.
    pub rms: RunningMeanStd,
    /// Clip after normalising.
    pub clip: f64,
    /// Off: observations pass through unchanged.
    pub enabled: bool,
}

impl ObsNormalizer {
    /// A normaliser for `dim` coordinates.
    pub fn new(dim: usize, clip: f64, enabled: bool) -> Self {
        Self {
            rms: RunningMeanStd::new(dim),
            clip,
            enabled,
        }
    }

    /// Updates with `raw` and writes the normalised observation to `out` (training).
    pub fn observe(&mut self, raw: &[f64], out: &mut [f32]) {
        if self.enabled {
            self.rms.update(raw);
        }
        self.normalize(raw, out);
    }

    /// Normalises without updating (evaluation, and the truncation bootstrap).
    pub fn normalize(&self, raw: &[f64], out: &mut [f32]) {
        if !self.enabled {
            for (o, &x) in out.iter_mut().zip(raw) {
                *o = x as f32;
            }
            return;
        }
        for (((o, &x), &m), &v) in out
            .iter_mut()
            .zip(raw)
            .zip(&self.rms.mean)
            .zip(&self.rms.var)
        {
            *o = ((x - m) / (v + 1e-8).sqrt()).clamp(-self.clip, self.clip) as f32;
        }
    }
}

/// `NormalizeReward(gamma)` then clip: scale by the std of a running discounted return (no mean
/// subtraction). The return is reset on termination only, as in Gymnasium 0.29.1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RewardNormalizer {
    /// Statistics of the discounted return.
    pub rms: RunningMeanStd,
    /// The running discounted return.
    pub ret: f64,
    /// Discount.
    pub gamma: f64,
    /// Clip after scaling.
    pub clip: f64,
    /// Off: rewards pass through unchanged.
    pub enabled: bool,
}

impl RewardNormalizer {
    /// A normaliser with discount `gamma`.
    pub fn new(gamma: f64, clip: f64, enabled: bool) -> Self {
        Self {
            rms: RunningMeanStd::new(1),
            ret: 0.0,
            gamma,
            clip,
            enabled,
        }
    }

    /// Scales the reward of a step that did (or did not) terminate.
    pub fn scale(&mut self, reward: f64, terminated: bool) -> f64 {
        if !self.enabled {
            return reward;
        }
        self.ret = self.ret * self.gamma * if terminated { 0.0 } else { 1.0 } + reward;
        self.rms.update(&[self.ret]);
        (reward / (self.rms.var[0] + 1e-8).sqrt()).clamp(-self.clip, self.clip)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn running_stats_match_numpy() {
        // Reference, Gymnasium's RunningMeanStd fed the batches [1.], [2.], [4.] one at a time:
        //   rms = RunningMeanStd(shape=(1,)); [rms.update(np.array([[x]])) for x in (1., 2., 4.)]
        //   rms.mean -> 2.33330000..., rms.var -> 1.55559259..., rms.count -> 3.0001
        let mut rms = RunningMeanStd::new(1);
        for x in [1.0, 2.0, 4.0] {
            rms.update(&[x]);
        }
        let n = 3.0001f64;
        let mean = 7.0 / n; // the prior's 1e-4 weight sits at 0
        let var = (1e-4 * (1.0 + mean * mean)
            + (1.0 - mean).powi(2)
            + (2.0 - mean).powi(2)
            + (4.0 - mean).powi(2))
            / n;
        assert!((rms.mean[0] - mean).abs() < 1e-12, "{}", rms.mean[0]);
        assert!((rms.var[0] - var).abs() < 1e-9, "{} vs {var}", rms.var[0]);
        assert!((rms.count - n).abs() < 1e-12);
    }

    #[test]
    fn reward_return_resets_on_termination_only() {
        let mut r = RewardNormalizer::new(0.5, 10.0, true);
        r.scale(1.0, false);
        r.scale(1.0, false);
        assert!((r.ret - 1.5).abs() < 1e-12);
        r.scale(2.0, true);
        assert!(
            (r.ret - 2.0).abs() < 1e-12,
            "reset before adding, as Gymnasium 0.29.1"
        );
    }

    #[test]
    fn observations_are_clipped() {
        let mut n = ObsNormalizer::new(2, 10.0, true);
        let mut out = [0.0f32; 2];
        n.observe(&[0.0, 0.0], &mut out);
        n.normalize(&[1e6, -1e6], &mut out);
        assert_eq!(out, [10.0, -10.0]);
    }
}
