//! `rlhps-bench render`: the human labeler's clips.
//!
//! - `frames`: per robot, frames drawn per second on one thread at the page's size (320x240 by
//!   default), MuJoCo offscreen on the CPU (`rlhps_render`, offsamples 0, shadowsize 1024), from
//!   qpos of a random-action episode: drawing alone, and drawing plus the JPEG strip.
//! - `pairs` (`--minutes M`): a real run (`deploy/rlhps run --labeler human`, Hopper) and a scripted
//!   person who asks for a pair, answers it after `--answer-every` seconds, and asks again; it
//!   records how many pairs were rendered and waiting ahead each time it asked (the goal: never
//!   zero), and the labeler's median / p99 from a segment's arrival to both clips ready.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rlhps_render::{ClipRenderer, RenderSize};
use rlhps_shared::envs::{Env, Robot};
use serde::Serialize;
use serde_json::{Value, json};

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

/// The page's `host:port` and its token, from the URL the labeler prints
/// (`http://HOST:PORT/?token=T`, or without the query when the run has no token).
pub(crate) fn page(url: &str) -> (String, Option<String>) {
    let rest = url.trim_start_matches("http://");
    let (hostport, query) = rest.split_once('/').unwrap_or((rest, ""));
    let token = query
        .trim_start_matches('?')
        .split('&')
        .find_map(|kv| kv.strip_prefix("token="))
        .map(str::to_string);
    (hostport.to_string(), token)
}

pub(crate) fn http(
    (base, token): &(String, Option<String>),
    method: &str,
    path: &str,
    body: Option<&str>,
) -> anyhow::Result<Value> {
    let mut s = TcpStream::connect(base).with_context(|| format!("connecting to {base}"))?;
    s.set_read_timeout(Some(Duration::from_secs(30)))?;
    let body = body.unwrap_or("");
    let auth = token
        .as_ref()
        .map(|t| format!("Authorization: Bearer {t}\r\n"))
        .unwrap_or_default();
    write!(
        s,
        "{method} {path} HTTP/1.1\r\nHost: {base}\r\n{auth}Content-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    )?;
    let mut out = String::new();
    s.read_to_string(&mut out)?;
    let json = out.split("\r\n\r\n").nth(1).unwrap_or("");
    Ok(serde_json::from_str(json).unwrap_or(Value::Null))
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
    let out = Command::new(repo.join("deploy/rlhps"))
        .args(["run", "--run"])
        .arg(&run)
        .arg("--config")
        .arg(&cfg)
        .arg("--detach")
        .env("RLHPS_BIN_DIR", bin_dir)
        .output()?;
    if !out.status.success() {
        bail!("deploy/rlhps run: {}", String::from_utf8_lossy(&out.stderr));
    }
    let result = (|| {
        let status = || -> Value {
            std::fs::read_to_string(run.join("labeler-status.json"))
                .ok()
                .and_then(|t| serde_json::from_str(&t).ok())
                .unwrap_or(Value::Null)
        };
        let url = status()["url"].as_str().unwrap_or("").to_string();
        let base = page(&url);
        let session = "benchscriptedperson";
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let start = Instant::now();
        let mut first_pair_s = None;
        let mut ready_seen = Vec::new();
        let mut zero = 0;
        while start.elapsed().as_secs_f64() < minutes * 60.0 {
            let d = http(&base, "GET", &format!("/api/pair?session={session}"), None)?;
            let Some(id) = d["pair"]["id"].as_str().map(str::to_string) else {
                if first_pair_s.is_some() {
                    zero += 1;
                }
                std::thread::sleep(Duration::from_millis(200));
                continue;
            };
            // Ready ahead: waiting beside the one this page now shows.
            let ready = d["progress"]["ready"].as_u64().unwrap_or(0) as usize;
            if first_pair_s.is_none() {
                first_pair_s = Some(start.elapsed().as_secs_f64());
            } else {
                ready_seen.push(ready);
            }
            std::thread::sleep(Duration::from_secs_f64(every));
            let body = json!({"session": session, "pair": id, "z": rng.random_range(0.0..=1.0)});
            let r = http(&base, "POST", "/api/answer", Some(&body.to_string()))?;
            if r["saved"] != json!(true) {
                bail!("answer refused: {r}");
            }
        }
        let s = status();
        let mut sorted = ready_seen.clone();
        sorted.sort_unstable();
        let pick = |q: f64| {
            sorted
                .get(((sorted.len() as f64 - 1.0) * q).round() as usize)
                .copied()
                .unwrap_or(0)
        };
        Ok(PairsReport {
            answers: ready_seen.len() + usize::from(first_pair_s.is_some()),
            answer_every_s: every,
            ready_ahead_min_median_max: [pick(0.0), pick(0.5), pick(1.0)],
            times_no_pair_ready: zero,
            first_pair_s: first_pair_s.unwrap_or(f64::NAN),
            arrival_to_ready_ms: s["arrival_to_ready_ms"].clone(),
            render_ms: s["render_ms"].clone(),
            rendered_pairs: s["rendered_pairs"].clone(),
        })
    })();
    let _ = Command::new(repo.join("deploy/rlhps"))
        .arg("stop")
        .arg(&run)
        .env("RLHPS_BIN_DIR", bin_dir)
        .output();
    result
}
