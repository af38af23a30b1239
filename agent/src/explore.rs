//! Labelling-only clips (`agent.explore_segments`): after each rollout the labeler also gets
//! segments the policy did not play as PPO sees it, so that the reward model meets what the
//! policy has not varied yet (issue 16: on Ant every clip of the policy pays about the same
//! control cost, so the model never learns that gentle actions pay).
//!
//! Each segment is `segment_len` steps of a second environment of the same robot (its own
//! episodes, reset when they end, seeded apart from the learner's), with actions
//!
//! ```text
//! a_t = clip(mu(o_t) + k sigma eps_t),   eps_t ~ N(0, I),   k ~ U(0, explore_noise_max) per segment
//! ```
//!
//! where `mu` and `sigma` are the current policy's mean and standard deviation and `o_t` is
//! normalised with the learner's running statistics *without updating them*. So `k = 1` is the
//! policy's own noise, `k = 0` its mean action (gentler on every robot that pays for torque),
//! and the clips span the range in between.
//!
//! The learner never sees these steps: they go into neither the rollout buffer nor the
//! observation or reward statistics nor the step counter (the [`Explorer`] holds only a shared
//! borrow of the [`Trainer`]); they are counted apart ([`Explorer::steps`], the agent's
//! `charts/explore_steps`) and flagged on the wire (`wire::SEGMENT_EXPLORE`).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use rlhps_shared::config::RunConfig;
use rlhps_shared::envs::Env;

use crate::ppo::{RawSteps, RewardRows, Trainer};

/// Mixed into the run's seed for the explorer's environment and noise (the learner's streams are
/// untouched, so a run with exploration trains on exactly the steps it would have without).
const EXPLORE_SEED: u64 = 0x6578_706c_6f72_6521;

/// A labelling-only segment just played: its steps and how it was played.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExploreSegment {
    /// The noise scale `k` of this segment.
    pub noise_scale: f64,
    /// Whether an episode ended (and the environment was reset) inside it.
    pub crosses_reset: bool,
}

/// The second environment that plays labelling-only segments with the learner's policy.
pub struct Explorer {
    env: Env,
    next_obs_raw: Vec<f64>,
    rng: ChaCha8Rng,
    noise_max: f64,
    /// The last segment's steps (`agent_step` is the learner's step counter at the time).
    pub raw: RawSteps,
    /// Environment steps played by the explorer so far (never counted as the learner's).
    pub steps: u64,
}

impl Explorer {
    /// The explorer of `config` (its robot, seeded from `config.seed`), reset.
    pub fn new(config: &RunConfig) -> anyhow::Result<Self> {
        let seed = config.seed ^ EXPLORE_SEED;
        let mut env = Env::with_options(config.env, &config.env_options, seed)?;
        let mut next_obs_raw = vec![0.0; env.obs_dim()];
        env.reset(&mut next_obs_raw)?;
        Ok(Self {
            env,
            next_obs_raw,
            rng: ChaCha8Rng::seed_from_u64(seed),
            noise_max: config.agent.explore_noise_max,
            raw: RawSteps::default(),
            steps: 0,
        })
    }

    /// Plays one segment of `len` steps with the trainer's current policy into [`Self::raw`].
    pub fn segment(&mut self, trainer: &Trainer, len: usize) -> anyhow::Result<ExploreSegment> {
        let (obs_dim, act_dim) = (self.env.obs_dim(), self.env.act_dim());
        let mut actor = trainer.policy.snapshot()?;
        let std: Vec<f32> = trainer
            .policy
            .logstd
            .flatten_all()
            .and_then(|l| l.to_vec1::<f32>())?
            .iter()
            .map(|l| l.exp())
            .collect();
        let (low, high) = (
            self.env.action_low().to_vec(),
            self.env.action_high().to_vec(),
        );
        let noise_scale = self.rng.random_range(0.0..=self.noise_max);
        let mut norm = vec![0.0f32; obs_dim];
        let mut mean = vec![0.0f32; act_dim];
        let mut clipped = vec![0.0f64; act_dim];
        let mut crosses_reset = false;
        let objective = trainer.config.objective();
        let robot = trainer.config.env;
        let mut before = Vec::new();
        self.raw.clear();
        for _ in 0..len {
            if objective.is_some() {
                before.clear();
                before.extend_from_slice(self.env.qpos());
            }
            self.raw.push_state(&self.next_obs_raw, self.env.qpos());
            trainer.obs_norm.normalize(&self.next_obs_raw, &mut norm);
            actor.mean(&norm, &mut mean);
            for (k, c) in clipped.iter_mut().enumerate() {
                let eps: f64 = self.rng.sample(StandardNormal);
                let a = f64::from(mean[k]) + noise_scale * f64::from(std[k]) * eps;
                *c = a.clamp(low[k], high[k]);
            }
            self.raw.act.extend(clipped.iter().map(|&x| x as f32));
            let s = self.env.step(&clipped, &mut self.next_obs_raw)?;
            self.raw.push_next(&self.next_obs_raw, self.env.qpos());
            self.steps += 1;
            self.raw.true_rewards.push(s.reward);
            if let Some(o) = objective {
                // The objective of the step, as the learner's rollout computes it.
                let v = o.step_value(robot, &before, self.env.qpos(), s.x_velocity);
                self.raw.objective.push(v);
            }
            self.raw.terminated.push(s.terminated);
            self.raw.agent_step.push(trainer.global_step);
            let done = s.terminated || s.truncated;
            self.raw.done.push(done);
            if done {
                crosses_reset = true;
                self.env.reset(&mut self.next_obs_raw)?;
            }
        }
        let rows = RewardRows::of(&trainer.config.agent, &self.env);
        self.raw.finish(&rows);
        Ok(ExploreSegment {
            noise_scale,
            crosses_reset,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(text: &str) -> RunConfig {
        RunConfig::parse(text, "test").expect("config")
    }

    #[test]
    fn the_learner_trains_on_exactly_the_steps_it_would_have_without_exploration() {
        let text = "env = \"hopper\"\n[agent]\ntotal_timesteps = 4096\n[agent.ppo]\nnum_steps = 512\nnum_minibatches = 8\nupdate_epochs = 2\n";
        let mut plain = Trainer::new(config(text)).expect("trainer");
        let mut explored = Trainer::new(config(text)).expect("trainer");
        let mut explorer = Explorer::new(&explored.config).expect("explorer");
        for _ in 0..2 {
            plain.iterate().expect("iterate");
            for _ in 0..6 {
                explorer.segment(&explored, 50).expect("segment");
            }
            explored.iterate().expect("iterate");
        }
        assert_eq!(explorer.steps, 600);
        assert_eq!(plain.global_step, explored.global_step);
        // Bit for bit: the explorer read the policy and the statistics and changed neither.
        assert_eq!(
            crate::ppo::policy_values(&plain),
            crate::ppo::policy_values(&explored)
        );
        assert_eq!(plain.raw().obs, explored.raw().obs);
        assert_eq!(plain.recent_returns, explored.recent_returns);
    }

    #[test]
    fn segments_span_the_noise_scale_and_gentler_clips_pay_less_control_cost() {
        // Ant: a fresh policy's mean action is near 0, so a clip's mean squared action grows
        // with k^2 (the policy's std is 1).
        let cfg = config("env = \"ant\"\n");
        let trainer = Trainer::new(cfg.clone()).expect("trainer");
        let mut explorer = Explorer::new(&cfg).expect("explorer");
        let mut seen = Vec::new();
        for _ in 0..40 {
            let seg = explorer.segment(&trainer, 25).expect("segment");
            assert_eq!(explorer.raw.act.len(), 25 * 8);
            assert_eq!(explorer.raw.obs.len(), 25 * trainer.env.obs_dim());
            assert_eq!(explorer.raw.true_rewards.len(), 25);
            assert!((0.0..=1.0).contains(&seg.noise_scale));
            assert!(explorer.raw.agent_step.iter().all(|&s| s == 0));
            let sq = explorer.raw.act.iter().map(|a| a * a).sum::<f32>() / 200.0;
            seen.push((seg.noise_scale, f64::from(sq)));
        }
        let (gentle, rough): (Vec<_>, Vec<_>) = seen.iter().partition(|(k, _)| *k < 0.3);
        assert!(
            !gentle.is_empty() && seen.iter().any(|(k, _)| *k > 0.7),
            "{seen:?}"
        );
        let mean = |v: &[&(f64, f64)]| v.iter().map(|x| x.1).sum::<f64>() / v.len() as f64;
        let (g, r) = (mean(&gentle), mean(&rough));
        assert!(g < 0.5 * r, "mean a^2: gentle {g}, rough {r}: {seen:?}");
        // Clipped to the box, as the environment gets them.
        assert!(explorer.raw.act.iter().all(|a| a.abs() <= 1.0));
        // explore_noise_max = 0: the policy's mean action, exactly.
        let mut still = Explorer::new(&config("env = \"ant\"\n[agent]\nexplore_noise_max = 0.0\n"))
            .expect("explorer");
        let seg = still.segment(&trainer, 5).expect("segment");
        assert_eq!(seg.noise_scale, 0.0);
        let mut actor = trainer.policy.snapshot().expect("snapshot");
        let mut norm = vec![0.0f32; trainer.env.obs_dim()];
        let obs: Vec<f64> = still.raw.obs[..trainer.env.obs_dim()]
            .iter()
            .map(|&x| f64::from(x))
            .collect();
        trainer.obs_norm.normalize(&obs, &mut norm);
        let mut mu = vec![0.0f32; 8];
        actor.mean(&norm, &mut mu);
        for (a, m) in still.raw.act[..8].iter().zip(&mu) {
            assert!((a - m.clamp(-1.0, 1.0)).abs() < 1e-6, "{a} vs {m}");
        }
    }
}
