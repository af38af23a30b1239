//! `rlhps-bench`: benchmarks that print figures and ratios measured side by side in one run.
//!
//! `rlhps-bench envs [--json]`: per robot, env steps per second of
//!   (a) `bare`: a bare `mj_step` x frame-skip loop on the same model (the physical ceiling),
//!       replaying exactly the episodes and actions of (b),
//!   (b) `ours`: `shared::envs::Env::step` with uniform random actions in the box, resetting at
//!       episode ends,
//!   (c) `gymnasium`: Gymnasium 1.4.0's `env.step` with `action_space.sample()` in the oracle venv,
//!   and the ratios `ours_over_bare` = (b)/(a) and `ours_over_gymnasium` = (b)/(c).
//!
//! `rlhps-bench ppo [--json] [--robots ...]`: per robot (default all five), PPO training steps per
//! second with the true reward (rollouts and updates, the whole `rlhps-agent train` loop without
//! file output) for the agent's plain-Rust update and for the candle update it replaced, their
//! iterations interleaved, beside the bare physics ceiling of the same robot measured as (a)
//! above, before and after the training; `ppo_over_bare` is their ratio.

use std::sync::Arc;
use std::time::Instant;

use anyhow::Context;
use clap::{Parser, Subcommand};
use mujoco_rs::prelude::{MjData, MjModel};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rlhps_shared::envs::{self, Env, Robot};
use serde::Serialize;
use serde_json::json;

mod detached;
mod person;
mod pipeline;
mod render;

#[derive(Parser)]
#[command(about = "RLHPS-rs benchmarks (figures and ratios measured in one run)")]
struct Args {
    #[command(subcommand)]
    what: What,
}

#[derive(Subcommand)]
enum What {
    /// The human labeler's clips: frames/s per robot, and pairs ready ahead of a scripted person.
    Render {
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
        /// Frames timed per robot.
        #[arg(long, default_value_t = 120)]
        frames: usize,
        /// Frame width (the page's default).
        #[arg(long, default_value_t = 320)]
        width: usize,
        /// Frame height.
        #[arg(long, default_value_t = 240)]
        height: usize,
        /// Also run the scripted person on a real run for this many minutes (0: skip).
        #[arg(long, default_value_t = 0.0)]
        minutes: f64,
        /// Seconds the scripted person takes per answer.
        #[arg(long, default_value_t = 3.0)]
        answer_every: f64,
        /// Only these robots (default: all five).
        #[arg(long, value_delimiter = ',')]
        robots: Vec<Robot>,
    },
    /// Agent SPS inside the three-process run against PPO alone; segment and weights latency.
    Pipeline {
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
        /// PPO updates to time in each run.
        #[arg(long, default_value_t = 15)]
        iterations: usize,
        /// Only time the learned reward's forward of a rollout (plain against candle's graph), no
        /// runs.
        #[arg(long)]
        forward_only: bool,
        /// Only time the segment and weights latencies (woken and polled receivers), no runs.
        #[arg(long, conflicts_with = "forward_only")]
        latency_only: bool,
        /// Only time one predictor round (4 epochs over 1,120 Hopper pairs, the 3-member
        /// ensemble) on candle's graph and on the plain engine, no runs.
        #[arg(long, conflicts_with_all = ["forward_only", "latency_only"])]
        round_only: bool,
        /// The predictor's training engine in the three-process runs: candle (the default) or
        /// plain.
        #[arg(long, default_value = "candle")]
        engine: EngineArg,
        /// `[predictor] round_interval_secs` in the three-process runs (0: a round as soon as
        /// new labels came, the default).
        #[arg(long, default_value_t = 0.0)]
        round_interval: f64,
        /// `[predictor] round_duty` in the three-process runs: the largest share of wall time
        /// the predictor trains, in (0, 1] (1: back to back, the default).
        #[arg(long, default_value_t = 1.0)]
        round_duty: f64,
        /// `[predictor] round_every_labels` in the three-process runs: a round once this many
        /// labels came since the last (0: as soon as any came, the default).
        #[arg(long, default_value_t = 0)]
        round_every_labels: u64,
        /// `[predictor] keep_freed_memory = true` in the three-process runs: candle's allocator
        /// keeps what it frees, as the main job's default config sets on Hopper.
        #[arg(long)]
        keep_freed_memory: bool,
    },
    /// What a whole paced run costs a person: a real `--labeler human` run and a scripted person
    /// answering every `--every` seconds until the agent finishes; writes the timeline, its plot
    /// and the figures into `--out`.
    Person {
        /// Print the figures as one JSON object instead of a line.
        #[arg(long)]
        json: bool,
        /// Seconds the scripted person takes per answer.
        #[arg(long, default_value_t = 1.0)]
        every: f64,
        /// Label budget.
        #[arg(long, default_value_t = 1400)]
        labels: u64,
        /// Agent steps.
        #[arg(long, default_value_t = 1_000_000)]
        steps: u64,
        /// The robot.
        #[arg(long, default_value = "hopper")]
        robot: Robot,
        /// Folder for timeline.csv, timeline.png and person.json.
        #[arg(long)]
        out: std::path::PathBuf,
    },
    /// PPO training steps per second against the bare physics ceiling.
    Ppo {
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
        /// Only these robots (default: all five).
        #[arg(long, value_delimiter = ',')]
        robots: Vec<Robot>,
        /// PPO iterations of 2048 steps to time per engine (after one warm-up iteration).
        #[arg(long, default_value_t = 10)]
        iterations: u64,
    },
    /// Environment steps per second: bare MuJoCo vs shared::envs vs Gymnasium.
    Envs {
        /// Print one JSON object instead of the table.
        #[arg(long)]
        json: bool,
        /// Environment steps per round of (a) and (b); 0 picks about 0.4 s of (b) per round.
        #[arg(long, default_value_t = 0)]
        steps: usize,
        /// Steps of the Gymnasium measurement (c).
        #[arg(long, default_value_t = 5_000)]
        gym_steps: usize,
        /// Paired rounds of (b) then (a); the medians are reported.
        #[arg(long, default_value_t = 15)]
        repeats: usize,
        /// Only these robots (default: all five).
        #[arg(long, value_delimiter = ',')]
        robots: Vec<Robot>,
    },
}

/// One robot's row of `bench envs` (the JSON field names).
#[derive(Serialize)]
struct EnvRow {
    robot: String,
    /// Environment steps in each paired round of (a) and (b).
    steps_per_round: usize,
    /// (a) bare mj_step x frame_skip, env steps per second.
    bare_steps_per_sec: f64,
    /// (b) shared::envs::Env::step, env steps per second.
    ours_steps_per_sec: f64,
    /// (c) Gymnasium env.step, env steps per second.
    gymnasium_steps_per_sec: f64,
    /// (b)/(a); target >= 0.95.
    ours_over_bare: f64,
    /// (b)/(c).
    ours_over_gymnasium: f64,
}

struct Recorded {
    starts: Vec<(Vec<f64>, Vec<f64>, usize)>,
    actions: Vec<f64>,
}

fn time_ours(
    robot: Robot,
    model: &Arc<MjModel>,
    steps: usize,
    seed: u64,
) -> anyhow::Result<(f64, Recorded)> {
    let mut env = Env::with_model(robot, model.clone(), seed)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (low, high) = (env.action_low().to_vec(), env.action_high().to_vec());
    let act_dim = env.act_dim();
    let actions: Vec<f64> = (0..steps * act_dim)
        .map(|i| rng.random_range(low[i % act_dim]..high[i % act_dim]))
        .collect();
    let mut obs = vec![0.0; env.obs_dim()];
    let mut starts = Vec::new();
    let start = Instant::now();
    env.reset(&mut obs)?;
    starts.push((env.qpos().to_vec(), env.qvel().to_vec(), 0));
    for a in actions.chunks_exact(act_dim) {
        let s = env.step(a, &mut obs)?;
        if let Some(last) = starts.last_mut() {
            last.2 += 1;
        }
        if s.terminated || s.truncated {
            env.reset(&mut obs)?;
            starts.push((env.qpos().to_vec(), env.qvel().to_vec(), 0));
        }
    }
    let elapsed = start.elapsed().as_secs_f64();
    Ok((steps as f64 / elapsed, Recorded { starts, actions }))
}

fn time_bare(robot: Robot, model: &Arc<MjModel>, rec: &Recorded) -> f64 {
    let frame_skip = robot.spec().frame_skip;
    let mut data = MjData::new(model.clone());
    let act_dim = model.ffi().nu as usize;
    let mut actions = rec.actions.chunks_exact(act_dim);
    let mut steps = 0;
    let start = Instant::now();
    for (qpos, qvel, len) in &rec.starts {
        data.reset();
        data.qpos_mut().copy_from_slice(qpos);
        data.qvel_mut().copy_from_slice(qvel);
        data.forward();
        for a in actions.by_ref().take(*len) {
            data.ctrl_mut().copy_from_slice(a);
            for _ in 0..frame_skip {
                data.step();
            }
            steps += 1;
        }
    }
    steps as f64 / start.elapsed().as_secs_f64()
}

fn bench_envs(
    json: bool,
    steps: usize,
    gym_steps: usize,
    repeats: usize,
    robots: Vec<Robot>,
) -> anyhow::Result<()> {
    let robots = or_all(robots);
    let mut rows = Vec::new();
    for robot in robots {
        let model = Arc::new(envs::load_model(robot)?);
        // Paired rounds: (b) then (a) replaying (b)'s episodes, so slow drift of a shared
        // machine hits both alike; the medians are reported.
        let steps = if steps > 0 {
            steps
        } else {
            let (warm, _) = time_ours(robot, &model, 2_000, 0)?;
            ((warm * 0.4) as usize).max(1_000)
        };
        let (mut ours, mut bare, mut ratio) = (Vec::new(), Vec::new(), Vec::new());
        for round in 0..repeats.max(1) {
            let (o, rec) = time_ours(robot, &model, steps, round as u64 + 1)?;
            let b = time_bare(robot, &model, &rec);
            ours.push(o);
            bare.push(b);
            ratio.push(o / b);
        }
        let gym = rlhps_tests::oracle::ask(
            &json!({"mode": "bench", "env": robot.spec().gym_id, "steps": gym_steps, "seed": 1}),
        )
        .context("Gymnasium benchmark")?["steps_per_sec"]
            .as_f64()
            .context("oracle answer without steps_per_sec")?;
        rows.push(EnvRow {
            robot: robot.to_string(),
            steps_per_round: steps,
            bare_steps_per_sec: median(&mut bare),
            ours_steps_per_sec: median(&mut ours),
            gymnasium_steps_per_sec: gym,
            ours_over_bare: median(&mut ratio),
            ours_over_gymnasium: median(&mut ours) / gym,
        });
    }
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(
                &json!({"benchmark": "envs", "steps": steps, "gym_steps": gym_steps, "repeats": repeats, "rows": rows})
            )?
        );
    } else {
        println!(
            "{:<12} {:>12} {:>12} {:>12} {:>10} {:>10}",
            "robot", "(a) bare", "(b) ours", "(c) gym", "(b)/(a)", "(b)/(c)"
        );
        for r in &rows {
            println!(
                "{:<12} {:>12.0} {:>12.0} {:>12.0} {:>10.3} {:>10.1}",
                r.robot,
                r.bare_steps_per_sec,
                r.ours_steps_per_sec,
                r.gymnasium_steps_per_sec,
                r.ours_over_bare,
                r.ours_over_gymnasium
            );
        }
        println!(
            "env steps per second, medians of {repeats} paired rounds (steps per round: --steps, or about 0.4 s of (b)); target (b)/(a) >= 0.95"
        );
    }
    Ok(())
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

/// `bench ppo` figures (the JSON field names), one row per robot and update engine.
#[derive(Serialize)]
struct PpoRow {
    robot: String,
    /// `plain` (the agent's update) or `candle` (the update before issue 18, for comparison).
    engine: String,
    /// PPO training, environment steps per second (rollout + update).
    ppo_steps_per_sec: f64,
    /// Bare mj_step x frame_skip with random actions, as `bench envs` (a); mean of before/after.
    bare_steps_per_sec: f64,
    /// The bare ceiling measured before and after the training.
    bare_before: f64,
    bare_after: f64,
    /// ppo / bare; target >= 0.75.
    ppo_over_bare: f64,
    /// Share of PPO time spent in rollouts (the rest is the update).
    rollout_share: f64,
    /// Rollout and update time per environment step, microseconds.
    rollout_us_per_step: f64,
    update_us_per_step: f64,
    /// Mean return of the last 100 episodes at the end (sanity: it learns).
    recent_return: f64,
    /// Environment steps timed.
    steps: u64,
}

fn bare_ceiling(robot: Robot, model: &Arc<MjModel>) -> anyhow::Result<f64> {
    let (warm, _) = time_ours(robot, model, 2_000, 0)?;
    let steps = ((warm * 0.4) as usize).max(1_000);
    let mut rates = Vec::new();
    for round in 0..5 {
        let (_, rec) = time_ours(robot, model, steps, round + 1)?;
        rates.push(time_bare(robot, model, &rec));
    }
    Ok(median(&mut rates))
}

/// The robots asked for, or all five.
fn or_all(robots: Vec<Robot>) -> Vec<Robot> {
    if robots.is_empty() {
        Robot::ALL.to_vec()
    } else {
        robots
    }
}

fn bench_ppo(json: bool, robots: &[Robot], iterations: u64) -> anyhow::Result<()> {
    use rlhps_agent::ppo::{Trainer, UpdateEngine};
    rlhps_agent::pin_candle_threads();
    let mut rows = Vec::new();
    for &robot in robots {
        let model = Arc::new(envs::load_model(robot)?);
        let before = bare_ceiling(robot, &model)?;
        let mut config = rlhps_shared::config::RunConfig {
            env: robot,
            ..Default::default()
        };
        config.agent.total_timesteps = (iterations + 1) * config.agent.ppo.num_steps as u64;
        // The two engines from the same seed, their iterations interleaved so that whatever
        // else the machine does weighs on both alike.
        let engines = [UpdateEngine::Plain, UpdateEngine::Candle];
        let mut trainers = Vec::new();
        for engine in engines {
            let mut t = Trainer::new(config.clone())?;
            t.engine = engine;
            t.iterate()?; // warm-up: allocations, first-touch
            trainers.push(t);
        }
        let mut times = [(0.0f64, 0.0f64, 0.0f64, 0u64); 2];
        for _ in 0..iterations {
            for (t, acc) in trainers.iter_mut().zip(times.iter_mut()) {
                let (first, start) = (t.global_step, Instant::now());
                let r = t.iterate()?;
                acc.0 += start.elapsed().as_secs_f64();
                acc.1 += r.rollout_secs;
                acc.2 += r.update_secs;
                acc.3 += t.global_step - first;
            }
        }
        let after = bare_ceiling(robot, &model)?;
        let bare = (before + after) / 2.0;
        for ((engine, t), (wall, rollout, update, steps)) in
            ["plain", "candle"].iter().zip(&trainers).zip(times)
        {
            let ppo = steps as f64 / wall;
            rows.push(PpoRow {
                robot: robot.to_string(),
                engine: engine.to_string(),
                ppo_steps_per_sec: ppo,
                bare_steps_per_sec: bare,
                bare_before: before,
                bare_after: after,
                ppo_over_bare: ppo / bare,
                rollout_share: rollout / (rollout + update),
                rollout_us_per_step: rollout / steps as f64 * 1e6,
                update_us_per_step: update / steps as f64 * 1e6,
                recent_return: t.recent_return(),
                steps,
            });
        }
    }
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&json!({
                "benchmark": "ppo",
                "kernels": rlhps_shared::kernels::isa_name(),
                "iterations": iterations,
                "rows": rows,
            }))?
        );
    } else {
        println!(
            "{:<12} {:<7} {:>9} {:>9} {:>7} {:>9} {:>12} {:>11}",
            "robot",
            "engine",
            "PPO SPS",
            "bare SPS",
            "ratio",
            "rollout",
            "us/step roll",
            "us/step upd"
        );
        for r in &rows {
            println!(
                "{:<12} {:<7} {:>9.0} {:>9.0} {:>7.3} {:>9.2} {:>12.1} {:>11.1}",
                r.robot,
                r.engine,
                r.ppo_steps_per_sec,
                r.bare_steps_per_sec,
                r.ppo_over_bare,
                r.rollout_share,
                r.rollout_us_per_step,
                r.update_us_per_step
            );
        }
        println!(
            "kernels: {}; target ratio >= 0.75 (plain); candle is the update before issue 18",
            rlhps_shared::kernels::isa_name()
        );
    }
    Ok(())
}

/// The reward forward's figures as one line.
fn forward_line(plain_ms: f64, candle_ms: f64) -> String {
    format!(
        "reward forward of a rollout (2048 steps, 3 members): plain {plain_ms:.2} ms, candle graph {candle_ms:.2} ms ({:.1}x)",
        candle_ms / plain_ms
    )
}

/// `--engine` of `bench pipeline`.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum EngineArg {
    Candle,
    Plain,
}

impl From<EngineArg> for rlhps_shared::config::TrainingEngine {
    fn from(e: EngineArg) -> Self {
        match e {
            EngineArg::Candle => Self::Candle,
            EngineArg::Plain => Self::Plain,
        }
    }
}

fn bench_pipeline(
    json: bool,
    iterations: usize,
    engine: rlhps_shared::config::TrainingEngine,
    cadence: pipeline::Cadence,
) -> anyhow::Result<()> {
    let exe = std::env::current_exe()?;
    let bin_dir = exe.parent().context("binary folder")?.to_path_buf();
    let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let r = pipeline::run(&repo, &bin_dir, iterations, engine, cadence)?;
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&json!({"benchmark": "pipeline", "report": r}))?
        );
    } else {
        println!(
            "agent SPS: PPO alone {:.0}, inside the pipeline {:.0}, ratio {:.3} (target >= 0.95; {} updates each); with the human kind rendering {:.0}, ratio {:.3}",
            r.ppo_alone_sps,
            r.pipeline_sps,
            r.sps_ratio,
            r.iterations,
            r.pipeline_human_sps,
            r.human_sps_ratio
        );
        println!(
            "same workload (the pipeline's agent on the true reward): {:.0}, ratio {:.3}; mean episode length alone / pipeline / same workload: {:.0} / {:.0} / {:.0}",
            r.pipeline_same_workload_sps,
            r.same_workload_sps_ratio,
            r.mean_episode_length[0],
            r.mean_episode_length[1],
            r.mean_episode_length[2]
        );
        println!(
            "{:<16} {:>12} {:>12} {:>14}",
            "latency (us)", "median", "p99", "p99 polled"
        );
        println!(
            "{:<16} {:>12.1} {:>12.1} {:>14.1}",
            "segments",
            r.segment_latency_us_median,
            r.segment_latency_us_p99,
            r.segment_latency_us_p99_polled
        );
        println!(
            "{:<16} {:>12.1} {:>12.1} {:>14.1}",
            "reward weights",
            r.weights_latency_us_median,
            r.weights_latency_us_p99,
            r.weights_latency_us_p99_polled
        );
        println!(
            "{}",
            forward_line(r.reward_forward_ms_plain, r.reward_forward_ms_candle)
        );
    }
    Ok(())
}

fn bench_person(
    json: bool,
    every: f64,
    labels: u64,
    steps: u64,
    robot: Robot,
    out: &std::path::Path,
) -> anyhow::Result<()> {
    if !(every.is_finite() && every >= 0.0) {
        anyhow::bail!("--every {every}: give the seconds per answer, 0 or more");
    }
    let exe = std::env::current_exe()?;
    let bin_dir = exe.parent().context("binary folder")?.to_path_buf();
    let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let r = person::run(&repo, &bin_dir, robot, labels, steps, every, out)?;
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&json!({"benchmark": "person", "report": r}))?
        );
    } else {
        println!(
            "{}: {} labels at {} s each, {} steps: {:.1} min of wall time, {} labels made when the agent ended, agent waited {:.1} min ({:.0} %, {} waits; its step still for {:.1} min), {} times no pair ready; {}",
            r.robot,
            r.labels,
            r.every_s,
            r.steps,
            r.wall_s / 60.0,
            r.labels_made,
            r.agent_waited_s / 60.0,
            100.0 * r.agent_waited_share,
            r.agent_waits,
            r.agent_stalled_s / 60.0,
            r.times_no_pair_ready,
            out.join("timeline.png").display()
        );
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn bench_render(
    json: bool,
    frames: usize,
    width: usize,
    height: usize,
    minutes: f64,
    answer_every: f64,
    robots: Vec<Robot>,
) -> anyhow::Result<()> {
    let robots = or_all(robots);
    let size = rlhps_render::RenderSize { width, height };
    let rows = render::frames(&robots, frames, size)?;
    let pairs = if minutes > 0.0 {
        let exe = std::env::current_exe().context("bench path")?;
        let bin_dir = exe.parent().context("binary folder")?.to_path_buf();
        let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        Some(render::pairs(&repo, &bin_dir, minutes, answer_every)?)
    } else {
        None
    };
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(
                &json!({"benchmark": "render", "width": width, "height": height, "frames": rows, "pairs": pairs})
            )?
        );
        return Ok(());
    }
    println!(
        "offscreen MuJoCo frames at {width}x{height}, one thread (offsamples 0, shadowsize 1024)"
    );
    println!(
        "{:<12} {:>10} {:>16} {:>14}",
        "robot", "frames/s", "frames/s + JPEG", "KiB/frame"
    );
    for r in &rows {
        println!(
            "{:<12} {:>10.1} {:>16.1} {:>14.1}",
            r.robot, r.frames_per_s, r.frames_per_s_with_jpeg, r.jpeg_kib_per_frame
        );
    }
    if let Some(p) = pairs {
        println!(
            "scripted person, one answer every {} s, {} answers on a real Hopper run:",
            p.answer_every_s, p.answers
        );
        println!(
            "  pairs ready ahead min/median/max {:?}; asked with none ready: {}; first pair after {:.1} s",
            p.ready_ahead_min_median_max, p.times_no_pair_ready, p.first_pair_s
        );
        println!(
            "  segment arrival -> both clips ready (ms, median, p99): {}; renderer hand-over -> ready: {}; pairs rendered {}",
            p.arrival_to_ready_ms, p.render_ms, p.rendered_pairs
        );
    }
    Ok(())
}

fn main() -> anyhow::Result<()> {
    match Args::parse().what {
        What::Render {
            json,
            frames,
            width,
            height,
            minutes,
            answer_every,
            robots,
        } => bench_render(json, frames, width, height, minutes, answer_every, robots),
        What::Pipeline {
            json,
            iterations,
            forward_only: true,
            ..
        } => {
            let (plain, candle) = pipeline::reward_forward(iterations.max(5))?;
            if json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&json!({"benchmark": "reward-forward",
                        "reward_forward_ms_plain": plain, "reward_forward_ms_candle": candle,
                        "ratio": candle / plain}))?
                );
            } else {
                println!("{}", forward_line(plain, candle));
            }
            Ok(())
        }
        What::Pipeline {
            json,
            iterations,
            round_only: true,
            ..
        } => {
            let (candle, plain) = pipeline::predictor_round(1120, 4, iterations.clamp(1, 5))?;
            if json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&json!({"benchmark": "predictor-round",
                        "round_s_candle": candle, "round_s_plain": plain,
                        "ratio": candle / plain}))?
                );
            } else {
                println!(
                    "predictor round (4 epochs, 1,120 Hopper pairs, 3 members): candle {candle:.2} s, plain {plain:.2} s ({:.1}x)",
                    candle / plain
                );
            }
            Ok(())
        }
        What::Pipeline {
            json,
            latency_only: true,
            ..
        } => {
            let dir = std::env::temp_dir().join(format!("rlhps-latency-{}", std::process::id()));
            let lat = pipeline::latencies(&dir);
            let _ = std::fs::remove_dir_all(&dir);
            let lat = lat?;
            if json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&json!({"benchmark": "latency", "report": lat}))?
                );
            } else {
                println!(
                    "latency (us): segments median {:.1} p99 {:.1} (polled p99 {:.1}); weights median {:.1} p99 {:.1} (polled p99 {:.1})",
                    lat.segment_us_median,
                    lat.segment_us_p99,
                    lat.segment_us_p99_polled,
                    lat.weights_us_median,
                    lat.weights_us_p99,
                    lat.weights_us_p99_polled
                );
            }
            Ok(())
        }
        What::Pipeline {
            json,
            iterations,
            engine,
            round_interval,
            round_duty,
            round_every_labels,
            keep_freed_memory,
            ..
        } => bench_pipeline(
            json,
            iterations,
            engine.into(),
            pipeline::Cadence {
                interval_secs: round_interval,
                duty: round_duty,
                every_labels: round_every_labels,
                keep_freed_memory,
            },
        ),
        What::Person {
            json,
            every,
            labels,
            steps,
            robot,
            out,
        } => bench_person(json, every, labels, steps, robot, &out),
        What::Ppo {
            json,
            robots,
            iterations,
        } => bench_ppo(json, &or_all(robots), iterations),
        What::Envs {
            json,
            steps,
            gym_steps,
            repeats,
            robots,
        } => bench_envs(json, steps, gym_steps, repeats, robots),
    }
}
