//! `rlhps-bench render`: the human labeler's clips.
//!
//! - `frames`: per robot, frames drawn per second on one thread at the page's size (320x240 by
//!   default), MuJoCo offscreen on the CPU (`rlhps_render`, offsamples 0, shadowsize 1024), from
//!   qpos of a random-action episode: drawing alone, and drawing plus the JPEG strip.
//! - `pairs` (`--minutes M`): a real run (`deploy/rlhps run --labeler human`, Hopper) and a scripted
//!   person who asks for a pair, answers it after `--answer-every` seconds, and asks again; it
//!   records how many pairs were rendered and waiting ahead each time it asked (the goal: never
//!   zero), and the labeler's median / p99 from a segment's arrival to both clips ready.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rlhps_render::{ClipRenderer, RenderSize};
use rlhps_shared::envs::{Env, Robot};
use serde::Serialize;
use serde_json::Value;

use crate::person::{answer_until, min_median_max};

/// One robot's row of `render frames`.
#[derive(Debug, Serialize)]
pub struct FrameRow {
    /// Robot.
    pub robot: String,
    /// Frames drawn per second (draw + read back).
    pub frames_per_s: f64,
    /// Frames per second including the JPEG strip.
    pub frames_per_s_with_jpeg: f64,
    /// KiB of JPEG per frame.
    pub jpeg_kib_per_frame: f64,
}

/// Frames per second per robot on this thread.
pub fn frames(robots: &[Robot], frames: usize, size: RenderSize) -> anyhow::Result<Vec<FrameRow>> {
    let mut rows = Vec::new();
    for &robot in robots {
        let mut r = ClipRenderer::new(robot, size)?;
        let mut env = Env::new(robot, 1)?;
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut obs = vec![0.0; env.obs_dim()];
        env.reset(&mut obs)?;
        let mut qpos = Vec::new();
        for _ in 0..frames {
            let a: Vec<f64> = env
                .action_low()
                .iter()
                .zip(env.action_high())
                .map(|(&l, &h)| rng.random_range(l..=h))
                .collect();
            let step = env.step(&a, &mut obs)?;
            qpos.extend(env.qpos().iter().map(|&q| q as f32));
            if step.terminated || step.truncated {
                env.reset(&mut obs)?;
            }
        }
        let nq = r.nq();
        r.render_pose(&qpos[..nq])?; // warm-up
        let t = Instant::now();
        for f in 0..frames {
            r.render_pose(&qpos[f * nq..(f + 1) * nq])?;
        }
        let draw = t.elapsed().as_secs_f64();
        // The strip draws every frame_stride-th step: time frames' worth of drawn frames.
        let stride = rlhps_render::frame_stride(r.dt());
        let mut strided = Vec::with_capacity(frames * stride * nq);
        while strided.len() < frames * stride * nq {
            strided.extend_from_slice(&qpos);
        }
        strided.truncate(frames * stride * nq);
        let t = Instant::now();
        let strip = r.render_clip(&strided)?;
        let with_jpeg = t.elapsed().as_secs_f64();
        rows.push(FrameRow {
            robot: robot.name().into(),
            frames_per_s: frames as f64 / draw,
            frames_per_s_with_jpeg: strip.frames as f64 / with_jpeg,
            jpeg_kib_per_frame: strip.jpeg.len() as f64 / 1024.0 / strip.frames as f64,
        });
    }
    Ok(rows)
}

/// What `render pairs` measured.
#[derive(Debug, Serialize)]
pub struct PairsReport {
    /// Answers given.
    pub answers: usize,
    /// Seconds between answers.
    pub answer_every_s: f64,
    /// Pairs rendered and waiting behind the one shown, each time the person asked: minimum,
    /// median, maximum.
    pub ready_ahead_min_median_max: [usize; 3],
    /// Times the person asked and no pair was ready, so they waited (after the first pair).
    pub times_no_pair_ready: usize,
    /// Seconds until the first pair was shown.
    pub first_pair_s: f64,
    /// Median and p99 ms from a pair's newer segment arriving to both clips ready.
    pub arrival_to_ready_ms: Value,
    /// Median and p99 ms from hand-over to the renderer to both clips ready.
    pub render_ms: Value,
    /// Pairs rendered.
    pub rendered_pairs: Value,
}

/// Runs the scripted person against a real run for `minutes`.
pub fn pairs(repo: &Path, bin_dir: &Path, minutes: f64, every: f64) -> anyhow::Result<PairsReport> {
    let root = std::env::temp_dir().join(format!("rlhps-bench-render-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root)?;
    let cfg = root.join("bench.toml");
    std::fs::write(
        &cfg,
        "env = \"hopper\"\n[agent]\ntotal_timesteps = 20000000\n[labeler]\nkind = \"human\"\ntotal_labels = 1400\n[labeler.human]\nport = 0\n",
    )?;
    let run = root.join("run");
    crate::detached::start(repo, bin_dir, &run, &cfg)?;
    let result = (|| {
        let status = || -> Value {
            std::fs::read_to_string(run.join("labeler-status.json"))
                .ok()
                .and_then(|t| serde_json::from_str(&t).ok())
                .unwrap_or(Value::Null)
        };
        let url = status()["url"].as_str().unwrap_or("").to_string();
        // The scripted person answers until `minutes` have passed.
        let done = AtomicBool::new(false);
        let start = Instant::now();
        let answered = std::thread::scope(|scope| {
            let person = scope.spawn(|| answer_until(&url, every, u64::MAX, &done, start));
            std::thread::sleep(Duration::from_secs_f64(minutes * 60.0));
            done.store(true, Ordering::Relaxed);
            person
                .join()
                .map_err(|_| anyhow::anyhow!("the scripted person panicked"))?
        })?;
        let s = status();
        Ok(PairsReport {
            answers: answered.answers,
            answer_every_s: every,
            ready_ahead_min_median_max: min_median_max(answered.ready_seen),
            times_no_pair_ready: answered.no_pair_ready,
            first_pair_s: answered.first_pair_s,
            arrival_to_ready_ms: s["arrival_to_ready_ms"].clone(),
            render_ms: s["render_ms"].clone(),
            rendered_pairs: s["rendered_pairs"].clone(),
        })
    })();
    crate::detached::stop(repo, bin_dir, &run);
    result
}
