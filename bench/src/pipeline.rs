//! `rlhps-bench pipeline`: the agent's training speed inside the three-process run against PPO
//! alone, and one-way latency of segments and reward weights through iceoryx2.
//!
//! SPS: both runs are the real `rlhps-agent` binary on the same config (Hopper, the paper's PPO
//! settings); the pipeline one runs under `deploy/rlhps run` beside the real predictor and
//! labeler (oracle). Each SPS is steps over wall time between the first and the last logged PPO
//! update, so the pipeline's wait for its first weights is not counted.
//!
//! Latency: a publisher and a subscriber on two threads, each with its own node, on the real
//! ports (`services::segment_publisher` and `segment_subscriber`, `services::weights_publisher`
//! and `weights_subscriber`, as the agent, labeler and predictor open them) with their event
//! wake-ups, Hopper-sized payloads (50-step segments written in place into the loan as the agent
//! does, the 3-member ensemble copied in from one buffer as the predictor does); the time from
//! before the loan to after the receive. Each is measured twice: with the receiver asleep on the
//! service's event as the labeler and the agent wait (the figures that count), and with it
//! spinning on `receive()`, which leaves out the operating system's wake-up of a sleeping thread.
//!
//! Human row: the same agent with the `human` labeler kind, its page's renderer drawing clips on
//! the second core for a scripted person who answers each pair as soon as it is shown (`pace =
//! "free"`: the agent's speed, not the person's).
//!
//! Same-workload row: the pipeline run again with its agent training on the true reward
//! (`RLHPS_BENCH_TRAIN_ON_TRUE_REWARD=1`: segments out, weights in, the ensemble evaluated on every
//! rollout, as in the learned-reward run). A learned-reward policy visits other states than PPO
//! alone's at the same step (early on, Hopper learns to stand: episodes of ~900 steps against ~170),
//! and MuJoCo's cost per step depends on the state (contacts), so the learned-reward ratio mixes
//! the pipeline's overhead with a different physics workload; this row leaves only the overhead.
//! Each SPS row also reports the mean episode length over its timed updates.
//!
//! Reward forward: the agent's per-rollout evaluation of the learned reward (2048 Hopper steps
//! through the 3-member ensemble, `RewardEnsemble::member_step_rewards`), the plain forward
//! against candle's graph (as before issue 18), interleaved, median of each.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use iceoryx2::port::update_connections::UpdateConnections;
use serde::Serialize;

use rlhps_shared::envs::Robot;
use rlhps_shared::reward_net::RewardNetSpec;
use rlhps_shared::services;
use rlhps_shared::wire::{MAGIC, SegmentHeader, WIRE_VERSION, WeightsHeader};

/// Figures of `bench pipeline` (the JSON field names).
#[derive(Serialize)]
pub struct PipelineReport {
    /// PPO alone (true reward), environment steps per second.
    pub ppo_alone_sps: f64,
    /// The agent inside the three-process run (learned reward), steps per second.
    pub pipeline_sps: f64,
    /// pipeline / alone; target >= 0.95.
    pub sps_ratio: f64,
    /// The same pipeline with its agent training on the true reward (the same workload as PPO
    /// alone: only the pipeline's overhead differs), steps per second.
    pub pipeline_same_workload_sps: f64,
    /// pipeline_same_workload_sps / alone.
    pub same_workload_sps_ratio: f64,
    /// Mean episode length over the timed updates: PPO alone, the learned-reward pipeline, the
    /// same-workload pipeline (what the physics had to do per step differs with it).
    pub mean_episode_length: [f64; 3],
    /// The agent in the three-process run with the `human` kind (the page rendering clips for a
    /// scripted person who answers at once, `pace = "free"`), steps per second.
    pub pipeline_human_sps: f64,
    /// pipeline with the human kind / alone.
    pub human_sps_ratio: f64,
    /// Segment one-way latency, median, microseconds.
    pub segment_latency_us_median: f64,
    /// Segment one-way latency, 99th percentile.
    pub segment_latency_us_p99: f64,
    /// Weights one-way latency, median.
    pub weights_latency_us_median: f64,
    /// Weights one-way latency, 99th percentile.
    pub weights_latency_us_p99: f64,
    /// Segment latency p99 with the receiver spinning on `receive()` (no event wake-up).
    pub segment_latency_us_p99_polled: f64,
    /// Weights latency p99 with the receiver spinning.
    pub weights_latency_us_p99_polled: f64,
    /// One rollout's learned rewards (2048 Hopper steps, 3 members), plain forward, median ms.
    pub reward_forward_ms_plain: f64,
    /// The same through candle's graph, median ms.
    pub reward_forward_ms_candle: f64,
    /// PPO updates timed per run.
    pub iterations: usize,
    /// The predictor's training engine in the three-process runs.
    pub predictor_engine: rlhps_shared::config::TrainingEngine,
    /// The predictor's `round_interval_secs` in the three-process runs.
    pub round_interval_secs: f64,
    /// The predictor's `round_duty` in the three-process runs.
    pub round_duty: f64,
    /// The predictor's `round_every_labels` in the three-process runs.
    pub round_every_labels: u64,
    /// The predictor's `keep_freed_memory` in the three-process runs (the main job's default).
    pub keep_freed_memory: bool,
}

/// When the predictor of the three-process runs trains its rounds (`[predictor]`'s
/// `round_interval_secs`, `round_duty`, `round_every_labels`) and whether candle's allocator keeps
/// what it frees (`keep_freed_memory`, which makes each round faster, so more of them).
#[derive(Debug, Clone, Copy)]
pub struct Cadence {
    pub interval_secs: f64,
    pub duty: f64,
    pub every_labels: u64,
    pub keep_freed_memory: bool,
}

/// Median milliseconds of one rollout's learned rewards, plain forward and candle graph,
/// `rounds` of each interleaved after one warm-up of each.
pub fn reward_forward(rounds: usize) -> anyhow::Result<(f64, f64)> {
    use rlhps_shared::reward_net::RewardEnsemble;
    let spec = RewardNetSpec {
        obs_dim: 11,
        act_dim: 3,
        hidden: 64,
        members: 3,
        activation: Default::default(),
        action_squares: false,
    };
    let net = RewardEnsemble::new(spec, 1)?;
    let n = 2048;
    // Deterministic inputs of a plausible scale (observations and actions of order 1).
    let obs: Vec<f32> = (0..n * 11)
        .map(|i| ((i * 37 % 101) as f32 / 50.0) - 1.0)
        .collect();
    let act: Vec<f32> = (0..n * 3)
        .map(|i| ((i * 53 % 97) as f32 / 48.0) - 1.0)
        .collect();
    let (mut plain, mut graph) = (Vec::new(), Vec::new());
    for round in 0..=rounds {
        let t = Instant::now();
        std::hint::black_box(net.member_step_rewards(&obs, &act, n)?);
        let p = t.elapsed().as_secs_f64() * 1e3;
        let t = Instant::now();
        std::hint::black_box(net.member_step_rewards_graph(&obs, &act, n)?);
        let g = t.elapsed().as_secs_f64() * 1e3;
        if round > 0 {
            plain.push(p);
            graph.push(g);
        }
    }
    Ok((percentile(&mut plain, 0.5), percentile(&mut graph, 0.5)))
}

/// Seconds of one predictor round (`epochs` epochs over `pairs` Hopper pairs of 50-step clips,
/// 3 members of 64 hidden, minibatches of 64, the soft loss) on each engine: `(candle, plain)`,
/// the median of `rounds` rounds each, interleaved.
pub fn predictor_round(pairs: usize, epochs: usize, rounds: usize) -> anyhow::Result<(f64, f64)> {
    use rand::SeedableRng;
    use rlhps_shared::config::TrainingEngine;
    use rlhps_shared::reward_net::{Clip, EnsembleTrainer, LabelLoss, LabeledPair};
    let spec = RewardNetSpec {
        obs_dim: 11,
        act_dim: 3,
        hidden: 64,
        members: 3,
        activation: Default::default(),
        action_squares: false,
    };
    let (len, mut k) = (50, 0usize);
    let mut value = || {
        k += 1;
        ((k * 37 % 101) as f32 / 50.0) - 1.0
    };
    let mut clip = || -> anyhow::Result<Clip> {
        let obs = (0..len * 11).map(|_| value()).collect();
        let act = (0..len * 3).map(|_| value()).collect();
        Ok(Clip::new(obs, act, len, 11, 3)?)
    };
    let data: Vec<LabeledPair> = (0..pairs)
        .map(|i| Ok(LabeledPair::new(clip()?, clip()?, (i % 2) as f32)?))
        .collect::<anyhow::Result<_>>()?;
    let refs: Vec<&LabeledPair> = data.iter().collect();
    let mut times = [Vec::new(), Vec::new()];
    for round in 0..=rounds {
        for (e, engine) in [TrainingEngine::Candle, TrainingEngine::Plain]
            .into_iter()
            .enumerate()
        {
            let mut trainer = EnsembleTrainer::new(spec.clone(), 1, 3e-4, LabelLoss::Soft)?;
            trainer.set_engine(engine);
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(round as u64);
            let t = Instant::now();
            for _ in 0..epochs {
                trainer.train_epoch(&refs, 64, &mut rng)?;
            }
            if round > 0 {
                times[e].push(t.elapsed().as_secs_f64());
            }
        }
    }
    let [mut candle, mut plain] = times;
    Ok((percentile(&mut candle, 0.5), percentile(&mut plain, 0.5)))
}

/// A run's SPS (steps over wall time between the first and the last logged update), the updates
/// timed, and the mean length of the episodes that ended between them (NaN when none did).
fn sps_and_episode_length(run: &Path) -> anyhow::Result<(f64, usize, f64)> {
    let text = std::fs::read_to_string(run.join("metrics.csv"))
        .with_context(|| format!("reading {}/metrics.csv", run.display()))?;
    let rows: Vec<(f64, f64)> = text
        .lines()
        .filter(|l| l.contains(",charts/learning_rate,"))
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            Some((f[0].parse().ok()?, f[1].parse().ok()?))
        })
        .collect();
    if rows.len() < 3 {
        bail!("{} logged only {} updates", run.display(), rows.len());
    }
    let (first, last) = (rows[0], rows[rows.len() - 1]);
    let lengths: Vec<f64> = text
        .lines()
        .filter(|l| l.contains(",charts/episodic_length,"))
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let step: f64 = f[0].parse().ok()?;
            (step > first.0 && step <= last.0).then(|| f[3].parse().ok())?
        })
        .collect();
    let mean_length = lengths.iter().sum::<f64>() / lengths.len() as f64;
    Ok((
        (last.0 - first.0) / (last.1 - first.1),
        rows.len() - 1,
        mean_length,
    ))
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

/// One-way latencies through the real ports, microseconds (the JSON field names of
/// `bench pipeline --latency-only`).
#[derive(Serialize)]
pub struct Latencies {
    /// Segments (Hopper-sized, 50 steps), the receiver woken by the service's event: median.
    pub segment_us_median: f64,
    /// The same, 99th percentile.
    pub segment_us_p99: f64,
    /// Segments, the receiver spinning on `receive()`: 99th percentile.
    pub segment_us_p99_polled: f64,
    /// Reward weights (the 3-member Hopper ensemble), woken by the event: median.
    pub weights_us_median: f64,
    /// The same, 99th percentile.
    pub weights_us_p99: f64,
    /// Weights, the receiver spinning: 99th percentile.
    pub weights_us_p99_polled: f64,
}

/// Segment and weights latencies on a fresh service under `dir`: 2,000 segments and 300 weights
/// messages, each once with the receiver woken by its event and once spinning.
pub fn latencies(dir: &Path) -> anyhow::Result<Latencies> {
    std::fs::create_dir_all(dir)?;
    let (segment_us_median, segment_us_p99) = latency(dir, false, 2000, false)?;
    let (weights_us_median, weights_us_p99) = latency(dir, true, 300, false)?;
    let (_, segment_us_p99_polled) = latency(dir, false, 2000, true)?;
    let (_, weights_us_p99_polled) = latency(dir, true, 300, true)?;
    Ok(Latencies {
        segment_us_median,
        segment_us_p99,
        segment_us_p99_polled,
        weights_us_median,
        weights_us_p99,
        weights_us_p99_polled,
    })
}

/// One-way latency of `count` messages, median and p99 in microseconds. `polled`: the receiver
/// spins on `receive()` instead of sleeping on the service's event (what is left is the
/// transport's own time, without the operating system's wake-up of a sleeping thread).
fn latency(run: &Path, weights: bool, count: usize, polled: bool) -> anyhow::Result<(f64, f64)> {
    let (obs, act, nq) = Robot::Hopper.dims();
    let spec = RewardNetSpec {
        obs_dim: obs,
        act_dim: act,
        hidden: 64,
        members: 3,
        activation: Default::default(),
        action_squares: false,
    };
    let len = if weights {
        spec.param_count()
    } else {
        50 * (obs + act + 1 + nq)
    };
    let what = if weights {
        "reward-weights"
    } else {
        "segments"
    };
    let base = Instant::now();
    let sent: Arc<Vec<AtomicU64>> = Arc::new((0..count).map(|_| AtomicU64::new(0)).collect());
    let ready = Arc::new(AtomicU64::new(0));
    let run_rx = run.to_path_buf();
    let (sent_rx, ready_rx) = (Arc::clone(&sent), Arc::clone(&ready));
    let receiver = std::thread::spawn(move || -> anyhow::Result<Vec<f64>> {
        let node = services::node(&run_rx, "bench-rx")?;
        let listener = if weights {
            services::weights_listener(&node, &run_rx)?
        } else {
            services::segment_listener(&node, &run_rx)?
        };
        let mut out = Vec::with_capacity(count);
        let deadline = Instant::now() + Duration::from_secs(60);
        macro_rules! drain {
            ($sub:expr) => {
                ready_rx.store(1, Ordering::SeqCst);
                while out.len() < count && Instant::now() < deadline {
                    if polled {
                        std::hint::spin_loop();
                    } else {
                        let _ = listener.timed_wait(|_| {}, Duration::from_millis(10));
                    }
                    while let Ok(Some(s)) = $sub.receive() {
                        let i = s.payload()[0] as usize;
                        let now = base.elapsed().as_nanos() as u64;
                        if i < count {
                            out.push((now - sent_rx[i].load(Ordering::SeqCst)) as f64 / 1e3);
                        }
                    }
                }
            };
        }
        if weights {
            let sub = services::weights_subscriber(&node, &run_rx)?;
            drain!(sub);
        } else {
            let sub = services::segment_subscriber(&node, &run_rx)?;
            drain!(sub);
        }
        Ok(out)
    });
    let node = services::node(run, "bench-tx")?;
    let notifier = if weights {
        services::weights_notifier(&node, run)?
    } else {
        services::segment_notifier(&node, run)?
    };
    let mut payload: Vec<f32> = vec![0.25; len];
    while ready.load(Ordering::SeqCst) == 0 {
        std::thread::sleep(Duration::from_millis(5));
    }
    std::thread::sleep(Duration::from_millis(100));
    let period = Duration::from_millis(if weights { 5 } else { 1 });
    if weights {
        let publisher = services::weights_publisher(&node, run, len)?;
        let _ = publisher.update_connections();
        for i in 0..count {
            sent[i].store(base.elapsed().as_nanos() as u64, Ordering::SeqCst);
            let mut s = publisher
                .loan_slice_uninit(len)
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            *s.user_header_mut() = WeightsHeader {
                magic: MAGIC,
                version: WIRE_VERSION,
                weights_version: i as u64 + 1,
                param_count: len as u32,
                ..Default::default()
            };
            // As the predictor: one copy from its flat parameter buffer into the loan.
            payload[0] = i as f32;
            s.write_from_slice(&payload)
                .send()
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            let _ = notifier.notify();
            std::thread::sleep(period);
        }
    } else {
        let publisher = services::segment_publisher(&node, run, len)?;
        for i in 0..count {
            sent[i].store(base.elapsed().as_nanos() as u64, Ordering::SeqCst);
            let mut s = publisher
                .loan_slice_uninit(len)
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            *s.user_header_mut() = SegmentHeader {
                magic: MAGIC,
                version: WIRE_VERSION,
                segment_id: i as u64,
                len: 50,
                obs_dim: obs as u32,
                act_dim: act as u32,
                nq: nq as u32,
                ..Default::default()
            };
            // As the agent: written in place into the loaned payload.
            payload[0] = i as f32;
            s.payload_mut().write_copy_of_slice(&payload);
            // SAFETY: the loan is `len` elements and all of them were just written.
            unsafe { s.assume_init() }
                .send()
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            let _ = notifier.notify();
            std::thread::sleep(period);
        }
    }
    let mut lat = receiver
        .join()
        .map_err(|_| anyhow::anyhow!("receiver panicked"))??;
    if lat.len() < count / 2 {
        bail!("only {} of {count} {what} messages arrived", lat.len());
    }
    Ok((percentile(&mut lat, 0.5), percentile(&mut lat, 0.99)))
}

fn wait_updates(run: &Path, n: usize, timeout: Duration) -> anyhow::Result<()> {
    let start = Instant::now();
    loop {
        let rows = std::fs::read_to_string(run.join("metrics.csv"))
            .unwrap_or_default()
            .lines()
            .filter(|l| l.contains(",charts/learning_rate,"))
            .count();
        if rows > n {
            return Ok(());
        }
        if start.elapsed() > timeout {
            bail!(
                "{} logged {rows} updates in {timeout:?}; see its logs/",
                run.display()
            );
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// The agent's SPS in a three-process run of `config` in `run` (`deploy/rlhps run --detach`) over
/// `iterations` updates, with the mean episode length over them; with `person`, a scripted person
/// answers on the run's page meanwhile; with `true_reward`, the agent trains on the true reward
/// (the same-workload row).
fn pipeline_sps(
    repo: &Path,
    bin_dir: &Path,
    run: &Path,
    config: &Path,
    iterations: usize,
    person: bool,
    true_reward: bool,
) -> anyhow::Result<(f64, usize, f64)> {
    let envs: &[(&str, &str)] = if true_reward {
        &[("RLHPS_BENCH_TRAIN_ON_TRUE_REWARD", "1")]
    } else {
        &[]
    };
    crate::detached::start_with(repo, bin_dir, run, config, envs)?;
    let done = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let answering = person.then(|| {
        let (run, done) = (run.to_path_buf(), Arc::clone(&done));
        std::thread::spawn(move || -> anyhow::Result<usize> {
            let dir = rlhps_shared::dir::RunDir::new(&run);
            let start = Instant::now();
            let url = loop {
                if let Some(u) = dir.read_labeler_status().and_then(|s| s.url) {
                    break u;
                }
                if done.load(Ordering::Relaxed) || start.elapsed() > Duration::from_secs(120) {
                    bail!("no page address in {}", run.display());
                }
                std::thread::sleep(Duration::from_millis(200));
            };
            Ok(crate::person::answer_until(&url, 0.0, u64::MAX, &done, start)?.answers)
        })
    });
    let waited = wait_updates(run, iterations + 1, Duration::from_secs(600));
    // The person stops first (its last request finishes while the page is up), then the run.
    done.store(true, Ordering::Relaxed);
    let answered = answering.map(|h| {
        h.join()
            .map_err(|_| anyhow::anyhow!("the scripted person panicked"))
    });
    crate::detached::stop(repo, bin_dir, run);
    if let Some(answers) = answered {
        eprintln!(
            "scripted person: {} answers on the human run's page",
            answers??
        );
    }
    waited?;
    sps_and_episode_length(run)
}

/// Runs the benchmark; `bin_dir` holds the release binaries, `repo` the checkout.
pub fn run(
    repo: &Path,
    bin_dir: &Path,
    iterations: usize,
    engine: rlhps_shared::config::TrainingEngine,
    cadence: Cadence,
) -> anyhow::Result<PipelineReport> {
    let Cadence {
        interval_secs: round_interval,
        duty: round_duty,
        every_labels: round_every_labels,
        keep_freed_memory,
    } = cadence;
    if !(round_interval >= 0.0 && round_interval.is_finite()) {
        bail!("--round-interval must be a finite number of seconds >= 0, not {round_interval}");
    }
    if !(round_duty > 0.0 && round_duty <= 1.0) {
        bail!("--round-duty must be a share of wall time in (0, 1], not {round_duty}");
    }
    let engine_name = match engine {
        rlhps_shared::config::TrainingEngine::Candle => "candle",
        rlhps_shared::config::TrainingEngine::Plain => "plain",
    };
    let predictor = format!(
        "[predictor]\nengine = \"{engine_name}\"\nround_interval_secs = {round_interval:?}\nround_duty = {round_duty:?}\nround_every_labels = {round_every_labels}\nkeep_freed_memory = {keep_freed_memory}\n"
    );
    let tmp: PathBuf =
        std::env::temp_dir().join(format!("rlhps-bench-pipeline-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp)?;
    let config = tmp.join("bench.toml");
    std::fs::write(
        &config,
        format!(
            "env = \"hopper\"\nseed = 1\n[agent]\ntotal_timesteps = 1000000\n[labeler]\nkind = \"oracle\"\ntotal_labels = 1400\n{predictor}"
        ),
    )?;

    // PPO alone.
    let alone = tmp.join("alone");
    let status = Command::new(bin_dir.join("rlhps-agent"))
        .args([
            "train",
            "--run",
            alone.to_str().unwrap_or_default(),
            "--config",
            config.to_str().unwrap_or_default(),
            "--reward",
            "true",
            "--quiet",
        ])
        .arg("--max-iterations")
        .arg((iterations + 1).to_string())
        .env("RAYON_NUM_THREADS", "1")
        .stderr(std::process::Stdio::null())
        .status()?;
    if !status.success() {
        bail!("rlhps-agent (PPO alone) failed");
    }
    let (alone_sps, _, alone_length) = sps_and_episode_length(&alone)?;

    // The same agent in the three-process run.
    let (pipe_sps, timed, pipe_length) = pipeline_sps(
        repo,
        bin_dir,
        &tmp.join("pipe"),
        &config,
        iterations,
        false,
        false,
    )?;
    // ... and on PPO alone's workload.
    let (same_sps, _, same_length) = pipeline_sps(
        repo,
        bin_dir,
        &tmp.join("same"),
        &config,
        iterations,
        false,
        true,
    )?;
    // And with a person's labeler: the page's renderer drawing clips on the second core for a
    // scripted person who answers each pair as soon as it is shown; `pace = "free"`, so that
    // the agent's speed is measured, not the person's.
    let human_config = tmp.join("human.toml");
    std::fs::write(
        &human_config,
        format!(
            "env = \"hopper\"\nseed = 1\n[agent]\ntotal_timesteps = 1000000\npace = \"free\"\n[labeler]\nkind = \"human\"\ntotal_labels = 1400\n[labeler.human]\nport = 0\n{predictor}"
        ),
    )?;
    let (human_sps, _, _) = pipeline_sps(
        repo,
        bin_dir,
        &tmp.join("human"),
        &human_config,
        iterations,
        true,
        false,
    )?;

    let lat = latencies(&tmp.join("latency"))?;
    let (fwd_plain, fwd_candle) = reward_forward(30)?;
    let _ = std::fs::remove_dir_all(&tmp);
    Ok(PipelineReport {
        ppo_alone_sps: alone_sps,
        pipeline_sps: pipe_sps,
        sps_ratio: pipe_sps / alone_sps,
        pipeline_same_workload_sps: same_sps,
        same_workload_sps_ratio: same_sps / alone_sps,
        mean_episode_length: [alone_length, pipe_length, same_length],
        pipeline_human_sps: human_sps,
        human_sps_ratio: human_sps / alone_sps,
        segment_latency_us_median: lat.segment_us_median,
        segment_latency_us_p99: lat.segment_us_p99,
        weights_latency_us_median: lat.weights_us_median,
        weights_latency_us_p99: lat.weights_us_p99,
        segment_latency_us_p99_polled: lat.segment_us_p99_polled,
        weights_latency_us_p99_polled: lat.weights_us_p99_polled,
        reward_forward_ms_plain: fwd_plain,
        reward_forward_ms_candle: fwd_candle,
        iterations: timed,
        predictor_engine: engine,
        round_interval_secs: round_interval,
        round_duty,
        round_every_labels,
        keep_freed_memory,
    })
}
