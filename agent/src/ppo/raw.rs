//! The last rollout's raw per-step data, kept for the segments and the learned reward.

use rlhps_shared::config::RewardObs;

/// The last rollout's raw per-step data: what segments are cut from.
#[derive(Default)]
pub struct RawSteps {
    /// Raw (unnormalised) observation at step t, `[T, obs_dim]`.
    pub obs: Vec<f32>,
    /// Raw observation step t led to, `[T, obs_dim]`: `obs[t + 1]` inside an episode, the
    /// episode's final observation (before the reset) where step t ended it.
    pub next_obs: Vec<f32>,
    /// `(obs[t] + next_obs[t]) / 2`, the step's midpoint, `[T, obs_dim]`: filled by
    /// [`RawSteps::finish`] when the learned reward reads it, empty otherwise.
    pub mid_obs: Vec<f32>,
    /// Action applied (clipped to the box) at step t, `[T, act_dim]`.
    pub act: Vec<f32>,
    /// qpos before step t, `[T, nq]`.
    pub qpos: Vec<f32>,
    /// True reward of step t.
    pub true_rewards: Vec<f64>,
    /// The objective's value of step t (`rlhps_run::objective`; empty without an objective).
    pub objective: Vec<f64>,
    /// Step t ended its episode by termination.
    pub terminated: Vec<bool>,
    /// Step t ended its episode (termination or truncation).
    pub done: Vec<bool>,
    /// Global step counter after step t.
    pub agent_step: Vec<u64>,
}

impl RawSteps {
    pub(crate) fn clear(&mut self) {
        self.obs.clear();
        self.next_obs.clear();
        self.mid_obs.clear();
        self.act.clear();
        self.qpos.clear();
        self.true_rewards.clear();
        self.objective.clear();
        self.terminated.clear();
        self.done.clear();
        self.agent_step.clear();
    }

    /// Records the state a step starts from: its raw observation and qpos.
    pub(crate) fn push_state(&mut self, obs_raw: &[f64], qpos: &[f64]) {
        self.obs.extend(obs_raw.iter().map(|&x| x as f32));
        self.qpos.extend(qpos.iter().map(|&x| x as f32));
    }

    /// Records the observation the step just taken led to (call right after `env.step`).
    pub(crate) fn push_next(&mut self, obs_raw: &[f64]) {
        self.next_obs.extend(obs_raw.iter().map(|&x| x as f32));
    }

    /// Ends a rollout's recording: the midpoints, once, when the learned reward reads them.
    pub(crate) fn finish(&mut self, which: RewardObs) {
        self.mid_obs.clear();
        if which == RewardObs::Mean {
            let mid = self
                .obs
                .iter()
                .zip(&self.next_obs)
                .map(|(&a, &b)| 0.5 * (a + b));
            self.mid_obs.extend(mid);
        }
    }

    /// The observations the learned reward reads for every step, `[T, obs_dim]`.
    pub fn reward_obs(&self, which: RewardObs) -> &[f32] {
        match which {
            RewardObs::Before => &self.obs,
            RewardObs::After => &self.next_obs,
            RewardObs::Mean => &self.mid_obs,
        }
    }
}
