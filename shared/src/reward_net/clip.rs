//! The training data: clips (observations and actions, no reward) and labelled pairs.

use serde::{Deserialize, Serialize};

use super::spec::{check_finite, check_len};
use super::{RewardNetError, RewardNetSpec};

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reward_net::test_util::spec;
    use crate::reward_net::{EnsembleTrainer, LabelLoss};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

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
}
