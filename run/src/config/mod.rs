//! The run config (TOML) that every process reads. Sections per process; every field has the
//! paper's or CleanRL's default, so an empty file is a valid config. This module holds the whole
//! config, `[agent]` and the validation; `labeler` and `predictor` hold their sections (all
//! re-exported here).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::robot::Robot;

mod labeler;
mod parse;
mod predictor;

pub use crate::error::ConfigError;
pub use labeler::*;
pub use predictor::*;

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
    /// The labeler process.
    pub labeler: LabelerConfig,
    /// The predictor process.
    pub predictor: PredictorConfig,
    /// `[env_options]`: Gymnasium v5 constructor arguments of the robot (all absent: its defaults).
    #[serde(skip_serializing_if = "crate::env_options::EnvOptions::is_empty")]
    pub env_options: crate::env_options::EnvOptions,
    /// `[robot.<name>]`: fields for one robot's runs, over the rest of the file; applied (and
    /// then emptied) when the config is parsed for its robot ([`RunConfig::parse_for`]).
    #[serde(skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub robot: std::collections::BTreeMap<String, toml::Table>,
}

/// Where the agent's rewards come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RewardSource {
    /// The environment's true reward (the paper's PPO baseline).
    True,
    /// The reward ensemble published by rlhps-predictor.
    Learned,
}

/// How the predicted reward r_hat becomes the reward PPO sees (after which PPO's own reward
/// scaling applies). Both standardise r_hat with running mean and variance first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LearnedRewardTransform {
    /// `sigmoid((r_hat - mean) / std)`, in (0, 1): every step alive is worth something, so on the
    /// robots that terminate (Hopper, Walker2d, Ant) the agent cannot gain by ending an episode
    /// early, which a zero-mean reward invites (Christiano et al. removed termination instead;
    /// here the environments stay Gymnasium's). The default.
    Sigmoid,
    /// `(r_hat - mean) / std`, zero mean (Christiano et al.'s normalisation).
    Standardize,
    /// `sigmoid((r_hat - mean) / std)` with the mean and std of the current rollout's own
    /// predictions: the agent's states always spread over the sigmoid's steep part, however far
    /// the policy has moved beyond the early predictions that dominate the running statistics.
    #[serde(rename = "sigmoid-rollout")]
    SigmoidRollout,
    /// `softplus((r_hat - mean) / std) = ln(1 + e^z)` with the running statistics: positive like
    /// the sigmoid (living pays, so ending an episode early never does), but linear rather than
    /// flat above the history's mean, so a state better than the ones seen so far keeps being
    /// worth more in proportion, as a faster gait is under the true reward.
    Softplus,
    /// The ensemble's prediction as it is, no running standardisation (PPO's own reward scaling,
    /// `agent.ppo.normalize_reward`, still applies): the hand-over closest to what PPO does with
    /// the true reward. A preference-trained reward is known only up to an offset, so on robots
    /// that terminate its zero decides whether living pays; meant for Swimmer and HalfCheetah,
    /// and for a frozen reward built on a known scale.
    Raw,
}

/// Which observation of a step the learned reward reads (`[agent] reward_obs`): the reward model
/// scores `(o, a_t)` for every step of a clip and of a rollout, `o` the step's observation before
/// its action, the one it led to, or their mean.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RewardObs {
    /// `o_t`, the state the action was taken in (rl-teacher's and the paper's). The default.
    #[default]
    Before,
    /// `o_{t+1}`, the state the action led to (before an episode's reset): Gymnasium's rewards are
    /// of the transition (the forward velocity over the step, the health after it), which a
    /// function of `o_t` can only see one step late.
    After,
    /// `(o_t + o_{t+1}) / 2`, the step's midpoint: a velocity read there is the trapezoid rule's
    /// estimate of the mean velocity over the step, which is what Gymnasium's forward reward is
    /// (the displacement over the step divided by its duration); either end alone misses the
    /// action's effect within the step (Swimmer: R^2 0.97 at either end, 0.999 at the midpoint).
    Mean,
    /// The step as a whole: the observed positions at its midpoint, `(qpos_t + qpos_{t+1}) / 2`,
    /// then every position's mean velocity over it, `(qpos_{t+1} - qpos_t) / dt`, in place of the
    /// observation's instantaneous velocities, then the rest of the observation (Ant's contact
    /// forces) at the midpoint. Gymnasium's forward reward is the root's entry of that velocity
    /// exactly; the instantaneous velocities, kept beside it, are all but collinear with it over
    /// a clip, so preferences cannot tell the model which of the two to weigh. Width
    /// `obs_dim + nq - nv` (Ant: one more, its quaternion).
    Step,
}

/// Whether the agent waits for the labels its schedule has due (`[agent] pace`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Pace {
    /// `labels` while a person answers (kind `human`, or `estimator` while its `human` base
    /// answers; the labeler says so in `labeler-status.json`), `free` for synthetic teachers, which
    /// keep the schedule by themselves. Switches with the kind on a live swap. The default.
    Auto,
    /// The agent takes no environment step while the labels made are more than `pace_slack`
    /// behind the schedule's due count at the end of its next rollout; it goes on when they arrive.
    Labels,
    /// The agent never waits for labels (what every run did before pacing existed).
    Free,
}

/// `[agent]`: rollouts and training budget.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AgentConfig {
    /// Environment steps to train for (CleanRL and the paper: 1M).
    pub total_timesteps: u64,
    /// Write a checkpoint every this many PPO iterations (and always at the end and on SIGTERM).
    pub checkpoint_every: u64,
    /// true: the environment's reward; learned: the predictor's reward ensemble.
    pub reward: RewardSource,
    /// How the ensemble's predicted reward is turned into the learner's reward.
    pub learned_reward: LearnedRewardTransform,
    /// A frozen learned reward (with `reward = "learned"`): a saved ensemble
    /// (`reward_ensemble.safetensors` of a run folder, its net as `[predictor]` describes) that
    /// the agent loads at start and trains on alone, no predictor, no labeler, no segments sent.
    /// A relative path is taken from the working directory of `rlhps-agent train`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reward_weights: Option<std::path::PathBuf>,
    /// The observation of each step the learned reward reads, in the clips the agent sends and in
    /// its rollouts: `before` (o_t), `after` (o_{t+1}) or `mean` (their midpoint).
    pub reward_obs: RewardObs,
    /// The learned reward (and the clips sent) also reads the step's displacement,
    /// `(qpos_{t+1} - qpos_t) / dt`, after the observation: every position's mean velocity over
    /// the step, which Gymnasium's forward reward is made of (`x_velocity`, the root's), and which
    /// no function of the observations at the step's ends gives exactly (they leave out x and
    /// carry the velocities at the instants). The input widens by the robot's `nq`
    /// ([`RunConfig::reward_obs_dim`]); off by default (rl-teacher's and the paper's input).
    pub reward_displacement: bool,
    /// Steps per segment published to the labeler (learned reward only).
    pub segment_len: usize,
    /// Segments sampled from each rollout (learned reward only).
    pub segments_per_rollout: usize,
    /// Labelling-only segments played after each rollout by a second environment with the
    /// policy's mean plus k times its noise, k ~ U(0, explore_noise_max) per segment (learned
    /// reward only; 0: none). PPO never trains on them (the agent's `explore` module).
    pub explore_segments: usize,
    /// The largest noise scale k of a labelling-only segment, in [0, 3] (1: the policy's own).
    pub explore_noise_max: f64,
    /// Exploration bonus beta_0 (learned reward only; 0: off; RUNE, Liang et al. 2022): the
    /// learner's reward adds beta_t times the ensemble members' standard deviation to their mean,
    /// beta_t = uncertainty_bonus 0.5^(steps / uncertainty_halflife); in [0, 10].
    pub uncertainty_bonus: f64,
    /// Steps over which the exploration bonus halves (> 0).
    pub uncertainty_halflife: f64,
    /// Unsupervised pre-training (PEBBLE; 0: none): PPO's reward for the rollouts that begin within
    /// the run's first this many steps is the state entropy of the rollout (each observation's
    /// distance to its 5th nearest), not the learned or true reward; below total_timesteps.
    pub unsupervised_steps: u64,
    /// Waiting for the labels the schedule has due (learned reward only): auto, labels, free.
    pub pace: Pace,
    /// Labels the made count may lag the schedule's due count before a paced agent waits.
    pub pace_slack: u64,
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
    /// The policy's initial log standard deviation, every action dimension (CleanRL: 0, std 1);
    /// learned from there. In [-5, 2].
    pub init_logstd: f64,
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

/// Rollouts a learned-reward agent takes, publishing their segments, before its first reward
/// weights; then it takes no step until they come.
pub const ROLLOUTS_BEFORE_FIRST_WEIGHTS: u64 = 4;

/// The predictor's first round against the labeler's schedule
/// ([`RunConfig::first_round_labels`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FirstRound {
    /// Labels the first round waits for: `predictor.min_labels`, or with pretraining the
    /// schedule's up-front labels if more.
    pub labels: u64,
    /// Labels the schedule asks for by `agent_step` (`None` under the true reward, when the
    /// agent never waits for weights).
    pub asked: Option<u64>,
    /// The agent's step when it stops to wait for its first weights: the unsupervised
    /// pre-training's rollouts, then [`ROLLOUTS_BEFORE_FIRST_WEIGHTS`].
    pub agent_step: u64,
}

impl FirstRound {
    /// The run cannot go on: the first round waits for labels that are asked only after steps
    /// the agent takes only once that round's weights have come.
    pub fn stalls(&self) -> bool {
        self.asked.is_some_and(|asked| self.labels > asked)
    }
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            env: Robot::Hopper,
            seed: 1,
            agent: AgentConfig::default(),
            labeler: LabelerConfig::default(),
            predictor: PredictorConfig::default(),
            env_options: crate::env_options::EnvOptions::default(),
            robot: Default::default(),
        }
    }
}

impl Default for AgentConfig {
    fn default() -> Self {
        Self {
            total_timesteps: 1_000_000,
            checkpoint_every: 10,
            reward: RewardSource::True,
            learned_reward: LearnedRewardTransform::Sigmoid,
            reward_weights: None,
            reward_obs: RewardObs::Before,
            reward_displacement: false,
            segment_len: 50,
            segments_per_rollout: 8,
            explore_segments: 0,
            explore_noise_max: 1.0,
            uncertainty_bonus: 0.0,
            uncertainty_halflife: 250_000.0,
            unsupervised_steps: 0,
            pace: Pace::Auto,
            pace_slack: 10,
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
            init_logstd: 0.0,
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
    /// The labels the predictor's first round waits for (`pretrain`: a fresh ensemble's long
    /// first round, `predictor.pretrain_epochs`) against those the schedule asks for before the
    /// agent stops to wait for the round's weights.
    pub fn first_round_labels(&self, pretrain: bool) -> FirstRound {
        let p = &self.predictor;
        let schedule = self.labeler.schedule(self.agent.total_timesteps).ok();
        let labels = match (&schedule, pretrain) {
            (Some(s), true) => s.initial_labels().max(p.min_labels),
            _ => p.min_labels,
        };
        let n = self.agent.ppo.num_steps.max(1) as u64;
        let agent_step =
            (self.agent.unsupervised_steps.div_ceil(n) + ROLLOUTS_BEFORE_FIRST_WEIGHTS) * n;
        let asked = match self.agent.reward {
            RewardSource::Learned => schedule.map(|s| s.wanted_by(agent_step)),
            RewardSource::True => None,
        };
        FirstRound {
            labels,
            asked,
            agent_step,
        }
    }

    /// Reads and checks a TOML config.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Parses and checks TOML text for the robot it names; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self, ConfigError> {
        Self::parse_for(text, origin, None)
    }

    /// The config as TOML (written into each run folder).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_default()
    }

    /// `(obs_dim, act_dim, nq)` of the run's robot under its `[env_options]`.
    pub fn dims(&self) -> (usize, usize, usize) {
        self.env_options.dims(self.env)
    }

    /// Width of the observation rows the learned reward reads, in the clips and in the agent's
    /// rollouts: the observation's, plus `nq` with `agent.reward_displacement`, plus `nq - nv`
    /// with `agent.reward_obs = "step"`.
    pub fn reward_obs_dim(&self) -> usize {
        let (obs_dim, _, nq) = self.dims();
        match self.agent.reward_obs {
            RewardObs::Step => obs_dim + nq - self.env.nv(),
            _ if self.agent.reward_displacement => obs_dim + nq,
            _ => obs_dim,
        }
    }

    /// The run's robot constants: Gymnasium's v5 defaults with `[env_options]` over them.
    pub fn robot_spec(&self) -> Result<crate::robot::RobotSpec, ConfigError> {
        self.env_options.spec(self.env)
    }

    /// The objective the synthetic teacher answers from, if any (`[labeler.teacher] objective`).
    pub fn objective(&self) -> Option<crate::objective::Objective> {
        self.labeler.teacher.objective
    }

    /// Checks value ranges that serde cannot.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.robot_spec()?;
        if let Some(o) = self.objective()
            && let Err(fix) = o.check_robot(self.env)
        {
            return Err(ConfigError::Unfit {
                field: "labeler.teacher.objective",
                value: format!("\"{o}\" with env = \"{}\"", self.env),
                fix,
            });
        }
        let person = self.labeler.kind == crate::kind::LabelerKind::Human
            || (self.labeler.kind == crate::kind::LabelerKind::Estimator
                && self.labeler.estimator.base == EstimatorBase::Human);
        if let Some(o) = self.objective()
            && person
        {
            return Err(ConfigError::Unfit {
                field: "labeler.teacher.objective",
                value: format!("\"{o}\" with a person labelling"),
                fix: "an objective is for the synthetic teachers (kind oracle or scaled, or the estimator's synthetic base); a person answers from what they see: remove it, or tell the person what to prefer".into(),
            });
        }
        let ppo = &self.agent.ppo;
        let invalid = |field, value: String, fix| Err(ConfigError::Invalid { field, value, fix });
        if let Some(w) = &self.agent.reward_weights
            && self.agent.reward != RewardSource::Learned
        {
            return invalid(
                "agent.reward_weights",
                format!("{} with reward = \"true\"", w.display()),
                "a frozen reward is a learned one: set agent.reward = \"learned\", or remove agent.reward_weights",
            );
        }
        if self.agent.reward_displacement && self.agent.reward_obs == RewardObs::Step {
            return invalid(
                "agent.reward_displacement",
                "true with reward_obs = \"step\"".into(),
                "reward_obs = \"step\" already reads the step's displacement: remove agent.reward_displacement",
            );
        }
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
        if !(-5.0..=2.0).contains(&ppo.init_logstd) {
            return invalid(
                "agent.ppo.init_logstd",
                ppo.init_logstd.to_string(),
                "must lie in [-5, 2] (0: std 1, CleanRL's; -1: std 0.37)",
            );
        }
        if self.agent.total_timesteps < ppo.num_steps as u64 {
            return invalid(
                "agent.total_timesteps",
                self.agent.total_timesteps.to_string(),
                "must be at least agent.ppo.num_steps (one rollout)",
            );
        }
        if self.agent.segment_len == 0 || self.agent.segment_len > 1000 {
            return invalid(
                "agent.segment_len",
                self.agent.segment_len.to_string(),
                "must be between 1 and 1000 steps",
            );
        }
        if self.agent.explore_segments > 64 || !(0.0..=3.0).contains(&self.agent.explore_noise_max)
        {
            return invalid(
                "agent.explore_segments / explore_noise_max",
                format!(
                    "{} / {}",
                    self.agent.explore_segments, self.agent.explore_noise_max
                ),
                "at most 64 labelling-only segments a rollout (0: none), noise scale in [0, 3]",
            );
        }
        let a = &self.agent;
        let halflife_ok = a.uncertainty_halflife.is_finite() && a.uncertainty_halflife > 0.0;
        if !(0.0..=10.0).contains(&a.uncertainty_bonus) || !halflife_ok {
            return invalid(
                "agent.uncertainty_bonus / uncertainty_halflife",
                format!("{} / {}", a.uncertainty_bonus, a.uncertainty_halflife),
                "a bonus in [0, 10] (0: off) and a half-life of more than 0 steps",
            );
        }
        if a.unsupervised_steps >= a.total_timesteps.max(1) {
            return invalid(
                "agent.unsupervised_steps",
                a.unsupervised_steps.to_string(),
                "fewer steps of unsupervised pre-training than agent.total_timesteps (0: none)",
            );
        }
        let l = &self.labeler;
        if !(0.0..=1.0).contains(&l.initial_fraction) || l.pool_size < 2 || l.total_labels == 0 {
            return invalid(
                "labeler.initial_fraction / pool_size / total_labels",
                format!(
                    "{} / {} / {}",
                    l.initial_fraction, l.pool_size, l.total_labels
                ),
                "the fraction must lie in [0, 1], the pool hold at least 2 segments, the budget be at least 1",
            );
        }
        if let Err(e) = l.schedule(self.agent.total_timesteps) {
            return invalid(
                "labeler.schedule / schedule_scale",
                format!("{:?} / {}", l.schedule, l.schedule_scale),
                match e {
                    crate::schedule::ScheduleError::ScaleOutOfRange(_) => {
                        "schedule_scale must be a positive number of steps (Christiano: 2e6)"
                    }
                    _ => "the schedule needs total_timesteps > 0 and initial_fraction in [0, 1]",
                },
            );
        }
        let e = &l.estimator;
        if !(0.0..1.0).contains(&e.predict_share) {
            return invalid(
                "labeler.estimator.predict_share",
                e.predict_share.to_string(),
                "must lie in [0, 1) (the paper: 0.3 or 0.5)",
            );
        }
        if !(e.svr_c > 0.0
            && e.svr_c.is_finite()
            && e.svr_epsilon >= 0.0
            && e.svr_epsilon.is_finite())
        {
            return invalid(
                "labeler.estimator.svr_c / svr_epsilon",
                format!("{} / {}", e.svr_c, e.svr_epsilon),
                "C must be positive and epsilon at least 0",
            );
        }
        if e.features == EstimatorFeatures::Returns && e.base == EstimatorBase::Human {
            return invalid(
                "labeler.estimator.features",
                "\"returns\" with base = \"human\"".into(),
                "true returns exist only for a synthetic base: use features = \"clip\" with a person",
            );
        }
        if !(0.0..=0.5).contains(&l.human.repeat_share) {
            return invalid(
                "labeler.human.repeat_share",
                l.human.repeat_share.to_string(),
                "must be a share in [0, 0.5] of the pairs shown again to measure agreement (default 0.05; 0: none)",
            );
        }
        if !(l.scaled_tau > 0.0 && l.scaled_tau.is_finite()) {
            return invalid(
                "labeler.scaled_tau",
                l.scaled_tau.to_string(),
                "must be a positive multiple of the spread of the returns seen (default 0.1)",
            );
        }
        let teacher = l.teacher.resolve()?;
        let recorded = l
            .scaled_rule
            .teacher_record(&teacher.name(l.teacher.preset), l.scaled_tau);
        if recorded.len() > crate::teacher::TEACHER_LEN {
            return Err(ConfigError::Invalid {
                field: "labeler.scaled_rule",
                value: recorded,
                fix: "the teacher and rule a label records must fit 96 bytes: give scaled_tau or the teacher's options with fewer digits",
            });
        }
        for (kind, role) in [
            (Some(l.kind), "labeler.kind"),
            (
                (l.kind == crate::kind::LabelerKind::Estimator).then(|| e.base.kind()),
                "labeler.estimator.base",
            ),
        ] {
            if let Some(kind) = kind
                && kind != crate::kind::LabelerKind::Estimator
                && let Err(fix) = teacher.check_kind(kind)
            {
                return Err(ConfigError::Teacher {
                    role,
                    kind: kind.name(),
                    fix,
                });
            }
        }
        let p = &self.predictor;
        if p.members == 0
            || p.hidden == 0
            || p.batch_size == 0
            || !(0.0..0.9).contains(&p.val_fraction)
        {
            return invalid(
                "predictor.members / hidden / batch_size / val_fraction",
                format!(
                    "{} / {} / {} / {}",
                    p.members, p.hidden, p.batch_size, p.val_fraction
                ),
                "members, hidden and batch_size must be at least 1 and val_fraction in [0, 0.9)",
            );
        }
        if p.action_squares && p.normalize_inputs {
            return invalid(
                "predictor.action_squares / normalize_inputs",
                "true / true".into(),
                "the input normalisation does not fold the actions' squares: set one of them false",
            );
        }
        if !(p.margin_scale >= 0.0 && p.margin_scale.is_finite()) {
            return invalid(
                "predictor.margin_scale",
                p.margin_scale.to_string(),
                "must be a finite number >= 0 (0: hard Bradley-Terry without a margin; default 1)",
            );
        }
        if !(p.weight_decay >= 0.0 && p.weight_decay.is_finite()) {
            return invalid(
                "predictor.weight_decay",
                p.weight_decay.to_string(),
                "must be a finite number >= 0 (0: plain Adam, the default)",
            );
        }
        if !(p.round_interval_secs >= 0.0 && p.round_interval_secs.is_finite()) {
            return invalid(
                "predictor.round_interval_secs",
                p.round_interval_secs.to_string(),
                "must be a finite number of seconds >= 0 (0: a round as soon as new labels came, the default)",
            );
        }
        if !(p.round_duty > 0.0 && p.round_duty <= 1.0) {
            return invalid(
                "predictor.round_duty",
                p.round_duty.to_string(),
                "must be a share of wall time in (0, 1] (1: rounds back to back, the default; 0.25: a round of d seconds is followed by 3 d without one)",
            );
        }
        if !(p.robust_bound > 0.0 && p.robust_bound.is_finite()) {
            return invalid(
                "predictor.robust_bound",
                p.robust_bound.to_string(),
                "must be a positive KL divergence in nats (default ln 10 = 2.30)",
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
mod tests;
