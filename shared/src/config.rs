//! The run config (TOML) that every process reads. Sections per process; every field has the
//! paper's or CleanRL's default, so an empty file is a valid config.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::envs::Robot;

/// A config that cannot be used, with what to change.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The TOML is malformed or names an unknown field.
    #[error(
        "config {path} is not valid: {message} (see deploy/configs/default.toml for every field)"
    )]
    Parse {
        /// The file.
        path: String,
        /// What the parser said.
        message: String,
    },
    /// A value is out of its range.
    #[error("config field {field} = {value} is invalid: {fix}")]
    Invalid {
        /// The dotted field name.
        field: &'static str,
        /// The value given.
        value: String,
        /// What would be valid.
        fix: &'static str,
    },
}

/// The whole run config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// The robot: hopper, walker2d, halfcheetah, swimmer or ant.
    pub env: Robot,
    /// Seed of every random choice in the run.
    pub seed: u64,
    /// The agent process.
    pub agent: AgentConfig,
}

/// `[agent]`: rollouts and training budget.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AgentConfig {
    /// Environment steps to train for (CleanRL and the paper: 1M).
    pub total_timesteps: u64,
    /// Write a checkpoint every this many PPO iterations (and always at the end and on SIGTERM).
    pub checkpoint_every: u64,
    /// `[agent.ppo]`.
    pub ppo: PpoConfig,
}

/// `[agent.ppo]`: the paper's Table of PPO hyper-parameters plus CleanRL's MuJoCo details.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Horizon: steps per rollout (paper: 2048).
    pub num_steps: usize,
    /// Minibatches per epoch (2048 / 32 = the paper's minibatch of 64).
    pub num_minibatches: usize,
    /// Epochs over each rollout (paper: 10).
    pub update_epochs: usize,
    /// Discount (paper: 0.99).
    pub gamma: f64,
    /// GAE lambda (paper: 0.95).
    pub gae_lambda: f64,
    /// Adam step size (paper: 3e-4).
    pub learning_rate: f64,
    /// Anneal the step size linearly to 0 over the run (CleanRL).
    pub anneal_lr: bool,
    /// Adam epsilon (CleanRL: 1e-5, not PyTorch's default 1e-8).
    pub adam_eps: f64,
    /// Policy ratio clip (0.2).
    pub clip_coef: f64,
    /// Clip the value update with the same coefficient (CleanRL: true).
    pub clip_vloss: bool,
    /// Entropy bonus (CleanRL MuJoCo: 0).
    pub ent_coef: f64,
    /// Value loss weight (0.5).
    pub vf_coef: f64,
    /// Global gradient-norm clip (0.5).
    pub max_grad_norm: f64,
    /// Normalise advantages per minibatch.
    pub norm_adv: bool,
    /// Hidden units of both two-layer tanh MLPs (paper: 64).
    pub hidden: usize,
    /// Running mean/std observation normalisation, then clip to +-obs_clip.
    pub normalize_obs: bool,
    /// Observation clip after normalisation (10).
    pub obs_clip: f64,
    /// Scale rewards by the std of the discounted return, then clip to +-reward_clip.
    pub normalize_reward: bool,
    /// Reward clip after scaling (10).
    pub reward_clip: f64,
    /// On time-limit truncation bootstrap from V(final observation), as SB3 does; false treats
    /// truncation as terminal, as CleanRL does.
    pub bootstrap_truncated: bool,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            env: Robot::Hopper,
            seed: 1,
            agent: AgentConfig::default(),
        }
    }
}

impl Default for AgentConfig {
    fn default() -> Self {
        Self {
            total_timesteps: 1_000_000,
            checkpoint_every: 10,
            ppo: PpoConfig::default(),
        }
    }
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            num_steps: 2048,
            num_minibatches: 32,
            update_epochs: 10,
            gamma: 0.99,
            gae_lambda: 0.95,
            learning_rate: 3e-4,
            anneal_lr: true,
            adam_eps: 1e-5,
            clip_coef: 0.2,
            clip_vloss: true,
            ent_coef: 0.0,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            norm_adv: true,
            hidden: 64,
            normalize_obs: true,
            obs_clip: 10.0,
            normalize_reward: true,
            reward_clip: 10.0,
            bootstrap_truncated: true,
        }
    }
}

impl PpoConfig {
    /// Samples per minibatch.
    pub fn minibatch_size(&self) -> usize {
        self.num_steps / self.num_minibatches
    }
}

impl RunConfig {
    /// Reads and checks a TOML config.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Parses and checks TOML text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let config: Self = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: origin.to_string(),
            message: e.message().to_string(),
        })?;
        config.validate()?;
        Ok(config)
    }

    /// The config as TOML (written into each run folder).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_default()
    }

    /// Checks value ranges that serde cannot.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let ppo = &self.agent.ppo;
        let invalid = |field, value: String, fix| Err(ConfigError::Invalid { field, value, fix });
        if ppo.num_steps == 0
            || ppo.num_minibatches == 0
            || !ppo.num_steps.is_multiple_of(ppo.num_minibatches)
        {
            return invalid(
                "agent.ppo.num_minibatches",
                format!("{} (num_steps {})", ppo.num_minibatches, ppo.num_steps),
                "must be > 0 and divide agent.ppo.num_steps",
            );
        }
        if ppo.minibatch_size() < 2 {
            return invalid(
                "agent.ppo.num_minibatches",
                ppo.num_minibatches.to_string(),
                "minibatches need at least 2 samples for advantage normalisation",
            );
        }
        if !(0.0..=1.0).contains(&ppo.gamma) || !(0.0..=1.0).contains(&ppo.gae_lambda) {
            return invalid(
                "agent.ppo.gamma / gae_lambda",
                format!("{} / {}", ppo.gamma, ppo.gae_lambda),
                "both must lie in [0, 1]",
            );
        }
        if !(ppo.learning_rate > 0.0 && ppo.learning_rate.is_finite()) {
            return invalid(
                "agent.ppo.learning_rate",
                ppo.learning_rate.to_string(),
                "must be a positive number",
            );
        }
        if ppo.hidden == 0 || ppo.update_epochs == 0 {
            return invalid(
                "agent.ppo.hidden / update_epochs",
                format!("{} / {}", ppo.hidden, ppo.update_epochs),
                "both must be at least 1",
            );
        }
        if self.agent.total_timesteps < ppo.num_steps as u64 {
            return invalid(
                "agent.total_timesteps",
                self.agent.total_timesteps.to_string(),
                "must be at least agent.ppo.num_steps (one rollout)",
            );
        }
        if self.agent.checkpoint_every == 0 {
            return invalid(
                "agent.checkpoint_every",
                "0".into(),
                "must be at least 1 iteration",
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_file_is_the_paper_default() {
        let c = RunConfig::parse("", "test").unwrap();
        assert_eq!(c, RunConfig::default());
        assert_eq!(c.agent.ppo.minibatch_size(), 64);
        assert_eq!(RunConfig::parse(&c.to_toml(), "round trip").unwrap(), c);
    }

    #[test]
    fn shipped_default_config_is_the_default() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/configs/default.toml");
        assert_eq!(RunConfig::load(&path).unwrap(), RunConfig::default());
    }

    #[test]
    fn errors_name_the_field_and_the_fix() {
        let e = RunConfig::parse("env = \"humanoid\"", "x.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.toml") && e.contains("humanoid"), "{e}");
        let e = RunConfig::parse("[agent.ppo]\nlearnin_rate = 1.0", "x.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("learnin_rate") && e.contains("default.toml"),
            "{e}"
        );
        let e = RunConfig::parse("[agent.ppo]\nnum_minibatches = 3", "x.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("divide"), "{e}");
    }
}
