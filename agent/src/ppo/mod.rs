//! PPO (Schulman et al. 2017) with CleanRL's `ppo_continuous_action.py` details, read top to
//! bottom: anneal the step size, roll out `num_steps`, GAE, then `update_epochs` x minibatches of
//! the clipped surrogate and the clipped value loss.

use std::collections::VecDeque;
use std::time::Instant;

use anyhow::Context;
use candle_core::Var;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use rlhps_shared::config::{LearnedRewardTransform, RewardSource, RunConfig};
use rlhps_shared::envs::{Env, EnvState};
use rlhps_shared::reward_net::RewardEnsemble;

use crate::loss::{self, RatioStats};
use crate::minibatch::{Coefficients, Losses, Minibatch, Workspace};
use crate::normalize::{ObsNormalizer, RewardNormalizer, RunningMeanStd};
use crate::optim::Adam;
use crate::optim::StepStats;
use crate::policy::ActorCritic;
use crate::rollout::RolloutBuffer;

mod bonus;
mod entropy;
mod raw;
mod update;

pub use raw::RawSteps;
pub(crate) use raw::RewardRows;

/// Episodes the "recent return" is averaged over (CleanRL's and the last 100).
pub const RECENT_EPISODES: usize = 100;

/// Losses and diagnostics of one update (CleanRL's `losses/` keys).
#[derive(Debug, Clone, Copy, Default)]
pub struct UpdateStats {
    /// Clipped surrogate loss of the last minibatch.
    pub policy_loss: f64,
    /// Value loss of the last minibatch.
    pub value_loss: f64,
    /// Policy entropy (state-independent std).
    pub entropy: f64,
    /// `mean(-logratio)` of the last minibatch.
    pub old_approx_kl: f64,
    /// `mean((ratio - 1) - logratio)` of the last minibatch.
    pub approx_kl: f64,
    /// Share of samples whose ratio was clipped, over all minibatches.
    pub clipfrac: f64,
    /// `1 - Var(returns - values) / Var(returns)` of the rollout.
    pub explained_variance: f64,
    /// Gradient norm before clipping, last minibatch.
    pub grad_norm: f64,
}

/// A finished episode: raw (true-reward) return and length, at the step it ended.
#[derive(Debug, Clone, Copy)]
pub struct EpisodeEnd {
    /// Global step at which it ended.
    pub global_step: u64,
    /// Sum of true rewards.
    pub ret: f64,
    /// Sum of the objective's per-step values (`[labeler.teacher] objective`; None without one).
    pub objective: Option<f64>,
    /// Mean forward velocity over the episode (Gymnasium's `x_velocity`, m/s).
    pub forward_velocity: f64,
    /// Steps.
    pub length: u64,
}

/// What one iteration produced, for logs and metrics.
pub struct IterationReport {
    /// Iteration number (1-based).
    pub iteration: u64,
    /// Environment steps so far.
    pub global_step: u64,
    /// Step size used.
    pub learning_rate: f64,
    /// Episodes that ended during the rollout.
    pub episodes: Vec<EpisodeEnd>,
    /// Update losses.
    pub stats: UpdateStats,
    /// Seconds of rollout and of update.
    pub rollout_secs: f64,
    /// Seconds of the update.
    pub update_secs: f64,
    /// The policy was updated (false while the learned reward has no weights yet).
    pub updated: bool,
    /// How the learned reward looked on this rollout (learned reward with weights only).
    pub learned: Option<LearnedRewardStats>,
    /// Mean k-NN distance of the rollout's observations while PPO's reward is the state entropy
    /// (`agent.unsupervised_steps`; `None` after).
    pub state_entropy: Option<f64>,
}

/// One rollout's learned reward, against the true one: what the reward model gives the agent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LearnedRewardStats {
    /// Mean and standard deviation of the ensemble's raw predictions on this rollout.
    pub raw_mean: f64,
    pub raw_std: f64,
    /// The running statistics the predictions are standardised with (after this rollout).
    pub running_mean: f64,
    pub running_std: f64,
    /// Mean of the rewards handed to PPO (before its reward normalisation).
    pub given_mean: f64,
    /// Share of steps whose standardised prediction is beyond +-3 (the sigmoid's flat ends).
    pub saturated_share: f64,
    /// Mean exploration bonus of the rollout's steps in running standard deviations (0: off).
    pub bonus_mean: f64,
    /// Pearson correlation of the raw predictions with the true per-step rewards (NaN when
    /// either is constant): how well the model ranks the states the policy visits now.
    pub true_corr: f64,
}

/// A time-limit truncation to bootstrap from: (step, normalised final observation).
type FinalObs = (usize, Vec<f32>);

/// Scalar state saved in a checkpoint beside the tensors.
#[derive(Serialize, Deserialize)]
pub struct ScalarState {
    /// Environment steps taken.
    pub global_step: u64,
    /// Iterations completed.
    pub iteration: u64,
    /// Adam's step count.
    pub adam_t: u64,
    /// Observation normaliser sample count.
    pub obs_norm_count: f64,
    /// Reward normaliser sample count and running return.
    pub reward_norm_count: f64,
    /// The running discounted return of the reward normaliser.
    pub reward_norm_ret: f64,
    /// The env mid-episode.
    pub env: EnvState,
    /// The raw observation the next step acts on.
    pub next_obs_raw: Vec<f64>,
    /// The last step ended an episode.
    pub next_done: bool,
    /// True return of the running episode so far.
    pub episode_return: f64,
    /// Length of the running episode so far.
    pub episode_length: u64,
    /// The last returns, oldest first.
    pub recent_returns: Vec<f64>,
    /// Action-sampling generator (seed, stream, word position).
    pub sample_rng: ([u8; 32], u64, u128),
    /// Minibatch-shuffling generator.
    pub shuffle_rng: ([u8; 32], u64, u128),
    /// Statistics of the learned reward (learned reward only).
    #[serde(default)]
    pub learned_rms: Option<RunningMeanStd>,
    /// The objective's return of the running episode so far (0 in checkpoints from before).
    #[serde(default)]
    pub episode_objective: f64,
    /// Sum of the running episode's forward velocities so far (0 in checkpoints from before).
    #[serde(default)]
    pub episode_x_velocity: f64,
}

/// The PPO learner with its env.
pub struct Trainer {
    /// The run config in force.
    pub config: RunConfig,
    /// The environment.
    pub env: Env,
    /// The networks.
    pub policy: ActorCritic,
    /// Adam over `policy.named_vars()` order.
    pub adam: Adam,
    /// Observation normalisation.
    pub obs_norm: ObsNormalizer,
    /// Reward scaling.
    pub reward_norm: RewardNormalizer,
    /// Environment steps taken.
    pub global_step: u64,
    /// Iterations completed.
    pub iteration: u64,
    /// The last 100 episode returns.
    pub recent_returns: VecDeque<f64>,
    buffer: RolloutBuffer,
    next_obs_raw: Vec<f64>,
    next_obs: Vec<f32>,
    next_done: bool,
    episode_return: f64,
    episode_objective: f64,
    episode_x_velocity: f64,
    episode_length: u64,
    /// qpos before the step being taken (the objective's `q-`).
    qpos_before: Vec<f64>,
    sample_rng: ChaCha8Rng,
    shuffle_rng: ChaCha8Rng,
    raw: RawSteps,
    /// The latest reward ensemble (learned reward only).
    pub ensemble: Option<RewardEnsemble>,
    /// Version of `ensemble` (0: none).
    pub ensemble_version: u64,
    /// Running statistics of the ensemble's predicted rewards.
    pub learned_rms: RunningMeanStd,
    /// How each minibatch's gradients are computed (plain Rust; candle for the benchmark).
    pub engine: UpdateEngine,
    /// Benchmark control (`bench pipeline`'s same-workload row): with the learned reward, still
    /// evaluate the ensemble on every rollout and report its statistics, but give PPO the true
    /// reward, so the policy visits the states PPO alone visits and the physics costs the same.
    pub train_on_true_reward: bool,
}

/// How [`Trainer`] computes a minibatch's losses and gradients. The two agree to ~1e-7
/// (`minibatch`'s tests); `bench ppo` times them side by side.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum UpdateEngine {
    /// Both MLPs forward and backward in plain Rust ([`crate::minibatch`]).
    #[default]
    Plain,
    /// candle's autograd over the graph of `ActorCritic` and `loss`'s fused ops (the update
    /// before issue 18).
    Candle,
}

fn rng_state(r: &ChaCha8Rng) -> ([u8; 32], u64, u128) {
    (r.get_seed(), r.get_stream(), r.get_word_pos())
}

fn rng_from((seed, stream, pos): ([u8; 32], u64, u128)) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::from_seed(seed);
    r.set_stream(stream);
    r.set_word_pos(pos);
    r
}

impl Trainer {
    /// A fresh learner: networks, env and generators all derived from `config.seed`.
    pub fn new(config: RunConfig) -> anyhow::Result<Self> {
        let ppo = &config.agent.ppo;
        let mut env = Env::with_options(config.env, &config.env_options, config.seed)
            .context("creating the environment")?;
        let mut init_rng = ChaCha8Rng::seed_from_u64(config.seed);
        let policy = ActorCritic::new(env.obs_dim(), env.act_dim(), ppo.hidden, &mut init_rng)?;
        policy.set_logstd(ppo.init_logstd as f32)?;
        let adam = Adam::new(
            &policy
                .named_vars()
                .iter()
                .map(|(_, v)| *v)
                .collect::<Vec<_>>(),
            ppo.adam_eps,
        )?;
        let mut obs_norm = ObsNormalizer::new(env.obs_dim(), ppo.obs_clip, ppo.normalize_obs);
        let reward_norm = RewardNormalizer::new(ppo.gamma, ppo.reward_clip, ppo.normalize_reward);
        let mut next_obs_raw = vec![0.0; env.obs_dim()];
        env.reset(&mut next_obs_raw)?;
        let mut next_obs = vec![0.0f32; env.obs_dim()];
        obs_norm.observe(&next_obs_raw, &mut next_obs);
        let buffer = RolloutBuffer::new(ppo.num_steps, env.obs_dim(), env.act_dim());
        Ok(Self {
            sample_rng: ChaCha8Rng::seed_from_u64(config.seed).tap_stream(1),
            shuffle_rng: ChaCha8Rng::seed_from_u64(config.seed).tap_stream(2),
            config,
            env,
            policy,
            adam,
            obs_norm,
            reward_norm,
            global_step: 0,
            iteration: 0,
            recent_returns: VecDeque::with_capacity(RECENT_EPISODES),
            buffer,
            next_obs_raw,
            next_obs,
            next_done: false,
            episode_return: 0.0,
            episode_objective: 0.0,
            episode_x_velocity: 0.0,
            episode_length: 0,
            qpos_before: Vec::new(),
            raw: RawSteps::default(),
            ensemble: None,
            ensemble_version: 0,
            learned_rms: RunningMeanStd::new(1),
            engine: UpdateEngine::default(),
            train_on_true_reward: false,
        })
    }

    /// Iterations the config's budget allows (CleanRL: `total_timesteps // batch_size`).
    pub fn num_iterations(&self) -> u64 {
        self.config.agent.total_timesteps / self.config.agent.ppo.num_steps as u64
    }

    /// The budget is spent.
    pub fn done(&self) -> bool {
        self.iteration >= self.num_iterations()
    }

    /// Mean of the last 100 episode returns (NaN before the first episode ends).
    pub fn recent_return(&self) -> f64 {
        if self.recent_returns.is_empty() {
            return f64::NAN;
        }
        self.recent_returns.iter().sum::<f64>() / self.recent_returns.len() as f64
    }

    /// One PPO iteration: rollout, GAE, update.
    pub fn iterate(&mut self) -> anyhow::Result<IterationReport> {
        self.iterate_with(|_| Ok(()))
    }

    /// One iteration with `between` run after the rollout and before the rewards are computed
    /// (the agent publishes segments and takes new reward weights there). With the learned
    /// reward and no weights yet, the rollout is kept for segments but the policy is not updated.
    pub fn iterate_with(
        &mut self,
        mut between: impl FnMut(&mut Trainer) -> anyhow::Result<()>,
    ) -> anyhow::Result<IterationReport> {
        let ppo = self.config.agent.ppo.clone();
        let iteration = self.iteration + 1;
        // ALGO LOGIC: linear step-size annealing, CleanRL's `frac = 1 - (iteration - 1) / num_iterations`.
        let frac = if ppo.anneal_lr {
            1.0 - (iteration - 1) as f64 / self.num_iterations() as f64
        } else {
            1.0
        };
        let lr = frac * ppo.learning_rate;

        let t0 = Instant::now();
        let (episodes, final_obs) = self.rollout()?;
        between(self)?;
        let (updated, learned, state_entropy) = self.rewards_and_advantages(&final_obs)?;
        let rollout_secs = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let stats = if updated {
            self.update(lr)?
        } else {
            UpdateStats::default()
        };
        let update_secs = t1.elapsed().as_secs_f64();
        if updated {
            // Rollouts before the first learned-reward weights are extra (rl-teacher's
            // random-policy pretraining): they do not use up the learning budget.
            self.iteration = iteration;
        }
        Ok(IterationReport {
            iteration,
            global_step: self.global_step,
            learning_rate: lr,
            episodes,
            stats,
            rollout_secs,
            update_secs,
            updated,
            learned,
            state_entropy,
        })
    }

    /// The last rollout's per-step raw data (for segments).
    pub fn raw(&self) -> &RawSteps {
        &self.raw
    }

    fn rollout(&mut self) -> anyhow::Result<(Vec<EpisodeEnd>, Vec<FinalObs>)> {
        let ppo = &self.config.agent.ppo;
        let (obs_dim, act_dim) = (self.env.obs_dim(), self.env.act_dim());
        let mut actor = self.policy.snapshot()?;
        let mut action = vec![0.0f32; act_dim];
        let mut clipped = vec![0.0f64; act_dim];
        let (low, high) = (
            self.env.action_low().to_vec(),
            self.env.action_high().to_vec(),
        );
        let mut final_obs: Vec<FinalObs> = Vec::new();
        let mut episodes = Vec::new();
        let mut norm_buf = vec![0.0f32; obs_dim];
        let objective = self.config.objective();
        let robot = self.config.env;
        self.buffer.clear();
        self.raw.clear();
        for step in 0..ppo.num_steps {
            self.raw.push_state(&self.next_obs_raw, self.env.qpos());
            if objective.is_some() {
                self.qpos_before.clear();
                self.qpos_before.extend_from_slice(self.env.qpos());
            }
            self.global_step += 1;
            self.buffer.obs.extend_from_slice(&self.next_obs);
            self.buffer.dones.push(self.next_done);
            let logprob = actor.sample(&self.next_obs, &mut action, &mut self.sample_rng);
            self.buffer.actions.extend_from_slice(&action);
            self.buffer.logprobs.push(logprob);
            // ClipAction: the env gets the action clipped to its box; the buffer keeps it raw.
            for (k, c) in clipped.iter_mut().enumerate() {
                *c = f64::from(action[k]).clamp(low[k], high[k]);
            }
            self.raw.act.extend(clipped.iter().map(|&x| x as f32));
            let s = self.env.step(&clipped, &mut self.next_obs_raw)?;
            self.raw.push_next(&self.next_obs_raw, self.env.qpos());
            self.episode_return += s.reward;
            self.episode_x_velocity += s.x_velocity;
            self.episode_length += 1;
            self.raw.true_rewards.push(s.reward);
            if let Some(o) = objective {
                let v = o.step_value(robot, &self.qpos_before, self.env.qpos(), s.x_velocity);
                self.episode_objective += v;
                self.raw.objective.push(v);
            }
            self.raw.terminated.push(s.terminated);
            self.raw.agent_step.push(self.global_step);
            // NormalizeObservation sees the final observation of an episode too.
            self.obs_norm.observe(&self.next_obs_raw, &mut norm_buf);
            let done = s.terminated || s.truncated;
            self.raw.done.push(done);
            if done {
                if s.truncated && !s.terminated && ppo.bootstrap_truncated {
                    final_obs.push((step, norm_buf.clone()));
                }
                episodes.push(EpisodeEnd {
                    global_step: self.global_step,
                    ret: self.episode_return,
                    objective: objective.map(|_| self.episode_objective),
                    forward_velocity: self.episode_x_velocity / self.episode_length.max(1) as f64,
                    length: self.episode_length,
                });
                if self.recent_returns.len() == RECENT_EPISODES {
                    self.recent_returns.pop_front();
                }
                self.recent_returns.push_back(self.episode_return);
                self.episode_return = 0.0;
                self.episode_objective = 0.0;
                self.episode_x_velocity = 0.0;
                self.episode_length = 0;
                self.env.reset(&mut self.next_obs_raw)?;
                self.obs_norm.observe(&self.next_obs_raw, &mut norm_buf);
            }
            self.next_obs.copy_from_slice(&norm_buf);
            self.next_done = done;
        }
        let rows = RewardRows::of(&self.config.agent, &self.env);
        self.raw.finish(&rows);
        Ok((episodes, final_obs))
    }

    /// Rewards the learner sees, then GAE. Returns false (nothing to learn from yet) with the
    /// learned reward before the first weights, the learned reward's statistics, and the mean
    /// state-entropy distance while the rollout is one of the unsupervised pre-training's.
    fn rewards_and_advantages(
        &mut self,
        final_obs: &[FinalObs],
    ) -> anyhow::Result<(bool, Option<LearnedRewardStats>, Option<f64>)> {
        let ppo = &self.config.agent.ppo;
        let obs_dim = self.env.obs_dim();
        let n = ppo.num_steps;
        let mut learned = None;
        let mut state_entropy = None;
        let unsupervised = self
            .raw
            .agent_step
            .first()
            .is_some_and(|&s| s < self.config.agent.unsupervised_steps);
        let base: Vec<f64> = match self.config.agent.reward {
            // The rollout began within the pre-training's steps: the state entropy, whatever the
            // reward source (no reward model needed yet), on the learned reward's scale.
            _ if unsupervised => {
                let d = entropy::knn_distances(&self.buffer.obs, obs_dim, entropy::K);
                state_entropy = Some(d.iter().sum::<f64>() / d.len().max(1) as f64);
                let transform = self.config.agent.learned_reward;
                entropy::standardized(&d)
                    .into_iter()
                    .map(|z| squash(z, transform))
                    .collect()
            }
            RewardSource::True => self.raw.true_rewards.clone(),
            RewardSource::Learned => {
                let Some(ensemble) = &self.ensemble else {
                    return Ok((false, None, None));
                };
                // r_hat(o_t, a_t) of the ensemble mean, normalised to zero mean and unit variance
                // with running statistics (Christiano et al. normalise the predictor's output),
                // plus the members' disagreement when the exploration bonus is on (`bonus`).
                let agent = &self.config.agent;
                let obs = self.raw.reward_obs();
                let (r, extra) = match bonus::weight(
                    agent.uncertainty_bonus,
                    agent.uncertainty_halflife,
                    self.global_step,
                ) {
                    None => (ensemble.step_rewards(obs, &self.raw.act, n)?, vec![]),
                    Some(beta) => {
                        let members = ensemble.member_step_rewards(obs, &self.raw.act, n)?;
                        let (mean, spread) = bonus::mean_and_spread(&members);
                        let extra = spread.iter().map(|s| (beta * f64::from(*s)) as f32);
                        (mean, extra.collect())
                    }
                };
                let given =
                    learned_rewards(&r, &extra, &mut self.learned_rms, agent.learned_reward);
                learned = Some(learned_reward_stats(
                    &r,
                    &extra,
                    &given,
                    &self.raw.true_rewards,
                    &self.learned_rms,
                ));
                if self.train_on_true_reward {
                    self.raw.true_rewards.clone()
                } else {
                    given
                }
            }
        };
        self.buffer.rewards.clear();
        for (t, &r) in base.iter().enumerate() {
            let scaled = self.reward_norm.scale(r, self.raw.terminated[t]) as f32;
            if !scaled.is_finite() {
                anyhow::bail!(
                    "non-finite reward {scaled} at step {}",
                    self.raw.agent_step[t]
                );
            }
            self.buffer.rewards.push(scaled);
        }

        // Values of every observation, the next one, and the final ones to bootstrap from, in
        // one batched critic forward (the critic does not change during the rollout).
        let mut all = self.buffer.obs.clone();
        all.extend_from_slice(&self.next_obs);
        for (_, o) in final_obs {
            all.extend_from_slice(o);
        }
        let mut critic = Workspace::new(obs_dim, self.env.act_dim(), ppo.hidden);
        let values = critic.values(self.adam.params(), &all);
        self.buffer.values.extend_from_slice(&values[..n]);
        let gamma = ppo.gamma as f32;
        for (i, (step, _)) in final_obs.iter().enumerate() {
            // Time-limit truncation is not a real end: r + gamma V(s_final) (SB3's fix).
            self.buffer.rewards[*step] += gamma * values[n + 1 + i];
        }
        self.buffer.compute_returns_and_advantage(
            values[n],
            self.next_done,
            gamma,
            ppo.gae_lambda as f32,
        );
        Ok((true, learned, state_entropy))
    }

    /// Entropy of the Gaussian policy (the same at every state).
    pub fn entropy(&self) -> anyhow::Result<f64> {
        let logstd: Vec<f32> = self.policy.logstd.flatten_all()?.to_vec1()?;
        Ok(logstd.iter().map(|&l| f64::from(l)).sum::<f64>() + entropy_const(self.env.act_dim()))
    }

    /// The scalar part of a checkpoint.
    pub fn scalar_state(&self) -> ScalarState {
        ScalarState {
            global_step: self.global_step,
            iteration: self.iteration,
            adam_t: self.adam.t,
            obs_norm_count: self.obs_norm.rms.count,
            reward_norm_count: self.reward_norm.rms.count,
            reward_norm_ret: self.reward_norm.ret,
            env: self.env.save_state(),
            next_obs_raw: self.next_obs_raw.clone(),
            next_done: self.next_done,
            episode_return: self.episode_return,
            episode_length: self.episode_length,
            recent_returns: self.recent_returns.iter().copied().collect(),
            sample_rng: rng_state(&self.sample_rng),
            shuffle_rng: rng_state(&self.shuffle_rng),
            learned_rms: Some(self.learned_rms.clone()),
            episode_objective: self.episode_objective,
            episode_x_velocity: self.episode_x_velocity,
        }
    }

    /// Puts back the scalar part of a checkpoint (tensors are loaded by `checkpoint`).
    pub fn restore_scalars(&mut self, s: ScalarState) -> anyhow::Result<()> {
        self.global_step = s.global_step;
        self.iteration = s.iteration;
        self.adam.t = s.adam_t;
        self.obs_norm.rms.count = s.obs_norm_count;
        self.reward_norm.rms.count = s.reward_norm_count;
        self.reward_norm.ret = s.reward_norm_ret;
        let mut obs = vec![0.0; self.env.obs_dim()];
        self.env.restore(&s.env, &mut obs)?;
        anyhow::ensure!(
            s.next_obs_raw.len() == self.env.obs_dim(),
            "checkpoint observation has {} entries, the env {}: resume with the run's own config",
            s.next_obs_raw.len(),
            self.env.obs_dim()
        );
        self.next_obs_raw = s.next_obs_raw;
        self.obs_norm
            .normalize(&self.next_obs_raw, &mut self.next_obs);
        self.next_done = s.next_done;
        self.episode_return = s.episode_return;
        self.episode_objective = s.episode_objective;
        self.episode_x_velocity = s.episode_x_velocity;
        self.episode_length = s.episode_length;
        self.recent_returns = s.recent_returns.into_iter().collect();
        self.sample_rng = rng_from(s.sample_rng);
        self.shuffle_rng = rng_from(s.shuffle_rng);
        if let Some(rms) = s.learned_rms {
            self.learned_rms = rms;
        }
        Ok(())
    }
}

/// The learner's rewards from the ensemble's predictions `r` of one rollout and the exploration
/// bonus `extra` of each step (empty: none; added to the prediction, not to the statistics):
/// standardised with the running statistics of every prediction so far (updated here) or, for
/// `sigmoid-rollout`, with this rollout's own, then through the sigmoid (or softplus) unless
/// `standardize`.
fn learned_rewards(
    r: &[f32],
    extra: &[f32],
    rms: &mut RunningMeanStd,
    transform: LearnedRewardTransform,
) -> Vec<f64> {
    for &x in r {
        rms.update(&[f64::from(x)]);
    }
    let bonus = |t: usize| extra.get(t).map_or(0.0, |&b| f64::from(b));
    if transform == LearnedRewardTransform::Raw {
        return (0..r.len()).map(|t| f64::from(r[t]) + bonus(t)).collect();
    }
    let (m, sd) = if transform == LearnedRewardTransform::SigmoidRollout {
        let k = r.len().max(1) as f64;
        let m = r.iter().map(|&x| f64::from(x)).sum::<f64>() / k;
        let var = r.iter().map(|&x| (f64::from(x) - m).powi(2)).sum::<f64>() / k;
        (m, (var + 1e-8).sqrt())
    } else {
        (rms.mean[0], (rms.var[0] + 1e-8).sqrt())
    };
    r.iter()
        .enumerate()
        .map(|(t, &x)| {
            let z = (f64::from(x) + bonus(t) - m) / sd;
            squash(z, transform)
        })
        .collect()
}

/// A standardised reward `z` through the learned reward's transform.
fn squash(z: f64, transform: LearnedRewardTransform) -> f64 {
    match transform {
        LearnedRewardTransform::Standardize | LearnedRewardTransform::Raw => z,
        // ln(1 + e^z), written so that it neither overflows nor loses digits for large |z|.
        LearnedRewardTransform::Softplus => z.max(0.0) + (-z.abs()).exp().ln_1p(),
        LearnedRewardTransform::Sigmoid | LearnedRewardTransform::SigmoidRollout => {
            1.0 / (1.0 + (-z).exp())
        }
    }
}

/// The rollout's learned-reward statistics from its raw predictions `r`, the rewards `given` to
/// PPO, the true rewards of the same steps, and the running statistics after the rollout.
fn learned_reward_stats(
    r: &[f32],
    extra: &[f32],
    given: &[f64],
    true_rewards: &[f64],
    rms: &RunningMeanStd,
) -> LearnedRewardStats {
    let raw: Vec<f64> = r.iter().map(|&x| f64::from(x)).collect();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let (raw_mean, true_mean) = (mean(&raw), mean(true_rewards));
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for (x, y) in raw.iter().zip(true_rewards) {
        let (dx, dy) = (x - raw_mean, y - true_mean);
        sxx += dx * dx;
        syy += dy * dy;
        sxy += dx * dy;
    }
    let k = raw.len().max(1) as f64;
    let running_std = (rms.var[0] + 1e-8).sqrt();
    let saturated = raw
        .iter()
        .filter(|&&x| ((x - rms.mean[0]) / running_std).abs() > 3.0)
        .count();
    LearnedRewardStats {
        raw_mean,
        raw_std: (sxx / k).sqrt(),
        running_mean: rms.mean[0],
        running_std,
        given_mean: mean(given),
        saturated_share: saturated as f64 / k,
        bonus_mean: extra.iter().map(|&b| f64::from(b)).sum::<f64>() / k / running_std,
        true_corr: if sxx > 0.0 && syy > 0.0 {
            sxy / (sxx * syy).sqrt()
        } else {
            f64::NAN
        },
    }
}

/// `0.5 + 0.5 ln(2 pi)` per action dimension: the Gaussian entropy without the log-stds.
fn entropy_const(act_dim: usize) -> f64 {
    act_dim as f64 * (0.5 + 0.5 * (2.0 * std::f64::consts::PI).ln())
}

/// `1 - Var(y - x) / Var(y)`, NaN when Var(y) is 0 (CleanRL's `explained_var`).
pub fn explained_variance(values: &[f32], returns: &[f32]) -> f64 {
    let var = |xs: &mut dyn Iterator<Item = f64>| {
        let v: Vec<f64> = xs.collect();
        let m = v.iter().sum::<f64>() / v.len() as f64;
        v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64
    };
    let var_y = var(&mut returns.iter().map(|&r| f64::from(r)));
    if var_y == 0.0 {
        return f64::NAN;
    }
    1.0 - var(&mut returns.iter().zip(values).map(|(&r, &v)| f64::from(r - v))) / var_y
}

trait TapStream {
    fn tap_stream(self, stream: u64) -> Self;
}

impl TapStream for ChaCha8Rng {
    /// Independent generators from one seed: same key, distinct ChaCha streams.
    fn tap_stream(mut self, stream: u64) -> Self {
        self.set_stream(stream);
        self
    }
}

/// Every policy parameter's values in `named_vars` order (tests compare two trainers bit for bit).
#[cfg(test)]
pub(crate) fn policy_values(t: &Trainer) -> Vec<f32> {
    t.policy
        .named_vars()
        .iter()
        .flat_map(|(_, v)| {
            v.flatten_all()
                .and_then(|x| x.to_vec1::<f32>())
                .unwrap_or_default()
        })
        .collect()
}

#[cfg(test)]
mod tests;
