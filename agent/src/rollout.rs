//! The rollout buffer and GAE (Schulman et al. 2016), CleanRL's loop over `reversed(range(T))`.

/// One rollout of `num_steps` transitions from one env.
pub struct RolloutBuffer {
    /// Observation length.
    pub obs_dim: usize,
    /// Action length.
    pub act_dim: usize,
    /// Normalised observations, `[T, obs_dim]`.
    pub obs: Vec<f32>,
    /// Sampled (unclipped) actions, `[T, act_dim]`.
    pub actions: Vec<f32>,
    /// Log-probabilities of the actions when sampled.
    pub logprobs: Vec<f32>,
    /// Rewards the learner sees (scaled; plus gamma V(final obs) on a bootstrapped truncation).
    pub rewards: Vec<f32>,
    /// `dones[t]`: obs t is the first of an episode (the previous step ended one).
    pub dones: Vec<bool>,
    /// V(obs t) before the update.
    pub values: Vec<f32>,
    /// GAE advantages.
    pub advantages: Vec<f32>,
    /// Value targets: advantages + values.
    pub returns: Vec<f32>,
}

impl RolloutBuffer {
    /// An empty buffer.
    pub fn new(num_steps: usize, obs_dim: usize, act_dim: usize) -> Self {
        Self {
            obs_dim,
            act_dim,
            obs: Vec::with_capacity(num_steps * obs_dim),
            actions: Vec::with_capacity(num_steps * act_dim),
            logprobs: Vec::with_capacity(num_steps),
            rewards: Vec::with_capacity(num_steps),
            dones: Vec::with_capacity(num_steps),
            values: Vec::with_capacity(num_steps),
            advantages: Vec::with_capacity(num_steps),
            returns: Vec::with_capacity(num_steps),
        }
    }

    /// Steps held.
    pub fn len(&self) -> usize {
        self.logprobs.len()
    }

    /// Holds no step.
    pub fn is_empty(&self) -> bool {
        self.logprobs.is_empty()
    }

    /// Forgets the last rollout.
    pub fn clear(&mut self) {
        self.obs.clear();
        self.actions.clear();
        self.logprobs.clear();
        self.rewards.clear();
        self.dones.clear();
        self.values.clear();
        self.advantages.clear();
        self.returns.clear();
    }

    /// GAE over the buffer (`values` must be filled). `next_value` = V(obs after the last step),
    /// `next_done` = the last step ended an episode.
    pub fn compute_returns_and_advantage(
        &mut self,
        next_value: f32,
        next_done: bool,
        gamma: f32,
        gae_lambda: f32,
    ) {
        let n = self.len();
        self.advantages.clear();
        self.advantages.resize(n, 0.0);
        let mut lastgaelam = 0.0f32;
        for t in (0..n).rev() {
            let (nextnonterminal, nextvalues) = if t == n - 1 {
                (if next_done { 0.0 } else { 1.0 }, next_value)
            } else {
                (
                    if self.dones[t + 1] { 0.0 } else { 1.0 },
                    self.values[t + 1],
                )
            };
            let delta = self.rewards[t] + gamma * nextvalues * nextnonterminal - self.values[t];
            lastgaelam = delta + gamma * gae_lambda * nextnonterminal * lastgaelam;
            self.advantages[t] = lastgaelam;
        }
        self.returns.clear();
        self.returns
            .extend(self.advantages.iter().zip(&self.values).map(|(a, v)| a + v));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn buffer(rewards: &[f32], values: &[f32], dones: &[bool]) -> RolloutBuffer {
        let mut b = RolloutBuffer::new(rewards.len(), 1, 1);
        b.rewards.extend_from_slice(rewards);
        b.values.extend_from_slice(values);
        b.dones.extend_from_slice(dones);
        b.logprobs.resize(rewards.len(), 0.0);
        b
    }

    #[test]
    fn gae_matches_hand_computation() {
        // gamma 0.9, lambda 0.5; an episode ends after step 1 (dones[2] = true).
        // t=3: delta = 1 + 0.9*4*1 - 3 = 1.6                    A3 = 1.6
        // t=2: delta = 0 + 0.9*3 - 2 = 0.7;  A2 = 0.7 + 0.45*1.6 = 1.42
        // t=1: next is a new episode: delta = 2 - 1 = 1.0        A1 = 1.0
        // t=0: delta = 1 + 0.9*1 - 0.5 = 1.4; A0 = 1.4 + 0.45*1.0 = 1.85
        let mut b = buffer(
            &[1.0, 2.0, 0.0, 1.0],
            &[0.5, 1.0, 2.0, 3.0],
            &[false, false, true, false],
        );
        b.compute_returns_and_advantage(4.0, false, 0.9, 0.5);
        let want = [1.85, 1.0, 1.42, 1.6];
        for (a, w) in b.advantages.iter().zip(want) {
            assert!((a - w).abs() < 1e-6, "{:?}", b.advantages);
        }
        for ((r, a), v) in b.returns.iter().zip(&b.advantages).zip(&b.values) {
            assert!((r - (a + v)).abs() < 1e-6);
        }
    }

    #[test]
    fn gae_with_lambda_one_is_discounted_return_minus_value() {
        // TD(1): A_t = sum_k gamma^k r_{t+k} - V_t when the rollout ends an episode.
        let mut b = buffer(&[1.0, 1.0, 1.0], &[0.3, 0.2, 0.1], &[false; 3]);
        b.compute_returns_and_advantage(9.0, true, 0.5, 1.0);
        let want = [1.75 - 0.3, 1.5 - 0.2, 1.0 - 0.1];
        for (a, w) in b.advantages.iter().zip(want) {
            assert!((a - w).abs() < 1e-6, "{:?}", b.advantages);
        }
    }
}
