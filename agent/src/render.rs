//! `rlhps-agent render`: a short video of a run's trained policy. The latest checkpoint of the run
//! folder drives one deterministic episode (the policy's mean action) on the true environment, cut
//! at `--max-steps`; the human labeler's renderer ([`rlhps_render::ClipRenderer`], Gymnasium's
//! camera) draws every [`rlhps_render::frame_stride`]-th pose, and the frames go into one animated
//! WebP.
//!
//! Why animated WebP (`reference/rendering.md`, measured on this machine kind): it plays in every
//! browser's `<img>` and in image viewers with no player; libwebp's encoder costs ~4 ms a frame
//! against ~30 ms to draw one, so H.264 (1.6 ms a frame, about half the size) would save under a
//! tenth of the time while adding openh264's C++ build and an MP4 muxer; GIF is larger and slower;
//! `image`'s own WebP encoder is lossless and still-only.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;
use tracing::info;

use rlhps_render::{ClipRenderer, RenderSize, frame_stride};
use rlhps_shared::config::RunConfig;

use crate::checkpoint;
use crate::ppo::Trainer;

/// The video's file name in the run folder when `--out` is not given.
pub const DEFAULT_FILE: &str = "policy.webp";
/// WebP quality (0-100): 80 measured 34+ dB on these scenes at ~300 KiB per 38 frames.
const QUALITY: f32 = 80.0;

/// `rlhps-agent render`.
#[derive(Args, Debug, Clone)]
pub struct RenderArgs {
    /// Run folder holding checkpoint.safetensors and config.toml.
    #[arg(long)]
    pub run: PathBuf,
    /// The animated WebP to write (default: RUN/policy.webp).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Steps of the episode at most (Hopper: 300 steps are 2.4 s).
    #[arg(long, default_value_t = 300)]
    pub max_steps: usize,
    /// Seed of the episode's reset noise.
    #[arg(long, default_value_t = 12345)]
    pub seed: u64,
    /// Frame width in pixels.
    #[arg(long, default_value_t = 480)]
    pub width: usize,
    /// Frame height in pixels.
    #[arg(long, default_value_t = 360)]
    pub height: usize,
}

/// What was written.
#[derive(Debug, Clone, PartialEq)]
pub struct Video {
    /// The file.
    pub path: PathBuf,
    /// Frames in it.
    pub frames: usize,
    /// Environment steps of the episode.
    pub steps: usize,
    /// The episode's true return.
    pub ret: f64,
    /// Frames per second of real time.
    pub fps: f64,
}

/// The poses (qpos, `[steps + 1, nq]`, the reset pose first) and true return of one deterministic
/// episode of the run's saved policy, at most `max_steps` steps.
fn episode(run: &Path, max_steps: usize, seed: u64) -> anyhow::Result<(Trainer, Vec<f32>, f64)> {
    let config_path = run.join(rlhps_shared::dir::CONFIG);
    if !config_path.is_file() {
        bail!(
            "{} is not a run folder (no config.toml): give the folder of a run, e.g. runs/<name>",
            run.display()
        );
    }
    let ckpt = run.join(checkpoint::FILE);
    if !ckpt.is_file() {
        bail!(
            "{} has no {}: train it first (deploy/rlhps train --run {}, or deploy/rlhps run)",
            run.display(),
            checkpoint::FILE,
            run.display()
        );
    }
    let config = RunConfig::load(&config_path)?;
    let mut trainer = Trainer::new(config)?;
    let loaded = checkpoint::read(&ckpt)?;
    checkpoint::load_policy(&mut trainer, &loaded)?;
    let mut actor = trainer.policy.snapshot()?;
    let env = &mut trainer.env;
    env.seed(seed);
    let (low, high) = (env.action_low().to_vec(), env.action_high().to_vec());
    let mut raw = vec![0.0; env.obs_dim()];
    let mut obs = vec![0.0f32; env.obs_dim()];
    let mut action = vec![0.0f32; env.act_dim()];
    let mut clipped = vec![0.0f64; env.act_dim()];
    env.reset(&mut raw)?;
    let mut qpos: Vec<f32> = env.qpos().iter().map(|&q| q as f32).collect();
    let mut ret = 0.0;
    for _ in 0..max_steps {
        trainer.obs_norm.normalize(&raw, &mut obs);
        actor.mean(&obs, &mut action);
        for (k, c) in clipped.iter_mut().enumerate() {
            *c = f64::from(action[k]).clamp(low[k], high[k]);
        }
        let s = env.step(&clipped, &mut raw)?;
        ret += s.reward;
        qpos.extend(env.qpos().iter().map(|&q| q as f32));
        if s.terminated || s.truncated {
            break;
        }
    }
    Ok((trainer, qpos, ret))
}

/// Renders the run's policy into an animated WebP (see the module doc).
pub fn render(args: &RenderArgs) -> anyhow::Result<Video> {
    if args.max_steps == 0 {
        bail!("--max-steps must be at least 1");
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| args.run.join(DEFAULT_FILE));
    let (trainer, qpos, ret) = episode(&args.run, args.max_steps, args.seed)?;
    let robot = trainer.env.robot();
    let size = RenderSize {
        width: args.width,
        height: args.height,
    };
    let mut renderer = ClipRenderer::with_spec(robot, trainer.env.spec(), size)?;
    let nq = renderer.nq();
    let poses = qpos.len() / nq;
    let stride = frame_stride(renderer.dt());
    let frame_ms = renderer.dt() * stride as f64 * 1000.0;
    let frame_bytes = size.width * size.height * 3;
    let mut rgb: Vec<Vec<u8>> = Vec::new();
    for t in (0..poses).step_by(stride) {
        let frame = renderer.render_pose(&qpos[t * nq..(t + 1) * nq])?;
        rgb.push(frame[..frame_bytes.min(frame.len())].to_vec());
    }
    let mut config = webp::WebPConfig::new()
        .map_err(|()| anyhow::anyhow!("libwebp refused its default encoder settings"))?;
    config.quality = QUALITY;
    config.lossless = 0;
    let (w, h) = (size.width as u32, size.height as u32);
    let mut enc = webp::AnimEncoder::new(w, h, &config);
    enc.set_loop_count(0); // loop forever
    let at = |i: usize| (i as f64 * frame_ms).round() as i32;
    for (i, f) in rgb.iter().enumerate() {
        enc.add_frame(webp::AnimFrame::from_rgb(f, w, h, at(i)));
    }
    // libwebp ends the animation at the last frame's timestamp (the webp crate closes it with
    // 0), which would show the last frame for 1 ms: repeat it once at the end time.
    if let Some(last) = rgb.last() {
        enc.add_frame(webp::AnimFrame::from_rgb(last, w, h, at(rgb.len())));
    }
    let data = enc
        .try_encode()
        .map_err(|e| anyhow::anyhow!("encoding the animated WebP: {e:?}"))?;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    // A new file renamed into place: a viewer never reads half a video.
    let tmp = out.with_extension("webp.tmp");
    std::fs::write(&tmp, &*data).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, &out).with_context(|| format!("writing {}", out.display()))?;
    let video = Video {
        path: out,
        frames: rgb.len(),
        steps: poses - 1,
        ret,
        fps: 1000.0 / frame_ms,
    };
    info!(
        run = %args.run.display(),
        robot = robot.name(),
        steps = video.steps,
        frames = video.frames,
        fps = format!("{:.1}", video.fps),
        true_return = format!("{:.1}", video.ret),
        kib = data.len() / 1024,
        "wrote {}",
        video.path.display()
    );
    Ok(video)
}
