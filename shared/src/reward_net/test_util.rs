//! Test helpers of the reward net's modules.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::RewardNetSpec;

/// A spec with these sizes.
pub(super) fn spec(obs_dim: usize, act_dim: usize, hidden: usize, members: usize) -> RewardNetSpec {
    RewardNetSpec {
        obs_dim,
        act_dim,
        hidden,
        members,
        activation: Default::default(),
        action_squares: false,
    }
}

/// `n` standard normal draws.
pub(super) fn normal_vec(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    (0..n)
        .map(|_| rng.sample::<f32, _>(StandardNormal))
        .collect()
}
