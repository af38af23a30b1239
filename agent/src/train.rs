//! The agent's commands: `train` (a run folder with config, checkpoint, metrics), `eval` and
//! `render` ([`crate::render`]).
//!
//! A run folder `runs/<name>/` holds `config.toml` (the resolved config), `checkpoint.safetensors`,
//! `metrics.csv` and `tb/` (TensorBoard). SIGTERM or Ctrl-C stops at the end of the iteration in
//! progress, after a checkpoint, so `--resume` loses nothing.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, bail};
use clap::{Args, Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tracing::info;

use rlhps_shared::config::{ROLLOUTS_BEFORE_FIRST_WEIGHTS, RewardSource, RunConfig};
use rlhps_shared::dir::{self, AgentDone};
use rlhps_shared::envs::Robot;

use crate::checkpoint;
use crate::metrics::Metrics;
use crate::pace::Pacer;
use crate::pipeline::Pipeline;
use crate::ppo::{IterationReport, Trainer};

/// rlhps-agent: PPO (candle) on Gymnasium-v5-exact MuJoCo robots.
#[derive(Parser)]
#[command(version, about)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Train PPO; the run folder gets the config, checkpoints and metrics.
    Train(TrainArgs),
    /// Run a saved policy for N episodes and report its true returns.
    Eval(EvalArgs),
    /// Render one deterministic episode of the run's latest checkpoint into an animated WebP
    /// (the labeler's renderer, Gymnasium's camera).
    Render(crate::render::RenderArgs),
    /// Prepare a run folder for the three-process pipeline: write its config.toml with the
    /// learned reward (used by `deploy/rlhps run`; an existing config is kept).
    Init(InitArgs),
}

/// `rlhps-agent init`.
#[derive(Args)]
pub struct InitArgs {
    /// Run folder to prepare.
    #[arg(long)]
    pub run: PathBuf,
    /// Base config (default: the paper's settings).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Robot.
    #[arg(long)]
    pub env: Option<Robot>,
    /// Seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Environment steps.
    #[arg(long)]
    pub total_timesteps: Option<u64>,
    /// Label budget.
    #[arg(long)]
    pub labels: Option<u64>,
    /// Labeler kind: oracle, scaled, human or estimator.
    #[arg(long)]
    pub labeler: Option<String>,
}

/// The command-line overrides `train` and `init` share.
fn apply_overrides(
    c: &mut RunConfig,
    env: Option<Robot>,
    seed: Option<u64>,
    total_timesteps: Option<u64>,
) {
    if let Some(e) = env {
        c.env = e;
    }
    if let Some(s) = seed {
        c.seed = s;
    }
    if let Some(t) = total_timesteps {
        c.agent.total_timesteps = t;
    }
}

fn init_run(a: &InitArgs) -> anyhow::Result<()> {
    let path = a.run.join(rlhps_shared::dir::CONFIG);
    if path.is_file() {
        let c = RunConfig::load(&path)?;
        println!("{}", c.labeler.kind.name());
        return Ok(());
    }
    // The file's [robot.<env>] table for the robot the run will use (--env, else the file's).
    let mut c = match &a.config {
        Some(p) => RunConfig::load_for(p, a.env)?,
        None => RunConfig::default(),
    };
    c.agent.reward = RewardSource::Learned;
    if let Some(w) = &c.agent.reward_weights {
        bail!(
            "agent.reward_weights ({}) trains the agent alone on a frozen reward: run `rlhps-agent train --config <file>`, not the three-process `deploy/rlhps run`, or remove it",
            w.display()
        );
    }
    apply_overrides(&mut c, a.env, a.seed, a.total_timesteps);
    if let Some(l) = a.labels {
        c.labeler.total_labels = l;
    }
    if let Some(k) = &a.labeler {
        c.labeler.kind = rlhps_shared::wire::LabelerKind::ALL
            .into_iter()
            .find(|x| x.name() == k.as_str())
            .with_context(|| {
                format!("unknown labeler kind '{k}': choose oracle, scaled, human or estimator")
            })?;
    }
    c.validate()?;
    std::fs::create_dir_all(&a.run).with_context(|| format!("creating {}", a.run.display()))?;
    own_model(&mut c, &a.run)?;
    rlhps_shared::files::write_text_atomic(&path, &c.to_toml())
        .with_context(|| format!("writing {}", path.display()))?;
    println!("{}", c.labeler.kind.name());
    Ok(())
}

/// A run with its own MJCF model (`[env_options] xml_file`): the path made absolute (the run
/// folder's config must not depend on where a process starts) and its SHA-256 recorded in the run
/// folder the first time, checked every time after ([`dir::MODEL_CHECKSUM`]).
fn own_model(c: &mut RunConfig, run: &Path) -> anyhow::Result<()> {
    let Some(xml) = c.env_options.xml_file.as_mut() else {
        return Ok(());
    };
    *xml = std::path::absolute(&*xml)
        .with_context(|| format!("resolving env_options.xml_file {}", xml.display()))?;
    let digest = dir::check_model(run, xml)?;
    info!(xml_file = %xml.display(), sha256 = %digest, "the run's own model");
    Ok(())
}

/// Where rewards come from (command-line form of the config's `agent.reward`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum RewardArg {
    /// The environment's true reward: the paper's "PPO" baseline.
    True,
    /// The learned reward ensemble published by rlhps-predictor.
    Learned,
}

/// `rlhps-agent train`.
#[derive(Args, Clone)]
pub struct TrainArgs {
    /// Run folder (default: runs/<env>__ppo__<seed>__<unix time>).
    #[arg(long)]
    pub run: Option<PathBuf>,
    /// Run config (TOML); default: the paper's settings.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Robot, overriding the config: hopper, walker2d, halfcheetah, swimmer, ant.
    #[arg(long)]
    pub env: Option<Robot>,
    /// Seed, overriding the config.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Environment steps, overriding the config (on --resume: extends the run).
    #[arg(long)]
    pub total_timesteps: Option<u64>,
    /// Continue the run folder's checkpoint exactly where it stopped.
    #[arg(long)]
    pub resume: bool,
    /// Reward the learner trains on, overriding the config (default: the config's, "true").
    #[arg(long, value_enum)]
    pub reward: Option<RewardArg>,
    /// Train alone on a frozen learned reward: a saved ensemble (a run folder's
    /// reward_ensemble.safetensors, its net as the config's [predictor] describes), no predictor
    /// or labeler; implies --reward learned (the config's `agent.reward_weights`).
    #[arg(long)]
    pub reward_weights: Option<PathBuf>,
    /// Stop after this many iterations of this invocation (tests and benchmarks).
    #[arg(long, hide = true)]
    pub max_iterations: Option<u64>,
    /// No progress bar, even on a terminal.
    #[arg(long)]
    pub quiet: bool,
}

/// `rlhps-agent eval`.
#[derive(Args)]
pub struct EvalArgs {
    /// Run folder holding checkpoint.safetensors and config.toml.
    #[arg(long)]
    pub run: PathBuf,
    /// Episodes to run.
    #[arg(long, default_value_t = 10)]
    pub episodes: usize,
    /// Sample actions from the policy instead of taking its mean.
    #[arg(long)]
    pub stochastic: bool,
    /// Seed of the evaluation episodes' reset noise.
    #[arg(long, default_value_t = 12345)]
    pub seed: u64,
}

/// Tests only: the agent stops itself (SIGSTOP) right after this update (iteration), so that a
/// test can send it a real signal at an exact point of its run, then SIGCONT.
pub const PAUSE_ENV: &str = "RLHPS_TEST_PAUSE_AFTER_ITERATION";

/// Benchmarks only (`bench pipeline`'s same-workload row): a learned-reward agent that runs the
/// whole pipeline (segments out, weights in, the ensemble evaluated on every rollout) but trains
/// on the true reward, so that its physics costs what PPO alone's does.
pub const BENCH_TRUE_REWARD_ENV: &str = "RLHPS_BENCH_TRAIN_ON_TRUE_REWARD";

/// While waiting for the first weights, how often the last rollout's segments are sampled again.
const REPUBLISH_EVERY: std::time::Duration = std::time::Duration::from_secs(2);

/// While the agent waits (for its first weights, or for its person's labels) and takes no step,
/// fresh segments for the labeler every [`REPUBLISH_EVERY`]: windows of the last rollout not sent
/// yet, and once every one has gone out (a rollout of short early episodes has few), as many
/// labelling-only clips of the current policy from the explorer's second environment (made here
/// the first time it is needed; PPO never trains on its steps). Without them a person could run
/// out of pairs while the agent waits for their labels: neither would move again.
fn refill(
    p: &mut Pipeline,
    trainer: &crate::ppo::Trainer,
    explorer: &mut Option<crate::explore::Explorer>,
) -> anyhow::Result<()> {
    if p.publish_segments(trainer)? > 0 {
        return Ok(());
    }
    let e = match explorer {
        Some(e) => e,
        None => explorer.insert(
            crate::explore::Explorer::new(&trainer.config).context("the explorer's environment")?,
        ),
    };
    let n = trainer.config.agent.segments_per_rollout;
    let sent = p.publish_explore(trainer, e, n)?;
    tracing::debug!(sent, "labelling-only segments while the agent waits");
    Ok(())
}

/// How a command ended, for the exit status.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// Its work is done (`train`: every update of the budget, or the iterations asked for).
    Done,
    /// `train` was stopped by a signal before its budget, checkpoint written: exit status
    /// [`dir::EXIT_STOPPED`], never 0, so no supervisor or runner reads it as finished.
    Stopped,
}

/// Dispatches a parsed command line.
pub fn run_cli(cli: Cli) -> anyhow::Result<Exit> {
    match cli.command {
        Command::Train(args) => {
            let stop = Arc::new(AtomicBool::new(false));
            for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
                signal_hook::flag::register(sig, Arc::clone(&stop))
                    .context("installing signal handlers")?;
            }
            let trainer = train(&args, &stop)?;
            if stop.load(Ordering::Relaxed) && !trainer.done() {
                return Ok(Exit::Stopped);
            }
            Ok(Exit::Done)
        }
        Command::Init(args) => init_run(&args).map(|()| Exit::Done),
        Command::Render(args) => {
            let v = crate::render::render(&args)?;
            println!(
                "{} ({} frames at {:.1} fps, {} steps, true return {:.1})",
                v.path.display(),
                v.frames,
                v.fps,
                v.steps,
                v.ret
            );
            Ok(Exit::Done)
        }
        Command::Eval(args) => {
            let r = evaluate(&args.run, args.episodes, !args.stochastic, args.seed)?;
            println!(
                "{} episodes: mean true return {:.2}, std {:.2}, min {:.2}, max {:.2}",
                r.len(),
                mean(&r),
                std_dev(&r),
                r.iter().copied().fold(f64::INFINITY, f64::min),
                r.iter().copied().fold(f64::NEG_INFINITY, f64::max)
            );
            Ok(Exit::Done)
        }
    }
}

fn resolve_config(args: &TrainArgs, run: &Path) -> anyhow::Result<RunConfig> {
    let saved = run.join(rlhps_shared::dir::CONFIG);
    let mut config = if args.resume {
        if args.config.is_some() || args.env.is_some() || args.seed.is_some() {
            bail!(
                "--resume continues {} with its own config.toml: drop --config/--env/--seed",
                run.display()
            );
        }
        RunConfig::load(&saved)?
    } else {
        match &args.config {
            Some(path) => RunConfig::load_for(path, args.env)?,
            // A run folder prepared by `deploy/rlhps run` already holds its config.
            None if saved.is_file() => RunConfig::load(&saved)?,
            None => RunConfig::default(),
        }
    };
    apply_overrides(&mut config, args.env, args.seed, args.total_timesteps);
    match args.reward {
        Some(RewardArg::True) => config.agent.reward = RewardSource::True,
        Some(RewardArg::Learned) => config.agent.reward = RewardSource::Learned,
        None => {}
    }
    if let Some(w) = &args.reward_weights {
        if args.resume {
            bail!("--resume keeps the run's own frozen reward: drop --reward-weights");
        }
        config.agent.reward_weights = Some(w.clone());
        if args.reward.is_none() {
            config.agent.reward = RewardSource::Learned;
        }
    }
    // The run folder's config must not depend on where a process starts (resume elsewhere).
    if let Some(w) = config.agent.reward_weights.as_mut() {
        *w = std::path::absolute(&*w)
            .with_context(|| format!("resolving agent.reward_weights {}", w.display()))?;
    }
    config.validate()?;
    Ok(config)
}

fn default_run_dir(args: &TrainArgs) -> anyhow::Result<PathBuf> {
    let base = match &args.config {
        Some(p) => RunConfig::load(p)?,
        None => RunConfig::default(),
    };
    let env = args.env.unwrap_or(base.env);
    let seed = args.seed.unwrap_or(base.seed);
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    Ok(PathBuf::from("runs").join(format!("{env}__ppo__{seed}__{now}")))
}

/// Trains until the budget, `max_iterations` or `stop`; returns the trainer at the end.
pub fn train(args: &TrainArgs, stop: &AtomicBool) -> anyhow::Result<Trainer> {
    let run = match &args.run {
        Some(r) => r.clone(),
        None if args.resume => bail!("--resume needs --run <folder> of the run to continue"),
        None => default_run_dir(args)?,
    };
    let mut config = resolve_config(args, &run)?;
    std::fs::create_dir_all(&run)
        .with_context(|| format!("creating run folder {}", run.display()))?;
    own_model(&mut config, &run)?;
    let ckpt_path = run.join(checkpoint::FILE);
    let mut trainer = Trainer::new(config.clone())?;
    let mut metrics = if args.resume {
        let loaded = checkpoint::read(&ckpt_path)?;
        checkpoint::load(&mut trainer, &loaded)?;
        info!(run = %run.display(), step = trainer.global_step, iteration = trainer.iteration, "resumed");
        Metrics::append(&run)?
    } else {
        if ckpt_path.exists() {
            bail!(
                "{} already holds a run: continue it with --resume, or pick another --run",
                run.display()
            );
        }
        Metrics::create(&run)?
    };
    // A record of an earlier, shorter budget no longer holds once the run is extended.
    if !trainer.done() {
        dir::clear_done(&run)
            .with_context(|| format!("removing {}", run.join(dir::AGENT_DONE).display()))?;
    }
    // Atomically: the labeler and predictor of a resumed run read it while the agent starts.
    rlhps_shared::files::write_text_atomic(&run.join(rlhps_shared::dir::CONFIG), &config.to_toml())
        .with_context(|| format!("writing {}/config.toml", run.display()))?;
    // A frozen learned reward: the saved ensemble, loaded once; the agent runs alone.
    let frozen = match &config.agent.reward_weights {
        Some(path) if config.agent.reward == RewardSource::Learned => {
            let spec = rlhps_shared::reward_net::RewardNetSpec::of_run(&config);
            let w = rlhps_shared::reward_net::saved::load_frozen(path, &spec)?;
            trainer.ensemble = Some(
                rlhps_shared::reward_net::RewardEnsemble::from_flat(spec, &w.flat)
                    .with_context(|| format!("agent.reward_weights {}", path.display()))?,
            );
            trainer.ensemble_version = w.version;
            info!(reward_weights = %path.display(), version = w.version,
                  labels_trained_on = w.labels_trained_on, "training on a frozen learned reward, no predictor");
            true
        }
        _ => false,
    };
    let learned = config.agent.reward == RewardSource::Learned && !frozen;
    if learned && std::env::var(BENCH_TRUE_REWARD_ENV).is_ok_and(|v| v == "1") {
        tracing::warn!(
            "{BENCH_TRUE_REWARD_ENV}=1: a benchmark's control, PPO trains on the true reward"
        );
        trainer.train_on_true_reward = true;
    }
    let mut pipeline = if learned {
        Some(Pipeline::open(&run, &trainer)?)
    } else {
        None
    };
    // Labelling-only segments (agent.explore_segments): a second environment, learned reward only.
    let mut explorer = if learned && config.agent.explore_segments > 0 {
        Some(crate::explore::Explorer::new(&config).context("the explorer's environment")?)
    } else {
        None
    };
    info!(run = %run.display(), env = %config.env, seed = config.seed,
          total_timesteps = config.agent.total_timesteps, reward = ?config.agent.reward, "training PPO");

    let total = trainer.num_iterations() * config.agent.ppo.num_steps as u64;
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(total)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{wide_bar}] {human_pos}/{human_len} steps  {msg}  ETA {eta}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_position(trainer.global_step);
    let start = Instant::now();
    let start_step = trainer.global_step;
    let mut ran = 0u64;
    let mut idle_rollouts = 0u64;
    let mut instant = crate::instant::Recorder::open(&run);
    // The run's first rollout ends here; a resumed attempt starts past it.
    let first_rollout_end = config.agent.ppo.num_steps as u64;
    let mut last_republish = Instant::now();
    let pause_at: Option<u64> = std::env::var(PAUSE_ENV).ok().and_then(|v| v.parse().ok());
    let mut pacer = learned.then(|| Pacer::new(&run, &config));
    let p = &config.predictor;
    let first = config.first_round_labels(p.pretrain_epochs > p.epochs_per_round);
    if learned && first.stalls() && trainer.ensemble.is_none() {
        tracing::warn!(
            first_round_labels = first.labels,
            asked = first.asked,
            agent_step = first.agent_step,
            "the predictor's first round waits for more labels than are asked before this agent stops at \
             agent_step to wait for its first weights: the run will not move; lower predictor.min_labels"
        );
    }
    while !trainer.done()
        && !stop.load(Ordering::Relaxed)
        && args.max_iterations.is_none_or(|m| ran < m)
    {
        let report = match pipeline.as_mut() {
            None => trainer.iterate()?,
            Some(p) => {
                p.poll_weights(&mut trainer);
                if trainer.ensemble.is_none() && idle_rollouts >= ROLLOUTS_BEFORE_FIRST_WEIGHTS {
                    // Enough segments for the first labels are out; wait for the first weights.
                    // Now and then more windows of the last rollout go out (no steps spent): a
                    // labeler that subscribed late (a person's page starting its renderer, a
                    // swap) still gets segments to label.
                    if last_republish.elapsed() >= REPUBLISH_EVERY {
                        refill(p, &trainer, &mut explorer)?;
                        last_republish = Instant::now();
                    }
                    std::thread::sleep(std::time::Duration::from_millis(100));
                    continue;
                }
                if trainer.ensemble.is_some()
                    && let Some(pacer) = pacer.as_mut()
                    && pacer.must_wait(trainer.global_step)
                {
                    // Paced to a person: no steps until the labels due arrive; meanwhile new
                    // windows of the last rollout, then labelling-only clips, give the page
                    // fresh pairs.
                    if last_republish.elapsed() >= REPUBLISH_EVERY {
                        refill(p, &trainer, &mut explorer)?;
                        last_republish = Instant::now();
                    }
                    std::thread::sleep(std::time::Duration::from_millis(100));
                    continue;
                }
                let report = trainer.iterate_with(|t| {
                    p.publish_segments(t)?;
                    if let Some(e) = explorer.as_mut() {
                        p.publish_explore(t, e, t.config.agent.explore_segments)?;
                    }
                    p.poll_weights(t);
                    Ok(())
                })?;
                instant.rollout(
                    trainer.global_step,
                    &trainer.raw().true_rewards,
                    trainer.global_step <= first_rollout_end,
                    false,
                )?;
                if !report.updated {
                    idle_rollouts += 1;
                    if idle_rollouts == 1 {
                        info!(
                            "waiting for the first reward weights from rlhps-predictor; publishing segments meanwhile"
                        );
                    }
                    log_episodes(&mut metrics, &report)?;
                    continue;
                }
                report
            }
        };
        if pipeline.is_none() || trainer.done() {
            instant.rollout(
                trainer.global_step,
                &trainer.raw().true_rewards,
                trainer.global_step <= first_rollout_end,
                trainer.done(),
            )?;
        }
        ran += 1;
        let sps = (trainer.global_step - start_step) as f64 / start.elapsed().as_secs_f64();
        log_iteration(&mut metrics, &report, sps, &trainer)?;
        if frozen {
            metrics.record("reward/weights_version", trainer.ensemble_version as f64);
            metrics.dump(trainer.global_step)?;
        }
        if let Some(p) = &pipeline {
            metrics.record("reward/weights_version", trainer.ensemble_version as f64);
            metrics.record("reward/segments_published", p.published as f64);
            metrics.record("reward/rejected_weights", p.rejected_weights as f64);
            if let Some(e) = &explorer {
                metrics.record("reward/explore_steps", e.steps as f64);
            }
            if let Some(pacer) = &pacer {
                metrics.record("pace/waited_secs", pacer.waited_secs());
                metrics.record("pace/waits", pacer.waits() as f64);
            }
            metrics.dump(trainer.global_step)?;
        }
        bar.set_position(trainer.global_step);
        bar.set_message(format!(
            "SPS {sps:.0}  return {:.1}",
            trainer.recent_return()
        ));
        if report.iteration % 10 == 0 || trainer.done() {
            info!(
                step = trainer.global_step,
                sps = format!("{sps:.0}"),
                recent_return = format!("{:.1}", trainer.recent_return()),
                "iteration {}",
                report.iteration
            );
        }
        if report.iteration % config.agent.checkpoint_every == 0 {
            checkpoint::save(&trainer, &ckpt_path)?;
        }
        if pause_at == Some(report.iteration) {
            // A test freezes the agent here to deliver a real signal between two exact updates.
            info!(
                iteration = report.iteration,
                "pausing (SIGSTOP) as {PAUSE_ENV} asks"
            );
            signal_hook::low_level::raise(signal_hook::consts::SIGSTOP)
                .context("raising SIGSTOP")?;
        }
    }
    checkpoint::save(&trainer, &ckpt_path)?;
    bar.finish_and_clear();
    if let Some(pacer) = pacer.as_mut() {
        pacer.close();
    }
    if trainer.done() {
        // The one statement that the run is complete, after the checkpoint that holds its last
        // update (rlhps_run::dir).
        let done = AgentDone {
            updates: trainer.iteration,
            of: trainer.num_iterations(),
            global_step: trainer.global_step,
            total_timesteps: config.agent.total_timesteps,
            finished_unix: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_secs())
                .unwrap_or(0),
        };
        dir::write_done(&run, &done)
            .with_context(|| format!("writing {}", run.join(dir::AGENT_DONE).display()))?;
    }
    if stop.load(Ordering::Relaxed) && !trainer.done() {
        info!(
            step = trainer.global_step,
            "stopped by signal; checkpoint written, continue with --resume"
        );
    } else {
        info!(
            step = trainer.global_step,
            recent_return = format!("{:.1}", trainer.recent_return()),
            "done"
        );
    }
    Ok(trainer)
}

fn log_episodes(metrics: &mut Metrics, r: &IterationReport) -> anyhow::Result<()> {
    for ep in &r.episodes {
        metrics.record("charts/episodic_return", ep.ret);
        metrics.record("charts/forward_velocity", ep.forward_velocity);
        if let Some(o) = ep.objective {
            metrics.record("charts/objective_return", o);
        }
        metrics.record("charts/episodic_length", ep.length as f64);
        metrics.dump(ep.global_step)?;
    }
    Ok(())
}

fn log_iteration(
    metrics: &mut Metrics,
    r: &IterationReport,
    sps: f64,
    t: &Trainer,
) -> anyhow::Result<()> {
    log_episodes(metrics, r)?;
    let s = &r.stats;
    for (k, v) in [
        ("charts/learning_rate", r.learning_rate),
        ("charts/SPS", sps),
        ("charts/recent_return", t.recent_return()),
        ("losses/value_loss", s.value_loss),
        ("losses/policy_loss", s.policy_loss),
        ("losses/entropy", s.entropy),
        ("losses/old_approx_kl", s.old_approx_kl),
        ("losses/approx_kl", s.approx_kl),
        ("losses/clipfrac", s.clipfrac),
        ("losses/explained_variance", s.explained_variance),
        ("losses/grad_norm", s.grad_norm),
        ("time/rollout_secs", r.rollout_secs),
        ("time/update_secs", r.update_secs),
    ] {
        metrics.record(k, v);
    }
    if let Some(d) = r.state_entropy {
        metrics.record("reward/state_entropy", d);
    }
    if let Some(l) = &r.learned {
        for (k, v) in [
            ("reward/raw_mean", l.raw_mean),
            ("reward/raw_std", l.raw_std),
            ("reward/running_mean", l.running_mean),
            ("reward/running_std", l.running_std),
            ("reward/given_mean", l.given_mean),
            ("reward/saturated_share", l.saturated_share),
            ("reward/true_corr", l.true_corr),
            ("reward/uncertainty_bonus", l.bonus_mean),
        ] {
            metrics.record(k, v);
        }
    }
    metrics.dump(r.global_step)
}

/// Runs the run folder's saved policy for `episodes` episodes; returns their true returns.
pub fn evaluate(
    run: &Path,
    episodes: usize,
    deterministic: bool,
    seed: u64,
) -> anyhow::Result<Vec<f64>> {
    let config = RunConfig::load(&run.join(rlhps_shared::dir::CONFIG))?;
    let mut trainer = Trainer::new(config)?;
    let loaded = checkpoint::read(&run.join(checkpoint::FILE))?;
    checkpoint::load_policy(&mut trainer, &loaded)?;
    let mut actor = trainer.policy.snapshot()?;
    let env = &mut trainer.env;
    env.seed(seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (low, high) = (env.action_low().to_vec(), env.action_high().to_vec());
    let mut raw = vec![0.0; env.obs_dim()];
    let mut obs = vec![0.0f32; env.obs_dim()];
    let mut action = vec![0.0f32; env.act_dim()];
    let mut clipped = vec![0.0f64; env.act_dim()];
    let mut returns = Vec::with_capacity(episodes);
    for _ in 0..episodes {
        env.reset(&mut raw)?;
        let mut ret = 0.0;
        loop {
            trainer.obs_norm.normalize(&raw, &mut obs);
            if deterministic {
                actor.mean(&obs, &mut action);
            } else {
                actor.sample(&obs, &mut action, &mut rng);
            }
            for (k, c) in clipped.iter_mut().enumerate() {
                *c = f64::from(action[k]).clamp(low[k], high[k]);
            }
            let s = env.step(&clipped, &mut raw)?;
            ret += s.reward;
            if s.terminated || s.truncated {
                break;
            }
        }
        returns.push(ret);
    }
    Ok(returns)
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len().max(1) as f64
}

fn std_dev(x: &[f64]) -> f64 {
    let m = mean(x);
    (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / x.len().max(1) as f64).sqrt()
}
